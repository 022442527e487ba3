"""A controller's parameters tuned by exact gradients through the compiled closed loop.

:func:`tune` moves a controller's declared parameters (``c_sky``, ``alpha``,
the groundhook and hybrid gains, SFM's force-ratio step ``k``...) within
their bounds to minimise a ride metric averaged over roads (seeds of an ISO
8608 road, say), optionally under limits on other metrics (suspension
travel no worse than the passive car's, for example). An LQR law's output
weights (:data:`LQR_WEIGHTS`) are parameters too: its gain is a Riccati
solution, so the loop's derivative by the gain is chained with the gain's
derivative by the weights (:func:`lqr_gain`, by implicit differentiation of
the Riccati equation), and the weights, positive, are tuned by their logs.
So are an MPC law's (``mpc+sfm``...), the same three output weights of the
LQR cost its QP is built from: its condensed QP is linear in the weights
and the terminal cost ``P`` (a discrete Riccati solution, differentiated
implicitly), and its solution is differentiated on its optimality
conditions with the active set held
(:class:`~mrsuspension.control.mpc.MPCWeights`), exact wherever the
active set does not change; the solution is continuous with kinks where it
does, so the MPC needs no smoothing of its own (its damper layer's
switching is smoothed as any). The exact runs rebuild the MPC at the
weights (:func:`~mrsuspension.control.mpc.reweighted`).

How the gradient is computed: the closed loop's period (measure, control,
one implicit Runge-Kutta step with its Newton iteration) is the one
:func:`~mrsuspension.control.feedback.closed_loop` runs, with the same
LU Newton iteration, so the values are the plain run's. Its derivative
with respect to the state and to the law's parameters comes from CasADi's
AD of the law and, for the plant's step, from the implicit function
theorem at each converged stage (one small linear solve per stage, not a
derivative of the Newton iteration); the period repeated in blocks,
compiled whole to machine code, carries ``dX/dtheta`` along the run
(forward sensitivities, one direction per parameter, the exact derivative
of the discrete loop). A run with sensitivities costs about 1.3 plain runs
(hybrid+SFM, 3 s, one to three parameters; it cost 4-4.5 when the
period's Newton iteration itself was differentiated). The RMS
metrics are trapezoidal integrals of the sampled signals and the ISO 2631-1
Wk weighting is a linear filter from a zero state, so their derivatives
follow exactly from the signals' sensitivities (the filter applied to
them). A period whose Newton iteration does not converge is integrated by
the adaptive kernel, as in ``closed_loop``, and differentiated through
IDAS's own sensitivities.

Switching laws (HSF, SFM, the dissipative clip of clipped LQR) are
piecewise constant in their arguments: their derivative is zero almost
everywhere and the metric jumps where a switch moves from one sample to
the next. They are tuned on smoothed laws (each sign and step function a
``tanh`` over a force width, :class:`~mrsuspension.control.laws.LawContext`),
the width shrunk from stage to stage (a homotopy, each stage starting warm
from the last one's optimum and multipliers; the stages before the last
end at a looser :data:`STAGE_TOL`), and the answer is evaluated on the exact law by
``closed_loop``: both values are reported, and the exact one is the result.
A narrow width can make the smoothed loop unstable in its derivatives
(near SFM's ``k = 0`` all levels switch through one steep ``tanh``, the
sampled loop's gain per period exceeds 1, and the sensitivities grow
exponentially over the run while the metric stays ordinary): a stage that
fails after meeting such a point (:data:`UNSTABLE_GROWTH`) ends the
homotopy at the width before, and the result is the better, on the exact
law, of that width's answer and the failed stage's best point.

The optimiser is Ipopt (through CasADi) with a limited-memory (L-BFGS)
approximation of the Hessian, on parameters scaled by their ranges and
the objective scaled by its starting value.

Pareto fronts between two of these metrics, each point a tuning, are
traced by :mod:`~mrsuspension.control.pareto` (``tune --front A:B``).
"""

from __future__ import annotations

import math
import re
import textwrap
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from .. import interrupt
from ..cache import BoundedCache
from ..checks import BadInput, BadType, bounded_integer, positive_number
from ..dampers import Damper, damper as make_damper
from ..fileio import json_ready
from ..ipopt import check_ipopt_options
from ..model.parameters import Parameter
from ..model.vehicle import QuarterCar, QuarterCarModel, static_tyre_load
from ..roads import SAMPLE_ABOVE_WAVES, Road, SumOfSines, sampled
from ..simulation.metrics import wk_filter
from ..simulation.blocks import buffered_call, compiled_blocks
from ..simulation.native import native_available
from ..simulation.stepper import DEFAULT_SUBSTEPS, converged, fixed_step
from .feedback import (BLOCK_SIZES, DEFAULT_PERIOD, ENERGY_STATES, NEWTON_STEPS, AdaptiveLoop, FixedLoop,
                       check_periods, check_road_content, closed_loop, command_range, loop_values, refuse_if_too_large,
                       takes_command)
from .laws import TUNING_RANGES, Controller

__all__ = ["tune", "TuneResult", "parse_constraint", "OBJECTIVES", "TUNABLE_METRICS", "DEFAULT_SMOOTHING",
           "MAX_POINTS", "MAX_SEEDS", "LQR_WEIGHTS", "WEIGHT_SPAN", "UNSTABLE_GROWTH", "loop_gradient", "lqr_gain",
           "sensitivity_growth"]

#: Objective names and the metric each stands for.
OBJECTIVES = {"comfort": "body_acceleration_wk_rms", "road-holding": "tyre_load_rms_ratio",
              "travel": "suspension_travel_rms"}

#: Metrics an objective or a constraint may use: time averages of the
#: sampled signals, differentiable in the law's parameters (a peak is not).
TUNABLE_METRICS = {"body_acceleration_wk_rms": "m/s^2", "body_acceleration_rms": "m/s^2",
                   "suspension_travel_rms": "m", "tyre_load_rms_ratio": "1"}

#: Widths [N] of the smoothed switching laws, stage by stage (the homotopy).
#: 100 N is about a tenth of the MR force on ISO C; at 10 N the smoothed
#: skyhook+SFM's Wk acceleration is within 0.4 % of the exact law's
#: (measured at c_sky 3000-7000 N s/m, two seeds of 2 s of ISO C); narrower
#: widths make the objective nearly as rough as the exact law's.
DEFAULT_SMOOTHING = (100.0, 30.0, 10.0)

#: Relative objective change over three iterations at which a homotopy
#: stage before the last ends (the last ends at ``tune``'s ``tol``): such a
#: stage only gives the next width its start.
STAGE_TOL = 1e-3

#: Ipopt's barrier parameter at the start of a warm homotopy stage (its
#: default start, 0.1, is a cold one's).
WARM_BARRIER = 1e-4

#: Backtracking steps of Ipopt's line search after which it takes the
#: trial point anyway. Where the smoothed objective is rough at the step's
#: scale, a backtracking search finds no descent and halves the step some
#: 30 times, a loop run each: lqr+sfm's weights and k (three seeds of 3 s)
#: took 2014 evaluations in 63 iterations, ending at the iteration limit;
#: with 4, 81 evaluations to a lower exact objective (0.70113 against
#: 0.70177). The best feasible point a stage evaluated is kept, so an
#: accepted worse step is not its end. (2 took lqr+sfm to 25 evaluations but
#: skyhook+ideal from 21 to 84.)
LINE_SEARCH_TRIALS = 4

#: Complementarity (scaled parameters, scaled objective) up to which a
#: solve whose objective has settled stops as acceptable. Ipopt's barrier
#: parameter only falls once the barrier problem is solved to its
#: tolerance, which a rough objective does not allow: groundhook on the
#: ideal device, whose optimum (about 200 N s/m) lies 0.7 % of its range
#: from the bound at 0, sat at a barrier of 8e-5 with complementarity of
#: that size and cycled to the iteration limit at the right answer (211.6 N
#: s/m, Wk 0.87052 m/s2, against a grid's 0.8705). A settled objective with
#: a complementarity of 1e-3 is a point whose bound multipliers move the
#: objective by less than that over the parameter's whole range.
ACCEPTABLE_COMPLEMENTARITY = 1e-3

#: Growth of a run's sensitivities (:func:`sensitivity_growth`) past which
#: the smoothed loop is unstable in its derivatives, its gradient not the
#: slope of anything the optimiser can follow. Measured over the default
#: tunings' evaluations (three seeds of 3 s of ISO C): at most 10^1.9 where
#: the loop is stable (skyhook+sfm at every width, mpc+sfm, lqr+sfm,
#: hybrid+sfm and the HSF laws at 100 and 30 N), 10^6 to 10^113 where it is
#: not (the 10 N stage of modified-skyhook+hsf, hybrid+hsf, hybrid+sfm and
#: mpc+sfm near k = 0, where all of SFM's levels switch through one steep
#: tanh and the sampled loop's gain per period exceeds 1). A stage that
#: fails after meeting such a point ends the homotopy at the width before.
UNSTABLE_GROWTH = 1e4

#: Signals the metrics read, by their names in the loop.
_SIGNALS = ("body_acceleration", "suspension_deflection", "tyre_force")

#: Layers whose command switches (sign or step functions of measurements).
_SWITCHING = ("hsf", "sfm", "sfm-thesis")


# -- one road: the loop with its sensitivities -----------------------------------

