"""The least-squares problem of a fit: each measured test simulated along its
stroke and command by the fixed implicit step, in compiled blocks, with the
residual scaled by the test's force spread and its exact Jacobian
(:class:`LeastSquares`), over parameters scaled to unit magnitude
(:func:`to_theta`).

Who does what: the simulation layer owns the step
(:func:`~mrsuspension.simulation.stepper.fixed_step`), its stage times
(:func:`~mrsuspension.simulation.stepper.stage_times`), the test of a
converged step (:func:`~mrsuspension.simulation.stepper.converged`) and the
compiled, cached blocks (:func:`~mrsuspension.simulation.blocks.compiled_blocks`).
This module writes one measured interval (the stroke interpolated at its
stages, the force at its end, the sensitivities), pads each test to whole
blocks of :data:`_BLOCK` intervals and runs several tests' blocks at once
(:class:`Lanes`)."""

from __future__ import annotations

import math
import os
import time

import casadi as ca
import numpy as np

from .data import Dataset
from ..roads import cubic, hermite_coefficients
from ..checks import BadInput
from ..dampers import Damper
from ..simulation.blocks import CACHE, compiled_blocks
from ..simulation.stepper import converged, fixed_step, stage_times


def substeps_for(dataset: Dataset, max_step: float) -> int:
    return max(1, int(math.ceil(float(np.max(dataset.steps)) / max_step - 1e-9)))


def stroke_at(dataset: Dataset, substeps: int) -> np.ndarray:
    """The stroke ``(x, v)`` at every stage time of every interval, by the
    cubic Hermite interpolant of the measured displacement and velocity:
    ``2 x (2 substeps) x intervals``, stages ordered as ``fixed_step`` reads
    them (``(j + gamma) h``, ``(j + 1) h``)."""
    t, x, v = dataset.t, dataset.x, dataset.v
    dt = np.diff(t)
    _, stages = stage_times(0.0, 1.0, substeps)          # in units of a substep
    frac = stages.ravel() / substeps
    s = frac[:, None]                                    # stages x intervals
    xs, vs = cubic(hermite_coefficients(x[:-1], v[:-1] * dt, x[1:], v[1:] * dt), s, dt)
    return np.stack([xs, vs])


#: Intervals per compiled block: one size for every test (the last block
#: of a test is padded with empty intervals, dt = 0, which leave the state
#: as it is), so a model needs two compiled functions whatever the data.
_BLOCK = 256


