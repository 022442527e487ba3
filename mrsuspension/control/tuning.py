"""A controller's parameters tuned by exact gradients through the compiled closed loop.

:func:`tune` moves a controller's declared parameters (``c_sky``, ``alpha``,
the groundhook and hybrid gains, SFM's force-ratio step ``k``...) within
their bounds to minimise a ride metric averaged over roads (seeds of an ISO
8608 road, say), optionally under limits on other metrics (suspension
travel no worse than the passive car's, for example).

How the gradient is computed: the closed loop's period (measure, control,
one implicit Runge-Kutta step with its Newton iteration) is the same
CasADi graph :func:`~mrsuspension.control.closed_loop.closed_loop` runs.
CasADi's forward AD of that graph gives, per period, the derivative of the
next loop state and of the sampled signals with respect to the state and to
the law's parameters; the period repeated with ``mapaccum`` and compiled to
machine code carries ``dX/dtheta`` along the run (forward sensitivities,
one direction per parameter, the exact derivative of the discrete loop:
the Newton stage enters through the implicit function theorem). The RMS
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
the width shrunk from stage to stage (a homotopy, each stage starting from
the last one's optimum), and the answer is evaluated on the exact law by
``closed_loop``: both values are reported, and the exact one is the result.

The optimiser is Ipopt (through CasADi) with a limited-memory (L-BFGS)
approximation of the Hessian, on parameters scaled by their ranges and
the objective scaled by its starting value.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from ..checks import BadInput, BadType, bounded_integer, positive_number
from ..dampers import Damper, damper as make_damper
from ..integrate import DEFAULT_SUBSTEPS, NEWTON_TOLERANCE
from ..metrics import wk_filter
from ..native import native
from ..roads import SAMPLE_ABOVE_WAVES, Road, SumOfSines, sampled
from ..vehicle import GRAVITY, QuarterCar, QuarterCarModel
from .closed_loop import (DEFAULT_PERIOD, ENERGY_STATES, _BLOCKS, _FixedLoop, _Loop, check_periods,
                          check_road_content, closed_loop, refuse_if_too_large, loop_values)
from .laws import TUNING_RANGES, Controller

__all__ = ["tune", "TuneResult", "TuneError", "OBJECTIVES", "TUNABLE_METRICS", "DEFAULT_SMOOTHING",
           "loop_gradient", "add_parser", "run"]

#: Objective names and the metric each stands for.
OBJECTIVES = {"comfort": "body_acceleration_wk_rms", "road-holding": "tyre_load_rms_ratio",
              "travel": "suspension_travel_rms"}

#: Metrics an objective or a constraint may use: time averages of the
#: sampled signals, differentiable in the law's parameters (a peak is not).
TUNABLE_METRICS = {"body_acceleration_wk_rms": "m/s^2", "body_acceleration_rms": "m/s^2",
                   "suspension_travel_rms": "m", "tyre_load_rms_ratio": "1"}

#: Widths [N] of the smoothed switching laws, stage by stage (the homotopy).
#: 100 N is about a tenth of the MR force on ISO C; at 3 N the smoothed
#: skyhook+SFM's Wk acceleration is within a fraction of a percent of the
#: exact law's.
DEFAULT_SMOOTHING = (100.0, 30.0, 10.0, 3.0)

#: Signals the metrics read, by their names in the loop.
_SIGNALS = ("body_acceleration", "suspension_deflection", "tyre_force")

#: Layers whose command switches (sign or step functions of measurements).
_SWITCHING = ("hsf", "sfm", "sfm-thesis")


class TuneError(RuntimeError):
    """The loop could not be evaluated at a point the optimiser asked for."""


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
        spec = plant.command
        lo = spec.min if spec.identified else (0.0 if spec.kind != "force" else -math.inf)
        hi = spec.max if spec.identified else (0.0 if spec.kind == "none" else math.inf)
        self.lo, self.hi = lo, hi
        self.index = list(index)
        if road.breakpoints:
            raise BadInput("roads: tuning runs on roads without breakpoints (random and ISO 8608 roads); "
                           f"{road.describe()} has some")
        self.loop = loop = _FixedLoop(model, road, controller, period, substeps, lo, hi, 0, smoothing=smooth)
        u0 = lo if math.isfinite(lo) else 0.0
        self.u0 = u0
        eq = model.equilibrium(u0, 0.0, None, road_height=road.height_before(0.0))
        self.eq = eq
        self.d_eq = float(eq["signals"]["suspension_deflection"])
        values = car.parameters.valuesdict()
        self.static_load = (values["m_b"] + values["m_w"]) * GRAVITY
        self.p = np.asarray(model.dae.parameter_vector(None), dtype=float)
        self.x0 = np.r_[eq["x"], np.zeros(len(ENERGY_STATES))]
        self.grid = period * np.arange(self.n + 1)
        rest = loop.rest_values(0.0, self.x0, self.p, u0, 0)
        loop.set_rest(rest)
        sig0, names = loop.first_signals(0.0, self.x0, self.p, u0, 0)
        self.rows = [names.index(s) for s in _SIGNALS]
        self.sig0 = sig0[self.rows]
        self.nodes = loop.nodes(0.0, self.n, 0)  # the road, once: it does not change with the parameters
        self._m0 = loop.measure(0.0, self.x0, self.p, [u0, *loop._road_at(0.0, 0)])
        self._blocks = {}
        self._sens = None
        self._slow = None
        self.fallbacks = 0

    # graphs ---------------------------------------------------------------

    def _sensitivity_period(self) -> ca.Function:
        """The period with ``dX/dtheta`` carried: ``(X, S, t, p, theta, eta,
        R, rest, preview[, width]) -> (X_next, S_next, out, signals,
        dsignals)``."""
        one = self.loop.period_function()
        ins = one.mx_in()
        X, theta = ins[0], ins[3]
        X_next, out, sig = one.call(ins)
        k = len(self.index)
        S = ca.MX.sym("S", X.numel(), k)
        E = ca.DM.zeros(theta.numel(), k)
        for j, i in enumerate(self.index):
            E[i, j] = 1.0
        z, seed = ca.vertcat(X, theta), ca.vertcat(S, E)
        rows = self.rows
        return ca.Function("tuning_period", [X, S, *ins[1:]],
                           [X_next, ca.jtimes(X_next, z, seed), out, sig[rows], ca.jtimes(sig[rows], z, seed)])

    def _block(self, m: int) -> ca.Function:
        hit = self._blocks.get(m)
        if hit is None:
            if self._sens is None:
                key = ("tuning", self.loop._key, tuple(self.index))
                cached = _SENSITIVITY_GRAPHS.get(key)
                if cached is None:
                    cached = native(self._sensitivity_period())
                    _SENSITIVITY_GRAPHS[key] = cached
                self._sens = cached
            hit = self._blocks[m] = self._sens.mapaccum("tuning_periods", m, 2)
        return hit

    # evaluation -----------------------------------------------------------

    def evaluate(self, theta: np.ndarray, width: float | None):
        """Signals and their sensitivities along the run: ``(sig, dsig)``,
        ``3 x (n + 1)`` and ``3 x k x (n + 1)``."""
        n, k = self.n, len(self.index)
        loop = self.loop
        wargs = [float(width)] if self.smooth else []
        s0 = np.asarray(loop._init(self._m0, theta, 0.0, self.x0, self.p, loop._rest, np.zeros((0, 1)),
                                   *wargs)).ravel()
        ns = s0.size
        X = np.r_[self.x0, s0, self.u0]
        nX = X.size
        # the law's memory at the first sample can depend on its parameters
        S = np.zeros((nX, k))
        if ns:
            jac = _init_jacobian(loop, self.index, self.smooth)
            S[self.x0.size:self.x0.size + ns] = np.asarray(jac(self._m0, theta, 0.0, self.x0, self.p, loop._rest,
                                                                np.zeros((0, 1)), *wargs))
        sig = np.empty((3, n + 1))
        dsig = np.zeros((3, k, n + 1))
        sig[:, 0] = self.sig0
        i = 0
        fallbacks = 0
        eta0 = np.zeros((len(self.controller.needs), _BLOCKS[0]))
        while i < n:
            m = next(b for b in _BLOCKS if b <= n - i)
            F = self._block(m)
            Xs, Ss, out, sg, dsg = F(X, S, self.grid[i:i + m].reshape(1, -1), self.p, theta, eta0[:, :m],
                                     self.nodes[:, i:i + m], loop._rest, np.zeros((0, m)), *wargs)
            Xs, Ss, out = np.asarray(Xs), np.asarray(Ss), np.asarray(out)
            bad = ~np.all(np.isfinite(Xs), axis=0) | ~(out[2] <= NEWTON_TOLERANCE) | \
                ~np.all(np.isfinite(Ss.reshape(nX, k, m)), axis=(0, 1))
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
        return sig, dsig

    def _slow_period(self, i, X, S, theta, width):
        if self.smooth:
            raise TuneError(f"{self.controller.name}: the fixed step did not converge at t = {self.grid[i]:g} s "
                            f"of {self.road.describe()} with a smoothed law; try a larger smoothing width or "
                            f"substeps=2")
        if self._slow is None:
            road = self.road
            solver_road = (sampled(road) if isinstance(road, SumOfSines) and len(road.amplitudes) > SAMPLE_ABOVE_WAVES
                           else road)
            self._slow = {"road": solver_road, "page": None}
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
            lp = _Loop(self.model, pg, self.controller, self.period, 1e-6, 1e-9, 200_000, self.lo, self.hi, 0,
                       self.road)
            lp.set_rest(self.loop._rest)
            F1 = lp._block(1)
            jac = F1.jacobian()
            page = slow["page"] = (lp, start, end, F1, jac)
        lp, _, _, F1, jac = page
        k = len(self.index)
        args = [X, np.array([[t]]), np.r_[self.p, 0.0], theta, np.zeros((len(self.controller.needs), 1)),
                np.zeros((0, 1))]
        Xn, out = lp.kernel.call(F1, args, t)
        J = lp.kernel.call(jac, [*args, Xn, out], t)
        # outputs: d(X_next)/d(X), d/d(t), d/d(p), d/d(theta), ...
        names = jac.name_out()
        dXdX = np.asarray(J[names.index("jac_o0_i0")])
        dXdth = np.asarray(J[names.index("jac_o0_i3")])[:, self.index]
        Xn = np.asarray(Xn).ravel()
        Sn = dXdX @ S + dXdth
        # the signals at the period's end from its states and the held command
        nx = self.x0.size
        sig_fn, dsig_x, dsig_u = _signal_derivatives(self.loop, self.rows)
        zr, vr = self.loop._road_at(t + self.period, 0)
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
_SENSITIVITY_GRAPHS: dict = {}


def _init_jacobian(loop, index, smooth):
    init = loop._init
    ins = init.mx_in()
    s0 = init.call(ins)[0]
    return ca.Function("init_jacobian", ins, [ca.jacobian(s0, ins[1])[:, index]])


def _signal_derivatives(loop, rows):
    f = loop._signals
    ins = f.sx_in() if f.is_a("SXFunction") else f.mx_in()
    t, x, p, u = ins
    y = f.call(ins)[0][rows]
    return (ca.Function("s", ins, [y]), ca.Function("dsdx", ins, [ca.jacobian(y, x)]),
            ca.Function("dsdu", ins, [ca.jacobian(y, u)[:, 0]]))