class _Case:
    """One road: its loop graph with forward sensitivities, the road at the
    nodes, the starting state; evaluated at any parameters and width."""

    def __init__(self, car, damper, controller: Controller, road: Road, duration, period, substeps, smooth: bool,
                 index: Sequence[int], parallel_damping):
        self.road, self.controller, self.period, self.smooth = road, controller, period, smooth
        self.n, _ = check_periods(duration, period)
        check_road_content(road, period)
        plant = make_damper(controller.plant) if controller.plant is not None else damper
        self.model = model = QuarterCarModel(car, plant, parallel_damping=parallel_damping)
        lo, _ = command_range(plant.command)
        self.index = list(index)
        if road.breakpoints:
            raise BadInput("roads: tuning runs on roads without breakpoints (random and ISO 8608 roads); "
                           f"{road.describe()} has some")
        self.loop = loop = FixedLoop(model, road, controller, period, substeps, delay=0, smoothing=smooth)
        u0 = lo if math.isfinite(lo) else 0.0
        self.u0 = u0
        eq = model.equilibrium(u0, 0.0, None, road_height=road.height_before(0.0))
        self.eq = eq
        self.d_eq = float(eq["signals"]["suspension_deflection"])
        values = car.parameters.valuesdict()
        self.static_load = static_tyre_load(values)
        self.p = np.asarray(model.dae.parameter_vector(None), dtype=float)
        self.x0 = np.r_[eq["x"], np.zeros(len(ENERGY_STATES))]
        self.grid = period * np.arange(self.n + 1)
        self.rest = rest = loop.rest_values(0.0, self.x0, self.p, u0, 0)
        loop.set_rest(rest)
        sig0, names = loop.first_signals(0.0, self.x0, self.p, u0, 0)
        self.rows = [names.index(s) for s in _SIGNALS]
        self.sig0 = sig0[self.rows]
        self.nodes = loop.nodes(0.0, self.n, 0)  # the road, once: it does not change with the parameters
        self._m0 = loop.measure(0.0, self.x0, self.p, [u0, *loop.road_at(0.0, 0)])
        self._blocks = {}
        self._sens = None
        self._slow = None
        self._sigd = None
        self.fallbacks = 0
        # an MPC's law on its weights reads its QP's solution and derivative
        # through its preview input (MPCWeights.law): computed here, in the
        # period, from the same measurements, not a road ahead
        src = controller.system.source
        self._held = None
        if controller.system.preview and hasattr(src, "linearization"):
            self._held = src.linearization(controller.needs, [q.name for q in controller.parameters])
        self._ahead0 = np.zeros((controller.system.preview if self._held is not None else 0, 1))

    # graphs ---------------------------------------------------------------

    def _sensitivity_period(self) -> ca.Function:
        """The period with ``dX/dtheta`` carried: ``(X, S, t, p, theta, eta,
        R, rest, preview[, width]) -> (X_next, S_next, out, signals,
        dsignals)``.

        The law is differentiated by CasADi's AD (an SX expression); the
        plant's step by the implicit function theorem at its converged
        stages, ``dY = (I - gamma h f_Y)^-1 (dc + gamma h f_u du)``
        (:func:`~mrsuspension.simulation.stepper.fixed_step`'s sensitivities), with
        the step's values from the same LU Newton iteration as the plain
        loop's. The command's derivative ``du`` enters the step as the
        direction of a shift ``u + sum_j delta_j du_j`` of the command,
        ``delta = 0``, whose sensitivities the step carries. Differentiating
        the period's Newton iteration itself (``fast_newton``, a sparse QR)
        instead cost 3.5 times the arithmetic (hybrid+sfm, 3 s, measured)."""
        loop, k = self.loop, len(self.index)
        dae = loop.dae
        if loop.delay:
            raise BadInput("tuning runs without a command delay")
        nx, nsl, npar = dae.x.numel(), self.controller.n_state, dae.p.numel()
        a, delta = ca.SX.sym("du", k), ca.SX.sym("delta", k)
        iu = dae.input_names.index("command")
        u = dae.u
        shifted = ca.vertcat(*[u[i] + (ca.dot(delta, a) if i == iu else 0) for i in range(u.numel())])

        def sub(e):
            return ca.substitute(e, u, shifted) if e is not None and e.numel() else e
        extra = tuple(Parameter(f"_{nm}{j}", 0.0) for nm in ("du", "delta") for j in range(k))
        aug = replace(dae, p=ca.vertcat(dae.p, a, delta), parameters=dae.parameters + extra, ode=sub(dae.ode),
                      alg=sub(dae.alg), output=sub(dae.output), explicit=sub(dae.explicit))
        step = fixed_step(aug, loop.period, loop.substeps, sensitivities=range(npar + k, npar + 2 * k),
                          newton_steps=NEWTON_STEPS)
        ns = loop.substeps
        X = ca.MX.sym("X", nx + nsl + 1)
        S = ca.MX.sym("S", X.numel(), k)
        t, p = ca.MX.sym("t"), ca.MX.sym("p", npar)
        theta = ca.MX.sym("theta", len(self.controller.parameters))
        eta = ca.MX.sym("eta", len(self.controller.needs))
        R = ca.MX.sym("R", 2 * (2 * ns + 1))
        rest = ca.MX.sym("rest", len(self.controller.needs))
        held = self._held is not None
        ahead = ca.MX.sym("preview", 0 if held else loop.n_preview)
        # the law reads the QP's solution and its derivative from a symbol of
        # its own, so that its derivative never differentiates the QP solver
        # (which has none); the solver's answer at the same measurements
        # takes its place after
        act = ca.MX.sym("qp_linearization", loop.n_preview) if held else ahead
        width = [ca.MX.sym("smoothing")] if loop.smoothing else []
        x, sl, u_prev = X[:nx], X[nx:nx + nsl], X[-1]
        meas = loop.measure(t, x, p, ca.vertcat(u_prev, R[0], R[1])) + eta
        cmd, s_next, f_d = loop.law(meas, sl, theta, t, x, p, rest, act, *width)
        E = ca.DM.zeros(theta.numel(), k)
        for j, i in enumerate(self.index):
            E[i, j] = 1.0
        z, seed = ca.vertcat(X, theta), ca.vertcat(S, E)
        dcmd = ca.jtimes(cmd, z, seed)  # 1 x k
        ds = ca.jtimes(s_next, z, seed) if nsl else ca.MX(0, k)
        U = ca.vertcat(ca.repmat(cmd, 1, 2 * ns), ca.reshape(R[2:], 2, 2 * ns))
        x_end, Sx_end, residual = step(x, S[:nx, :], ca.vertcat(p, dcmd.T, ca.DM.zeros(k)), t, U)
        # the signals at the period's end and their derivatives, by the
        # end state and the held command
        ts, xs, ps, us = (ca.SX.sym(nm, v.sparsity()) for nm, v in zip("txpu", (loop.t_symbol, loop.x_symbol, loop.p_symbol, u)))
        sx, su = ca.SX.sym("Sx", nx, k), ca.SX.sym("Su", 1, k)
        y = loop.signals(ts, xs, ps, us)[self.rows]
        dy = ca.jtimes(y, ca.vertcat(xs, us[iu]), ca.vertcat(sx, su))
        sig_fn = ca.Function("tuning_signals", [ts, xs, ps, us, sx, su], [y, dy])
        sig, dsig = sig_fn(t + loop.period, x_end, p, ca.vertcat(cmd, R[-2], R[-1]), Sx_end, dcmd)
        outs = [ca.vertcat(x_end, s_next, cmd), ca.vertcat(Sx_end, ds, dcmd), ca.vertcat(cmd, f_d, residual), sig,
                dsig]
        ins = [X, S, t, p, theta, eta, R, rest, ahead, *width]
        if held:
            inner = ca.Function("tuning_period_linearized_qp", [*ins, act], outs)
            outs = inner.call([*ins, self._held(meas, theta, rest)])
        return ca.Function("tuning_period", ins, outs)

    def _block(self, m: int) -> ca.Function:
        hit = self._blocks.get(m)
        if hit is None:
            if self._sens is None:
                # the sensitivity period's blocks of BLOCK_SIZES periods, each compiled
                # whole into one library, as the plain loop's are: a block is one call
                # of machine code (through a call buffer), its loop over the periods in C
                key = None if self.loop.structure_key is None else \
                    ("tuning", self.loop.structure_key, tuple(self.index))
                self._sens = compiled_blocks(key, self._sensitivity_period, BLOCK_SIZES,
                                             [f"tuning_block_{b}" for b in BLOCK_SIZES],
                                             whole=native_available(), accumulate=2, name="tuning_periods",
                                             cache=_SENSITIVITY_GRAPHS)
            hit = self._blocks[m] = self._sens[m]
        return hit

    # evaluation -----------------------------------------------------------

    def evaluate(self, theta: np.ndarray, width: float | None):
        """Signals and their sensitivities along the run: ``(sig, dsig)``,
        ``3 x (n + 1)`` and ``3 x k x (n + 1)``."""
        n, k = self.n, len(self.index)
        loop = self.loop
        wargs = [float(width)] if self.smooth else []
        s0 = np.asarray(loop.law_init(self._m0, theta, 0.0, self.x0, self.p, loop.rest_input, self._ahead0,
                                   *wargs)).ravel()
        ns = s0.size
        X = np.r_[self.x0, s0, self.u0]
        nX = X.size
        # the law's memory at the first sample can depend on its parameters
        S = np.zeros((nX, k))
        if ns:
            jac = _init_jacobian(loop, self.index, self.smooth)
            S[self.x0.size:self.x0.size + ns] = np.asarray(jac(self._m0, theta, 0.0, self.x0, self.p, loop.rest_input,
                                                                self._ahead0, *wargs))
        sig = np.empty((3, n + 1))
        dsig = np.zeros((3, k, n + 1))
        sig[:, 0] = self.sig0
        i = 0
        fallbacks = 0
        eta0 = np.zeros((len(self.controller.needs), BLOCK_SIZES[0]))
        while i < n:
            m = next(b for b in BLOCK_SIZES if b <= n - i)
            F = self._block(m)
            Xs, Ss, out, sg, dsg = buffered_call(F, (X, S, self.grid[i:i + m].reshape(1, -1), self.p, theta, eta0[:, :m],
                                             self.nodes[:, i:i + m], loop.rest_input, np.zeros((0, m)), *wargs))
            # a period stands where its step converged and its sensitivities are finite
            bad = ~converged(out[2], Xs) | ~np.all(np.isfinite(Ss.reshape(nX, k, m)), axis=(0, 1))
            good = int(np.argmax(bad)) if bad.any() else m
            sg, dsg = np.asarray(sg), np.asarray(dsg).reshape(3, m, k).transpose(0, 2, 1)
            sig[:, i + 1:i + good + 1] = sg[:, :good]
            dsig[:, :, i + 1:i + good + 1] = dsg[:, :, :good]
            if good:
                X, S = Xs[:, good - 1], Ss[:, (good - 1) * k:good * k]
            i += good
            if good < m:
                # the Newton iteration did not converge in period i: that one
                # period by the adaptive kernel, as closed_loop does
                X, S, sig[:, i + 1], dsig[:, :, i + 1] = self._slow_period(i, X, S, theta, width)
                fallbacks += 1
                i += 1
        self.fallbacks = fallbacks
        self.growth = sensitivity_growth(dsig)
        return sig, dsig

    def _slow_period(self, i, X, S, theta, width):
        if self._slow is None or self._slow["width"] != width:
            road = self.road
            solver_road = (sampled(road) if isinstance(road, SumOfSines) and len(road.amplitudes) > SAMPLE_ABOVE_WAVES
                           else road)
            self._slow = {"road": solver_road, "page": None, "width": width}
        slow = self._slow
        t = float(self.grid[i])
        page = slow["page"]
        if page is None or not (page[1] <= t < page[2]):
            sr = slow["road"]
            if hasattr(sr, "page"):
                pg, end = sr.page(t, float(self.grid[-1]))
                start = getattr(pg, "start", -math.inf)
            else:
                pg, start, end = sr, -math.inf, math.inf
            lp = AdaptiveLoop(self.model, pg, self.controller, self.period, 1e-6, 1e-9, 200_000, delay=0,
                              road=self.road, smoothing=None if width is None else float(width))
            lp.set_rest(self.rest)
            # forward sensitivities through IDAS, one direction per parameter
            F1 = lp._block(1)
            ins = F1.mx_in()
            X_next, out = F1.call(ins)
            S_in = ca.MX.sym("S", ins[0].numel(), len(self.index))
            E = ca.DM.zeros(ins[3].numel(), len(self.index))
            for j, i_theta in enumerate(self.index):
                E[i_theta, j] = 1.0
            sens = ca.Function("adaptive_period", [*ins, S_in],
                               [X_next, ca.jtimes(X_next, ca.vertcat(ins[0], ins[3]), ca.vertcat(S_in, E))])
            page = slow["page"] = (lp, start, end, sens)
        lp, _, _, sens = page
        ahead = np.zeros((0, 1))
        if self._held is not None:  # the MPC's active set at this sample's measurements
            nx = self.x0.size
            m = self.loop.measure(t, X[:nx], self.p, [X[-1], *self.loop.road_at(t, 0)])
            ahead = np.asarray(self._held(m, theta, self.loop.rest_input)).reshape(-1, 1)
        args = [X, np.array([[t]]), np.r_[self.p, 0.0], theta, np.zeros((len(self.controller.needs), 1)),
                ahead, S]
        Xn, Sn = lp.kernel.call(sens, args, t)
        Xn, Sn = np.asarray(Xn).ravel(), np.asarray(Sn)
        # the signals at the period's end from its states and the held command
        nx = self.x0.size
        if self._sigd is None:
            self._sigd = _signal_derivatives(self.loop, self.rows)
        sig_fn, dsig_x, dsig_u = self._sigd
        zr, vr = self.loop.road_at(t + self.period, 0)
        u = [Xn[-1], zr, vr]
        sg = np.asarray(sig_fn(t + self.period, Xn[:nx], self.p, u)).ravel()
        dsg = np.asarray(dsig_x(t + self.period, Xn[:nx], self.p, u)) @ Sn[:nx] + \
            np.asarray(dsig_u(t + self.period, Xn[:nx], self.p, u)) @ Sn[-1:]
        return Xn, Sn, sg, dsg

    def metrics(self, theta, width):
        """The tunable metrics and their gradients (``{name: (value, ndarray)}``)."""
        sig, dsig = self.evaluate(theta, width)
        dt = self.period
        span = self.n * dt
        w = np.full(self.n + 1, dt)
        w[0] = w[-1] = 0.5 * dt
        acc, defl, tyre = sig
        out = {}
        for name, y, dy, scale in (("body_acceleration_rms", acc, dsig[0], 1.0),
                                   ("body_acceleration_wk_rms", wk_filter(acc, dt),
                                    np.array([wk_filter(d, dt) for d in dsig[0]]), 1.0),
                                   ("suspension_travel_rms", defl - self.d_eq, dsig[1], 1.0),
                                   ("tyre_load_rms_ratio", tyre, dsig[2], 1.0 / self.static_load)):
            value = math.sqrt(float(np.sum(w * y * y)) / span)
            grad = (dy @ (w * y)) / (span * value) if value > 0 else np.zeros(dy.shape[0])
            out[name] = (value * scale, grad * scale)
        return out