class Blocks:
    """The simulation of a damper along measured intervals, in compiled
    blocks that do not depend on the data: the stroke, the times and the
    command are inputs, so one model's blocks serve every test (and are
    cached on disk by :mod:`~mrsuspension.simulation.native`).

    With sensitivities each interval also carries ``dx/dp`` forward
    (``S' = (dx_end/dx) S + dx_end/dp``, exact derivatives of the step) and
    gives ``df/dp`` of its force; the block accumulates them over its
    intervals, and blocks chain in Python."""

    def __init__(self, damper: Damper, substeps: int, newton_steps: int | None = None, key=None):
        dae = damper.dae()
        if dae.explicit_algebraic() is None:
            raise BadInput(f"damper model {damper.model!r} has implicit algebraic variables, which the fit's "
                             f"fixed step does not solve")
        self.substeps = ns = substeps
        self.newton_steps = newton_steps
        step = fixed_step(dae, None, ns, newton_steps=newton_steps)
        out = dae.eliminate_algebraic(dae.output)
        self.force = ca.Function("force", [dae.t, dae.x, dae.p, dae.u], [out[0]])
        self._force_jacobian = ca.Function("force_jacobian", [dae.t, dae.x, dae.p, dae.u],
                                           [ca.jacobian(out[0], dae.x), ca.jacobian(out[0], dae.p)])
        self._dae = dae
        self.nx, self.np = nx, npar = dae.x.numel(), dae.p.numel()
        X = ca.MX.sym("x", nx)
        P = ca.MX.sym("p", npar)
        t, dt, c = ca.MX.sym("t"), ca.MX.sym("dt"), ca.MX.sym("command")
        S = ca.MX.sym("stroke", 4 * ns)                  # vec of the 2 x 2ns stage strokes
        Sm = ca.reshape(S, 2, 2 * ns)
        x_end, res = step(X, P, t, ca.vertcat(ca.repmat(c, 1, 2 * ns), Sm), dt)
        f_end = self.force(t + dt, x_end, P, ca.vertcat(c, Sm[:, -1]))
        self._plain = ca.Function("fit_interval", [X, P, t, dt, S, c], [x_end, ca.vertcat(f_end, res)])
        self._step = (X, P, t, dt, S, c)
        # what determines the intervals: the model's structure and substeps
        self.key = ("fit", _structure(damper), ns) if key is None else key
        self.lanes: dict = {}  # free -> LaneChoice

    def _sensitivities(self, free: tuple) -> ca.Function:
        """The interval with ``dx/dp`` carried forward for the free parameters
        only (the cost of forward sensitivities grows with their number), by
        the step's own stage sensitivities (:func:`fixed_step`)."""
        X, P, t, dt, S, c, *_ = self._step
        ns, nx, nf = self.substeps, self.nx, len(free)
        dae = self._dae
        step = fixed_step(dae, None, ns, sensitivities=free, newton_steps=self.newton_steps)
        Sm = ca.reshape(S, 2, 2 * ns)
        Sx = ca.MX.sym("dx_dp", nx, nf)
        x_end, Sx_end, res = step(X, Sx, P, t, ca.vertcat(ca.repmat(c, 1, 2 * ns), Sm), dt)
        u_end = ca.vertcat(c, Sm[:, -1])
        f_end = self.force(t + dt, x_end, P, u_end)
        fx, fp = self._force_jacobian(t + dt, x_end, P, u_end)
        df = fx @ Sx_end + fp[:, list(free)]
        return ca.Function("fit_interval_sens", [ca.vertcat(X, ca.vec(Sx)), P, t, dt, S, c],
                           [ca.vertcat(x_end, ca.vec(Sx_end)), ca.vertcat(f_end, res, df.T)])

    def _compiled(self, free: tuple | None):
        """The blocks of :data:`_BLOCK` intervals, plain or with the
        sensitivities of ``free``, compiled whole and kept by structure
        (:func:`~mrsuspension.simulation.blocks.compiled_blocks`)."""
        suffix = "" if free is None else "_sens"
        return compiled_blocks((*self.key, self.newton_steps, free),
                               lambda: self._plain if free is None else self._sensitivities(free),
                               (_BLOCK,), (f"fit_block{suffix}",), name=f"fit_blocks{suffix}")

    def block(self, free: tuple | None = None) -> ca.Function:
        """The compiled block: plain (``free`` None), or with the sensitivities
        of the parameters at indices ``free``."""
        return self._compiled(free)[_BLOCK]

    def dense_block(self, free: tuple | None = None) -> ca.Function:
        """:meth:`block` with every output dense, as :meth:`Function.buffer`
        writes nonzeros only (:func:`~mrsuspension.simulation.blocks.dense_outputs`)."""
        return self._compiled(free).dense(_BLOCK)


def blocks_for(damper: Damper, substeps: int) -> Blocks:
    """One :class:`Blocks` per model structure and substep count (parameter
    values are inputs), kept for the process in the simulation layer's
    cache of compiled blocks (:data:`~mrsuspension.simulation.blocks.CACHE`),
    beside its blocks: tests of one structure share it, and so its
    compiled blocks and its choice of lanes."""
    key = ("fit", _structure(damper), substeps)  # parameter values are inputs
    return CACHE.get_or_make(("fit-intervals", key), lambda: Blocks(damper, substeps, _NEWTON_STEPS, key))


def _structure(damper: Damper) -> str:
    d = damper.dae()
    return ca.Function("m", [d.t, d.x, d.z, d.p, d.u], [d.ode, d.alg, d.output]).serialize()


#: Newton steps of a stage solved by an LU on the stage Jacobian's pattern
#: before ``fast_newton`` (:func:`~mrsuspension.simulation.stepper.fixed_step`'s
#: ``newton_steps``; the closed loop's choice). Interleaved in one process on
#: the five 10 mm tests with sensitivities (load 5): 499 ms wall and 328 ms
#: CPU an evaluation against 607 and 399 by ``fast_newton`` alone; the
#: forces agree to 7e-11 of the measured spread, the Jacobians to 4e-10
#: (each stage's root to the iteration's tolerance).
_NEWTON_STEPS = 4


