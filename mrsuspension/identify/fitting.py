"""Identification: damper parameters fitted to measured force with Ipopt.

:func:`fit` takes a damper model of the catalogue (``'modified-bouc-wen'``,
``'bingham'``, ...) and measured tests (:mod:`~mrsuspension.identify.data`), and
finds the parameters whose simulated force best matches the measured one:
output-error least squares. The damper's internal states are simulated
along each measured stroke and command; several tests at different commands
are fitted jointly, so the command-dependent parameters are identified
across them.

How
---
The model is the damper's own symbolic DAE (:meth:`Damper.dae`), with the
command and the stroke as inputs: the same equations :func:`~mrsuspension.simulate`
and :func:`~mrsuspension.simulation.hysteresis.loop` integrate, not a copy. Each test is
simulated by the fixed-step implicit method of the closed loop
(:func:`~mrsuspension.simulation.stepper.fixed_step`), one CasADi graph per test
(``mapaccum`` over the measured intervals), on an internal step of at most
``max_step`` whatever the data's sampling step: the stroke is interpolated
between samples (a cubic from the measured displacement and velocity), and
the force is compared at the measured times. So a test resampled from 1 ms
to 5 ms predicts the same force.

The residual of each test is scaled by its measured force's standard
deviation, so each test weighs by its NRMSE, whatever its force level. Ipopt
minimises half the sum of squares over the free parameters, scaled by their
starting magnitudes (they span 1 to 1e7), within their bounds, with the
exact gradient and the Gauss-Newton Hessian ``J' J`` of the residual
(``J`` by CasADi's forward derivatives through the whole simulation: exact,
not finite differences).

A result (:class:`FitResult`) carries the values with standard errors (from
``J' J`` and the residual variance) and their correlations, the NRMSE per
test and overall, Ipopt's status, iterations and time, a readable report,
and what was held and why (:attr:`FitResult.held`).

What a fit holds
----------------
A default fit frees only what the force can resolve. Each model declares
the parameters no data can (:attr:`Damper.fit_holds`: for the Bouc-Wen
family the scale ``A``, which trades exactly against ``alpha``, ``beta`` and
``gamma``, and the preload ``x0``, which is one offset with the free ``f0``)
and those of the command's dynamics (:attr:`Damper.command_dynamics`:
``eta``), held when no test's command changes within the test. A direction
the data leave flat (a singular value of the residual's Jacobian, with unit
columns, under :data:`FLAT_DIRECTION` of the largest: a parameter gone to a
bound that leaves another unconstrained, say) is left out of the stopping
test while the fit runs, and once it has converged the parameter leading it
is held at its start value and the fit goes on from there.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from ..checks import BadInput, BadType, MRSuspensionError, positive_integer, positive_number, renamed
from ..dampers import Damper, damper as make_damper
from ..dampers.base import CommandSpec
from .data import Dataset, DatasetError, as_datasets, check as check_dataset
from ..simulation.stepper import SDIRK_GAMMA, fixed_step
from ..simulation.native import native
from ..parallel import check_parallel, run_tasks
from ..model.parameters import ParameterError

__all__ = ["fit", "predict", "FitResult", "Prediction", "nrmse", "FitError", "DEFAULT_MAX_STEP", "STARTS"]

#: Largest internal step [s] of the simulation along a measured stroke: the
#: Bouc-Wen state crosses its range in ``2 z_max / (A |v|)``, about 0.6 ms at
#: the measured tests' 70 mm/s, so steps of 0.25 ms resolve it.
DEFAULT_MAX_STEP = 2.5e-4

#: Singular value of the residual Jacobian ``J`` with unit columns, relative
#: to the largest, below which a direction is called flat: a combination of
#: parameters whose columns cancel to 1e-5 (two parameters correlated to
#: 1 - 1e-10), which no data of this kind can resolve.
FLAT_DIRECTION = 1e-5


#: The preset a fit of each model starts from when no ``initial`` is given.
STARTS = {"modified-bouc-wen": "spencer1997", "bingham": "thesis-bingham"}


#: a fit's status when its own least-squares test stopped Ipopt (:func:`_step_in_stderr`)
CONVERGED = "Converged_Step_Below_Stderr"


class FitError(MRSuspensionError, RuntimeError):
    """Ipopt did not find a fit: its status, and what to try."""

    def __init__(self, status: str, advice: str):
        self.status, self.advice = status, advice
        super().__init__(f"the fit did not converge: Ipopt says {status!r}; {advice}")


def nrmse(predicted, measured) -> float:
    """``100 rms(predicted - measured) / std(measured)`` [%]."""
    p, m = np.asarray(predicted, dtype=float), np.asarray(measured, dtype=float)
    return float(100.0 * np.sqrt(np.mean((p - m) ** 2)) / np.std(m))


# -- the simulation of one test ---------------------------------------------------------------------

def _substeps(dataset: Dataset, max_step: float) -> int:
    return max(1, int(math.ceil(float(np.max(dataset.steps)) / max_step - 1e-9)))


def _stroke_at(dataset: Dataset, substeps: int) -> np.ndarray:
    """The stroke ``(x, v)`` at every stage time of every interval, by the
    cubic Hermite interpolant of the measured displacement and velocity:
    ``2 x (2 substeps) x intervals``, stages ordered as ``fixed_step`` reads
    them (``(j + gamma) h``, ``(j + 1) h``)."""
    t, x, v = dataset.t, dataset.x, dataset.v
    dt = np.diff(t)
    frac = np.array([(j + off) / substeps for j in range(substeps) for off in (SDIRK_GAMMA, 1.0)])
    s = frac[:, None]                                    # stages x intervals
    x0, x1, v0, v1 = x[:-1], x[1:], v[:-1] * dt, v[1:] * dt
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    xs = h00 * x0 + h10 * v0 + h01 * x1 + h11 * v1
    d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    vs = (d00 * x0 + d10 * v0 + d01 * x1 + d11 * v1) / dt
    return np.stack([xs, vs])


#: Intervals per compiled block: one size for every test (the last block
#: of a test is padded with empty intervals, dt = 0, which leave the state
#: as it is), so a model needs two compiled functions whatever the data.
_BLOCK = 256


class _Blocks:
    """The simulation of a damper along measured intervals, in compiled
    blocks that do not depend on the data: the stroke, the times and the
    command are inputs, so one model's blocks serve every test (and are
    cached on disk by :mod:`~mrsuspension.simulation.native`).

    With sensitivities each interval also carries ``dx/dp`` forward
    (``S' = (dx_end/dx) S + dx_end/dp``, exact derivatives of the step) and
    gives ``df/dp`` of its force; the block accumulates them over its
    intervals, and blocks chain in Python."""

    def __init__(self, damper: Damper, substeps: int, newton_steps: int | None = None):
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
        self._built: dict = {}
        self.lanes: dict = {}  # free -> _LaneChoice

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

    def block(self, free: tuple | None = None) -> ca.Function:
        """The compiled block: plain (``free`` None), or with the sensitivities
        of the parameters at indices ``free``."""
        hit = self._built.get(free)
        if hit is None:
            one = self._plain if free is None else self._sensitivities(free)
            hit = native(one.mapaccum(f"fit_block{'' if free is None else '_sens'}", _BLOCK))
            self._built[free] = hit
        return hit

    def dense_block(self, free: tuple | None = None) -> ca.Function:
        """:meth:`block` with every output dense, as :meth:`Function.buffer`
        writes nonzeros only (a model without states has no Newton residual:
        Bingham's block gives 3 of its 4 rows); the compiled block itself
        when it is dense already."""
        key = ("dense", free)
        hit = self._built.get(key)
        if hit is None:
            F = self.block(free)
            hit = F
            if not all(F.sparsity_out(i).is_dense() for i in range(F.n_out())):
                ins = [ca.MX.sym(F.name_in(i), F.sparsity_in(i)) for i in range(F.n_in())]
                hit = ca.Function(F.name() + "_dense", ins, [ca.densify(o) for o in F(*ins)])
            self._built[key] = hit
        return hit


def _blocks_for(damper: Damper, substeps: int) -> _Blocks:
    """One :class:`_Blocks` per model structure and substep count (parameter
    values are inputs), kept for the process."""
    key = (_structure(damper), substeps)  # parameter values are inputs
    hit = _BLOCK_CACHE.get(key)
    if hit is None:
        hit = _Blocks(damper, substeps, _NEWTON_STEPS)
        _BLOCK_CACHE[key] = hit
        while len(_BLOCK_CACHE) > 16:
            _BLOCK_CACHE.pop(next(iter(_BLOCK_CACHE)))
    return hit


def _structure(damper: Damper) -> str:
    d = damper.dae()
    return ca.Function("m", [d.t, d.x, d.z, d.p, d.u], [d.ode, d.alg, d.output]).serialize()


_BLOCK_CACHE: dict = {}

#: Newton steps of a stage solved by an LU on the stage Jacobian's pattern
#: before ``fast_newton`` (:func:`~mrsuspension.simulation.stepper.fixed_step`'s
#: ``newton_steps``; the closed loop's choice). Interleaved in one process on
#: the five 10 mm tests with sensitivities (load 5): 499 ms wall and 328 ms
#: CPU an evaluation against 607 and 399 by ``fast_newton`` alone; the
#: forces agree to 7e-11 of the measured spread, the Jacobians to 4e-10
#: (each stage's root to the iteration's tolerance).
_NEWTON_STEPS = 4


class _Simulation:
    """One test's predicted force (and its derivative by the parameters)."""

    def __init__(self, damper: Damper, dataset: Dataset, max_step: float):
        self.dataset = dataset
        self.substeps = ns = _substeps(dataset, max_step)
        self.blocks = _blocks_for(damper, ns)
        n = dataset.n - 1
        stroke = _stroke_at(dataset, ns)                 # 2 x 2ns x n
        # the inputs of every block, padded once to whole blocks with empty
        # intervals (dt = 0 leaves the state as it is), and laid out as the
        # compiled blocks read them (column-major: one row per interval), so a
        # block's inputs are contiguous slices (:func:`_run_all`)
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
        (``n x len(free)``, or None without ``free``), and the largest Newton
        residual."""
        return _run_all([self], p, free)[0]

    def first_force(self, p) -> float:
        d = self.dataset
        return float(self.blocks.force(d.t[0], self._x0, p, [d.command[0], d.x[0], d.v[0]]))


class _Lanes:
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
    thread map runs the lanes side by side in C with one buffer call."""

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


class _LaneChoice:
    """How many lanes (:class:`_Lanes`) a model's blocks run in: all the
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


def _run_all(sims, p, free: tuple | None) -> list:
    """Every test's :meth:`_Simulation.run`: ``(f, df, worst)`` per test.

    Block by block, several tests at once (:class:`_Lanes`, one lane per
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
        choice = blocks.lanes.setdefault(free, _LaneChoice(min(cores, len(members))))
        width = choice.pick()
        started = time.perf_counter()
        nxs, n_out = F.size_in(0)[0], F.size_out(1)[0]
        state = {i: np.r_[sims[i]._x0, np.zeros(nxs - sims[i]._x0.size)] for i in members}
        out = {i: np.empty((sims[i].count * _BLOCK, n_out)) for i in members}
        done = {i: 0 for i in members}
        lanes: dict = {}
        B = _BLOCK
        while True:
            ready = sorted((i for i in members if done[i] < sims[i].count),
                           key=lambda i: (done[i] - sims[i].count, i))[:width]
            if not ready:
                break
            L = lanes.get(len(ready))
            if L is None:
                L = lanes[len(ready)] = _Lanes(F, len(ready), p)
            for j, i in enumerate(ready):
                s, a, b = sims[i], done[i] * B, (done[i] + 1) * B
                L.state[j] = state[i]
                L.t[j * B:(j + 1) * B] = s._t[a:b]
                L.dt[j * B:(j + 1) * B] = s._dt[a:b]
                L.c[j * B:(j + 1) * B] = s._c[a:b]
                L.S[j * B:(j + 1) * B] = s._S[a:b]
            L.trigger()
            for j, i in enumerate(ready):
                state[i] = L.xs[(j + 1) * B - 1].copy()
                out[i][done[i] * B:(done[i] + 1) * B] = L.out[j * B:(j + 1) * B]
                done[i] += 1
        choice.record(width, (time.perf_counter() - started) / sum(sims[i].count for i in members))
        for i in members:
            n, o = sims[i].n, out[i]
            results[i] = (o[:n, 0].copy(), None if free is None else o[:n, 2:],
                          float(np.max(o[:n, 1])))
    return results


#: share of a parameter's start below which its fit coordinate is linear (:func:`_to_theta`)
LINEAR_SHARE = 0.1


def _to_theta(p, scales) -> np.ndarray:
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


def _from_theta(theta, scales) -> np.ndarray:
    return scales * np.sinh(np.asarray(theta, dtype=float).ravel())


def _dp_dtheta(theta, scales) -> np.ndarray:
    return scales * np.cosh(np.asarray(theta, dtype=float).ravel())


class _LeastSquares:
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
        self._sim = None  # (parameters' bytes, r, J by the parameters, worst, each test's forces)
        self._at = None  # (theta's and scales' bytes, J by theta)
        self.evaluations = 0

    def params(self, theta) -> np.ndarray:
        p = self.p0.copy()
        p[self.free] = _from_theta(theta, self.scales)
        return p

    def _simulate(self, p):
        """``(r, J_p, worst, forces)`` at the parameters ``p`` [SI]: ``J_p``
        the residual's Jacobian by the free parameters, ``forces`` each
        test's at ``t_1 .. t_n`` [N]."""
        key = p.tobytes()
        if self._sim is None or self._sim[0] != key:
            rs, Js, forces, worst = [], [], [], 0.0
            for sim, mask, sig, (f, df, w) in zip(self.sims, self.masks, self.sigma,
                                                  _run_all(self.sims, p, tuple(self.free))):
                worst = max(worst, w)
                rs.append((f[mask] - sim.dataset.force[1:][mask]) / sig)
                Js.append(df[mask] / sig)
                forces.append(f)
            self._sim = (key, np.concatenate(rs), np.vstack(Js), worst, forces)
            self._at = None
            self.evaluations += 1
        return self._sim[1:]

    def at(self, theta):
        """``(r, J, worst)`` at ``theta``. The Jacobian is computed with every
        residual: Ipopt asks for the gradient at every point it accepts, and
        the simulation with sensitivities costs about 1.6 times one without
        (0.72 s against 0.45 s on the five 10 mm tests), so simulating once
        per point is cheaper than twice unless most trial points are
        rejected."""
        theta = np.asarray(theta, dtype=float).ravel()
        r, Jp, worst, _ = self._simulate(self.params(theta))
        key = theta.tobytes() + self.scales.tobytes()
        if self._at is None or self._at[0] != key:
            self._at = (key, Jp * _dp_dtheta(theta, self.scales))
        return r, self._at[1], worst

    def forces(self, theta) -> list:
        """Each test's simulated force at ``t_1 .. t_n`` [N] at ``theta``."""
        return self._simulate(self.params(theta))[3]


#: the fit has converged when its Gauss-Newton step is shorter than this many standard errors
STEP_TOLERANCE = 1e-2


def _held_by_bounds(theta, r, J, lbx, ubx) -> tuple[np.ndarray, np.ndarray]:
    """Which parameters (scaled) their lower and their upper bound hold: the gradient presses them on
    it, and they lie within :data:`STEP_TOLERANCE` of their conditional
    standard error ``s / |J_i|`` from it (or 1e-6 of the bound's size, at
    least 1).

    Why the standard error and not only a fixed distance: Ipopt's iterates
    come down to an active bound gradually, and while the bound is only
    weakly active the rest of the fit can be converged with the parameter
    still 1e-3 inside (seen: ``f0 = 0.0013 N`` for a bound at 0 with a
    standard error of 3 N). Moving a parameter by a hundredth of its
    conditional standard error changes the fit by a hundredth of a standard
    error in the metric of :func:`_step_in_stderr`."""
    g = J.T @ r
    dof = max(1, r.size - theta.size)
    s = math.sqrt(float(r @ r) / dof)
    norms = np.linalg.norm(J, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        near = np.where(norms > 0, STEP_TOLERANCE * s / norms, np.inf)
        lower = np.isfinite(lbx) & (theta - lbx <= np.maximum(near, 1e-6 * np.maximum(1.0, np.abs(lbx)))) & (g > 0)
        upper = np.isfinite(ubx) & (ubx - theta <= np.maximum(near, 1e-6 * np.maximum(1.0, np.abs(ubx)))) & (g < 0)
    return lower, upper


def _range_basis(J: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(sv, Vt, c, norms)``: the singular values and right singular vectors
    of ``J`` with its columns scaled to unit length (``J / norms``; a zero
    column stays zero), and ``c = U' r``, the residual's coordinates along
    the left ones.

    Why unit columns: whether two parameters can be told apart is a matter
    of the angle between their columns, not of their units. In the fit's
    scaling (each parameter relative to its start) a parameter starting at
    0 is scaled by 1 in its SI unit, and its column was 1e-5 of the largest
    though nothing else could stand in for it (seen: the offset ``f0``, in
    N, beside ``alpha`` in N/m at 1e4). The range of ``J``, and so ``c``, is
    the same either way.

    From a QR factorisation of ``[J / norms, r]`` and the SVD of the small
    ``R``: ``J`` is tall (tens of thousands of residuals, a dozen
    parameters), where the SVD of ``J`` itself took 160 ms a call under
    load with two BLAS threads fighting. The residual's column gives
    ``Q' r`` without ``Q`` being formed (half the work of the reduced QR,
    which built the tall ``Q`` only to multiply it by ``r``). :func:`fit`
    runs on one BLAS thread."""
    norms = np.linalg.norm(J, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    n = J.shape[1]
    R = np.linalg.qr(np.column_stack([J / norms, r]), mode="r")
    Ur, sv, Vt = np.linalg.svd(R[:n, :n])
    c = Ur.T @ R[:n, n]
    return sv, Vt, c, norms


def _free_directions(theta, r, J, lbx, ubx) -> np.ndarray:
    """Which parameters (scaled) the fit still moves: not held by a bound
    (:func:`_held_by_bounds`) and not pinned (equal bounds: a parameter held
    along a flat direction)."""
    lower, upper = _held_by_bounds(theta, r, J, lbx, ubx)
    return ~(lower | upper | (lbx == ubx))


def _step_in_stderr(theta, r, J, lbx, ubx) -> float:
    """Length of the Gauss-Newton step from ``theta`` in standard errors
    (``sqrt(g' (J'J)^+ g / s^2)``, ``s^2`` the residual variance), over the
    parameters not held at a bound (:func:`_held_by_bounds`) nor pinned, and
    the directions that are not flat (singular value above
    :data:`FLAT_DIRECTION` of the largest).

    Why this stopping test and not only Ipopt's: with a residual that stays
    large at the optimum (a model fitted to measurements), Gauss-Newton
    converges linearly, and Ipopt's tolerance on the gradient is met only
    tens of iterations after the parameters stopped moving (measured on the
    five 10 mm tests: the cost settled to 8 digits at iteration 47, Ipopt
    stopped at 77). A step of a hundredth of a standard error changes no
    reported digit that the data can support.

    Why flat directions are left out: along one the data set no value, the
    Gauss-Newton step there is long in standard errors however converged
    the rest is, and the fit crept along it to its iteration limit (seen:
    ``x0`` after ``k1`` reached its bound 0, 170 iterations for the last
    1e-3 of the cost). The fit holds such parameters afterwards
    (:func:`fit`)."""
    keep = _free_directions(theta, r, J, lbx, ubx)
    if not np.any(keep):
        return 0.0
    dof = max(1, r.size - theta.size)
    s2 = float(r @ r) / dof
    if s2 <= 0:
        return math.inf
    # g' (J'J)^+ g is the squared length of r's projection on J's range
    sv, _, c, _ = _range_basis(J[:, keep], r)
    if sv[0] <= 0:
        return 0.0
    return math.sqrt(float(np.sum(np.square(c[sv > FLAT_DIRECTION * sv[0]]))) / s2)


#: iterations over which a cost that changed by less than :data:`SETTLED`
#: (relative) ends the fit as converged
SETTLED_ITERATIONS = 5
SETTLED = 1e-10

#: a fit's status when its cost had stopped changing (:data:`SETTLED`)
SETTLED_STATUS = "Converged_Cost_Settled"


class _Damping:
    """Levenberg-Marquardt damping of the Gauss-Newton Hessian: ``H = J'J +
    lam mean(diag J'J) I`` in the scaled parameters (each relative to its
    starting magnitude), ``lam`` adapted as a trust region's.

    Why: the Bouc-Wen family's residual is nearly flat along a few
    directions (gamma against beta, the stiffnesses), where the pure
    Gauss-Newton step is many times the parameters' size; Ipopt's line
    search then cuts step after step to about a tenth and the fit creeps
    (measured: four backtracks per iteration for tens of iterations). After
    each step, the cost's actual decrease is compared with the decrease the
    damped quadratic model predicted for the step taken: where they agree
    (ratio above 3/4) ``lam`` shrinks, so near the optimum the step is
    Gauss-Newton's again; where the model was poor (below 1/4) it grows.
    Where Ipopt's line search rejected trial points before accepting one
    (``trials - 1`` of them, counted as the residuals evaluated since the
    last Hessian), the full step was too long: ``lam`` doubles for each,
    from its current value, as Levenberg-Marquardt's does after a failed
    step. (Doubling from at least the starting 1e-3 instead threw a
    ``lam`` of 1e-6, where the steps had been good, back up by four decades,
    and the fit spent the next eight iterations bringing it down again, in
    cycles: a random-excitation test of Spencer's model took 142 iterations
    that way, 49 this way, to the same optimum.) A step shortened by a
    bound agrees with the model and does not raise it. The gradient is
    exact throughout, so the optimum is the same. The damping is uniform in
    the scaled parameters, not Marquardt's ``diag(J'J)``, which makes the
    flat directions the cheapest to move. Measured on the five 10 mm tests
    (Spencer's model from ``spencer1997``): undamped, 77 iterations and 200
    residuals; damped by the ratio alone, Ipopt's steps were still cut to
    about a tenth (four trials an iteration) for 17 iterations; with the
    doubling too, 53 iterations and 92 residuals to the same optimum (cost
    equal to 9 digits, with the stopping test of :func:`_step_in_stderr`);
    quadrupling instead of doubling, 65 and 105. Those counts, in the
    coordinates of the time, had every first rejected trial twice (Ipopt's
    second-order correction, now off: see :func:`fit`), and so counted
    twice in ``trials``: the doubling was a quadrupling per rejected trial.
    Counted once, on the same case in today's coordinates (:func:`_to_theta`),
    doubling takes 30 iterations and 41 simulations, quadrupling 34 and 43,
    doubling with ``lam`` shrunk by 2 instead of 3 31 and 39 but the
    catalogue's convergence tests 385 iterations instead of 362, shrunk by
    5 31 and 46, a start of 1e-2 39 and 53, of 1e-4 30 and 44."""

    START, LOWEST, HIGHEST = 1e-3, 1e-9, 1e6
    SHRINK, GROW = 3.0, 2.0

    def __init__(self):
        self.lam = self.START
        self.seen = 0  # residual evaluations when the Hessian was last asked for
        self._last = None  # (theta, cost, gradient, Hessian) at the previous iterate

    def hessian(self, theta, J, r, trials: int = 1) -> np.ndarray:
        JJ = J.T @ J
        g = J.T @ r
        cost = 0.5 * float(r @ r)
        rejected = trials - 1
        if self._last is not None and rejected > 0:
            self.lam = min(max(self.lam, self.LOWEST) * self.GROW ** rejected, self.HIGHEST)
        elif self._last is not None and not np.array_equal(theta, self._last[0]):
            t0, c0, g0, H0 = self._last
            step = theta - t0
            predicted = -(float(g0 @ step) + 0.5 * float(step @ H0 @ step))
            ratio = (c0 - cost) / predicted if predicted > 0 else -1.0
            if ratio > 0.75:
                self.lam = max(self.lam / self.SHRINK, self.LOWEST)
            elif ratio < 0.25:
                self.lam = min(self.lam * 2.0, self.HIGHEST)
        H = JJ + self.lam * max(float(np.trace(JJ)) / JJ.shape[0], 1e-300) * np.eye(JJ.shape[0])
        self._last = (theta.copy(), cost, g, H)
        return H


def _ipopt_options(options) -> dict:
    """``options`` checked: a dict of Ipopt option names to numbers or
    strings that Ipopt accepts, tried on ``min x^2`` (a few milliseconds)
    so that a misspelt name is refused before the fit, not reported by
    Ipopt as ``Invalid_Option`` after the data are loaded."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise BadType(f"ipopt_options must be a dict {{name: value}} of Ipopt options, got {options!r}")
    for k, v in options.items():
        if not isinstance(k, str) or isinstance(v, bool) or not isinstance(v, (int, float, str)):
            raise BadType(f"ipopt_options: {k!r} = {v!r}: each option must be a name (str) with a number or a "
                          f"string value")
    x = ca.SX.sym("x")
    why, status = "", None
    with _quiet_stdout():  # Ipopt prints its complaint from C++, on file descriptor 1
        try:
            probe = ca.nlpsol("probe", "ipopt", {"x": x, "f": x ** 2},
                              {"ipopt": {"print_level": 0, "sb": "yes", **options}, "print_time": False,
                               "error_on_fail": False})
            probe(x0=1.0)
            status = probe.stats()["return_status"]
        except RuntimeError as exc:
            lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
            why = lines[-1].split(": ", 1)[-1] if lines else ""
    if why or status == "Invalid_Option":
        raise BadInput(f"ipopt_options {options!r}: Ipopt refuses them ({why or 'an invalid option'}); each must "
                       f"be an option of Ipopt's reference with a value of its kind and range")
    return dict(options)


@contextlib.contextmanager
def _quiet_stdout():
    """File descriptor 1 sent to /dev/null for the block (C++ prints included)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _ipopt(ls: _LeastSquares, n: int, lbx, ubx, options: dict, progress=None) -> ca.Function:
    """Ipopt on ``0.5 |r(theta)|^2`` with the exact gradient ``J' r`` and the
    Gauss-Newton Hessian ``J' J`` (damped, :class:`_Damping`), both from
    :class:`_LeastSquares`."""

    class Hessian(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.construct("fit_gauss_newton", {})

        def get_n_in(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(n, 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(n, n)

        def eval(self, arg):
            theta = np.asarray(arg[0], dtype=float).ravel()
            r, J, _ = ls.at(arg[0])
            trials, damping.seen = ls.evaluations - damping.seen, ls.evaluations
            return [damping.hessian(theta, J, r, trials)]

    class Gradient(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.construct("fit_gradient", {})

        def get_n_in(self):
            return 2

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(n, 1) if i == 0 else ca.Sparsity.dense(1, 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(1, n)

        def eval(self, arg):
            r, J, _ = ls.at(arg[0])
            return [(J.T @ r).reshape(1, -1)]

    class Objective(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.gradient = Gradient()
            self.construct("fit_objective", {"enable_fd": False})

        def get_n_in(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(n, 1)

        def eval(self, arg):
            r, _, _ = ls.at(arg[0])
            return [0.5 * float(r @ r)]

        def has_jacobian(self):
            return True

        def get_jacobian(self, name, inames, onames, opts):
            x, f = ca.MX.sym("x", n), ca.MX.sym("f")
            return ca.Function(name, [x, f], [self.gradient(x, f)], inames, onames)

    class Iteration(ca.Callback):
        """Ipopt's iteration callback: ``progress(iteration, cost, seconds)``,
        and the least-squares stopping test (:func:`_step_in_stderr`)."""

        def __init__(self):
            ca.Callback.__init__(self)
            self.reset()
            self.construct("fit_progress", {})

        def reset(self):
            self.count, self.start, self.converged, self.settled, self.costs = 0, time.perf_counter(), False, \
                False, []

        def get_n_in(self):
            return ca.nlpsol_n_out()

        def get_name_in(self, i):
            return ca.nlpsol_out(i)

        def get_sparsity_in(self, i):
            name = ca.nlpsol_out(i)
            return ca.Sparsity.dense(n, 1) if name in ("x", "lam_x") else (
                ca.Sparsity.dense(1, 1) if name == "f" else ca.Sparsity(0, 1))

        def eval(self, arg):
            self.converged = self.settled = False  # until this iterate passes a test
            cost = float(arg[1])
            if progress is not None:
                progress(self.count, cost, time.perf_counter() - self.start)
            self.count += 1
            theta = np.asarray(arg[0], dtype=float).ravel()
            r, J, _ = ls.at(theta)
            step = _step_in_stderr(theta, r, J, lbx, ubx)
            self.converged = step < STEP_TOLERANCE
            # a cost that has stopped changing within a standard error of the
            # optimum: what is left lies along directions too curved for the
            # Gauss-Newton step to measure
            self.costs.append(cost)
            last = self.costs[-SETTLED_ITERATIONS - 1:]
            self.settled = (not self.converged and step < 1.0 and len(last) > SETTLED_ITERATIONS
                            and max(last) - min(last) <= SETTLED * abs(cost))
            return [1 if self.converged or self.settled else 0]  # nonzero: Ipopt stops

    damping = _Damping()
    obj, hess_cb = Objective(), Hessian()
    theta, lam = ca.MX.sym("theta", n), ca.MX.sym("lam_f")
    hess = ca.Function("hess_lag", [theta, ca.MX(0, 1), lam, ca.MX(0, 1)], [ca.triu(lam * hess_cb(theta))],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    options = {**options, "hess_lag": hess}
    keep = [obj, hess_cb, damping, Iteration()]
    options["iteration_callback"] = keep[-1]
    solver = ca.nlpsol("fit", "ipopt", {"x": theta, "f": obj(theta)}, options)
    solver._keep = keep  # the callbacks live as long as the solver
    return solver


# -- fitting ----------------------------------------------------------------------------------------

def dataset_rows(datasets, scores: dict) -> list:
    """One JSON row per test: ``{"file"`` (the path it was read from, or
    its name), ``"command"`` (constant, else None, with ``"command_range"``),
    ``"command_unit"``, ``"nrmse"`` [%]``}``."""
    rows = []
    for d in datasets:
        c = d.constant_command
        row = {"file": str(d.source) if d.source else d.name, "command": c, "command_unit": d.command_unit,
               "nrmse": scores[d.name]}
        if c is None:
            row["command_range"] = [float(d.command.min()), float(d.command.max())]
        rows.append(row)
    return rows


@dataclass
class Prediction:
    """A damper's force on measured tests (:func:`predict`).

    Attributes
    ----------
    datasets : list of Dataset
    force : list of ndarray
        Predicted force [N] at each test's measured times.
    nrmse : dict
        Test name -> NRMSE [%] over the compared samples.
    skip : float
        Seconds at each test's start left out of the comparison.
    """

    datasets: list
    force: list
    nrmse: dict
    skip: float

    @property
    def median_nrmse(self) -> float:
        return float(np.median(list(self.nrmse.values())))

    def to_dict(self, damper: str | None = None) -> dict:
        """What ``mrsuspension predict --json`` writes: ``{"damper", "tests",
        "nrmse" (the median, %), "skip" [s]}``, each test as
        :func:`dataset_rows` gives it."""
        return {"damper": damper, "tests": dataset_rows(self.datasets, self.nrmse), "nrmse": self.median_nrmse,
                "skip": self.skip}

    def plot(self, label: str = "predicted", title: str | None = None):
        """Measured against predicted loops: force-velocity and
        force-displacement, one row per test. Returns a matplotlib Figure
        (no pyplot state)."""
        from matplotlib.figure import Figure
        n = len(self.datasets)
        fig = Figure(figsize=(9, 2.6 * n), layout="constrained")
        axes = fig.subplots(n, 2, squeeze=False)
        for row, (d, f) in enumerate(zip(self.datasets, self.force)):
            keep = d.t - d.t[0] >= self.skip
            for col, (x, xlabel) in enumerate(((d.v, "velocity [m/s]"), (d.x, "displacement [m]"))):
                ax = axes[row, col]
                ax.plot(x[keep], d.force[keep], color="0.55", lw=1.0, label="measured")
                ax.plot(x[keep], f[keep], color="C3", lw=1.0, label=label)
                ax.set_xlabel(xlabel)
                ax.set_ylabel("force [N]")
                ax.grid(alpha=0.3)
            axes[row, 0].set_title(f"{d.name}: NRMSE {self.nrmse[d.name]:.1f} %", fontsize=9, loc="left")
        axes[0, 1].legend(fontsize=8)
        if title:
            fig.suptitle(title, fontsize=10)
        return fig


@dataclass
class FitResult:
    """What :func:`fit` returns.

    Attributes
    ----------
    damper : Damper
        The fitted damper (its command unit is the data's).
    model : str
    values, stderr : dict of float
        Fitted value and standard error [SI] of each free parameter.
    fixed : dict of float
        The parameters held fixed, with their values.
    correlation : ndarray
        Correlation matrix of the free parameters (order of :attr:`free`).
    free : list of str
    nrmse : dict
        NRMSE [%] per test (name -> value) over the fitted samples.
    nrmse_overall : float
        Root mean square of the tests' NRMSE [%].
    status : str
        Ipopt's return status, or :data:`CONVERGED` when the fit's own
        least-squares test stopped Ipopt (the Gauss-Newton step shorter than
        :data:`STEP_TOLERANCE` standard errors).
    success : bool
    iterations : int
    wall_time : float
        Seconds of the fit.
    flat_directions : list of dict
        Directions the data hardly constrain: ``{"singular_value": relative to
        the largest, "direction": {name: weight}}`` (scaled parameters).
    starts : list of dict
        With ``starts > 1``: each start's final cost and status.
    at_bound : list of str
        Free parameters that ended on a bound the gradient presses them on
        (their standard errors are those of unconstrained estimates).
    held : dict of str
        Why each held parameter (:attr:`fixed`) was held: the model's own
        holds (:attr:`Damper.fit_holds`), the command's dynamics on
        constant-command tests, the user's ``fix``, or a flat direction the
        fit found (held at its start value; ``free=`` frees it).
    datasets : list of Dataset
    prediction : Prediction
        The fitted damper's force on the fitted tests: the fit's own
        simulation at the optimum (:func:`predict` of :attr:`damper` gives
        the same force, to about 1e-13 of its spread).
    """

    damper: Damper
    model: str
    values: dict
    stderr: dict
    fixed: dict
    correlation: np.ndarray
    free: list
    nrmse: dict
    nrmse_overall: float
    status: str
    success: bool
    iterations: int
    wall_time: float
    flat_directions: list = field(default_factory=list)
    starts: list = field(default_factory=list)
    at_bound: list = field(default_factory=list)
    held: dict = field(default_factory=dict)
    datasets: list = field(default_factory=list, repr=False)
    prediction: Prediction | None = field(default=None, repr=False)

    def fitted_ranges(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """``((v_min, v_max), (x_min, x_max))``: the piston velocity [m/s]
        and stroke [m] the fitted samples span (after ``skip``). Outside
        them the fitted force is an extrapolation; the measured sine tests
        reach 0.088 m/s, a car on an ISO C road 0.5 m/s."""
        skip = self.prediction.skip if self.prediction is not None else 0.0
        v = np.concatenate([d.v[d.t - d.t[0] >= skip] for d in self.datasets])
        x = np.concatenate([d.x[d.t - d.t[0] >= skip] for d in self.datasets])
        return (float(v.min()), float(v.max())), (float(x.min()), float(x.max()))

    def to_preset(self, path, *, name: str | None = None, description: str = "", overwrite: bool = False,
                  held_out: "Prediction | None" = None, out=None):
        """Write the fitted damper as a preset in the ``models/`` format.

        Its ``source`` names the data and the fit; its ``[provenance]`` table
        records the data files, the model, the date, the free and fixed
        parameters with standard errors, and the NRMSE per test, so
        ``simulate``, ``loops`` and ``compare`` use it as any preset and a
        reader sees how good it is. The command's unit and range are the
        data's. Written atomically; an existing file is not replaced unless
        ``overwrite``. ``held_out``: a prediction of tests not fitted
        (:func:`predict`), recorded as the preset's validation. ``out``: a
        transaction of other files (:func:`mrsuspension.fileio.outputs`) to
        write the preset in, placed all or none with them when it commits;
        by default the preset is its own.

        Returns
        -------
        pathlib.Path

        Raises
        ------
        FitError
            If the fit did not converge (:attr:`success` is false).
        """
        import datetime

        from ..fileio import check_output
        from ..model.presets import write_preset
        if not self.success:
            raise FitError(self.status, "a fit that did not converge is not written as a preset: raise max_iter, "
                           "start from other values or free fewer parameters, then fit again")
        target = check_output(path, "preset", overwrite)
        if target.suffix.lower() != ".toml":
            raise BadInput(f"preset {target}: a preset is a .toml file")
        name = name or target.stem
        files = [_recorded_source(d.source) for d in self.datasets]
        units = {q.name: q.unit for q in self.damper.parameters.values()}
        spec = self.damper.command
        doc = {"kind": "damper", "model": self.model, "name": name,
               "description": description or f"{self.model} fitted to {len(files)} measured test(s)",
               "source": f"fitted with mrsuspension.fit (Ipopt, output-error least squares) to "
                         f"{', '.join(Path(f).name for f in files)}; NRMSE overall {self.nrmse_overall:.2f} %"}
        if spec.kind != "none":
            doc["command"] = {"kind": spec.kind, "min": float(spec.min), "max": float(spec.max)}
        doc["parameters"] = {k: {"value": float(q.value), "unit": units.get(k, "")}
                             for k, q in self.damper.parameters.items()}
        (v_lo, v_hi), (x_lo, x_hi) = self.fitted_ranges()
        prov = {"fitted": datetime.date.today().isoformat(), "model": self.model, "data": files,
                "status": self.status, "iterations": int(self.iterations),
                "nrmse_overall_percent": float(self.nrmse_overall), "free": list(self.free),
                "fixed": list(self.fixed), "velocity_range": [float(v_lo), float(v_hi)],
                "stroke_range": [float(x_lo), float(x_hi)]}
        if held_out is not None:
            prov["held_out_data"] = [_recorded_source(d.source) for d in held_out.datasets]
            prov["held_out_median_percent"] = float(held_out.median_nrmse)
        prov["nrmse_percent"] = {k: float(v) for k, v in self.nrmse.items()}
        if self.held:
            prov["held"] = dict(self.held)
        prov["stderr"] = {k: float(v) for k, v in self.stderr.items()}
        if held_out is not None:
            prov["held_out_nrmse_percent"] = {k: float(v) for k, v in held_out.nrmse.items()}
        doc["provenance"] = prov
        header = ("A damper preset written by FitResult.to_preset (mrsuspension identify --out).\n"
                  "provenance.velocity_range [m/s] and stroke_range [m]: the fitted samples' ranges;\n"
                  "outside them the force is an extrapolation. provenance.stderr: standard errors in\n"
                  "the parameters' units (inf: a direction the data do not constrain).")
        return write_preset(target, doc, header=header, overwrite=overwrite, out=out)

    def plot(self, datasets=None, prediction: "Prediction | None" = None):
        """Measured against fitted loops: force-velocity and force-displacement,
        one row per test (the fitted tests, or ``datasets`` predicted by the
        fitted damper). Returns a matplotlib Figure (no pyplot state)."""
        if datasets is not None and prediction is None:
            prediction = predict(self.damper, datasets, skip=self.prediction.skip if self.prediction else 0.0)
        pred = prediction or self.prediction
        return pred.plot(label="fitted" if pred is self.prediction else "predicted", title=self.model)

    def _fitted_samples(self) -> str:
        """Which samples the residual took: the tests' steady parts and ramps
        are said, so a reader knows whether the ramps were fitted."""
        skip = self.prediction.skip if self.prediction is not None else 0.0
        used = sum(int(np.count_nonzero(d.t - d.t[0] >= skip)) for d in self.datasets)
        total = sum(d.n for d in self.datasets)
        ramps = sum(1 for d in self.datasets if d.steady is not None
                    and (d.steady[0] - d.t[0] > skip or d.t[-1] - d.steady[1] > 0))
        where = f"every sample after the first {skip:g} s of each test" if skip else "every sample"
        note = (f"; {ramps} test(s) have amplitude ramps outside their steady part, fitted with the rest"
                if ramps else "")
        return f"fitted: {where} ({used} of {total}){note}"

    def to_dict(self) -> dict:
        """What ``mrsuspension identify --json`` writes: ``model``,
        ``parameters`` (``{name: {"value", "stderr"}}`` in SI, ``stderr``
        None where the data give none; held ones with ``"fixed": True``),
        ``held`` (name -> reason), ``at_bound``, ``nrmse`` (overall, %),
        ``tests`` (:func:`dataset_rows`), ``status``, ``success``,
        ``iterations``, ``seconds``."""
        return {"model": self.model,
                "parameters": {k: {"value": self.values[k],
                                   "stderr": self.stderr[k] if math.isfinite(self.stderr[k]) else None}
                               for k in self.free}
                | {k: {"value": v, "stderr": None, "fixed": True} for k, v in self.fixed.items()},
                "held": dict(self.held), "at_bound": list(self.at_bound),
                "nrmse": self.nrmse_overall, "tests": dataset_rows(self.datasets, self.nrmse),
                "status": self.status, "success": self.success, "iterations": self.iterations,
                "seconds": self.wall_time}

    def report(self) -> str:
        """The fit as text: values with standard errors, strong correlations,
        NRMSE per test, the solver's status."""
        units = {q.name: q.unit for q in self.damper.parameters.values()}
        lines = [f"fit of {self.model} to {len(self.nrmse)} test(s): {self.status} after {self.iterations} "
                 f"iterations, {self.wall_time:.1f} s",
                 f"NRMSE overall {self.nrmse_overall:.2f} % (per test: "
                 + ", ".join(f"{k} {v:.2f} %" for k, v in self.nrmse.items()) + ")",
                 self._fitted_samples(), "",
                 f"{'parameter':12s} {'value':>14s} {'std error':>12s} {'rel':>8s}  unit"]
        for k in self.free:
            v, e = self.values[k], self.stderr[k]
            if k in self.at_bound:
                # held by its bound: the standard error is that of an unconstrained estimate
                lines.append(f"{k:12s} {v:14.6g} {e:12.3g} {'at bound':>8s}  {units.get(k, '')}")
                continue
            if not math.isfinite(e):  # along a flat direction: the data do not set it
                lines.append(f"{k:12s} {v:14.6g} {'unresolved':>12s} {'':8s}  {units.get(k, '')}")
                continue
            rel = abs(e / v) * 100 if v else math.inf
            lines.append(f"{k:12s} {v:14.6g} {e:12.3g} {rel:7.2g}%  {units.get(k, '')}")
        for k, v in self.fixed.items():
            lines.append(f"{k:12s} {v:14.6g} {'(held)':>12s} {'':8s}  {units.get(k, '')}")
        if self.held:
            lines += ["", "held, and why:"]
            lines += [f"  {k}: {why}" for k, why in self.held.items()]
        strong = [(self.free[i], self.free[j], self.correlation[i, j]) for i in range(len(self.free))
                  for j in range(i + 1, len(self.free)) if abs(self.correlation[i, j]) > 0.9]
        if strong:
            lines += ["", "correlations above 0.9 in magnitude:"]
            lines += [f"  {a} - {b}: {r:+.3f}" for a, b, r in sorted(strong, key=lambda q: -abs(q[2]))]
        for d in self.flat_directions:
            lines.append(f"near-flat direction (singular value {d['singular_value']:.1e} of the largest): "
                         + ", ".join(f"{k} {w:+.2f}" for k, w in d["direction"].items()))
        return "\n".join(lines)


def _recorded_source(source) -> str:
    """A test's file as a preset records it: the shipped sine tests by their
    place in the repository (not this machine's path), others as given."""
    from .data import SINE_FOLDER, sine_tests_folder
    path = Path(str(source))
    try:
        shipped = sine_tests_folder()
    except DatasetError:
        return str(source)
    try:
        return (SINE_FOLDER / path.resolve().relative_to(shipped.resolve())).as_posix()
    except ValueError:
        return str(source)


def _unit(datasets) -> str:
    units = {d.command_unit for d in datasets}
    if len(units) > 1:
        raise DatasetError(f"the tests' commands are in different units ({', '.join(sorted(units))}): fit "
                           f"tests of one command unit together")
    return units.pop()


def _command_spec(datasets) -> CommandSpec:
    unit = _unit(datasets)
    kind = {"A": "current", "V": "voltage", "": "none"}[unit]
    if kind == "none":
        return CommandSpec("none", 0.0, 0.0)
    lo = float(min(np.min(d.command) for d in datasets))
    hi = float(max(np.max(d.command) for d in datasets))
    return CommandSpec(kind, lo, hi)


def _default_start(model: str) -> str | None:
    """The preset a fit of ``model`` starts from by default: :data:`STARTS`,
    else the shipped preset fitted to the measured sine tests."""
    if model in STARTS:
        return STARTS[model]
    from ..model.presets import models_dir
    fitted = f"sine-tests-{model}"
    return fitted if (models_dir() / "dampers" / f"{fitted}.toml").is_file() else None


def _start(model: str, initial, spec: CommandSpec) -> Damper:
    """The damper the fit starts from: ``initial`` (a Damper, a preset name
    or a dict of values) on the data's command."""
    from ..model.presets import load_damper
    if isinstance(initial, str):
        initial = load_damper(initial)
    if isinstance(initial, Damper):
        if initial.model != model:
            raise BadInput(f"start: a {initial.model!r} damper cannot start a fit of {model!r}")
        values = dict(initial.parameters.valuesdict())
        old = initial.command
        # a starting guess in another command unit: per-unit-command terms
        # rescaled so the top of each range gives the same force
        if old.kind != spec.kind and old.max and spec.max:
            ratio = old.max / spec.max
            for q in type(initial).parameter_specs:
                if "{u}" in q.unit:
                    values[q.name] = values[q.name] * ratio ** (2 if "{u}^2" in q.unit else 1)
        initial = values
    if initial is None:
        raise BadInput(f"fit of {model!r}: give start= (a preset name, a Damper of that model or a dict of "
                         f"starting values); there is no starting preset for it (STARTS has "
                         f"{', '.join(sorted(STARTS))}, and there is no sine-tests-{model} preset)")
    if not isinstance(initial, dict):
        raise BadType(f"start must be a preset name, a Damper or a dict, got {type(initial).__name__}")
    return make_damper(model, dict(initial), command=spec)


def _on_one_blas_thread(f):
    """``f`` run with the BLAS libraries limited to one thread.

    Why: the fit's linear algebra is on tall, thin matrices (``J`` is tens of
    thousands by a dozen: ``J' J``, ``J' r``, the QR of the stopping test),
    milliseconds each on one thread, and on a shared machine two BLAS
    threads wait for each other (measured on the five 10 mm tests at load
    7 to 8: 7.6 s of a 45 s fit outside the simulation, 75 ms a QR). The
    simulation runs in CasADi's own threads, which this does not limit."""
    import functools

    @functools.wraps(f)
    def limited(*args, **kwargs):
        from threadpoolctl import threadpool_limits
        with threadpool_limits(1, user_api="blas"):
            return f(*args, **kwargs)
    return limited


@_on_one_blas_thread
def fit(model: str, datasets, *, start=None, fix=None, free=None, bounds=None, skip: float = 0.0,
        max_step: float = DEFAULT_MAX_STEP, starts: int = 1, seed: int = 0, max_iter: int = 200,
        tol: float = 1e-10, verbose: bool = False, progress=None, workers: int = 1,
        scheduler=None, initial=None, fixed=None, ipopt_options=None) -> FitResult:
    """Fit a damper model's parameters to measured force.

    Parameters
    ----------
    model : str
        A catalogue model (``'modified-bouc-wen'``, ``'bingham'``, ...).
    datasets : Dataset or list of Dataset
        The tests, fitted jointly. Their command unit becomes the damper's.
    start : str, Damper or dict, optional
        Starting values: a preset name (``'spencer1997'``), a Damper of the
        model, or ``{name: value}`` [SI]. A preset in another command unit
        starts with its per-unit-command terms rescaled to the data's range.
        Default: the model's preset in :data:`STARTS`, else the shipped
        preset ``sine-tests-<model>`` fitted to the measured sine tests.
        (The CLI's ``--start``.)
    fix : dict or sequence, optional
        Parameters to hold besides those held by default (``{"A": 301.0}``
        [SI], or names, or ``None`` values, at their starting value). Held
        by default: the model's own (:attr:`Damper.fit_holds`: ``A`` and
        ``x0`` for the Bouc-Wen family, with why), the command's dynamics
        (``eta``) when every test's command is constant (it leaves no trace
        in the force then), and those the starting values mark fixed. A
        direction the data leave flat is found during the fit, and the
        parameter leading it is held at its start value too. Every hold and
        its reason is in :attr:`FitResult.held`. (``--fix``.)
    free : sequence of str, optional
        Parameters to free even if held by default or along a flat
        direction. (``--free``.)
    bounds : dict, optional
        ``{name: (lower, upper)}`` [SI], replacing the declared bounds.
    skip : float
        Seconds at each test's start left out of the residual (the model's
        states start at rest while a test may start in motion) [s].
    max_step : float
        Largest internal integration step [s] (default 0.25 ms).
    starts : int
        Number of starts (``--starts``): the first from ``start``, the others from
        seeded log-uniform perturbations of it (a decade either way, within
        the bounds). The best fit is returned.
    seed : int
        Seed of the perturbed starts.
    ipopt_options : dict, optional
        Further Ipopt options, ``{name: value}`` as Ipopt's documentation
        names them (``{"linear_solver": "mumps", "acceptable_tol": 1e-6}``),
        applied over the fit's own (``mu_strategy`` adaptive, ``max_soc``
        0, and ``max_iter``, ``tol``, which the arguments above set). Checked by
        Ipopt on a one-variable problem before the fit: an unknown name or a
        wrong value is refused first.
    max_iter, tol
        Ipopt's iteration limit and tolerance. The fit also ends, with
        status :data:`CONVERGED`, once its Gauss-Newton step is shorter
        than :data:`STEP_TOLERANCE` (a hundredth) of a standard error.
    initial, fixed
        Former names of ``start`` and ``fix`` (deprecated).
    progress : callable, optional
        ``progress(iteration, cost, seconds)`` after each Ipopt iteration
        (cost: half the sum of squared scaled residuals; seconds since the
        start began). Serial fits only.
    workers : int
        Local processes to run the starts in (default 1: in this process).
    scheduler : str or distributed.Client, optional
        Run the starts on this Dask cluster instead. Either way the result
        is the serial one.

    Returns
    -------
    FitResult

    Raises
    ------
    DatasetError, ValueError, TypeError
        Bad data or arguments, before the fit.
    FitError
        Ipopt failed from every start.

    Examples
    --------
    Two synthetic tests of Spencer's damper (0 and 2 V, 5 N of noise),
    fitted from a start 40 % off in ``c0a`` with the shape held:

    >>> import mrsuspension as ms
    >>> from mrsuspension.identify.data import synthetic
    >>> mr = ms.load_damper("spencer1997")
    >>> tests = [synthetic(mr, amplitude=0.01, frequency=2.0, command=c, cycles=2, noise=5.0, seed=k)
    ...          for k, c in enumerate([0.0, 2.0])]
    >>> shape = ["gamma", "beta", "n", "A", "x0", "eta", "k0", "k1", "c1a", "c1b", "f0"]
    >>> r = fit("modified-bouc-wen", tests, start={**mr.parameters.valuesdict(), "c0a": 3000.0}, fix=shape)
    >>> r.success, r.free
    (True, ['c0a', 'c0b', 'alpha_a', 'alpha_b'])
    >>> print(f"c0a = {r.values['c0a']:.0f} +- {r.stderr['c0a']:.0f} N s/m (made with 2100)")
    c0a = 2106 +- 4 N s/m (made with 2100)
    """
    initial, fixed = renamed(start, initial, "start", "initial"), renamed(fix, fixed, "fix", "fixed")
    wall = time.perf_counter()
    _check_model(model)
    sets = as_datasets(datasets)
    max_step = positive_number("max_step", max_step, "s")
    starts = positive_integer("starts", starts)
    if starts > MAX_STARTS:
        raise BadInput(f"starts must be at most {MAX_STARTS} (each is a whole fit), got {starts}")
    positive_integer("seed", seed, minimum=0)
    max_iter = positive_integer("max_iter", max_iter)
    tol = positive_number("tol", tol, "")
    skip = _skip(skip)
    check_parallel(workers, scheduler)
    extra_ipopt = _ipopt_options(ipopt_options)
    if progress is not None and not callable(progress):
        raise BadType(f"progress must be a callable progress(iteration, cost, seconds), got {progress!r}")
    spec = _command_spec(sets)
    damper = _start(model, _default_start(model) if initial is None else initial, spec)
    names = list(damper.parameters)
    for d in sets:
        check_dataset(d, min_samples=4 * len(names), damper=damper)
        if np.count_nonzero(d.t - d.t[0] >= skip) < 2 * len(names):
            raise DatasetError(f"{d.where}: skip = {skip:g} s leaves too few samples to fit")
        if _substeps(d, max_step) * d.n > MAX_STAGES:
            raise BadInput(f"max_step = {max_step:g} s gives {_substeps(d, max_step) * d.n:.3g} internal steps "
                             f"on {d.where}, more than {MAX_STAGES:.0e}: a larger max_step (default "
                             f"{DEFAULT_MAX_STEP:g} s) or a decimated test")
    _check_free_and_fix(fixed, free)
    held, why = _held(damper, model, fixed, free, constant=all(d.constant_command is not None for d in sets))
    if "x0" in why and why["x0"] == type(damper).fit_holds.get("x0"):
        # the same force with the preload in f0: x0 held at 0, not at a value
        # that makes the stiffness's column nearly the offset's
        damper = damper.offset_form()
        held["x0"] = damper.parameters["x0"].value
    lo, hi = _bounds(damper, bounds)
    for k, v in held.items():
        i = names.index(k)
        if not (math.isfinite(v) and lo[i] <= v <= hi[i]):
            raise ParameterError(f"fix: {k} = {v!r} is outside its bounds [{lo[i]:g}, {hi[i]:g}] "
                                 f"{damper.parameters[k].unit}".rstrip())
    p0 = np.array([damper.parameters[k].value for k in names], dtype=float)
    free_idx = [i for i, k in enumerate(names) if k not in held]
    if not free_idx:
        raise BadInput("every parameter is fixed: nothing to fit")
    for k, v in held.items():
        p0[names.index(k)] = v
    masks = [d.t[1:] - d.t[0] >= skip for d in sets]
    scales = np.array([LINEAR_SHARE * max(abs(p0[i]), 1e-12) if p0[i] != 0 else _magnitude(lo[i], hi[i])
                       for i in free_idx])
    # no second-order corrections: they restore constraints, and the fit has
    # only bounds; after each rejected trial point Ipopt computed the same
    # point again (to rounding, 1e-15) and the fit simulated it again (7 of
    # the benchmark case's 51 simulations)
    opts = {"ipopt": {"max_iter": int(max_iter), "tol": float(tol), "print_level": 5 if verbose else 0,
                      "sb": "yes", "mu_strategy": "adaptive", "max_soc": 0} | extra_ipopt, "print_time": False}
    lbx = _to_theta(np.array([lo[i] for i in free_idx]), scales)
    ubx = _to_theta(np.array([hi[i] for i in free_idx]), scales)
    problem = _Problem(model, dict(damper.parameters.valuesdict()), damper.command, damper.smoothing, sets, masks,
                       p0, free_idx, scales, lbx, ubx, opts, max_step)
    ls = problem.least_squares()
    _scale_zero_starts(ls, p0, free_idx, scales, lo, hi, lbx, ubx)
    x0s = _starting_points(_to_theta(p0[free_idx], scales), lbx, ubx, starts, seed)
    if scheduler is None and workers == 1:
        solver = _ipopt(ls, len(free_idx), lbx, ubx, opts, progress)
        tried = [problem.solve(solver, x0, progress) for x0 in x0s]
    else:
        tried = run_tasks(_solve_start, [(problem, x0) for x0 in x0s], workers=workers, scheduler=scheduler)
    best = None
    for t in tried:
        if np.isfinite(t["cost"]) and (best is None or t["cost"] < best["cost"]):
            best = t
    ok = {"Solve_Succeeded", "Solved_To_Acceptable_Level", CONVERGED, SETTLED_STATUS}
    if best is None:
        raise FitError(tried[-1]["status"], "start from other values (start=), use starts > 1, free fewer "
                       "parameters, or check the data's units and sign convention")
    th = best["theta"]
    # flat directions: hold the parameter that leads each at its start value
    # and fit again from here, until none is left (each round is short: the
    # rest has converged, and the stopping test leaves flat directions out)
    start_theta = np.clip(_to_theta(p0[free_idx], scales), lbx, ubx)
    free_names_all = [names[i] for i in free_idx]
    rounds = 0
    while True:
        th = np.clip(th, lbx, ubx)
        rv, Jv, _ = ls.at(th)
        moving = _free_directions(th, rv, Jv, lbx, ubx)
        cols = np.flatnonzero(moving)
        if cols.size == 0:
            break
        sv, Vt, _, _ = _range_basis(Jv[:, cols], rv)
        pins = {}
        for k in np.flatnonzero(sv < FLAT_DIRECTION * sv[0]) if sv[0] > 0 else ():
            # the leading parameter of the direction that the user did not free by name
            order = [cols[i] for i in np.argsort(-np.abs(Vt[k]))
                     if abs(Vt[k][i]) > 0.2 and free_names_all[cols[i]] not in (free or ()) and cols[i] not in pins]
            if order:
                j = order[0]
                pins[j] = (f"held at its start value along a flat direction of the data (singular value "
                           f"{sv[k] / sv[0]:.1e} of the largest: "
                           + ", ".join(f"{free_names_all[cols[i]]} {Vt[k][i]:+.2f}"
                                       for i in np.argsort(-np.abs(Vt[k])) if abs(Vt[k][i]) > 0.2)
                           + "); free it with free=")
        if not pins:
            break
        for j, reason in pins.items():
            lbx[j] = ubx[j] = th[j] = start_theta[j]
            why[free_names_all[j]] = reason
        rounds += 1
        if scheduler is not None or workers != 1:
            solver = _ipopt(ls, len(free_idx), lbx, ubx, opts, progress)
        again = problem.solve(solver, th, progress)
        if not np.isfinite(again["cost"]):
            break
        best = {**again, "iterations": best["iterations"] + again["iterations"]}
        th = best["theta"]
    # Ipopt relaxes bounds by about 1e-8 of a variable: a parameter at its bound
    # may come back just outside (k0 = -5e-5 N/m was seen), which no damper
    # takes, or just inside (k0 = 1.4e-11 N/m): one the bound holds is put on
    # it, so a preset records the bound and a fit started from it scales that
    # parameter by its bounds, not by 1e-11
    th = np.clip(th, lbx, ubx)
    rv, Jv, _ = ls.at(th)
    at_lower, at_upper = _held_by_bounds(th, rv, Jv, lbx, ubx)
    th = _onto_bounds(th, at_lower, at_upper, lbx, ubx)
    p_fit = ls.params(th)
    try:
        fitted = damper.with_values(**{k: float(p_fit[i]) for i, k in enumerate(names)})
    except ParameterError as exc:  # a condition no bound expresses (Bouc-Wen's beta + gamma > 0)
        raise FitError(best["status"], f"it ended at parameters the model does not accept ({exc}); bound the "
                       f"parameters involved (bounds=), fix some of them or start elsewhere") from None
    # statistics from the Gauss-Newton matrix at the optimum
    rv, Jv, worst = ls.at(th)
    if worst > 1e-6:
        warnings.warn("the fit's fixed-step simulation had Newton iterations that did not converge at the "
                      "optimum: lower max_step", RuntimeWarning, stacklevel=2)
    # parameters pinned along a flat direction are held, not fitted
    stat = np.flatnonzero(lbx != ubx)
    for j in np.flatnonzero(lbx == ubx):
        why.setdefault(free_names_all[j], "held by equal bounds")
    held_names = [k for k in names if k in held or k in why]
    Jv = Jv[:, stat]
    dof = max(1, rv.size - stat.size)
    s2 = float(rv @ rv) / dof
    # from the SVD of J, not the eigenvalues of J'J: that squares J's
    # condition number and leaves its small directions at rounding level
    sv, Vt, _, norms = _range_basis(Jv, rv)
    inv = np.zeros_like(sv)
    kept = sv > 1e-14 * sv[0]
    inv[kept] = 1.0 / sv[kept] ** 2
    cov_scaled = s2 * (Vt.T * inv) @ Vt / np.outer(norms, norms)
    dp = _dp_dtheta(th, scales)[stat]
    cov = cov_scaled * np.outer(dp, dp)
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    free_names = [free_names_all[j] for j in stat]
    flat = _flat_directions(sv, Vt, free_names)
    # a parameter along a flat direction the user kept free has no standard
    # error the data support: the pseudo-inverse would print its smallest
    for d in flat:
        for k in d["direction"]:
            sd[free_names.index(k)] = math.inf
    for d in flat:
        warnings.warn(f"fit of {model}: the data hardly constrain the direction "
                      + ", ".join(f"{k} {w:+.2f}" for k, w in d["direction"].items())
                      + f" (singular value {d['singular_value']:.1e} of the largest): consider fixing one of them",
                      RuntimeWarning, stacklevel=2)
    # the fit's own simulation at the optimum, not a new one of the fitted
    # damper: the same force (the Bouc-Wen family's |z| smoothing scale, a
    # millionth of z's range, is the start's here and the fitted values'
    # there), without a simulation, and without building and compiling
    # blocks for a smoothing scale no other fit uses
    pred = _prediction(ls.sims, p_fit, ls.forces(th), skip)
    return FitResult(
        damper=fitted, model=model, values={k: float(p_fit[names.index(k)]) for k in free_names},
        stderr={k: float(sd[j]) for j, k in enumerate(free_names)},
        fixed={k: float(p_fit[names.index(k)]) for k in held_names}, correlation=corr,
        held={k: why[k] for k in held_names if k in why},
        free=free_names, nrmse=pred.nrmse, nrmse_overall=float(np.sqrt(np.mean(np.square(list(pred.nrmse.values()))))),
        status=best["status"], success=best["status"] in ok, iterations=int(best["iterations"]),
        wall_time=time.perf_counter() - wall, flat_directions=flat,
        at_bound=[free_names_all[j] for j in stat if at_lower[j] or at_upper[j]],
        starts=[{k: t[k] for k in ("cost", "status", "iterations")} for t in tried] if starts > 1 else [],
        datasets=sets, prediction=pred)


@dataclass
class _Problem:
    """One fit, picklable: what a local process or a Dask worker needs to run
    a start of it (the damper by model, values and command; the data)."""

    model: str
    values: dict
    command: CommandSpec
    smoothing: float
    datasets: list
    masks: list
    p0: np.ndarray
    free: list
    scales: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    options: dict
    max_step: float

    def least_squares(self) -> _LeastSquares:
        damper = make_damper(self.model, dict(self.values), command=self.command, smoothing=self.smoothing)
        sims = [_Simulation(damper, d, self.max_step) for d in self.datasets]
        return _LeastSquares(sims, self.masks, self.p0, self.free, self.scales)

    def solve(self, solver, x0, progress=None) -> dict:
        solver._keep[2].__init__()  # each start damps from the beginning, as in a fresh process
        it = solver._keep[-1]
        it.reset()
        sol = solver(x0=x0, lbx=self.lbx, ubx=self.ubx)
        st = solver.stats()
        status = st["return_status"]
        if status == "User_Requested_Stop" and it.converged:
            status = CONVERGED
        elif status == "User_Requested_Stop" and it.settled:
            status = SETTLED_STATUS
        return {"cost": float(sol["f"]), "theta": np.asarray(sol["x"]).ravel(), "status": status,
                "iterations": int(st["iter_count"])}


@_on_one_blas_thread
def _solve_start(task) -> dict:
    """One start of a fit, in a worker process (on one BLAS thread, as
    :func:`fit`)."""
    problem, x0 = task
    ls = problem.least_squares()
    return problem.solve(_ipopt(ls, len(problem.free), problem.lbx, problem.ubx, problem.options), x0)


#: Most starts a fit takes (each is a whole fit: 100 already take hours).
MAX_STARTS = 1000

#: Most internal steps (substeps x intervals) of one test: at about 1 us
#: each with sensitivities, 1e8 is minutes per residual.
MAX_STAGES = 1e8


def _check_model(model) -> None:
    from ..dampers import catalogue
    if not isinstance(model, str) or model not in catalogue():
        raise BadInput(f"unknown model {model!r}; the catalogue has: {', '.join(catalogue())}")


def _skip(skip) -> float:
    from ..checks import is_number
    if not is_number(skip) or not (math.isfinite(float(skip)) and float(skip) >= 0):
        raise BadInput(f"skip must be a number of seconds >= 0, got {skip!r}")
    return float(skip)


def _check_free_and_fix(fixed, free) -> None:
    if free is None:
        return
    if isinstance(free, str) or not all(isinstance(k, str) for k in free):
        raise BadType(f"free must be a list of parameter names, got {free!r}")
    both = sorted(set(free) & set(fixed or ()))
    if both:
        raise BadInput(f"{', '.join(both)}: both in fix and in free; name each parameter in one of them")


def _onto_bounds(theta, lower, upper, lbx, ubx) -> np.ndarray:
    """``theta`` (scaled) with the ``lower`` values on their lower bound and
    the ``upper`` ones on their upper bound."""
    return np.where(lower, lbx, np.where(upper, ubx, theta))


def _scale_zero_starts(ls, p0, free_idx, scales, lo, hi, lbx, ubx) -> None:
    """Scale the free parameters that start at 0 by what they do to the
    residual, in place (``scales``, and the scaled bounds ``lbx``, ``ubx``).

    Why: every other parameter is scaled by its start, so its Jacobian
    column measures a relative change; one starting at 0 has no magnitude
    of its own, and its bounds often none either (an offset force on
    ``(-inf, inf)`` was scaled by 1 N, its column 1e-3 of the others'), so
    the damping, which is uniform in the scaled parameters, all but froze
    it and the fit crept (the shear-thinning variant on the 5 mm tests: no
    convergence in 200 iterations). Such a parameter's scale is set so its
    column's length is the median of the others': one Jacobian at the
    start, about one residual's cost."""
    zero = [j for j, i in enumerate(free_idx) if p0[i] == 0]
    if not zero:
        return
    theta0 = _to_theta(p0[free_idx], scales)
    _, J, _ = ls.at(np.clip(theta0, lbx, ubx))
    norms = np.linalg.norm(J, axis=0)
    others = [norms[j] for j in range(len(free_idx)) if j not in zero and norms[j] > 0]
    target = float(np.median(others)) if others else 1.0
    for j in zero:
        if norms[j] > 0:
            scales[j] *= target / norms[j]
    lbx[:] = _to_theta(np.array([lo[i] for i in free_idx]), scales)
    ubx[:] = _to_theta(np.array([hi[i] for i in free_idx]), scales)


def _magnitude(lo: float, hi: float) -> float:
    finite = [abs(b) for b in (lo, hi) if math.isfinite(b) and b != 0]
    return min(finite) if finite else 1.0


def _held(damper: Damper, model: str, fixed, free, constant: bool = False) -> tuple[dict, dict]:
    """Parameters held, with their values, and why each is held
    (``constant``: every test's command is constant).

    Held: the model's :attr:`~Damper.fit_holds`, its
    :attr:`~Damper.command_dynamics` when ``constant``, those its preset
    marks fixed, and ``fixed``; less ``free``."""
    names = list(damper.parameters)
    held: dict = {}
    why: dict = {}
    for k, reason in type(damper).fit_holds.items():
        if k in names:
            held[k], why[k] = damper.parameters[k].value, reason
    if constant:
        for k in type(damper).command_dynamics:
            if k in names:
                held[k] = damper.parameters[k].value
                why[k] = "the command's dynamics: no test's command changes within the test, so it leaves no trace"
    for k, q in damper.parameters.items():
        if getattr(q, "fixed", False):
            held[k], why[k] = q.value, "marked fixed in the starting values"
    if fixed is None:
        given = {}
    elif isinstance(fixed, dict):
        given = dict(fixed)
    elif not isinstance(fixed, str) and all(isinstance(k, str) for k in fixed):
        given = {k: None for k in fixed}
    else:
        raise BadType(f"fix must be a dict of values or a list of names, got {fixed!r}")
    unknown = set(given) - set(names)
    if unknown:
        raise ParameterError(f"fix: {', '.join(sorted(unknown))} not parameters of {model} "
                             f"({', '.join(names)})")
    for k, v in given.items():
        held[k] = damper.parameters[k].value if v is None else float(v)
        why[k] = "fixed by the user" if v is None else "fixed by the user at a given value"
    for k in free or ():
        if k not in names:
            raise ParameterError(f"free: {k!r} is not a parameter of {model} ({', '.join(names)})")
        held.pop(k, None)
        why.pop(k, None)
    return held, why


def _bounds(damper: Damper, bounds) -> tuple[list, list]:
    names = list(damper.parameters)
    lo = [float(damper.parameters[k].min) for k in names]
    hi = [float(damper.parameters[k].max) for k in names]
    if bounds is not None and not isinstance(bounds, dict):
        raise BadType(f"bounds must be a dict {{name: (lower, upper)}}, got {type(bounds).__name__}")
    for k, pair in (bounds or {}).items():
        if k not in names:
            raise ParameterError(f"bounds: {k!r} is not a parameter ({', '.join(names)})")
        try:
            a, b = (float(x) for x in pair)
        except (TypeError, ValueError):
            raise ParameterError(f"bounds: {k} must be a pair of numbers (lower, upper), got {pair!r}") from None
        if math.isnan(a) or math.isnan(b) or a > b:
            raise ParameterError(f"bounds: {k} = ({a:g}, {b:g}) is inverted or not a number: give (lower, upper) "
                                 f"with lower <= upper")
        if not a <= damper.parameters[k].value <= b:
            raise ParameterError(f"bounds: {k} = {damper.parameters[k].value:g} starts outside [{a:g}, {b:g}]")
        lo[names.index(k)], hi[names.index(k)] = float(a), float(b)
    return lo, hi


def _starting_points(x0, lbx, ubx, starts, seed) -> list:
    out = [np.clip(x0, lbx, ubx)]
    rng = np.random.default_rng(seed)
    for _ in range(starts - 1):
        # a decade either way of each parameter, not of its coordinate
        factor = 10.0 ** rng.uniform(-1, 1, size=x0.size)
        out.append(np.clip(np.arcsinh(np.sinh(x0) * factor), lbx, ubx))
    return out


def _flat_directions(sv: np.ndarray, Vt: np.ndarray, names: list) -> list:
    """Directions (in the parameters scaled to unit Jacobian columns,
    :func:`_range_basis`) whose singular value is below
    :data:`FLAT_DIRECTION` of the largest, with their main components."""
    out = []
    for k in range(sv.size):
        if sv[0] > 0 and sv[k] < FLAT_DIRECTION * sv[0]:
            v = Vt[k]
            order = np.argsort(-np.abs(v))
            out.append({"singular_value": float(sv[k] / sv[0]),
                        "direction": {names[i]: float(v[i]) for i in order if abs(v[i]) > 0.2}})
    return out


def predict(damper: Damper | str, datasets, *, skip: float = 0.0, max_step: float = DEFAULT_MAX_STEP) -> Prediction:
    """A damper's force on measured tests, and its NRMSE on each.

    Parameters
    ----------
    damper : Damper or str
        A damper (a fitted one, or a preset name). Its command unit must be
        the tests'.
    datasets : Dataset or list of Dataset
    skip : float
        Seconds at each test's start left out of the NRMSE [s].
    max_step : float
        Largest internal integration step [s].

    Returns
    -------
    Prediction
    """
    from ..model.presets import as_damper
    damper = as_damper(damper)
    sets = as_datasets(datasets)
    max_step = positive_number("max_step", max_step, "s")
    skip = _skip(skip)
    for d in sets:
        check_dataset(d, min_samples=2, damper=damper)
        if np.count_nonzero(d.t - d.t[0] >= skip) < 2:
            raise DatasetError(f"{d.where}: skip = {skip:g} s leaves fewer than 2 of its {d.duration:g} s to score")
    p = np.asarray(damper.dae().parameter_vector(), dtype=float)
    sims = [_Simulation(damper, d, max_step) for d in sets]
    return _prediction(sims, p, [f for f, _, _ in _run_all(sims, p, None)], skip)


def _prediction(sims, p, forces, skip: float) -> Prediction:
    """The :class:`Prediction` of simulated ``forces`` (each test's at
    ``t_1 .. t_n`` [N], by ``sims`` at the parameters ``p``)."""
    sets = [s.dataset for s in sims]
    out, scores = [], {}
    for d, sim, f in zip(sets, sims, forces):
        force = np.r_[sim.first_force(p), f]
        keep = d.t - d.t[0] >= skip
        out.append(force)
        scores[d.name] = nrmse(force[keep], d.force[keep])
    return Prediction(sets, out, scores, float(skip))