#: Compiled sensitivity periods by structure (model, laws, period, parameters).
_SENSITIVITY_GRAPHS = BoundedCache(32)


def sensitivity_growth(dsig: np.ndarray) -> float:
    """How much a run's signal sensitivities grew: the largest, over the
    parameters, of ``max |dsig|`` over the run's last tenth divided by the
    same over its second tenth (the first is the start from zero); 1 for a
    run too short to have tenths or sensitivities that are zero there.

    ``dsig`` is ``signals x parameters x samples``. A loop that is stable in
    its derivatives keeps its sensitivities at the scale the road drives them
    to; an unstable one multiplies them by its growth per period over
    thousands of periods (:data:`UNSTABLE_GROWTH`)."""
    n = dsig.shape[2]
    q = n // 10
    if q < 1:
        return 1.0
    a = np.abs(dsig)
    early, late = a[:, :, q:2 * q].max(axis=(0, 2)), a[:, :, -q:].max(axis=(0, 2))
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        ratio = np.where(early > 0, late / np.where(early > 0, early, 1.0), 1.0)
    return float(np.max(np.nan_to_num(ratio, nan=np.inf, posinf=np.inf), initial=1.0))  # (inf / inf: grown past floats)


def _init_jacobian(loop, index, smooth):
    init = loop.law_init
    ins = init.mx_in()
    s0 = init.call(ins)[0]
    return ca.Function("init_jacobian", ins, [ca.jacobian(s0, ins[1])[:, index]])


def _signal_derivatives(loop, rows):
    f = loop.signals
    ins = f.sx_in() if f.is_a("SXFunction") else f.mx_in()
    t, x, p, u = ins
    y = f.call(ins)[0][rows]
    return (ca.Function("s", ins, [y]), ca.Function("dsdx", ins, [ca.jacobian(y, x)]),
            ca.Function("dsdu", ins, [ca.jacobian(y, u)[:, 0]]))


def loop_gradient(car: QuarterCar, damper: Damper | None, controller: Controller, road: Road, *, duration: float,
                  parameters: Sequence[str] | None = None, smoothing: float | None = None,
                  period: float = DEFAULT_PERIOD, substeps: int = DEFAULT_SUBSTEPS,
                  parallel_damping: bool | None = None) -> dict[str, tuple[float, np.ndarray]]:
    """The tunable metrics of one closed-loop run and their exact gradients.

    Parameters
    ----------
    car, damper, controller, road, duration, period, substeps, parallel_damping
        As for :func:`~mrsuspension.control.feedback.closed_loop` (no
        delay, no sensor noise).
    parameters : sequence of str, optional
        The controller's parameters to differentiate by (default: every
        parameter that is not fixed); for an LQR law also its output
        weights (:data:`LQR_WEIGHTS`), at their defaults (the controller's
        gain must be their design, ``lqr(car).K``): the loop's derivative
        by the gain chained with the gain's by the weights (:func:`lqr_gain`).
    smoothing : float, optional
        Width [N] of the smoothed switching laws (``None``: the exact law).

    Returns
    -------
    dict
        ``{metric: (value, gradient)}`` for each of :data:`TUNABLE_METRICS`,
        the gradient by ``parameters`` in their order [metric's unit per
        parameter's unit].
    """
    _check_law(controller)
    names = _parameter_names(controller, parameters)
    _check_lqr_start(controller, car, names)
    if smoothing is not None:
        smoothing = positive_number("smoothing", smoothing, "N")
    # y = the parameters themselves: a range of width 1 from the value (a
    # weight's log range e wide, from the weight), so dtheta/dy is the
    # chain's inner derivative per unit of each parameter
    pz = _Parameters(controller, car, names, np.zeros(len(names)), np.ones(len(names)))
    for j, i in pz.direct:
        pz.lo[j], pz.hi[j] = pz.theta0[i], pz.theta0[i] + 1.0
    for j, out in pz.weights:
        pz.lo[j], pz.hi[j] = pz.w0[out], pz.w0[out] * math.e
    y = np.zeros(len(names))
    case = _Case(car, damper, pz.loop_controller, road, duration, period, substeps, smoothing is not None,
                 pz.index, parallel_damping)
    J = pz.jacobian(y)
    # per unit of a weight, not of its log
    scale = np.ones(len(names))
    for j, out in pz.weights:
        scale[j] = 1.0 / pz.w0[out]
    return {k: (v, (g @ J) * scale) for k, (v, g) in case.metrics(pz.theta(y), smoothing).items()}


def _check_law(controller) -> None:
    if not isinstance(controller, Controller):
        raise BadType(f"controller must be a Controller, got {type(controller).__name__}")
    if _mpc_of(controller) is not None:
        from .estimation import EstimatedController
        if isinstance(controller, EstimatedController):
            # the QP's derivative is taken at the measurements the loop hands the law, which here
            # are the sensors', not the states the MPC reads behind the filter
            raise BadInput(f"{controller.name}: the MPC is tuned through its QP's derivative at the true "
                           f"states; on a Kalman filter's estimates it is not tuned: tune "
                           f"{controller.inner.name} instead")
        return  # its QP's solution is differentiated on its optimality conditions (MPCWeights)
    if controller.system.name in ("mpc-preview", "mpc-control"):
        raise BadInput(f"{controller.name}: tuning runs the MPC without road preview, on its own QP (mpc+...); "
                       f"{controller.system.name} is not tuned")
    if controller.system.symbolic != "SX" or controller.system.preview or controller.system.n_state:
        raise BadInput(f"{controller.name}: tuning takes a law built of symbolic expressions without memory or "
                       f"preview; use skyhook, groundhook, hybrid, modified-skyhook, lqr or mpc")


def _parameter_names(controller, parameters, ranged: bool = False, label: str | None = None) -> list[str]:
    # label: the name the user gave the controller by (the registry's, mr-constant say), for the messages
    known = [p.name for p in controller.parameters]
    if parameters is None:
        names = [p.name for p in controller.parameters if not p.fixed]
        if not names:
            weights = _is_lqr(controller) or _mpc_of(controller) is not None
            fixed = [n for n in known if n not in _GAINS and n != "sensor_seed"]
            why = []
            if weights:
                why.append(f"its gain is its {'MPC' if _mpc_of(controller) is not None else 'LQR'} design's, "
                           f"whose output weights are tuned when named: parameters=[{', '.join(LQR_WEIGHTS)}]")
            if fixed:
                ranged = [n if all(map(math.isfinite, _default_range(controller, n))) else f"{n}: (min, max)"
                          for n in fixed]
                named = (f"parameters=[{', '.join(ranged)}]" if ranged == fixed else
                         "parameters={" + ", ".join(f"{n!r}: (min, max)" if ":" in r else f"{n!r}: None"
                                                   for n, r in zip(fixed, ranged)) + "}")
                why.append(f"{', '.join(fixed)} {'is' if len(fixed) == 1 else 'are'} fixed, tuned when named: {named}")
            raise BadInput(f"controller {label or controller.name} has no parameter tuned by default"
                           + (f" ({'; '.join(why)})" if why else ": it has nothing to tune"))
        # a parameter without a finite range to tune in (the thesis SFM's v_max, 12 V above the
        # damper's identified 2.25 V) is held at its value unless named with a range; with none
        # left, _bounds refuses, saying how to give one
        within = [n for n in names if all(map(math.isfinite, _default_range(controller, n)))] if ranged else names
        return within or names
    if isinstance(parameters, str):
        raise BadType(f"parameters must be a list of names or a dict name -> (min, max), got the string "
                      f"{parameters!r}: give [{parameters!r}]")
    names = list(parameters)
    lqr = _is_lqr(controller) or _mpc_of(controller) is not None
    for n in names:
        why = controller.not_tunable(n) if n not in known else None
        if why:
            raise BadInput(f"parameters: {why}")
        if n not in known and not (lqr and n in LQR_WEIGHTS):
            extra = (f" (and the {'MPC' if _mpc_of(controller) is not None else 'LQR'} weights "
                     f"{', '.join(LQR_WEIGHTS)})") if lqr else ""
            raise BadInput(f"parameters: {n!r} is not a parameter of {controller.name}; it has "
                           f"{', '.join(known) or 'none'}{extra}")
    if any(n in LQR_WEIGHTS for n in names) and any(n in _GAINS for n in names):
        raise BadInput(f"parameters: tune {controller.name}'s LQR weights or its gains, not both (the weights "
                       f"set the gains); got {names}")
    if len(set(names)) != len(names) or not names:
        raise BadInput(f"parameters must name each of {controller.name}'s parameters at most once, and at least "
                       f"one; got {names}")
    return names