class StrokeSimulation:
    """One test's predicted force (and its derivative by the parameters)."""

    def __init__(self, damper: Damper, dataset: Dataset, max_step: float):
        self.dataset = dataset
        self.substeps = ns = substeps_for(dataset, max_step)
        self.blocks = blocks_for(damper, ns)
        n = dataset.n - 1
        stroke = stroke_at(dataset, ns)                 # 2 x 2ns x n
        # the inputs of every block, padded once to whole blocks with empty
        # intervals (dt = 0 leaves the state as it is), and laid out as the
        # compiled blocks read them (column-major: one row per interval), so a
        # block's inputs are contiguous slices (:func:`run_all`)
        self.count = -(-n // _BLOCK)
        total = self.count * _BLOCK

        def padded(a):  # intervals along the first axis
            return np.ascontiguousarray(np.concatenate([a, np.repeat(a[-1:], total - n, axis=0)]))

        # row i: vec of the interval's 2 x 2ns stage strokes (x, v per stage)
        self._S = padded(stroke.transpose(2, 1, 0).reshape(n, 4 * ns))
        self._t = padded(dataset.t[:-1])
        self._dt = padded(np.diff(dataset.t))
        self._dt[n:] = 0.0
        self._c = padded(dataset.command[:-1])
        rest = damper.rest_state(float(dataset.x[0]), float(dataset.command[0]))
        self._x0 = np.array([float(rest[s]) for s in damper.state_names])
        self.n = n

    def run(self, p: np.ndarray, free: tuple | None = None):
        """Forces at ``t_1 .. t_n`` [N], their derivative by ``p[free]``
        (``n x len(free)``, or None without ``free``), and whether every
        step's Newton iteration converged (:func:`~mrsuspension.simulation.stepper.converged`)."""
        return run_all([self], p, free)[0]

    def first_force(self, p) -> float:
        d = self.dataset
        return float(self.blocks.force(d.t[0], self._x0, p, [d.command[0], d.x[0], d.v[0]]))


class Lanes:
    """``lanes`` blocks of different tests in one call of the compiled block
    mapped over CasADi's own threads (``map(lanes, 'thread', lanes)``),
    through a :meth:`Function.buffer` that reads and writes numpy arrays in
    place.

    Why not Python threads, one test each, calling ``F(...)``: that call
    converts every input and output between numpy and CasADi's DM under the
    GIL (2.2 of 4.9 ms a block, measured), and the buffer's call, which
    skips the conversion (2.7 ms), holds the GIL for the whole block
    (measured: another Python thread ran during 4 % of its calls against 67 %
    of ``F(...)``'s), so it would run the threads one at a time. CasADi's
    thread map runs the lanes side by side in C with one buffer call.

    Why its own buffers, not :func:`~mrsuspension.simulation.blocks.buffered_call`
    (which the closed loop's blocks go through): they are allocated once per
    lane count and each lane's slice of every input is written in place,
    where ``buffered_call`` would need the lanes' inputs stacked into new
    arrays and allocates its outputs at every call. Measured on one lane,
    interleaved, the same bits (Spencer's model, 8 sensitivities, a 10 mm
    test's 46 blocks, load 4.4 on 2 cores): 1.10 ms CPU a block against
    1.15 ms."""

    def __init__(self, F: ca.Function, lanes: int, p: np.ndarray):
        self.F = F if lanes == 1 else F.map(lanes, "thread", lanes)
        self.lanes, B = lanes, _BLOCK
        self.buf, self.trigger = self.F.buffer()
        nxs, n_out = F.size_in(0)[0], F.size_out(1)[0]
        # column-major (r x c) CasADi matrices are C-ordered (c x r) arrays
        self.state = np.empty((lanes, nxs))
        self.p = np.ascontiguousarray(np.tile(np.asarray(p, dtype=float).ravel(), (lanes * B, 1)))
        self.t, self.dt, self.c = np.empty(lanes * B), np.empty(lanes * B), np.empty(lanes * B)
        self.S = np.empty((lanes * B, F.size_in(4)[0]))
        self.xs, self.out = np.empty((lanes * B, nxs)), np.empty((lanes * B, n_out))
        for i, a in enumerate((self.state, self.p, self.t, self.dt, self.S, self.c)):
            self.buf.set_arg(i, a)
        self.buf.set_res(0, self.xs)
        self.buf.set_res(1, self.out)


class LaneChoice:
    """How many lanes (:class:`Lanes`) a model's blocks run in: all the
    cores, or one, whichever ran a block faster when last tried, each
    tried first and the other tried again every :attr:`PROBE` evaluations.

    Why not always all the cores: this machine is shared, and when the other
    core is busy a two-lane call waits for whichever of its threads the
    system has set aside (measured at load 5 on 2 cores, five 10 mm tests
    with sensitivities: 6.1-7.3 ms a two-lane call against 2 x 2.65 ms for
    two one-lane calls, 700-840 against 600 ms an evaluation), while on idle
    cores two lanes take each evaluation about half the time. The lanes do
    not change a number, so the choice can follow the load."""

    PROBE = 16

    def __init__(self, most: int):
        self.options = (most, 1) if most > 1 else (1,)
        self.per_block: dict = {}
        self.calls = 0

    def pick(self) -> int:
        self.calls += 1
        for k in self.options:
            if k not in self.per_block:
                return k
        best = min(self.options, key=self.per_block.__getitem__)
        if len(self.options) > 1 and self.calls % self.PROBE == 0:
            return next(k for k in self.options if k != best)
        return best

    def record(self, lanes: int, seconds_per_block: float) -> None:
        self.per_block[lanes] = seconds_per_block


def run_all(sims, p, free: tuple | None) -> list:
    """Every test's :meth:`StrokeSimulation.run`: ``(f, df, converged)`` per test.

    Block by block, several tests at once (:class:`Lanes`, one lane per
    core), each call taking the next block of the tests with the most blocks
    left, so the lanes stay full until the last block: with a thread per
    test, five tests on two cores ran three on one thread, and one
    evaluation waited on it (433 against 204 ms, from the issue's profile).
    Each test's blocks run in order from its own state, so its numbers are
    the same bit for bit as run alone."""
    p = np.asarray(p, dtype=float).ravel()
    results: list = [None] * len(sims)
    groups: dict = {}
    for i, s in enumerate(sims):                   # tests of one substep count share a block
        groups.setdefault(id(s.blocks), []).append(i)
    cores = os.cpu_count() or 1
    for members in groups.values():
        blocks = sims[members[0]].blocks
        F = blocks.dense_block(free)
        choice = blocks.lanes.setdefault(free, LaneChoice(min(cores, len(members))))
        width = choice.pick()
        started = time.perf_counter()
        nxs, n_out = F.size_in(0)[0], F.size_out(1)[0]
        state = {i: np.r_[sims[i]._x0, np.zeros(nxs - sims[i]._x0.size)] for i in members}
        out = {i: np.empty((sims[i].count * _BLOCK, n_out)) for i in members}
        done = {i: 0 for i in members}
        ok = {i: True for i in members}
        lanes: dict = {}
        B = _BLOCK
        while True:
            ready = sorted((i for i in members if done[i] < sims[i].count),
                           key=lambda i: (done[i] - sims[i].count, i))[:width]
            if not ready:
                break
            L = lanes.get(len(ready))
            if L is None:
                L = lanes[len(ready)] = Lanes(F, len(ready), p)
            for j, i in enumerate(ready):
                s, a, b = sims[i], done[i] * B, (done[i] + 1) * B
                L.state[j] = state[i]
                L.t[j * B:(j + 1) * B] = s._t[a:b]
                L.dt[j * B:(j + 1) * B] = s._dt[a:b]
                L.c[j * B:(j + 1) * B] = s._c[a:b]
                L.S[j * B:(j + 1) * B] = s._S[a:b]
            L.trigger()
            for j, i in enumerate(ready):
                real = j * B + min(B, sims[i].n - done[i] * B)  # not the padding
                ok[i] = ok[i] and bool(np.all(converged(L.out[j * B:real, 1], L.xs[j * B:real].T)))
                state[i] = L.xs[(j + 1) * B - 1].copy()
                out[i][done[i] * B:(done[i] + 1) * B] = L.out[j * B:(j + 1) * B]
                done[i] += 1
        choice.record(width, (time.perf_counter() - started) / sum(sims[i].count for i in members))
        for i in members:
            n, o = sims[i].n, out[i]
            results[i] = (o[:n, 0].copy(), None if free is None else o[:n, 2:], ok[i])
    return results


#: share of a parameter's start below which its fit coordinate is linear (:func:`to_theta`)
LINEAR_SHARE = 0.1


def to_theta(p, scales) -> np.ndarray:
    """The coordinates Ipopt moves, ``theta = asinh(p / scale)``, with
    ``scale`` a tenth of the parameter's start (:data:`LINEAR_SHARE`; for a
    parameter starting at 0, the scale :func:`_scale_zero_starts` gives it).

    Why not ``p / |p_start|``: the fits of the Bouc-Wen family cross factors
    of ten to a hundred (on the five 10 mm tests from Spencer's values c1b
    grows 120-fold, alpha and gamma shrink 15- and 70-fold), and a
    Gauss-Newton step, linear in its coordinates, covered such a change in
    equal increments, a few percent of the way per iteration. ``asinh`` is
    logarithmic for ``|p| >> scale``, so a change by a factor is a constant
    step, and linear within ``scale`` of 0, so a parameter still reaches a
    bound at 0 in a few steps or changes sign (Bouc-Wen's beta); it maps
    bounds monotonically, infinite ones to infinite ones. The optimum is the
    same: the gradient and the Gauss-Newton matrix are exact in any
    coordinates, and the standard errors are mapped back by ``dp/dtheta``.
    Measured (iterations to the same optimum, linear coordinates against
    these): the five 10 mm tests from Spencer's values 51 against 34; all
    ten shipped tests from the model's default 60 against 46; a
    random-excitation test of Spencer's model 49 against 33; the whole
    catalogue on the ramps and on a random test each 352 against 326. A
    linear share of 0.01 did better on the five tests (28) but worse on the
    rest (354 over the catalogue): its longer logarithmic range makes a
    parameter bound for 0 (k1 on the ten tests) take more steps."""
    return np.arcsinh(np.asarray(p, dtype=float) / scales)


def from_theta(theta, scales) -> np.ndarray:
    return scales * np.sinh(np.asarray(theta, dtype=float).ravel())


def dp_dtheta(theta, scales) -> np.ndarray:
    return scales * np.cosh(np.asarray(theta, dtype=float).ravel())


class LeastSquares:
    """The fit's residual ``r(theta)`` and Jacobian, computed once per point
    and shared by Ipopt's objective, gradient and Hessian callbacks, the
    stopping test, the statistics and the fit's prediction.

    The simulation is kept by the parameters it ran (SI), not by ``theta``:
    the Jacobian by ``theta`` is the simulation's by the parameters times
    ``dp/dtheta``, so when the scales change and the parameters do not (the
    start, once :func:`_scale_zero_starts` has scaled the parameters that
    start at 0), the point is not simulated again."""

    def __init__(self, sims, masks, p0, free_idx, scales):
        self.sims, self.masks, self.p0, self.free, self.scales = sims, masks, p0, free_idx, scales
        self.sigma = [float(np.std(s.dataset.force[1:][m])) for s, m in zip(sims, masks)]
        self._sim = None  # (parameters' bytes, r, J by the parameters, converged, each test's forces)
        self._at = None  # (theta's and scales' bytes, J by theta)
        self.evaluations = 0

    def params(self, theta) -> np.ndarray:
        p = self.p0.copy()
        p[self.free] = from_theta(theta, self.scales)
        return p

    def _simulate(self, p):
        """``(r, J_p, converged, forces)`` at the parameters ``p`` [SI]: ``J_p``
        the residual's Jacobian by the free parameters, ``converged`` whether
        every step of every test did, ``forces`` each test's at ``t_1 .. t_n``
        [N]."""
        key = p.tobytes()
        if self._sim is None or self._sim[0] != key:
            rs, Js, forces, every = [], [], [], True
            for sim, mask, sig, (f, df, ok) in zip(self.sims, self.masks, self.sigma,
                                                   run_all(self.sims, p, tuple(self.free))):
                every = every and ok
                rs.append((f[mask] - sim.dataset.force[1:][mask]) / sig)
                Js.append(df[mask] / sig)
                forces.append(f)
            self._sim = (key, np.concatenate(rs), np.vstack(Js), every, forces)
            self._at = None
            self.evaluations += 1
        return self._sim[1:]

    def at(self, theta):
        """``(r, J, converged)`` at ``theta``. The Jacobian is computed with every
        residual: Ipopt asks for the gradient at every point it accepts, and
        the simulation with sensitivities costs about 1.6 times one without
        (0.72 s against 0.45 s on the five 10 mm tests), so simulating once
        per point is cheaper than twice unless most trial points are
        rejected."""
        theta = np.asarray(theta, dtype=float).ravel()
        r, Jp, ok, _ = self._simulate(self.params(theta))
        key = theta.tobytes() + self.scales.tobytes()
        if self._at is None or self._at[0] != key:
            self._at = (key, Jp * dp_dtheta(theta, self.scales))
        return r, self._at[1], ok

    def forces(self, theta) -> list:
        """Each test's simulated force at ``t_1 .. t_n`` [N] at ``theta``."""
        return self._simulate(self.params(theta))[3]

