"""Compiled blocks of fixed steps: many intervals of a simulation in one call
of machine code, kept for the process, and called on numpy arrays.

A consumer of :func:`~mrsuspension.simulation.stepper.fixed_step` writes
one interval as a CasADi function of its state (the fit: one measured
interval of a stroke; the closed loop: one control period, its law and its
step). :func:`compiled_blocks` repeats it with ``mapaccum`` over blocks of
fixed sizes, compiles them (:mod:`~mrsuspension.simulation.native`) into one
library, and keeps them in :data:`CACHE` by the consumer's structure key, so
every run of the same structure reuses them. :func:`buffered_call` calls a
block on numpy arrays without converting them to CasADi's matrices.

What each consumer keeps: the fit, its blocks of 256 measured intervals, its
multi-lane calls and its tests' padding
(:mod:`~mrsuspension.identify.problem`); the closed loop, its block sizes,
which block runs next and the fallback of a period whose Newton iteration
did not converge (:func:`~mrsuspension.simulation.stepper.converged`) to
the adaptive kernel (:mod:`~mrsuspension.control.feedback`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Hashable, Sequence

import casadi as ca
import numpy as np

from ..cache import BoundedCache
from .native import native, native_many

__all__ = ["CompiledBlocks", "compiled_blocks", "dense_outputs", "buffered_call", "CACHE"]

#: The compiled blocks of the process (and the fit's interval functions that
#: build them), by structure: the closed loop keeps one entry per model,
#: controller, period, substeps and delay (32 before they shared this cache),
#: a fit about three per model and substep count (its intervals, and their
#: plain and sensitivity blocks; 16 models before).
CACHE = BoundedCache(96)


def dense_outputs(F: ca.Function) -> ca.Function:
    """``F`` with every output dense, as :meth:`casadi.Function.buffer`
    writes nonzeros only (a model without states has no Newton residual:
    Bingham's fit block gives 3 of its 4 rows); ``F`` itself when its outputs
    are dense already."""
    if all(F.sparsity_out(i).is_dense() for i in range(F.n_out())):
        return F
    ins = [ca.MX.sym(F.name_in(i), F.sparsity_in(i)) for i in range(F.n_in())]
    return ca.Function(F.name() + "_dense", ins, [ca.densify(o) for o in F.call(ins)])


class CompiledBlocks:
    """Blocks of one interval function, by size: ``blocks[m]`` repeats the
    interval ``m`` times (``mapaccum``: its first ``accumulate`` outputs feed
    its first inputs, the others are stacked by interval).

    Built by :func:`compiled_blocks`, which says what ``whole`` and
    ``compiled`` mean.

    Attributes
    ----------
    one : casadi.Function
        The interval function (compiled alone where the blocks are not
        compiled whole).
    native : bool
        Whether the blocks run machine code (every block compiled whole, or
        the interval compiled alone).
    """

    def __init__(self, one: ca.Function, sizes: Sequence[int], names: Sequence[str], whole: bool, compiled: bool,
                 accumulate: int, name: str):
        self.sizes, self.accumulate, self._name = tuple(sizes), int(accumulate), name
        self._made: dict = {}
        if whole:
            gen = ca.CodeGenerator(one.name(), {"with_header": False})
            gen.add(one)

            def build():  # (a mapaccum of 1 is the interval itself, under its own name)
                return [self._repeat(one, nm, b) for nm, b in zip(names, self.sizes)]
            # keyed by the interval's C (which, with the sizes and names, determines the
            # blocks' C): the mapaccum of a thousand periods, 0.4 s to build, is built only
            # when the library is
            made = native_many(build, names=list(names),
                               identity="\0".join(["mapaccum", *map(str, self.sizes), gen.dump()]))
            self._made.update(zip(self.sizes, made))
            self.native = all(f.is_a("External") for f in made)
        elif compiled:
            one = native(one)
            self.native = one.is_a("External")
        else:
            self.native = False
        self.one = one

    def _repeat(self, one: ca.Function, name: str, m: int) -> ca.Function:
        if m == 1:
            return ca.Function(name, one.mx_in(), one.call(one.mx_in()))
        return self._mapaccum(one, name, m)

    def _mapaccum(self, one: ca.Function, name: str, m: int) -> ca.Function:
        return one.mapaccum(name, m) if self.accumulate == 1 else one.mapaccum(name, m, self.accumulate)

    def __getitem__(self, m: int) -> ca.Function:
        """The block of ``m`` intervals: compiled whole if ``m`` is one of
        the sizes and the blocks are, else CasADi's virtual machine stepping
        a ``mapaccum`` of :attr:`one`."""
        hit = self._made.get(m)
        if hit is None:
            hit = self._made[m] = self._mapaccum(self.one, self._name, m)
        return hit

    def dense(self, m: int) -> ca.Function:
        """The block of ``m`` intervals with every output dense (:func:`dense_outputs`)."""
        key = ("dense", m)
        hit = self._made.get(key)
        if hit is None:
            hit = self._made[key] = dense_outputs(self[m])
        return hit


def compiled_blocks(key: Hashable | None, one: Callable[[], ca.Function], sizes: Sequence[int],
                    names: Sequence[str], *, whole: bool = True, compiled: bool = True, accumulate: int = 1,
                    name: str = "intervals", cache=None) -> CompiledBlocks:
    """Blocks of ``sizes`` intervals of ``one()``, built once per ``key``.

    Parameters
    ----------
    key : hashable or None
        Everything that determines ``one()`` (a model's serialised
        equations, the step's settings, the law's graph...): runs with
        equal keys share the blocks. ``None``: built anew and not kept (a
        graph that cannot be keyed).
    one : callable
        Returns the interval function, called only when the key is new.
    sizes : sequence of int
        Block sizes [intervals] compiled ahead.
    names : sequence of str
        The compiled blocks' names, one per size (they name the functions in
        the library).
    whole : bool
        Every size compiled whole into one library, its loop over the
        intervals in C (with ``mapaccum``), the default; where no native
        code is available (:func:`~mrsuspension.simulation.native.native_available`),
        the same blocks run in CasADi's virtual machine. ``False``: the
        interval alone is compiled (``compiled``) and the virtual machine
        steps a ``mapaccum`` of it.
    compiled : bool
        With ``whole=False``: compile the interval alone (default), or not
        at all (a graph that calls a solver CasADi cannot generate C for).
    accumulate : int
        Outputs of ``one`` fed back as its first inputs (``mapaccum``'s).
    name : str
        The name of blocks of sizes not among ``sizes``.
    cache : mapping, optional
        Where the blocks are kept (default :data:`CACHE`).

    Returns
    -------
    CompiledBlocks
    """
    def make():
        return CompiledBlocks(one(), sizes, names, whole, compiled, accumulate, name)
    if key is None:
        return make()
    cache = CACHE if cache is None else cache
    full = (key, tuple(sizes), tuple(names), bool(whole), bool(compiled), int(accumulate))
    hit = cache.get(full)
    if hit is None:
        hit = cache[full] = make()
    return hit


def buffered_call(F: ca.Function, args) -> list[np.ndarray]:
    """``F(*args)`` as numpy arrays, through a call buffer: the arguments'
    memory is handed to ``F`` as it is and the results written into numpy
    arrays, with no conversion to and from CasADi's matrices (15-25 % of a
    closed-loop run, measured). Dense inputs and outputs only (a sparse one:
    the plain call).

    Parameters
    ----------
    F : casadi.Function
        Typically a block of :func:`compiled_blocks`.
    args : sequence of array_like
        ``F``'s inputs, each ``r x c`` as ``F`` takes it (or ``r`` values
        for an input of ``c`` equal columns, repeated once per run).

    Returns
    -------
    list of numpy.ndarray
        ``F``'s outputs, ``r x c`` each.

    Raises
    ------
    ValueError
        An input has the wrong number of values (named by its index).
    RuntimeError
        ``F`` returned a failure flag.
    """
    mine = _BUFFERS.__dict__.setdefault("by_function", BoundedCache(64))  # a buffer is one call's memory: one per thread
    hit = mine.get(id(F))
    if hit is None or hit[0] is not F:
        dense = all(F.sparsity_in(i).is_dense() for i in range(F.n_in())) and \
            all(F.sparsity_out(i).is_dense() for i in range(F.n_out()))
        hit = (F, *(F.buffer() if dense else (None, None)),
               [F.size_in(i) for i in range(F.n_in())], [F.size_out(i) for i in range(F.n_out())], {})
        mine[id(F)] = hit
    _, buf, trigger, shapes_in, shapes_out, tiled = hit
    if buf is None:
        return [np.asarray(r, dtype=float) for r in F(*args)]
    keep = []
    for i, (a, (r, c)) in enumerate(zip(args, shapes_in)):
        a = np.asarray(a, dtype=float)
        if a.size == r and c > 1:  # one column for all (as the plain call repeats it)
            # the parameters, the same at every call of a run: repeated once
            last = tiled.get(i)
            if last is None or not np.array_equal(last[0], a.reshape(-1)):
                last = tiled[i] = (a.reshape(-1).copy(), np.ascontiguousarray(np.broadcast_to(a.reshape(-1), (c, r))))
            keep.append(last[1])
            buf.set_arg(i, memoryview(last[1]))
            continue
        elif a.size != r * c:
            raise ValueError(f"{F.name()}: input {i} has {a.size} values, not {r} x {c}")
        else:
            # CasADi's matrices are column-major: the memory of a C-ordered c x r array
            a = a.reshape(r, c).T if a.ndim == 2 else a
        a = np.ascontiguousarray(a)
        keep.append(a)
        buf.set_arg(i, memoryview(a))
    outs = []
    for i, (r, c) in enumerate(shapes_out):
        o = np.empty((c, r))
        outs.append(o)
        buf.set_res(i, memoryview(o))
    trigger()
    flag = buf.ret()
    if flag:
        raise RuntimeError(f"{F.name()} failed (return flag {flag})")
    return [o.T for o in outs]


#: Call buffers by thread and function.
_BUFFERS = threading.local()