# -- LQR weights ----------------------------------------------------------------

#: The LQR's output weights a tuning may move, by parameter name: the
#: output of :func:`~mrsuspension.control.linear.lqr` each weighs and its
#: unit. The force weight ``r`` stays at its default: the gain depends on
#: the weights' ratios only, so with it free the problem would have a flat
#: direction.
LQR_WEIGHTS = {"w_body_acceleration": ("body_acceleration", "s^4/m^2"),
               "w_suspension_deflection": ("suspension_deflection", "1/m^2"),
               "w_tyre_deflection": ("tyre_deflection", "1/m^2")}

#: A weight's default range: its start divided and multiplied by this.
WEIGHT_SPAN = 100.0

#: The LQR law's gains, in the order of ``lqr(car).K``.
_GAINS = tuple(f"k_{n}" for n in ("suspension_deflection", "body_velocity", "tyre_deflection", "wheel_velocity"))


def _is_lqr(controller) -> bool:
    names = {p.name for p in controller.parameters}
    return all(g in names for g in _GAINS)


class _LQRDesign:
    """The ideal active car's LQR gain as a function of the output weights,
    with its derivative: the plant linearised once (as
    :func:`~mrsuspension.control.linear.lqr` does), the Riccati equation
    solved by python-control at each weight."""

    def __init__(self, car, force_weight=None):
        from .linear import DEFAULT_FORCE_WEIGHT, DEFAULT_OUTPUTS, lqr
        self.outputs = DEFAULT_OUTPUTS
        self.r = DEFAULT_FORCE_WEIGHT if force_weight is None else float(force_weight)
        design = lqr(car, force_weight=self.r)
        P = design.plant
        A, B, C, D = (np.asarray(m, dtype=float) for m in (P.A, P.B, P.C, P.D))
        self.A, self.b, self.C, self.d = A, B[:, :1], C, D[:, :1]
        self.default = dict(design.weights)

    def gain(self, weights: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """``(K, dK)``: the gain ``(4,)`` [N/m, N s/m, N/m, N s/m] at the
        output weights ``{output: weight}`` (the others at their defaults),
        and its derivative by the log of each output's weight, ``(4, 3)``
        in :data:`~mrsuspension.control.linear.DEFAULT_OUTPUTS` order.

        The derivative by implicit differentiation of the Riccati equation
        ``A'P + PA - K'RK + Q = 0``, ``K = R^-1 (b'P + N')``: with ``A_c = A
        - b K``, ``dP`` solves the Lyapunov equation ``A_c' dP + dP A_c + dQ
        - dN K - K' dN' + K' dR K = 0`` and ``dK = R^-1 (b' dP + dN' - dR
        K)``; ``Q = C'WC``, ``R = d'Wd + r``, ``N = C'Wd``, so the log of
        weight ``i`` moves them by ``w_i`` times row ``i``'s terms."""
        import control
        from scipy.linalg import solve_continuous_lyapunov
        w = np.array([float(weights.get(n, self.default[n])) for n in self.outputs])
        A, b, C, d = self.A, self.b, self.C, self.d
        W = np.diag(w)
        Q, R, N = C.T @ W @ C, d.T @ W @ d + self.r, C.T @ W @ d
        K = np.asarray(control.lqr(A, b, Q, R, N)[0], dtype=float).reshape(1, 4)
        Ac = A - b @ K
        dK = np.empty((4, len(w)))
        for i in range(len(w)):
            ci, di = C[i:i + 1, :], d[i:i + 1, :]
            dQ, dR, dN = w[i] * ci.T @ ci, w[i] * di.T @ di, w[i] * ci.T @ di
            M = dQ - dN @ K - K.T @ dN.T + K.T @ dR @ K
            dP = solve_continuous_lyapunov(Ac.T, -M)
            dK[:, i] = np.linalg.solve(R, b.T @ dP + dN.T - dR @ K).ravel()
        return K.ravel(), dK


def lqr_gain(car: QuarterCar, weights: Mapping[str, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The LQR gain of :func:`~mrsuspension.control.linear.lqr` and its
    derivative by the logs of the output weights.

    Parameters
    ----------
    car : QuarterCar
    weights : dict, optional
        ``{output: weight}`` for ``body_acceleration`` [s^4/m^2],
        ``suspension_deflection`` [1/m^2], ``tyre_deflection`` [1/m^2]
        (the others at :data:`~mrsuspension.control.linear.DEFAULT_WEIGHTS`);
        the force weight at its default.

    Returns
    -------
    K : ndarray, shape (4,)
        ``lqr(car, weights).K`` [N/m, N s/m, N/m, N s/m].
    dK : ndarray, shape (4, 3)
        ``dK / d log(weight)`` for the three outputs in that order [the gain's unit].
    """
    if not isinstance(car, QuarterCar):
        raise BadType(f"car must be a QuarterCar, got {type(car).__name__}")
    design = _LQRDesign(car)
    given = dict(weights or {})
    for k, v in given.items():
        if k not in design.default:
            raise BadInput(f"weights: {k!r} is not one of {', '.join(design.default)}")
        if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) or not (math.isfinite(v) and v > 0):
            raise BadInput(f"weights[{k!r}] must be a positive number, got {v!r}")
    return design.gain(given)


def _mpc_of(controller):
    """The :class:`~mrsuspension.control.mpc.SemiActiveMPC` a controller's
    system law solves (``mpc+...``), or ``None``."""
    system = getattr(controller, "system", None)
    if system is None or system.name != "mpc":
        return None
    from .mpc import SemiActiveMPC
    src = system.source
    return src if isinstance(src, SemiActiveMPC) else None


class _Parameters:
    """The tuned parameters as the optimiser sees them, ``y`` in ``[0, 1]``
    each: a controller parameter over its range, an LQR's or an MPC's output
    weight by its log over the log of its range (a weight is positive and
    acts by ratios). Maps ``y`` to the loop's parameter vector and gives the
    derivative of the parameters the loop differentiates by (:attr:`index`)
    with respect to ``y``.

    For an MPC the loop runs :attr:`loop_controller`, the same controller
    with the MPC's law on its weights and terminal cost
    (:class:`~mrsuspension.control.mpc.MPCWeights`), whose derivative is
    exact; :meth:`controller_at` is the controller itself at ``y``, its MPC
    rebuilt at the weights, which the exact runs use."""

    def __init__(self, controller, car, names, lo, hi):
        self.controller = controller
        self.mpc = _mpc_of(controller)
        self.mpc_weights = None
        loop_ctrl = controller
        if self.mpc is not None:
            from .mpc import MPCWeights
            self.mpc_weights = MPCWeights(self.mpc)
            law = self.mpc_weights.law()
            ns = len(controller.system.parameters)
            loop_ctrl = replace(controller, system=law, parameters=law.parameters + controller.parameters[ns:])
        self.loop_controller = loop_ctrl
        all_names = [p.name for p in loop_ctrl.parameters]
        self.public_names = [p.name for p in controller.parameters]
        self.names, self.lo, self.hi = list(names), np.asarray(lo, float), np.asarray(hi, float)
        self.theta0 = np.array([p.value for p in loop_ctrl.parameters], dtype=float)
        self.direct = [(j, all_names.index(n)) for j, n in enumerate(names) if n not in LQR_WEIGHTS]
        self.weights = [(j, LQR_WEIGHTS[n][0]) for j, n in enumerate(names) if n in LQR_WEIGHTS]
        self.index = [i for _, i in self.direct]
        self.design = None
        self.gains = []
        if self.weights and self.mpc_weights is not None:
            mw = self.mpc_weights
            tuned = {out for _, out in self.weights}
            # the tuned weights and the terminal cost, which every weight moves
            self.gains = [all_names.index(f"w_{o}") for o in mw.outputs if o in tuned] + \
                [all_names.index(n) for n in mw.names if not n.startswith("w_")]
            self.index += self.gains
            self.w0 = dict(mw.weights0)
            self.sys_index = [all_names.index(n) for n in mw.names]
        elif self.weights:
            self.design = _LQRDesign(car)
            self.gains = [all_names.index(g) for g in _GAINS]
            self.index += self.gains
            self.w0 = dict(self.design.default)
        self._memo = None

    def start(self) -> np.ndarray:
        y = np.empty(len(self.names))
        for j, i in self.direct:
            y[j] = (self.theta0[i] - self.lo[j]) / (self.hi[j] - self.lo[j])
        for j, out in self.weights:
            y[j] = math.log(self.w0[out] / self.lo[j]) / math.log(self.hi[j] / self.lo[j])
        return y

    def _weights(self, y):
        return {out: self.lo[j] * (self.hi[j] / self.lo[j]) ** float(np.clip(y[j], 0.0, 1.0))
                for j, out in self.weights}

    def _design(self, y):
        """The weights' design at ``y``: the LQR's ``(K, dK)``, or the MPC's
        law parameters and their derivative by the logs of the weights."""
        key = y.tobytes()
        if self._memo is None or self._memo[0] != key:
            w = self._weights(y)
            self._memo = (key, self.mpc_weights.theta(w) if self.mpc_weights is not None else self.design.gain(w))
        return self._memo[1]

    def theta(self, y) -> np.ndarray:
        """The loop's parameter vector at ``y`` (:attr:`loop_controller`'s)."""
        th = self.theta0.copy()
        for j, i in self.direct:
            th[i] = self.lo[j] + (self.hi[j] - self.lo[j]) * float(np.clip(y[j], 0.0, 1.0))
        if self.weights and self.mpc_weights is not None:
            th[self.sys_index] = self._design(y)[0]
        elif self.weights:
            th[self.gains] = self._design(y)[0]
        return th

    def jacobian(self, y) -> np.ndarray:
        """``d theta[index] / d y``, ``len(index) x len(y)``."""
        J = np.zeros((len(self.index), len(self.names)))
        for r, (j, _) in enumerate(self.direct):
            J[r, j] = self.hi[j] - self.lo[j]
        if self.weights:
            dK = self._design(y)[1]
            if self.mpc_weights is not None:
                outputs = self.mpc_weights.outputs
                rows = [self.sys_index.index(i) for i in self.gains]
                dK = dK[rows]  # (the tuned weights and the terminal cost) x outputs
            else:
                outputs = self.design.outputs
            col = {out: c for c, out in enumerate(outputs)}
            for j, out in self.weights:
                J[len(self.direct):, j] = dK[:, col[out]] * math.log(self.hi[j] / self.lo[j])
        return J

    def values(self, y) -> np.ndarray:
        """The tuned parameters' values at ``y``, in :attr:`names` order (weights in their units)."""
        v = np.empty(len(self.names))
        for j, i in self.direct:
            v[j] = self.lo[j] + (self.hi[j] - self.lo[j]) * float(np.clip(y[j], 0.0, 1.0))
        for j, out in self.weights:
            v[j] = self._weights(y)[out]
        return v

    def controller_at(self, y) -> Controller:
        """The controller (its exact law) at ``y``: its parameters set, an
        LQR's gains the weights' design, an MPC rebuilt at the weights."""
        th = self.theta(y)
        loop_names = [p.name for p in self.loop_controller.parameters]
        c = self.controller
        if self.mpc_weights is not None and self.weights:
            w = self._weights(y)
            if any(w[o] != self.w0[o] for o in w):
                from .mpc import mpc_law, reweighted
                law = mpc_law(reweighted(self.mpc, w))
                ns = len(c.system.parameters)
                c = replace(c, system=law, parameters=law.parameters + c.parameters[ns:])
            return c.with_values(**{loop_names[i]: float(th[i]) for _, i in self.direct})
        return c.with_values(**{loop_names[i]: float(th[i]) for i in self.index})


# -- the problem as Ipopt sees it ----------------------------------------------

class _Values(ca.Callback):
    """``y -> (f, g)`` of the scaled problem, by the loop (one run per road)."""

    def __init__(self, problem, n, m):
        ca.Callback.__init__(self)
        self.problem, self.n, self.m = problem, n, m
        self.construct("tuning_values", {"enable_fd": False})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1 + self.m, 1)

    def eval(self, arg):
        v, _ = self.problem(np.asarray(arg[0], dtype=float).ravel())
        return [ca.DM(v)]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac = _Jacobian(self.problem, self.n, self.m, name, opts)  # kept: CasADi holds no reference
        return self._jac


class _Jacobian(ca.Callback):
    def __init__(self, problem, n, m, name, opts):
        ca.Callback.__init__(self)
        self.problem, self.n, self.m = problem, n, m
        self.construct(name, {**opts, "enable_fd": False})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n, 1) if i == 0 else ca.Sparsity.dense(1 + self.m, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1 + self.m, self.n)

    def eval(self, arg):
        y = np.asarray(arg[0], dtype=float).ravel()
        # the objective's row and the constraints' come together: one point
        self.problem.gradient_points.add((self.problem.width, y.tobytes()))
        _, J = self.problem(y)
        return [ca.DM(J)]


class _Problem:
    """The scaled problem at one smoothing width: ``y`` the parameters over
    their ranges, ``f`` the objective over its starting value, ``g`` each
    constraint's metric over its limit, minus 1 (``g <= 0``)."""

    def __init__(self, cases, parameters: _Parameters, objective, constraints, f_scale):
        self.cases, self.parameters = cases, parameters
        self.objective, self.constraints, self.f_scale = objective, constraints, f_scale
        self.width = None
        self.runs = 0
        #: points refused: not finite, or with a value or gradient not finite
        self.rejected = 0
        self.gradient_points: set = set()
        self._last = None
        #: the lowest scaled objective among the points evaluated that met
        #: the constraints (to ``feasible``), and where
        self.best = None
        self.feasible = 0.0
        #: which constraints are equalities (held at their limit)
        self.equal = np.zeros(len(constraints), dtype=bool)
        #: the largest sensitivity growth of a run (:func:`sensitivity_growth`)
        #: since it was last reset (at each stage)
        self.growth = 1.0

    def meets(self, g, tol) -> bool:
        """Whether the scaled constraint values ``g`` are met to ``tol``."""
        g = np.asarray(g, dtype=float)
        return bool(np.all(np.where(self.equal, np.abs(g), g) <= tol))

    def theta(self, y):
        return self.parameters.theta(y)

    def evaluate(self, theta):
        """Means over the roads: ``{metric: (value, gradient by theta[index])}``, and per road."""
        per = [c.metrics(theta, self.width) for c in self.cases]
        self.runs += 1
        self.growth = max(self.growth, *(c.growth for c in self.cases))
        mean = {k: (float(np.mean([p[k][0] for p in per])), np.mean([p[k][1] for p in per], axis=0))
                for k in TUNABLE_METRICS}
        return mean, per

    def __call__(self, y):
        key = y.tobytes()
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        # a recorded signal ends the tuning here, not at its end (in a front's worker
        # process a KeyboardInterrupt inside Ipopt's callbacks is turned into a warning)
        interrupt.check()
        n, m = y.size, len(self.constraints)
        if not np.all(np.isfinite(y)):
            # Where the smoothed loop is unstable in its derivatives (hybrid+SFM at a 10 N width with
            # k near 0: sensitivities of 1e63-1e130 after 3 s, the metrics themselves ordinary),
            # L-BFGS steps to a NaN point. Refused (a NaN value makes Ipopt cut the step back), not
            # run: the loop failed on it and CasADi printed each failure's traceback. Large finite
            # gradients are kept: refused too, they ended LQR+SFM's weight tuning at its first 10 N
            # iterate (gradients of 1e21 there) with Invalid_Number_Detected, where Ipopt's line
            # search, on the values, went on to meet its travel limit
            self.rejected += 1
            return np.full(1 + m, np.nan), np.full((1 + m, n), np.nan)
        mean, _ = self.evaluate(self.theta(y))
        J = self.parameters.jacobian(y)  # the loop's parameters by y
        f = sum(w * mean[k][0] for k, w in self.objective.items())
        df = sum(w * mean[k][1] for k, w in self.objective.items())
        vals = [f / self.f_scale]
        rows = [df @ J / self.f_scale]
        for metric, limit in self.constraints:
            vals.append(mean[metric][0] / limit - 1.0)
            rows.append(mean[metric][1] @ J / limit)
        out = (np.array(vals), np.vstack(rows))
        if not (np.all(np.isfinite(out[0])) and np.all(np.isfinite(out[1]))):
            self.rejected += 1  # a failed evaluation for Ipopt, as a point that is not finite
            out = (np.full(1 + m, np.nan), np.full((1 + m, n), np.nan))
        self._last = (key, out)
        if self.meets(vals[1:], self.feasible) and (self.best is None or vals[0] < self.best[0]):
            self.best = (vals[0], y.copy())
        return out


# -- results -------------------------------------------------------------------

@dataclass
class TuneResult:
    """What :func:`tune` returns.

    Attributes
    ----------
    controller : Controller
        The controller at the tuned parameters (the exact law).
    name : str
        Its name (``'skyhook+sfm'``).
    objective : dict
        ``metric`` (the metric or the weighted sum, as text), ``weights``,
        ``initial`` (exact law at the starting parameters), ``tuned`` (the
        optimiser's value at its last smoothing width; for a law that does
        not switch, the exact value), ``tuned_exact`` (the exact law at the
        tuned parameters: the result) [the metric's unit].
    parameters : dict
        ``{name: {"initial", "tuned", "min", "max", "unit"}}``.
    constraints : list of dict
        ``{"metric", "limit", "limit_from", "initial", "tuned", "tuned_exact", "equal", "satisfied"}``
        (``limit_from``: ``'passive'`` or ``'value'``; ``equal``: held at
        the limit, within ``tol``, not below it); ``satisfied``
        judges the exact value.
    per_road : list of dict
        ``{"road", "seed", "initial": {metric: value}, "tuned_exact": {metric: value}}``
        for every road, exact law (every metric of the run).
    stages : list of dict
        The homotopy: per smoothing width [N] (``None``: exact), Ipopt's
        ``status``, ``iterations``, the ``objective`` (of that stage's law)
        and the parameters it ended at; ``best_evaluated``: Ipopt's last
        point was worse than a feasible point it had evaluated, which the
        stage ended at instead; ``sensitivity_growth``: the largest growth
        of a run's sensitivities over the stage's evaluations
        (:func:`sensitivity_growth`); ``unstable_derivatives``: the stage
        failed after meeting growth past :data:`UNSTABLE_GROWTH`, and the
        homotopy ended at the stage before; ``point_kept`` (on such a stage
        only): its best point, not the stage before's answer, is the
        result, the better of the two on the exact law.
    iterations, evaluations, gradient_evaluations : int
        Ipopt iterations over all stages; loop evaluations (each one run per
        road, values and gradients together); points at which Ipopt asked
        for the gradient (the rest of the evaluations were line-search trials).
    simulated_seconds : float
        Simulated time of every run the tuning made, the final exact runs included [s].
    seconds : float
        Wall time [s].
    success : bool
        Ipopt converged (or stopped at its acceptable level) in the last
        stage, or in the stage before a last one that failed on unstable
        derivatives (``stages``), whose answer, or the failed stage's best
        point where that is better on the exact law, is the result.
    status : str
        Ipopt's return status of the last stage that counts: the last, or
        the one before a stage that failed on unstable derivatives.
    message : str
        What happened, and on a failure what to try.
    """

    controller: Controller
    name: str
    objective: dict
    parameters: dict
    constraints: list
    per_road: list
    stages: list
    iterations: int
    evaluations: int
    gradient_evaluations: int
    simulated_seconds: float
    seconds: float
    success: bool
    status: str
    message: str
    settings: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready: the command line's ``--json`` keys (``controller``,
        ``objective``, ``parameters``, ``constraints``, ``evaluations``,
        ``gradient_evaluations``, ``seconds``) and the rest; a metric that
        is undefined on a run (``settling_time`` on a random road) is
        ``None``."""
        return json_ready({"controller": self.name, "objective": dict(self.objective),
                "parameters": {k: dict(v) for k, v in self.parameters.items()},
                "constraints": [dict(c) for c in self.constraints], "evaluations": self.evaluations,
                "gradient_evaluations": self.gradient_evaluations, "iterations": self.iterations,
                "simulated_seconds": self.simulated_seconds, "seconds": self.seconds, "success": self.success,
                "status": self.status, "message": self.message, "stages": [dict(s) for s in self.stages],
                "per_road": [dict(r) for r in self.per_road], "settings": dict(self.settings)})

    def summary(self) -> str:
        """A few lines: parameters, objective, constraints, cost."""
        o = self.objective
        ended = [s for s in self.stages if s.get("unstable_derivatives")]
        lines = [f"{self.name}: {o['metric']} {o['initial']:.5g} -> {o['tuned_exact']:.5g} (exact law; "
                 f"optimiser's value {o['tuned']:.5g})", f"  Ipopt: {self.status}"]
        notes = []  # why the result is not simply the last stage's answer, wrapped under the status
        if ended:
            which = ("that stage" if ended[0].get("point_kept")
                     else f"the {self.stages[-2]['smoothing']:g} N stage")
            notes.append(f"the homotopy ended at {self.stages[-2]['smoothing']:g} N: the {ended[0]['smoothing']:g} N "
                         f"stage ended with {ended[0]['status']}, its loop unstable in its derivatives; the result "
                         f"is {which}'s point, the better on the exact law")
        start_kept = re.search(r"the tuned point was worse on the exact law than the start [^;]*: the start is kept",
                               self.message or "")
        if start_kept:
            notes.append(start_kept.group(0))
        for note in notes:
            lines += textwrap.wrap(note, 100, initial_indent="    ", subsequent_indent="    ")
        for n, p in self.parameters.items():
            lines.append(f"  {n} = {p['tuned']:.6g} {p['unit']} (from {p['initial']:.6g}; range "
                         f"{p['min']:g} to {p['max']:g})")
        for n, v in (self.settings.get("held") or {}).items():
            lines.append(f"  {n} = {v:g} held (no finite range to tune in; name it with one to tune it)")
        for c in self.constraints:
            lines.append(f"  {c['metric']} {'==' if c.get('equal') else '<='} {c['limit']:.5g} ({c['limit_from']}): {c['tuned_exact']:.5g} "
                         f"{'met' if c['satisfied'] else 'NOT met'}")
        lines.append(f"  {self.iterations} iterations, {self.evaluations} evaluations, {self.gradient_evaluations} "
                     f"gradients, {self.simulated_seconds:.4g} s simulated, {self.seconds:.3g} s")
        return "\n".join(lines)

    def report(self) -> str:
        """The tuning as text (:meth:`summary`): what ``mrsuspension tune`` prints."""
        return self.summary()

    def to_dataframe(self):
        """The parameters as a pandas DataFrame: ``initial``, ``tuned``,
        ``unit``, ``min``, ``max`` per parameter (SI). Needs pandas."""
        from ..checks import import_pandas
        pd = import_pandas("to_dataframe")
        return pd.DataFrame({n: {k: p.get(k) for k in ("initial", "tuned", "unit", "min", "max")}
                             for n, p in self.parameters.items()}).T.rename_axis("parameter")


def _seed_of(road):
    """The seed a random road was drawn with (from its description), or None."""
    import re
    found = re.search(r"\bseed (\d+)", getattr(road, "info", "") or road.describe())
    return int(found.group(1)) if found else None


# -- tune ----------------------------------------------------------------------

def _objective_weights(objective) -> dict[str, float]:
    if isinstance(objective, str):
        metric = OBJECTIVES.get(objective, objective)
        if metric not in TUNABLE_METRICS:
            raise BadInput(f"objective must be {', '.join(OBJECTIVES)}, a metric of {', '.join(TUNABLE_METRICS)} "
                           f"or a dict metric -> weight; got {objective!r}"[:400])
        return {metric: 1.0}
    if isinstance(objective, Mapping):
        out = {}
        for k, w in objective.items():
            metric = OBJECTIVES.get(k, k)
            if metric not in TUNABLE_METRICS:
                raise BadInput(f"objective: {k!r} is not one of {', '.join([*OBJECTIVES, *TUNABLE_METRICS])}")
            if isinstance(w, bool) or not isinstance(w, (int, float, np.number)) or not (math.isfinite(w) and w >= 0):
                raise BadInput(f"objective[{k!r}] must be a weight >= 0 [1 per the metric's unit], got {w!r}")
            out[metric] = out.get(metric, 0.0) + float(w)
        if not out or not any(out.values()):
            raise BadInput(f"objective: give at least one metric with a weight > 0, got {dict(objective)!r}")
        return out
    raise BadType(f"objective must be a name ('comfort', 'road-holding', a metric) or a dict metric -> weight, "
                  f"got {type(objective).__name__}")


def parse_constraint(text: str) -> tuple[str, float | str]:
    """``'METRIC<=VALUE'`` -> ``(metric, value)``; VALUE a number in the
    metric's SI unit or ``passive`` (the passive car's value on the same
    roads)."""
    if not isinstance(text, str) or text.count("<=") != 1:
        raise BadInput(f"a constraint must read 'METRIC<=VALUE' (VALUE a number in SI or 'passive'), for "
                       f"example 'suspension_travel_rms<=passive'; got {text!r}"[:300])
    metric, value = (s.strip() for s in text.split("<="))
    metric = OBJECTIVES.get(metric, metric)
    if metric not in TUNABLE_METRICS:
        raise BadInput(f"constraint {text!r}: {metric!r} is not one of {', '.join(TUNABLE_METRICS)}")
    if value == "passive":
        return metric, "passive"
    try:
        v = float(value)
    except ValueError:
        raise BadInput(f"constraint {text!r}: the limit must be a number in {TUNABLE_METRICS[metric]} or "
                       f"'passive', got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise BadInput(f"constraint {text!r}: the limit must be a positive number in {TUNABLE_METRICS[metric]}")
    return metric, v


def constraint_list(constraints) -> list[tuple[str, float | str]]:
    if constraints is None:
        return []
    if isinstance(constraints, str):
        return [parse_constraint(constraints)]
    if isinstance(constraints, Mapping):
        items = list(constraints.items())
    else:
        try:
            items = list(constraints)
        except TypeError:
            raise BadType(f"constraints must be a dict metric -> limit or a list of 'METRIC<=VALUE', got "
                          f"{type(constraints).__name__}") from None
    out = []
    for it in items:
        if isinstance(it, str):
            out.append(parse_constraint(it))
        elif isinstance(it, tuple) and len(it) == 2:
            out.append(parse_constraint(f"{it[0]}<={it[1]}"))
        else:
            raise BadType(f"constraints: each must be 'METRIC<=VALUE' or (metric, limit), got {it!r}"[:300])
    metrics = [m for m, _ in out]
    if len(set(metrics)) != len(metrics):
        raise BadInput(f"constraints: each metric at most once, got {metrics}")
    return out


def _default_range(controller, name) -> tuple[float, float]:
    """A controller parameter's default range: its declared bounds, narrowed
    to :data:`~mrsuspension.control.laws.TUNING_RANGES`."""
    p = next(q for q in controller.parameters if q.name == name)
    a, c = p.min, p.max
    if name in TUNING_RANGES:
        a, c = max(a, TUNING_RANGES[name][0]), min(c, TUNING_RANGES[name][1])
    return a, c


def _bounds(controller, names, parameters) -> tuple[np.ndarray, np.ndarray]:
    given = parameters if isinstance(parameters, Mapping) else {}
    lo, hi = [], []
    for n in names:
        if n in LQR_WEIGHTS:
            mpc = _mpc_of(controller)
            a, c = _weight_range(n, given.get(n), None if mpc is None else mpc.design.weights[LQR_WEIGHTS[n][0]])
            lo.append(a)
            hi.append(c)
            continue
        p = next(q for q in controller.parameters if q.name == n)
        if n in given and given[n] is not None:
            b = given[n]
            try:
                a, c = (float(v) for v in b)
            except (TypeError, ValueError):
                raise BadInput(f"parameters[{n!r}] must be (min, max) in {p.unit or '1'}, got {b!r}") from None
            if not (math.isfinite(a) and math.isfinite(c) and a < c):
                raise BadInput(f"parameters[{n!r}]: (min, max) must be finite with min < max, got {b!r}")
            if a < p.min or c > p.max:
                raise BadInput(f"parameters[{n!r}]: ({a:g}, {c:g}) leaves the declared bounds [{p.min:g}, "
                               f"{p.max:g}] {p.unit}")
        else:
            a, c = _default_range(controller, n)
            if not (math.isfinite(a) and math.isfinite(c)):
                raise BadInput(f"parameter {n!r} of {controller.name} has no finite range to tune in "
                               f"([{a:g}, {c:g}] {p.unit}): give parameters={{{n!r}: (min, max)}}")
        if not a <= p.value <= c:
            raise BadInput(f"parameter {n!r} starts at {p.value:g} {p.unit}, outside its range [{a:g}, {c:g}]: "
                           f"start inside (controller.with_values) or widen the range")
        lo.append(a)
        hi.append(c)
    return np.array(lo), np.array(hi)


def _weight_range(name, given, start=None) -> tuple[float, float]:
    """An LQR weight's range: given, or its start (the default, Bryson's
    rule; an MPC's, its design's weight) divided and multiplied by
    :data:`WEIGHT_SPAN`; the start inside."""
    from .linear import DEFAULT_WEIGHTS
    out, unit = LQR_WEIGHTS[name]
    w0 = DEFAULT_WEIGHTS[out] if start is None else float(start)
    if given is None:
        return w0 / WEIGHT_SPAN, w0 * WEIGHT_SPAN
    try:
        a, c = (float(v) for v in given)
    except (TypeError, ValueError):
        raise BadInput(f"parameters[{name!r}] must be (min, max) in {unit}, got {given!r}") from None
    if not (math.isfinite(a) and math.isfinite(c) and 0 < a < c):
        raise BadInput(f"parameters[{name!r}]: (min, max) must be finite with 0 < min < max [{unit}] (a weight is "
                       f"tuned by its log), got {given!r}")
    if not a <= w0 <= c:
        raise BadInput(f"parameter {name!r} starts at the {'default' if start is None else 'MPC design'} weight "
                       f"{w0:g} {unit}, outside its range "
                       f"[{a:g}, {c:g}]: widen the range")
    return a, c


def _check_lqr_start(controller, car, names) -> None:
    """Tuned LQR weights start at the defaults: the controller's gain must be their design."""
    if not any(n in LQR_WEIGHTS for n in names) or _mpc_of(controller) is not None:
        return  # (an MPC's weights start at its own design's)
    K0 = _LQRDesign(car).gain({})[0]
    K = np.array([controller.parameter_values()[g] for g in _GAINS])
    if not np.allclose(K, K0, rtol=1e-9, atol=0.0):
        raise BadInput(f"{controller.name}: its LQR weights are tuned from the default (Bryson) weights, but its "
                       f"gain {np.round(K, 6).tolist()} is not their design {np.round(K0, 6).tolist()}: build it "
                       f"with lqr_law(lqr(car).K, clip=True) (or tune its gains instead)")


def resolve_controller(controller, car, damper):
    if isinstance(controller, str):
        if controller.startswith(("mpc-preview", "mpc-control")):
            raise BadInput(f"{controller}: tuning runs the MPC without road preview, on its own QP (mpc+sfm, "
                           f"mpc+ideal...); {controller.partition('+')[0]} is not tuned")
        from .registry import controller_by_name
        ctrl, plant = controller_by_name(controller, car, damper)
        return ctrl, plant
    if not isinstance(controller, Controller):
        raise BadType("controller must be a Controller (mrsuspension.control.laws.controller('skyhook', 'sfm')) "
                      f"or a name such as 'skyhook+sfm', got {type(controller).__name__}")
    return controller, damper


def check_tuning(car, damper, controller, roads, objective, constraints, parameters, duration, period, max_iter,
             tol, smoothing):
    """Every argument of :func:`tune` checked and normalised, before any
    run (shared with :mod:`~mrsuspension.control.pareto`, which checks all
    its points' arguments before the first one runs)."""
    if not isinstance(car, QuarterCar):
        raise BadType(f"car must be a QuarterCar (mrsuspension.load_vehicle('passenger-car')), got "
                      f"{type(car).__name__}")
    given = damper
    controller_name = controller if isinstance(controller, str) else None
    controller, damper = resolve_controller(controller, car, damper)
    if controller_name is not None and damper is not given and isinstance(damper, Damper) and \
            not takes_command(damper):
        raise BadInput(f"{controller_name} runs the car's passive damper ({damper.model}), which takes no command: "
                       f"there is nothing to tune")
    _check_law(controller)
    if controller.plant is None and not isinstance(damper, Damper):
        raise BadType(f"damper must be a Damper (mrsuspension.load_damper('spencer1997-passenger-car')) for "
                      f"{controller.name}, got {type(damper).__name__}")
    if controller.plant is None and not takes_command(damper):
        raise BadInput(f"damper {damper.name!r} ({damper.model}) takes no command: {controller.name} runs it as "
                       f"a passive damper whatever its parameters, so there is nothing to tune; give a "
                       f"controllable damper (spencer1997-passenger-car)")
    if isinstance(roads, Road):
        roads = [roads]
    try:
        roads = list(roads)
    except TypeError:
        raise BadType(f"roads must be a Road or a list of Roads, got {type(roads).__name__}") from None
    if not roads or not all(isinstance(r, Road) for r in roads):
        raise BadType("roads must be a non-empty list of Roads, for example "
                      "[mrsuspension.iso8608('C', 20.0, seed=k) for k in range(3)]")
    for r in roads:
        if r.breakpoints:
            raise BadInput(f"roads: tuning runs on roads without breakpoints (random and ISO 8608 roads); "
                           f"{r.describe()} has some")
    weights = _objective_weights(objective)
    cons = constraint_list(constraints)
    clash = [m for m, _ in cons if m in weights]
    if clash:
        raise BadInput(f"constraints: {', '.join(clash)} is also in the objective; constrain the others")
    names = _parameter_names(controller, parameters, ranged=True, label=controller_name)
    lo, hi = _bounds(controller, names, parameters)
    _check_lqr_start(controller, car, names)
    n, period = check_periods(duration, period)
    duration = float(duration)
    for r in roads:
        check_road_content(r, period)
    max_iter = bounded_integer("max_iter", max_iter, 1, 10_000, "iterations of each Ipopt solve")
    tol = positive_number("tol", tol, "1")
    switching = controller.damper.name in _SWITCHING or controller.system.dissipative_clip
    if smoothing is None:
        widths = list(DEFAULT_SMOOTHING)
    else:
        try:
            widths = [positive_number("smoothing", w, "N") for w in smoothing]
        except TypeError:
            raise BadType(f"smoothing must be a sequence of widths [N], got {smoothing!r}"[:200]) from None
        if not widths or any(b >= a for a, b in zip(widths, widths[1:])):
            raise BadInput(f"smoothing must be widths [N] that shrink from stage to stage, got {list(smoothing)}")
    widths = widths if switching else [None]
    plant = make_damper(controller.plant) if controller.plant is not None else damper
    weighted = any(nm in LQR_WEIGHTS for nm in names)
    sensitivities = len(names) + (0 if not weighted else len(_GAINS) if _mpc_of(controller) is None else 10)
    refuse_if_too_large(n, loop_values(QuarterCarModel(car, plant)) + 3 * sensitivities, 0, runs=len(roads) + 1)
    return (controller, damper, roads, weights, cons, names, lo, hi, n, period, duration, max_iter, tol, switching,
            widths)


def tune(car: QuarterCar, damper: Damper | None, controller: Controller | str, roads, objective="comfort",
         constraints=None, parameters=None, *, duration: float = 3.0, period: float = DEFAULT_PERIOD,
         substeps: int = DEFAULT_SUBSTEPS, smoothing: Sequence[float] | None = None, max_iter: int = 50,
         tol: float = 1e-5, parallel_damping: bool | None = None, equal: Sequence[str] = (),
         ipopt_options: dict | None = None) -> TuneResult:
    """Tune a controller's parameters by exact gradients through the closed loop.

    Parameters
    ----------
    car : QuarterCar
    damper : Damper or None
        The controlled damper (ignored for an ideal device's controller).
    controller : Controller or str
        A controller (:func:`~mrsuspension.control.laws.controller`) or a
        comparison name (``'skyhook+sfm'``); its parameter values are the
        start.
    roads : Road or sequence of Road
        The objective is the mean over them (seeds of one ISO road, say:
        ``[ms.iso8608('C', 20.0, seed=k) for k in range(3)]``). Roads
        without breakpoints.
    objective : str or dict
        ``'comfort'`` (``body_acceleration_wk_rms``), ``'road-holding'``
        (``tyre_load_rms_ratio``), ``'travel'`` (``suspension_travel_rms``),
        one of :data:`TUNABLE_METRICS`, or ``{metric: weight}`` for a
        weighted sum (weights in 1 per the metric's unit).
    constraints : dict, str or list, optional
        Limits on the mean of other metrics over the roads: ``{metric:
        limit}`` or ``['suspension_travel_rms<=passive', ...]``; a limit is a
        number in the metric's SI unit or ``'passive'``, the passive car's
        value on the same roads.
    parameters : list of str or dict, optional
        The parameters to tune (default: the controller's parameters that
        are not fixed), or ``{name: (min, max)}`` with their ranges; by
        default each parameter's declared bounds, narrowed to
        :data:`~mrsuspension.control.laws.TUNING_RANGES` where those are
        unbounded; a parameter with no finite range even so (the thesis
        SFM's ``v_max``, 12 V) is held at its value unless named, and
        listed in the result's ``settings['held']``. For an LQR law (``lqr+sfm``, ``lqr+ideal``) also the
        output weights of :data:`LQR_WEIGHTS` (``w_body_acceleration``
        [s^4/m^2], ``w_suspension_deflection``, ``w_tyre_deflection``
        [1/m^2]; the force weight stays at its default, as only ratios
        act), tuned by their logs from the defaults of
        :func:`~mrsuspension.control.linear.lqr` (the controller's gain
        must be their design, as ``compare``'s is), by default over the
        start divided and multiplied by :data:`WEIGHT_SPAN`; the tuned
        controller carries the tuned weights' gain. For an MPC law
        (``mpc+sfm``, ``mpc+ideal``; not ``mpc-preview`` or
        ``mpc-control``) the same weights of its design, from the design's
        values; the tuned controller carries the MPC rebuilt at them.
        Like LQR's, they are tuned only when named.
    duration : float
        Length of each run [s] (default 3).
    period, substeps, parallel_damping
        As for :func:`~mrsuspension.control.feedback.closed_loop`.
    smoothing : sequence of float, optional
        Widths [N] of the smoothed switching laws, one Ipopt solve each,
        shrinking (default :data:`DEFAULT_SMOOTHING`); ignored for a law
        that does not switch.
    max_iter : int
        Most Ipopt iterations per stage.
    tol : float
        A stage ends when the objective changes by less than ``tol``
        (relative) over three iterations with the constraints met to
        ``tol`` of their limits, or at Ipopt's own optimality test.
    equal : sequence of str
        Constrained metrics held *at* their limit (within ``tol``,
        relative) instead of below it: the ε-constraint of a Pareto front
        (:mod:`~mrsuspension.control.pareto`), where a limit below the
        unconstrained optimum's value binds, and an inequality lets the
        solve stop short of it where the objective is flat.
    ipopt_options : dict, optional
        Further Ipopt options, ``{name: value}`` as Ipopt's documentation
        names them (``{"max_cpu_time": 60.0}``), applied over the tuning's
        own (the L-BFGS Hessian approximation, its acceptable-level stop,
        and ``max_iter`` and ``tol``, which the arguments above set); the
        homotopy's per-stage settings (a stage before the last stops at a
        looser objective change; later stages start warm) are applied over
        them. Checked by Ipopt on a one-variable problem before any run,
        as :func:`~mrsuspension.identify.fitting.fit` checks its own.

    Returns
    -------
    TuneResult
        Failure to converge is reported in it (``success``, ``status`` and
        what to try), not raised.

    Raises
    ------
    ValueError, TypeError
        Bad arguments, before any run.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> from mrsuspension.control.tuning import tune
    >>> car = ms.load_vehicle("passenger-car")
    >>> mr = ms.load_damper("spencer1997-passenger-car")
    >>> roads = [ms.iso8608("C", 20.0, seed=k) for k in range(3)]
    >>> r = tune(car, mr, "skyhook+sfm", roads, "comfort",
    ...          constraints=["suspension_travel_rms<=passive"])   # doctest: +SKIP
    >>> print(r.summary())                                       # doctest: +SKIP
    """
    from ..model.presets import as_damper, as_vehicle  # a preset's name is read
    car = as_vehicle(car, "car")
    damper = as_damper(damper, "damper") if damper is not None else None
    wall = time.perf_counter()
    (controller, damper, roads, weights, cons, names, lo, hi, n, period, duration, max_iter, tol, switching,
     widths) = check_tuning(car, damper, controller, roads, objective, constraints, parameters, duration, period,
                        max_iter, tol, smoothing)
    extra_ipopt = check_ipopt_options(ipopt_options)

    all_names = [p.name for p in controller.parameters]
    # tunable by default but without a finite range to tune in: held at their values
    held = ({p.name: float(p.value) for p in controller.parameters if not p.fixed and p.name not in names}
            if parameters is None else {})
    pz = _Parameters(controller, car, names, lo, hi)
    index = pz.index  # the controller's parameters the loop differentiates by
    simulated = 0.0

    def exact(y_):
        nonlocal simulated
        c = pz.controller_at(y_)
        out = [closed_loop(car, damper, c, r, duration=duration, period=period, substeps=substeps,
                           parallel_damping=parallel_damping).metrics for r in roads]
        simulated += duration * len(roads)
        return out

    if isinstance(equal, str) or not all(isinstance(m, str) for m in equal):
        raise BadType(f"equal must be a list of constrained metrics, got {equal!r}"[:200])
    equal = [OBJECTIVES.get(m, m) for m in equal]
    loose = [m for m in equal if m not in [c for c, _ in cons]]
    if loose:
        raise BadInput(f"equal: {', '.join(loose)} has no limit in constraints; give one there")
    limits = []
    passive_values = None
    for metric, limit in cons:
        if limit == "passive":
            if passive_values is None:
                from .registry import controller_by_name
                pc, pd = controller_by_name("passive", car, damper)
                passive_values = [closed_loop(car, pd, pc, r, duration=duration, period=period,
                                              substeps=substeps).metrics for r in roads]
                simulated += duration * len(roads)
            limits.append((metric, float(np.mean([m[metric] for m in passive_values])), "passive"))
        else:
            limits.append((metric, float(limit), "value"))

    cases = [_Case(car, damper, pz.loop_controller, r, duration, period, substeps, switching, index,
                   parallel_damping) for r in roads]
    y0 = pz.start()
    initial_exact = exact(y0)

    def weighted(ms_):
        return float(sum(w * np.mean([m[k] for m in ms_]) for k, w in weights.items()))

    f0 = weighted(initial_exact)
    problem = _Problem(cases, pz, weights, [(m, v) for m, v, _ in limits], f0 if f0 > 0 else 1.0)
    fixed = np.array([m in equal for m, _, _ in limits], dtype=bool)
    problem.equal = fixed
    y = y0
    fn = _Values(problem, len(names), len(limits))
    ysym = ca.MX.sym("y", len(names))
    fg = fn(ysym)
    nlp = {"x": ysym, "f": fg[0], "g": fg[1:] if limits else ca.MX(0, 1)}
    # A sampled loop's metric is not smooth at the finest scale (a command
    # flips a sample earlier or later, a period falls back to the adaptive
    # kernel), so its gradient never vanishes to the last digits: beside
    # Ipopt's own test, a solve stops as acceptable once the objective has
    # changed by less than tol (relative) for three iterations, with the
    # constraints met to tol of their limits.
    opts = {"ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": max_iter, "ipopt.tol": 1e-8,
            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "show_eval_warnings": False,
            "ipopt.acceptable_tol": 1e20, "ipopt.acceptable_dual_inf_tol": 1e20, "ipopt.acceptable_iter": 3,
            "ipopt.acceptable_obj_change_tol": tol, "ipopt.acceptable_constr_viol_tol": tol,
            "ipopt.acceptable_compl_inf_tol": max(tol, ACCEPTABLE_COMPLEMENTARITY),
            "ipopt.accept_after_max_steps": LINE_SEARCH_TRIALS,
            "error_on_fail": False} | {f"ipopt.{k}": v for k, v in extra_ipopt.items()}
    stages = []
    iterations = 0
    status, success, f_last = "not run", False, math.nan
    problem.feasible = tol
    sol = None
    ended = None  # (point, objective, status) of the last converged stage, where the homotopy ended on unstable derivatives
    f_before = math.nan
    for stage, width in enumerate(widths):
        problem.width = width
        problem._last = None
        problem.best = None
        problem.growth = 1.0
        rejected_before = problem.rejected
        # A stage before the last only leads the homotopy to the next width:
        # it stops at STAGE_TOL, and every later stage starts warm, from the
        # last one's point and multipliers with a small barrier. Started
        # cold (a barrier of 0.1) at a bound the last stage's optimum leans
        # on, Ipopt walked back into the interior and took 47 iterations and
        # 377 evaluations (lqr+ideal's weights, two seeds of 2 s) where the
        # warm stages took 30 evaluations in all, to the same exact
        # objective within 0.06 %.
        o = dict(opts)
        if stage < len(widths) - 1:
            o["ipopt.acceptable_obj_change_tol"] = max(tol, STAGE_TOL)
        warm = {}
        if sol is not None:
            o.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": WARM_BARRIER,
                      "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6})
            warm = {"lam_x0": sol["lam_x"], "lam_g0": sol["lam_g"]}
        solver = ca.nlpsol("tune", "ipopt", nlp, o)
        try:
            sol = solver(x0=y, lbx=0.0, ubx=1.0, lbg=np.where(fixed, 0.0, -np.inf), ubg=0.0, **warm)
        except RuntimeError as exc:
            status, success = f"evaluation failed: {exc}", False
            stages.append({"smoothing": width, "status": status, "iterations": 0, "objective": math.nan,
                           "parameters": dict(zip(names, pz.values(y).tolist()))})
            break
        st = solver.stats()
        status, success = st.get("return_status", "unknown"), bool(st.get("success", False))
        it = int(st.get("iter_count", 0))
        iterations += it
        y_new = np.clip(np.asarray(sol["x"], dtype=float).ravel(), 0.0, 1.0)
        values = problem(y_new)[0]
        f_new, met = values[0], problem.meets(values[1:], tol)
        # On a rough objective an interior-point solve can end above a point
        # it has already evaluated (its barrier still large where the
        # objective stalled): a stage then ends at the best point it met
        # that meets the constraints, if that is lower by more than tol (or
        # Ipopt's point misses a constraint).
        best_seen = problem.best is not None and (not met or problem.best[0] < f_new - tol * abs(f_new))
        if best_seen:
            f_new, y_new = problem.best[0], problem.best[1]
        f_last = float(f_new) * problem.f_scale
        stages.append({"smoothing": width, "status": status, "iterations": it, "objective": f_last,
                       "best_evaluated": bool(best_seen), "rejected": problem.rejected - rejected_before,
                       "sensitivity_growth": problem.growth, "unstable_derivatives": False,
                       "parameters": dict(zip(names, pz.values(y_new).tolist()))})
        if not success and status not in ("Solved_To_Acceptable_Level",):
            # A stage after the first that met a loop unstable in its derivatives (growth past
            # UNSTABLE_GROWTH) failed because its gradients were not slopes: at 10 N, L-BFGS handed
            # gradients of 1e28-1e60 stepped across the whole range and ended in
            # Error_In_Step_Computation (mpc+sfm, modified-skyhook+hsf) or at max_iter (hybrid+hsf,
            # hybrid+sfm), while the previous width had converged. The homotopy ends at that width;
            # the failed stage's best point is still a candidate, judged on the exact law below
            if stage > 0 and problem.growth > UNSTABLE_GROWTH:
                stages[-1]["unstable_derivatives"] = True
                ended = (y, f_before, stages[-2]["status"])
            y = y_new
            break
        y = y_new
        f_before = f_last

    def met(metric, limit, value) -> bool:
        # the exact law's value against its limit: at it (an equality) or below it
        if metric in equal:
            return abs(value / limit - 1) <= max(tol, 1e-6)
        return value <= limit * (1 + 1e-6)

    def meets_all(ms_):
        return all(met(metric, limit, float(np.mean([m[metric] for m in ms_]))) for metric, limit, _ in limits)
    tuned_exact = exact(y)
    fallback = None
    if ended is not None:
        # the better on the exact law of the last converged stage's answer and the failed stage's
        # point, each meeting every limit there (the exact law is the result, the stages its guides)
        y_before, f_at, status = ended
        success = True
        before_exact = exact(y_before)
        keep = meets_all(before_exact) and (not meets_all(tuned_exact) or
                                            weighted(before_exact) <= weighted(tuned_exact))
        fallback = (weighted(tuned_exact), weighted(before_exact), keep)
        stages[-1]["point_kept"] = not keep
        if keep:
            y, f_last, tuned_exact = y_before, f_at, before_exact
    theta = problem.theta(y)
    tuned_value = weighted(tuned_exact)
    # The homotopy tunes the smoothed law; on the exact law its answer can be worse than the start
    # (measured: SFM's v_max from 2.25 to 1.24 V, Wk 0.7316 -> 0.7350, where a grid of the exact law is
    # best at 2.25 V). The result is the exact law's, so the start is kept where it is better and
    # meets every limit
    worse = tuned_value if tuned_value > f0 and meets_all(initial_exact) else None
    if worse is not None:
        y, theta, tuned_exact, tuned_value = y0, problem.theta(y0), initial_exact, f0
        f_last = f0
    ok = success or status == "Solved_To_Acceptable_Level"
    smoothed = problem.evaluate(theta)[0] if switching and limits else None
    simulated += problem.runs * duration * len(roads)
    cons_out = []
    for metric, limit, src in limits:
        ini = float(np.mean([m[metric] for m in initial_exact]))
        ex = float(np.mean([m[metric] for m in tuned_exact]))
        cons_out.append({"metric": metric, "limit": limit, "limit_from": src, "initial": ini,
                         "tuned": float(smoothed[metric][0]) if smoothed is not None else ex, "tuned_exact": ex,
                         "equal": metric in equal,
                         "satisfied": bool(met(metric, limit, ex))})
    if ok:
        done = len(stages) - (fallback is not None)
        message = (f"converged in {iterations} iterations ({done}{f' of {len(stages)}' if fallback else ''} "
                   f"stage{'s' if len(stages) > 1 else ''})")
        if any(not c["satisfied"] for c in cons_out):
            message += ("; the exact law misses a constraint the smoothed law met: tighten the limit a little "
                        "or end the homotopy at a smaller width (smoothing=)")
    else:
        message = (f"Ipopt ended with {status} after {iterations} iterations: try a larger max_iter, another "
                   f"start (controller.with_values), wider or narrower parameter ranges, looser constraints, "
                   f"or longer runs (duration) for a smoother objective")
    if fallback is not None:
        bad, good = stages[-1], stages[-2]
        at_new, at_before, keep = fallback
        message += (f"; the {bad['smoothing']:g} N stage ended with {bad['status']}: the smoothed loop is unstable "
                    f"in its derivatives there (sensitivities grown {bad['sensitivity_growth']:.1e}-fold over a run), "
                    f"so the homotopy ends at {good['smoothing']:g} N; on the exact law its answer gives "
                    f"{at_before:.6g} and the {bad['smoothing']:g} N stage's best point {at_new:.6g}, which "
                    f"{'is not kept' if keep else 'is the result'}")
    if worse is not None:
        message += (f"; the tuned point was worse on the exact law than the start ({worse:.6g} against "
                    f"{f0:.6g}): the start is kept")
    if problem.rejected:
        message += (f"; {problem.rejected} trial point{'s' if problem.rejected > 1 else ''} refused as not finite "
                    f"(after a step from a gradient the smoothed loop blew up; Ipopt stepped back)")
    label = " + ".join(f"{w:g}*{k}" if w != 1 else k for k, w in weights.items())
    per_road = [{"road": r.describe(), "seed": _seed_of(r),
                 "initial": dict(a), "tuned_exact": dict(b)} for r, a, b in zip(roads, initial_exact, tuned_exact)]
    start_values, tuned_values = pz.values(y0), pz.values(y)
    params = {nm: {"initial": float(start_values[j]), "tuned": float(tuned_values[j]), "min": float(lo[j]),
                   "max": float(hi[j]),
                   "unit": LQR_WEIGHTS[nm][1] if nm in LQR_WEIGHTS else controller.parameters[all_names.index(nm)].unit}
              for j, nm in enumerate(names)}
    tuned_ctrl = pz.controller_at(y)
    return TuneResult(
        controller=tuned_ctrl, name=controller.name,
        objective={"metric": label, "weights": weights, "initial": f0,
                   "tuned": f_last if switching else tuned_value, "tuned_exact": tuned_value},
        parameters=params, constraints=cons_out, per_road=per_road, stages=stages, iterations=iterations,
        evaluations=problem.runs, gradient_evaluations=len(problem.gradient_points), simulated_seconds=simulated,
        seconds=time.perf_counter() - wall, success=ok, status=status, message=message,
        settings={"duration": duration, "period": period, "substeps": int(substeps), "roads": len(roads),
                  "smoothing": widths if switching else None, "held": held,
                  **({"lqr_gain": {g: float(theta[all_names.index(g)]) for g in _GAINS}}
                     if pz.weights and pz.mpc is None else {})})


# -- command line --------------------------------------------------------------

#: Most seeds of a tuning: each is a run per evaluation.
MAX_SEEDS = 100

#: Most points of one Pareto front (:mod:`~mrsuspension.control.pareto`): each is a whole tuning.
MAX_POINTS = 50
