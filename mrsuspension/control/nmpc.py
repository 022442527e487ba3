"""Nonlinear MPC of the semi-active quarter car on the damper's own model.

:func:`nmpc` builds a controller whose prediction model is the quarter car
composed with the damper DAE (any catalogue model and preset, Spencer's
modified Bouc-Wen with its command filter included) and whose decision
variables are the damper's commands themselves (V or A), within the
damper's identified range. No force is planned and no damper controller
(SFM, HSF) is paired with it: its output is the command.

**Prediction.** Multiple shooting over ``horizon`` intervals of the control
period ``T``; each interval is integrated by the step the closed loop uses
(:func:`~mrsuspension.simulation.stepper.fixed_step`: ``substeps`` steps of
Alexander's two-stage L-stable SDIRK method, its stages solved by Newton's
method to convergence), with the command held. Without preview the road is
held at its present height with no velocity (the road ahead taken as flat);
with ``preview=True`` (``nmpc-preview``) every stage reads the road's height
and velocity at its own time over the horizon, as an ideal preview sensor or
a road map would give them (see **Road preview**).

**Cost.** The LQR's ride cost (:func:`~mrsuspension.control.linear.lqr`):
``integral of y' W y + r F^2 dt`` with ``y = (body_acceleration,
suspension_deflection, tyre_deflection)`` as deviations from the static
equilibrium at the lowest command and ``F`` the damper's force
(``mr_force``, its static value subtracted), integrated over each step with
the method's own quadrature (weights ``1 - gamma`` and ``gamma`` at its two
stages), plus the terminal cost ``q_N' P q_N`` of the linear MPC
(:func:`~mrsuspension.control.mpc.discretize`, the discrete Riccati
solution on the car's relative states ``q``). On a damper that makes the car
linear in a force (Bingham with no friction at zero command: ``F = fc_b u``
with the suspension velocity's sign) the problem is the linear MPC's, and
its plan equals the linear MPC's semi-active plan up to the step's
discretisation (the tests check it, and that it vanishes at second order).

**Real-time iteration** (:class:`NMPC`, the default). Each sample runs one
Gauss-Newton SQP iteration from the previous solution shifted by one
sample: the intervals are integrated and linearised at the shifted nodes
(the first from the measured state), the defects and sensitivities are
condensed into a dense QP in the ``horizon`` command changes, solved by a
CasADi conic solver (daqp by default), and the first command applied. The
integration, linearisation and condensing are one CasADi function compiled
to machine code (:mod:`~mrsuspension.simulation.native`); the QP is a node after it.
:meth:`NMPC.solve` solves the same problem to convergence with Ipopt (the
stage equations as constraints, exact Hessian), for checking.

The next nodes keep the car's states from the linearised step and the
damper's internal states as integrated: a linear update of a stiff
hysteretic state overshoots its bound, and the next Newton solve from there
diverged (2 s of ISO C, before this was done: the iteration's numbers turned
non-finite and the loop fell back to its adaptive kernel at 1995 of 2000
periods). An
iteration that still fails (a Newton residual above 1e-6 or a non-finite
number) applies the previous plan's command and restarts cold; on the
benchmark's 2000 samples none did.

**State.** The plan starts from the plant model's state as the closed loop
integrates it: the car's positions and velocities and the damper's internal
states (Bouc-Wen ``z``, Spencer's ``y`` and filtered command), which no
sensor measures, and the road height (from the tyre deflection, which LQR
reads too). That is an idealised observer. ``nmpc_controller(...,
observer='predicted')`` (``nmpc-predicted`` in
:func:`~mrsuspension.control.comparison.compare`) takes the damper's states from its
own one-step prediction with the applied command instead, and gives the same
ride metrics to 0.02 % (five seeds of ISO C): the hysteresis is driven by
the car's motion and forgets its start quickly. ``observer='ekf'``
(``nmpc-ekf``) is what a car would run: an extended Kalman filter on the same
model (:func:`nmpc_ekf`) estimates every state and the road height (a random
walk) from the measured damper force and deflection, body acceleration and
velocity and wheel velocity (:data:`EKF_MEASUREMENTS`); over the same five
seeds it loses 0.3 % of Wk-weighted acceleration against the model's states
and nothing measurable on travel and tyre load.

**Road preview.** The closed loop hands ``nmpc-preview`` the road at the
stage times ``t_k + i T + (j + gamma) h`` and ``t_k + i T + (j + 1) h``
(:attr:`NMPCController.preview_stages`), the times its own step reads the
road; :meth:`NMPC.road_ahead` gives the same outside the loop. Its
prediction of the next sample is then the plant's to rounding (the
predicted damper force, median 4e-13 N off on ISO C, against 0.95 N with the
road held), and its real-time iteration comes closer to Ipopt's optimum
(within 0.11 % of the optimal cost on a smooth road, against 2.8 %). What
it pays, measured (``benchmarks/mpc.py --nmpc-preview``; three seeds of 5 s
of ISO C at 20 m/s, load 9 on 2 cores): against ``nmpc``, dynamic tyre load
-5.6 +- 2.4 %, Wk-weighted acceleration +0.3 +- 0.9 % and suspension travel
+0.5 +- 2.2 % (tied); against ``mpc-preview+sfm``, -5.3 +- 13 % Wk, -14 +-
31 % travel, -6.5 +- 7 % tyre load. The gain is small because 20 samples
see 20 ms ahead (0.4 m of road at 20 m/s) against the body's 0.8 s period,
and it goes to the tyre because the cost weighs the tyre deflection 25 times
the travel. On single bumps (1-5 cm over 0.03-0.5 s, from rest) the preview
lowers the ride cost the plan minimises, measured from the plant's signals,
on 9 of 15 at N = 20 (by up to 28 %; within 0.01 % on one; higher by
0.8-1.7 % on the 0.2 s bumps and the 0.5 s bumps of 3-5 cm) and on all 15
at N = 50; its RMS travel is 4-13 % higher on the 0.1-0.2 s bumps. From
rest a bump ahead does not move the plan off the lowest command (the soft
damper is already the best for a wheel pushed up under a still body); from
a moving body it does, within the horizon before the bump.

**Measured** (``benchmarks/mpc.py``; the default car and damper, N = 20 at
1 ms, a 2-core machine shared with other work, load 4.6-7.1): the RTI step
0.33-0.50 ms median wall time, of which the 20 shooting intervals take about
seven eighths, the condensing 0.05 ms and the QP about 0.1 ms; Ipopt to
convergence 25-44 ms (46-140 times longer). Over five seeds of ISO C at
20 m/s against ``mpc+sfm``: -4.6 % Wk-weighted body acceleration, -14 %
suspension travel, -3 % dynamic tyre load, each paired interval clear of 0,
at 5-6 times its compute per sample; ``nmpc-ekf`` -4.3 % on comfort.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from ..checks import BadInput, BadType, finite_number, positive_integer, positive_number
from ..dampers import Damper
from ..simulation.stepper import NEWTON_OPTIONS, SDIRK_GAMMA
from ..simulation.native import native
from ..model.vehicle import QuarterCar, QuarterCarModel, check_car_and_damper
from .laws import Controller, DamperLaw, SystemLaw
from .linear import DEFAULT_FORCE_WEIGHT, RELATIVE_STATES, lqr
from .mpc import SOLVER_OPTIONS, SOLVER_PREFERENCE, MPCError, available_solvers, discretize

__all__ = ["NMPC", "nmpc", "NMPCController", "nmpc_controller", "nmpc_ekf", "DEFAULT_HORIZON", "MAX_HORIZON",
           "OBSERVERS", "EKF_MEASUREMENTS", "EKF_ROAD_VELOCITY"]

#: Default horizon [intervals of the control period].
DEFAULT_HORIZON = 20
#: Longest horizon: the condensed QP is dense and its graph grows as N^2.
MAX_HORIZON = 200
#: Levenberg-Marquardt term added to the normalised Gauss-Newton Hessian
#: (its largest diagonal is 1): late moves act on the cost only through the
#: command filter and can leave the Hessian nearly singular.
DEFAULT_REGULARISATION = 1e-8
#: Ipopt's settings for the converged variant.
_IPOPT = {"ipopt.tol": 1e-12, "ipopt.acceptable_tol": 1e-10, "ipopt.print_level": 0, "print_time": False,
          "ipopt.max_iter": 500, "ipopt.sb": "yes"}

#: Largest scaled Newton residual of a stage the real-time iteration accepts
#: (the loop's own step refuses above 1e-8; a prediction is looser).
_NEWTON_LIMIT = 1e-6

_Q_NAMES = RELATIVE_STATES


class NMPC:
    """Nonlinear semi-active MPC on the quarter car with the damper DAE (see the module notes).

    Use :func:`nmpc` to make one.

    Attributes
    ----------
    car : QuarterCar
    damper : Damper
    model : QuarterCarModel
        The prediction model (the plant's model).
    horizon : int
        ``N`` [intervals].
    period : float
        Control period ``T`` [s], one shooting interval.
    substeps : int
        SDIRK steps per interval.
    command_min, command_max : float
        The command range [the damper's unit].
    solver : str
        CasADi conic plugin of the QP.
    n_state : int
        Size of the warm start kept between samples: the commands (``N``)
        and the shooting nodes ``1 .. N`` (``N nx``).
    state_names : tuple of str
        The model's states, the order of ``x`` in :meth:`step`.
    x_rest : ndarray
        The static equilibrium at the lowest command, road at height 0 [SI].
    native : bool
        Whether the integration, linearisation and condensing run as
        compiled machine code.
    preview : bool
        Whether the prediction reads the road ahead (else: flat at its
        height now).
    stage_offsets : ndarray, shape (2 substeps horizon,)
        Times after the sample [s] of the prediction's stages, where a
        preview NMPC reads the road (:meth:`road_ahead`).
    """

    def __init__(self, car, damper, horizon=DEFAULT_HORIZON, period=1e-3, *, substeps=1, weights=None,
                 force_weight=DEFAULT_FORCE_WEIGHT, parallel_damping=None, solver=None, regularisation=None,
                 native_code=True, preview=False):
        check_car_and_damper(car, damper)
        spec = damper.command
        if not spec.identified or spec.kind == "none" or not spec.max > spec.min:
            raise BadInput(f"damper {damper.name!r}: the NMPC plans the damper's command within its identified "
                           f"range, and this damper has {spec.describe() if hasattr(spec, 'describe') else spec}; "
                           f"give a damper with a command range (for example spencer1997-passenger-car)")
        N = positive_integer("horizon", horizon, 1)
        if N > MAX_HORIZON:
            raise BadInput(f"horizon must be at most {MAX_HORIZON} intervals (a dense QP solved every period), "
                           f"got {N}")
        T = positive_number("period", period, "s")
        ns = positive_integer("substeps", substeps, 1)
        if ns > 20:
            raise BadInput(f"substeps must be at most 20 (each adds Newton solves to every interval), got {ns}")
        rho = DEFAULT_REGULARISATION if regularisation is None else finite_number("regularisation",
                                                                                   regularisation, "1")
        if rho < 0:
            raise BadInput(f"regularisation must be >= 0 (relative to the Hessian's largest diagonal), got {rho!r}")
        avail = available_solvers()
        if solver is None:
            if not avail:
                raise MPCError(f"none of the CasADi QP solvers {', '.join(SOLVER_PREFERENCE)} loads here")
            solver = avail[0]
        elif solver not in SOLVER_PREFERENCE or solver not in avail:
            raise BadInput(f"solver must be one of the CasADi QP plugins that load here "
                           f"({', '.join(avail) or 'none'}), got {solver!r}")
        if not isinstance(preview, (bool, np.bool_)):
            raise BadType(f"preview must be True (the road ahead known at the prediction's stages) or False "
                          f"(the road ahead taken as flat), got {type(preview).__name__}")
        if parallel_damping is not None:
            car = replace(car, parallel_damping=bool(parallel_damping))
        self.car, self.damper = car, damper
        self.preview = bool(preview)
        self.horizon, self.period, self.substeps, self.solver = N, T, ns, solver
        self.command_min, self.command_max = float(spec.min), float(spec.max)
        self.regularisation = rho
        h = T / ns
        within = np.ravel([[(j + SDIRK_GAMMA) * h, (j + 1) * h] for j in range(ns)])
        self._within = tuple(within.tolist())
        self.stage_offsets = (T * np.arange(N)[:, None] + within[None, :]).ravel()
        self.model = QuarterCarModel(car, damper)
        self.design = lqr(car, weights, force_weight)
        self._terminal = discretize(self.design, T).P
        self._build_model()
        self._build_rti(native_code)
        self._nlp = None
        self._last = None

    # -- the model's pieces -----------------------------------------------------------------

    def _build_model(self):
        dae = self.model.dae
        g = dae.explicit_algebraic()
        if g is None:
            raise BadInput(f"damper {self.damper.name!r} has implicit algebraic variables, which the NMPC's "
                           f"fixed step does not solve")
        p = ca.DM(dae.parameter_vector(None))
        ode, out = dae.eliminate_algebraic(dae.ode), dae.eliminate_algebraic(dae.output)
        self.nx = nx = dae.x.numel()
        self.state_names = tuple(dae.state_names)
        x, u, zr, vr = ca.SX.sym("x", nx), ca.SX.sym("u"), ca.SX.sym("z_r"), ca.SX.sym("v_r")
        # without preview the road's velocity is the constant 0 in the graph, as it was before the
        # preview existed, so the flat NMPC's compiled arithmetic (and every command) stays the same
        inputs = {"command": u, "road_displacement": zr, "road_velocity": vr if self.preview else ca.SX(0)}
        uvec = ca.vertcat(*[inputs[n] for n in dae.input_names])

        def closed(e):
            return ca.substitute(ca.substitute(e, dae.p, p), ca.vertcat(dae.x, dae.u), ca.vertcat(x, uvec))
        f = closed(ode)
        names = {**{n: g[k] for k, n in enumerate(dae.algebraic_names)},
                 **{n: out[k] for k, n in enumerate(dae.output_names)}}
        iz_b, iv_b, iz_w, iv_w = (self.state_names.index(n) for n in ("z_b", "v_b", "z_w", "v_w"))
        acc, defl, force = (closed(names[n]) for n in ("body_acceleration", "suspension_deflection", "mr_force"))
        tyre = x[iz_w] - zr
        # deviations from the static equilibrium at the lowest command (as the loop starts)
        rest = self.model.equilibrium(self.command_min, road_height=0.0)
        sig = rest["signals"]
        self.rest = {"body_acceleration": sig["body_acceleration"], "suspension_deflection":
                     sig["suspension_deflection"], "tyre_deflection": rest["states"]["z_w"],
                     "mr_force": sig["mr_force"]}
        self.x_rest = np.asarray(rest["x"], dtype=float)
        w = self.design.weights
        scale = [math.sqrt(w["body_acceleration"]), math.sqrt(w["suspension_deflection"]),
                 math.sqrt(w["tyre_deflection"]), math.sqrt(self.design.force_weight)]
        y = ca.vertcat(scale[0] * (acc - self.rest["body_acceleration"]),
                       scale[1] * (defl - self.rest["suspension_deflection"]),
                       scale[2] * (tyre - self.rest["tyre_deflection"]),
                       scale[3] * (force - self.rest["mr_force"]))
        self.ny = y.numel()
        q = ca.vertcat(x[iz_b] - x[iz_w] - self.rest["suspension_deflection"], x[iv_b],
                       x[iz_w] - zr - self.rest["tyre_deflection"], x[iv_w])
        L = np.linalg.cholesky(0.5 * (self._terminal + self._terminal.T)).T  # L' L = P
        rN = ca.mtimes(ca.DM(L), q)
        self._f = ca.Function("nmpc_rate", [x, u, zr, vr], [f])
        self._y = ca.Function("nmpc_residual", [x, u, zr, vr], [y])
        self._force = ca.Function("nmpc_force", [x, u, zr, vr], [force])
        self._terminal_residual = ca.Function("nmpc_terminal", [x, zr], [rN, ca.jacobian(rN, x)])
        h = self.period / self.substeps
        gh = SDIRK_GAMMA * h
        Y, c = ca.SX.sym("Y", nx), ca.SX.sym("c", nx)
        G = Y - c - gh * ca.substitute(f, x, Y)
        residual = ca.Function("nmpc_stage_residual", [Y, c, u, zr, vr], [G])
        self._stage = ca.rootfinder("nmpc_stage", "fast_newton", residual, dict(NEWTON_OPTIONS))
        self._stage_error = ca.Function("nmpc_stage_error", [Y, c, u, zr, vr],
                                        [ca.norm_inf(G / (1 + ca.fabs(Y)))])
        # exact derivative of one SDIRK step at its converged stages (the implicit function theorem):
        # (I - gh f_x(Y)) dY = dc + gh f_u(Y) du
        Y1, Y2 = ca.SX.sym("Y1", nx), ca.SX.sym("Y2", nx)
        R1, R2 = ca.SX.sym("R1", 2), ca.SX.sym("R2", 2)  # the road's height and velocity at each stage
        Sx, Su = ca.SX.sym("Sx", nx, nx), ca.SX.sym("Su", nx)
        wgt = (1.0 - SDIRK_GAMMA) / SDIRK_GAMMA
        fx, fu, I = ca.jacobian(f, x), ca.jacobian(f, u), ca.SX.eye(nx)
        yx, yu = ca.jacobian(y, x), ca.jacobian(y, u)

        def at(e, Yv, Rv):
            return ca.substitute(e, ca.vertcat(x, zr, vr), ca.vertcat(Yv, Rv))
        M1 = I - gh * at(fx, Y1, R1)
        D1x = ca.solve(M1, Sx)
        D1u = ca.solve(M1, Su + gh * at(fu, Y1, R1))
        M2 = I - gh * at(fx, Y2, R2)
        D2x = ca.solve(M2, (1 - wgt) * Sx + wgt * D1x)
        D2u = ca.solve(M2, (1 - wgt) * Su + wgt * D1u + gh * at(fu, Y2, R2))
        b1, b2 = math.sqrt(h * (1.0 - SDIRK_GAMMA)), math.sqrt(h * SDIRK_GAMMA)
        r = ca.vertcat(b1 * at(y, Y1, R1), b2 * at(y, Y2, R2))
        Jx = ca.vertcat(b1 * ca.mtimes(at(yx, Y1, R1), D1x), b2 * ca.mtimes(at(yx, Y2, R2), D2x))
        Ju = ca.vertcat(b1 * (ca.mtimes(at(yx, Y1, R1), D1u) + at(yu, Y1, R1)),
                        b2 * (ca.mtimes(at(yx, Y2, R2), D2u) + at(yu, Y2, R2)))
        self._substep_sens = ca.Function("nmpc_substep_sensitivity", [Y1, Y2, u, R1, R2, Sx, Su],
                                         [D2x, D2u, r, Jx, Ju])
        self._h, self._gh, self._wgt = h, gh, wgt

    def _interval(self) -> ca.Function:
        """One shooting interval: ``(x, u, R) -> (x_end, A, B, r, Jx, Ju, worst)``.

        ``R`` is ``2 x 2 substeps``: the road's height [m] and velocity
        [m/s] at each stage, in time order (:attr:`stage_offsets`; a flat
        road is its height with velocity 0 in every column). ``A =
        dx_end/dx``, ``B = dx_end/du``; ``r`` the cost residuals at the
        stages (``||r||^2`` is the interval's cost) and ``Jx, Ju`` their
        derivatives; ``worst`` the largest scaled Newton residual left."""
        nx = self.nx
        x, u, R = ca.MX.sym("x", nx), ca.MX.sym("u"), ca.MX.sym("R", 2, 2 * self.substeps)
        xf, Sx, Su = x, ca.MX.eye(nx), ca.MX.zeros(nx)
        rs, Jxs, Jus, worst = [], [], [], ca.MX(0)
        wgt = self._wgt
        for j in range(self.substeps):
            (z1, v1), (z2, v2) = (R[0, 2 * j], R[1, 2 * j]), (R[0, 2 * j + 1], R[1, 2 * j + 1])
            Y1 = self._stage(xf, xf, u, z1, v1)
            c2 = xf + wgt * (Y1 - xf)
            Y2 = self._stage(c2 + (Y1 - xf), c2, u, z2, v2)
            worst = ca.fmax(worst, ca.fmax(self._stage_error(Y1, xf, u, z1, v1),
                                           self._stage_error(Y2, c2, u, z2, v2)))
            Sx_n, Su_n, r, Jx, Ju = self._substep_sens(Y1, Y2, u, R[:, 2 * j], R[:, 2 * j + 1], Sx, Su)
            rs.append(r)
            Jxs.append(Jx)
            Jus.append(Ju)
            xf, Sx, Su = Y2, Sx_n, Su_n
        return ca.Function("nmpc_interval", [x, u, R],
                           [xf, Sx, Su, ca.vertcat(*rs), ca.vertcat(*Jxs), ca.vertcat(*Jus), worst])

    def _flat(self, z_r, stages: int):
        """The road matrix of a flat road at height ``z_r`` over ``stages`` stages."""
        return ca.repmat(ca.vertcat(z_r, 0), 1, stages)

    # -- the real-time iteration ----------------------------------------------------------

    def _build_rti(self, compile_native: bool):
        N, nx = self.horizon, self.nx
        nst = 2 * self.substeps * N
        interval = self._interval().map(N)
        x0 = ca.MX.sym("x0", nx)
        # the road input: its height now (flat ahead), or the heights then the velocities at every stage
        zr = ca.MX.sym("road", 2 * nst) if self.preview else ca.MX.sym("z_r")
        Z = ca.reshape(zr, nst, 2).T if self.preview else self._flat(zr, nst)
        Xn = ca.MX.sym("X", nx, N)  # the guessed nodes 1 .. N
        U = ca.MX.sym("U", 1, N)    # the guessed commands
        starts = ca.horzcat(x0, Xn[:, :N - 1])
        xe, A, B, r, Jx, Ju, worst = interval(starts, U, Z)
        nr = r.shape[0]
        defect = xe - Xn
        # condensing: dx_k = G_k du + s_k (dx_0 = 0: the first interval starts at the measured state)
        Gk, sk = ca.MX(nx, 0), ca.MX.zeros(nx)
        Jrows, rrows, Gs, ss = [], [], [], []
        for k in range(N):
            Ak, Bk = A[:, k * nx:(k + 1) * nx], B[:, k]
            Jxk, Juk, rk = Jx[:, k * nx:(k + 1) * nx], Ju[:, k], r[:, k]
            Jrows.append(ca.horzcat(ca.mtimes(Jxk, Gk), Juk, ca.MX(nr, N - k - 1)))
            rrows.append(rk + ca.mtimes(Jxk, sk))
            Gk = ca.horzcat(ca.mtimes(Ak, Gk), Bk)
            sk = ca.mtimes(Ak, sk) + defect[:, k]
            Gs.append(ca.horzcat(Gk, ca.MX(nx, N - k - 1)))
            ss.append(sk)
        rN, JN = self._terminal_residual(Xn[:, N - 1], Z[0, nst - 1])
        Jrows.append(ca.mtimes(JN, Gk))
        rrows.append(rN + ca.mtimes(JN, sk))
        J, rv = ca.vertcat(*Jrows), ca.vertcat(*rrows)
        H = ca.mtimes(J.T, J)
        gvec = ca.mtimes(J.T, rv)
        sigma = 1.0 / ca.fmax(ca.mmax(ca.diag(H)), 1e-300)
        Hn = sigma * H + self.regularisation * ca.MX.eye(N)
        Gstack, sstack = ca.vertcat(*Gs), ca.vertcat(*ss)
        cost = ca.sumsqr(rv)
        road = "road" if self.preview else "z_r"
        prep = ca.Function("nmpc_rti_prepare", [x0, zr, Xn, U],
                           [Hn, sigma * gvec, Gstack, sstack, cost, ca.mmax(worst), xe],
                           ["x0", road, "X", "U"], ["H", "g", "G", "s", "cost", "worst", "x_end"])
        self._prepare_mx = prep
        self._prepare = native(prep) if compile_native else prep
        self.native = self._prepare.is_a("External")
        opts = {"error_on_fail": False, **SOLVER_OPTIONS.get(self.solver, {})}
        hs = ca.Sparsity.dense(N, N)
        self._qp = ca.conic("nmpc_qp", self.solver, {"h": hs, "a": ca.Sparsity(0, N)}, opts)
        # the RTI step: (x0, z_r, memory) -> (command, memory, planned commands, predicted force, cost, worst)
        self.n_state = N + N * nx
        s = ca.MX.sym("s", self.n_state)
        Ug = ca.reshape(s[:N], 1, N)
        Xg = ca.reshape(s[N:], nx, N)
        Hn_, g_, Gst, sst, cost_, worst_, xe_ = self._prepare(x0, zr, Xg, Ug)
        lo, hi = self.command_min, self.command_max
        sol = self._qp(h=Hn_, g=g_, lbx=lo - Ug.T, ubx=hi - Ug.T, x0=ca.MX.zeros(N))
        du = sol["x"]
        Unew = ca.fmin(ca.fmax(Ug.T + du, lo), hi)
        # next nodes: the car's states by the linearised step (exact for its linear part); the
        # damper's internal states as integrated from the present nodes, since a linear update of a
        # stiff hysteretic state overshoots its bound by far and its next Newton solve can diverge
        Xlin = ca.reshape(ca.vec(Xg) + ca.mtimes(Gst, du) + sst, nx, N)
        car = ca.DM([1.0 if n in ("z_b", "v_b", "z_w", "v_w") else 0.0 for n in self.state_names])
        Xnew = ca.diag(car) @ Xlin + ca.diag(1 - car) @ xe_
        shifted = ca.vertcat(Unew[1:], Unew[N - 1], ca.vec(ca.horzcat(Xnew[:, 1:], Xnew[:, N - 1])))
        # a failed iteration (a Newton solve or the QP giving no finite numbers): apply the previous
        # plan's command for this sample and restart cold from the measured state
        total = ca.sumsqr(Unew) + ca.sumsqr(Xnew)
        ok = ca.logic_and(total - total == 0, worst_ <= _NEWTON_LIMIT)  # false for NaN and inf
        fallback = ca.vertcat(ca.MX.ones(N) * lo, ca.repmat(x0, N, 1))
        shifted = ca.if_else(ok, shifted, fallback)
        Unew = ca.if_else(ok, Unew, ca.repmat(Ug[0], N, 1))
        # the road at the next sample: the end of the first interval
        f_next = self._force(ca.if_else(ok, Xnew[:, 0], x0), Unew[0], Z[0, nst // N - 1], Z[1, nst // N - 1])
        self._rti = ca.Function("nmpc_rti", [x0, zr, s], [Unew[0], shifted, Unew, f_next, cost_, worst_, ok],
                                ["x0", road, "s"], ["command", "s_next", "plan", "force", "cost", "worst", "ok"])
        self._predict = None
        if not self.preview:
            # one interval with the applied command: the damper's internal states at the next sample, for
            # a plan that does not read them from the model (observer 'predicted')
            xp, up = ca.MX.sym("x", nx), ca.MX.sym("u")
            pred = ca.Function("nmpc_predict", [xp, up, zr],
                               [self._interval()(xp, up, self._flat(zr, 2 * self.substeps))[0]])
            self._predict = native(pred) if compile_native else pred
        self._car_mask = np.array([1.0 if n in ("z_b", "v_b", "z_w", "v_w") else 0.0 for n in self.state_names])
        x_init = ca.MX.sym("x", nx)
        self._init = ca.Function("nmpc_init", [x_init],
                                 [ca.vertcat(ca.MX.ones(N) * lo, ca.repmat(x_init, N, 1))])

    def initial_memory(self, x0) -> np.ndarray:
        """The warm start before the first sample: the lowest command over the
        horizon and every node at ``x0``."""
        return np.asarray(self._init(np.asarray(x0, dtype=float))).ravel()

    def reset(self) -> None:
        """Forget the previous solution (the next :meth:`step` starts cold)."""
        self._last = None

    def road_ahead(self, road, t) -> np.ndarray:
        """The road ahead as a preview NMPC reads it (an ideal preview sensor).

        Parameters
        ----------
        road : Road
            Any road of :mod:`mrsuspension.roads`.
        t : float
            The sample's time [s].

        Returns
        -------
        ndarray, shape (2, 2 substeps horizon)
            The road's height [m] (row 0) and velocity [m/s] (row 1) at the
            prediction's stages, ``t +`` :attr:`stage_offsets`: the ``ahead``
            of :meth:`step`, :meth:`solve` and :meth:`plan_cost`.
        """
        from ..roads import Road
        if not isinstance(road, Road):
            raise BadType(f"road must be a road of mrsuspension.roads (ms.iso8608(...), ms.bump()...), "
                          f"got {type(road).__name__}")
        t = finite_number("t", t, "s")
        z, v = road(t + self.stage_offsets)
        return np.vstack([np.asarray(z, dtype=float).ravel(), np.asarray(v, dtype=float).ravel()])

    def _check_state(self, x, z_r, ahead=None):
        """``(x, the RTI's road input, the road at the stages as 2 x stages)``."""
        x = np.asarray(x, dtype=float).ravel()
        if x.shape != (self.nx,) or not np.all(np.isfinite(x)):
            raise BadInput(f"x must be {self.nx} finite numbers, the model's states "
                           f"{', '.join(self.state_names)} [SI], got shape {np.shape(x)}")
        n = self.stage_offsets.size
        if not self.preview:
            if ahead is not None:
                raise BadInput("ahead: this NMPC takes the road ahead as flat; build it with "
                               "nmpc(..., preview=True) to give it the road ahead")
            z = finite_number("z_r", z_r, "m")
            return x, z, np.vstack([np.full(n, z), np.zeros(n)])
        if ahead is None:
            raise BadInput(f"ahead is required by a preview NMPC: the road's heights [m] and velocities [m/s] "
                           f"at its {n} stages, shape (2, {n}) (NMPC.road_ahead(road, t) gives them)")
        R = np.asarray(ahead, dtype=float)
        if R.shape != (2, n) or not np.all(np.isfinite(R)):
            raise BadInput(f"ahead must be the road's heights [m] and velocities [m/s] at the NMPC's {n} stages, "
                           f"finite numbers of shape (2, {n}), got shape {R.shape}")
        return x, R.ravel(), R

    def step(self, x, z_r=0.0, ahead=None):
        """One real-time iteration at the state ``x``: the command to apply.

        Parameters
        ----------
        x : array_like, shape (nx,)
            The model's states (:attr:`state_names`: car positions [m] and
            velocities [m/s] from the static equilibrium, the damper's
            internal states).
        z_r : float
            Road height under the tyre now [m], taken as the road ahead by
            an NMPC without preview (a preview NMPC does not read it: its
            first stage is after the sample).
        ahead : array_like, shape (2, 2 substeps horizon), optional
            For a preview NMPC, and only for it: the road's heights [m] and
            velocities [m/s] at the prediction's stages
            (:meth:`road_ahead`).

        Returns
        -------
        command : float
            In ``[command_min, command_max]`` [the damper's unit].
        info : dict
            ``plan`` (the ``horizon`` commands), ``force`` (the damper force
            the model predicts at the next sample [N]), ``cost`` (the
            horizon cost at the warm start, the unit of the LQR cost times
            s), ``newton_residual`` (largest scaled stage residual), ``ok``
            (False: the iteration failed, the previous plan's command is
            returned and the next step starts cold), ``solve_time`` [s].

        Raises
        ------
        ValueError
            ``x`` not ``nx`` finite numbers, ``z_r`` not finite, or
            ``ahead`` missing, misshapen or given to an NMPC without preview.
        MPCError
            No finite command at all.
        """
        x, road, _ = self._check_state(x, z_r, ahead)
        s = self.initial_memory(x) if self._last is None else self._last
        t0 = time.perf_counter()
        u, s_next, plan, force, cost, worst, ok = self._rti(x, road, s)
        dt = time.perf_counter() - t0
        plan = np.asarray(plan).ravel()
        if not np.all(np.isfinite(plan)):
            self._last = None
            raise MPCError(f"NMPC: the real-time iteration gave no finite command at x={x.tolist()}")
        self._last = np.asarray(s_next).ravel()
        return float(u), {"plan": plan, "force": float(force), "cost": float(cost),
                          "newton_residual": float(worst), "ok": bool(ok), "solve_time": dt}

    # -- the converged variant ----------------------------------------------------------

    def _build_nlp(self):
        """The same problem for Ipopt: commands, stages and nodes as
        variables, the SDIRK stage equations as constraints."""
        N, nx, ns = self.horizon, self.nx, self.substeps
        gh, wgt = self._gh, self._wgt
        h = self._h
        b1, b2 = math.sqrt(h * (1.0 - SDIRK_GAMMA)), math.sqrt(h * SDIRK_GAMMA)
        nst = 2 * ns * N
        x0, R = ca.SX.sym("x0", nx), ca.SX.sym("R", 2, nst)
        U = ca.SX.sym("U", N)
        Y = ca.SX.sym("Y", nx, nst)  # stage values; the last of each interval is its end node
        f, yf = self._f, self._y
        cons, cost = [], 0
        xk = x0
        for k in range(N):
            for j in range(ns):
                i = 2 * (k * ns + j)
                Y1, Y2 = Y[:, i], Y[:, i + 1]
                r1, r2 = (R[0, i], R[1, i]), (R[0, i + 1], R[1, i + 1])
                cons.append(Y1 - xk - gh * f(Y1, U[k], *r1))
                c2 = xk + wgt * (Y1 - xk)
                cons.append(Y2 - c2 - gh * f(Y2, U[k], *r2))
                cost += ca.sumsqr(b1 * yf(Y1, U[k], *r1)) + ca.sumsqr(b2 * yf(Y2, U[k], *r2))
                xk = Y2
        rN, _ = self._terminal_residual(xk, R[0, nst - 1])
        cost += ca.sumsqr(rN)
        w = ca.vertcat(U, ca.vec(Y))
        nlp = {"x": w, "p": ca.vertcat(x0, ca.vec(R)), "f": cost, "g": ca.vertcat(*cons)}
        self._nlp = ca.nlpsol("nmpc_ipopt", "ipopt", nlp, dict(_IPOPT))
        # a forward simulation of the guess, to start Ipopt on the model's trajectory
        Ug = ca.MX.sym("U", N)
        x0m, Rm = ca.MX.sym("x0", nx), ca.MX.sym("R", 2, nst)
        xs, stages = x0m, []
        for k in range(N):
            for j in range(ns):
                i = 2 * (k * ns + j)
                Y1 = self._stage(xs, xs, Ug[k], Rm[0, i], Rm[1, i])
                c2 = xs + wgt * (Y1 - xs)
                Y2 = self._stage(c2 + (Y1 - xs), c2, Ug[k], Rm[0, i + 1], Rm[1, i + 1])
                stages += [Y1, Y2]
                xs = Y2
        self._simulate = ca.Function("nmpc_simulate", [x0m, Rm, Ug], [ca.horzcat(*stages)])

    def solve(self, x, z_r=0.0, guess=None, ahead=None):
        """The same horizon problem solved to convergence with Ipopt (for checking).

        Parameters
        ----------
        x, z_r, ahead
            As for :meth:`step`.
        guess : array_like, shape (horizon,), optional
            Starting commands (default: the lowest command).

        Returns
        -------
        plan : ndarray, shape (horizon,)
            The optimal commands.
        info : dict
            ``cost``, ``status``, ``iterations``, ``solve_time`` [s].

        Raises
        ------
        MPCError
            Ipopt did not converge.
        """
        x, _, R = self._check_state(x, z_r, ahead)
        if self._nlp is None:
            self._build_nlp()
        N = self.horizon
        U0 = np.full(N, self.command_min) if guess is None else np.clip(np.asarray(guess, float).ravel(),
                                                                        self.command_min, self.command_max)
        if U0.shape != (N,):
            raise BadInput(f"guess must be {N} commands, got shape {np.shape(guess)}")
        Y0 = np.asarray(self._simulate(x, R, U0))
        w0 = np.r_[U0, Y0.ravel(order="F")]
        nY = Y0.size
        lbx = np.r_[np.full(N, self.command_min), np.full(nY, -np.inf)]
        ubx = np.r_[np.full(N, self.command_max), np.full(nY, np.inf)]
        t0 = time.perf_counter()
        sol = self._nlp(x0=w0, p=np.r_[x, R.ravel(order="F")], lbx=lbx, ubx=ubx, lbg=0, ubg=0)
        dt = time.perf_counter() - t0
        st = self._nlp.stats()
        if not st.get("success", False):
            raise MPCError(f"NMPC: Ipopt did not converge ({st.get('return_status')}) at x={x.tolist()}")
        plan = np.clip(np.asarray(sol["x"]).ravel()[:N], self.command_min, self.command_max)
        return plan, {"cost": float(sol["f"]), "status": st.get("return_status"),
                      "iterations": st.get("iter_count"), "solve_time": dt}

    def plan_cost(self, x, z_r, plan, ahead=None) -> float:
        """The horizon cost of a command sequence, by simulating the model (no linearisation).

        Parameters
        ----------
        x, z_r, ahead
            As for :meth:`step`.
        plan : array_like, shape (horizon,)
            Commands [the damper's unit].

        Returns
        -------
        float
            The cost the QP and Ipopt minimise (the unit of the LQR cost times s).
        """
        x, _, R = self._check_state(x, z_r, ahead)
        if self._nlp is None:
            self._build_nlp()
        U = np.asarray(plan, dtype=float).ravel()
        if U.shape != (self.horizon,) or not np.all(np.isfinite(U)):
            raise BadInput(f"plan must be {self.horizon} finite commands, got shape {np.shape(plan)}")
        Y = np.asarray(self._simulate(x, R, U))
        b1, b2 = math.sqrt(self._h * (1.0 - SDIRK_GAMMA)), math.sqrt(self._h * SDIRK_GAMMA)
        J = 0.0
        ns = self.substeps
        for k in range(self.horizon):
            for j in range(ns):
                i = 2 * (k * ns + j)
                J += float(ca.sumsqr(b1 * self._y(Y[:, i], U[k], R[0, i], R[1, i])))
                J += float(ca.sumsqr(b2 * self._y(Y[:, i + 1], U[k], R[0, i + 1], R[1, i + 1])))
        rN, _ = self._terminal_residual(Y[:, -1], R[0, -1])
        return J + float(ca.sumsqr(rN))


def nmpc(car: QuarterCar, damper: Damper, horizon: int = DEFAULT_HORIZON, period: float = 1e-3, *,
         substeps: int = 1, weights: dict | None = None, force_weight: float = DEFAULT_FORCE_WEIGHT,
         parallel_damping: bool | None = None, solver: str | None = None,
         regularisation: float | None = None, preview: bool = False) -> NMPC:
    """Nonlinear semi-active MPC of ``car`` with ``damper`` (see :class:`NMPC` and the module notes).

    Parameters
    ----------
    car : QuarterCar
    damper : Damper
        Any catalogue damper with an identified command range.
    horizon : int
        Shooting intervals ``N`` (each one control period), >= 1.
    period : float
        Control period [s] (the closed loop's).
    substeps : int
        SDIRK steps per interval (1: the loop's own step).
    weights, force_weight
        The ride cost's weights, as for :func:`~mrsuspension.control.linear.lqr`.
    parallel_damping : bool, optional
        Whether the damper acts beside the car's ``c_b`` (default: the car's setting).
    solver : str, optional
        CasADi conic plugin for the QP (default: the first of
        :data:`~mrsuspension.control.mpc.SOLVER_PREFERENCE` that loads).
    regularisation : float, optional
        Added to the normalised Hessian's diagonal (default 1e-8).
    preview : bool
        False (default): the road ahead is taken as flat, at its height
        now. True: the prediction reads the road's height and velocity at
        each of its stages over the horizon (an ideal preview, given to
        :meth:`NMPC.step` as ``ahead``, and by the closed loop to
        ``nmpc-preview``).

    Returns
    -------
    NMPC

    Examples
    --------
    >>> import mrsuspension as ms
    >>> from mrsuspension.control.nmpc import nmpc
    >>> ctrl = nmpc(ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car"))
    >>> x = ctrl.x_rest.copy(); x[1] = 0.2          # body moving up at 0.2 m/s
    >>> u, info = ctrl.step(x)
    >>> 0.0 <= u <= 2.25
    True
    """
    from ..model.presets import as_damper, as_vehicle  # a preset's name is read
    car = as_vehicle(car, "car")
    damper = as_damper(damper, "damper")
    return NMPC(car, damper, horizon, period, substeps=substeps, weights=weights, force_weight=force_weight,
                parallel_damping=parallel_damping, solver=solver, regularisation=regularisation, preview=preview)


# -- in the closed loop ----------------------------------------------------------------

#: Where the plan's starting state comes from in the loop (see :func:`nmpc_controller`).
OBSERVERS = ("model", "predicted", "ekf")

#: The measurements the extended Kalman filter reads, and its sensor noise
#: (standard deviations, SI): what the filter assumes, not what the loop adds.
EKF_MEASUREMENTS = {"body_velocity": 0.01, "body_acceleration": 0.1, "wheel_velocity": 0.01,
                    "suspension_deflection": 5e-4, "damper_force": 20.0}
#: Its process noise per sample (standard deviations): the road height as a
#: random walk of a rough road's rms velocity (0.34 m/s on ISO C at 20 m/s)
#: times the period; the wheel's velocity by the unknown road velocity
#: through the tyre's damping; small model errors elsewhere.
EKF_ROAD_VELOCITY = 0.34
_EKF_PROCESS = {"z_b": 1e-6, "v_b": 1e-4, "z_w": 1e-6, "v_w": 1e-3}
_EKF_DAMPER_PROCESS = 1e-4


def _unused_law(*args, **kwargs):  # pragma: no cover - the NMPC controller builds its own function
    raise RuntimeError("the NMPC's layers are not called on their own")


def nmpc_ekf(ctrl: NMPC, needs=None) -> ca.Function:
    """One step of the extended Kalman filter on an NMPC's model, the one
    ``nmpc_controller(ctrl, observer='ekf')`` runs in the loop.

    ``(xi, P, u_prev, m) -> (xi_next, P_next)``: from the estimate after the
    last sample and its covariance, the command held over the last period
    and this sample's measurements, the estimate and covariance now. The
    prediction is the NMPC's own interval with the command held over the
    last period (its exact derivative ``A``); the road height's column
    follows from the lift invariance (a car lifted with its road moves the
    same: ``dx_end/dz_r = l - A l``, ``l`` the lift of ``z_b`` and ``z_w``).
    The update is the measurement model's exact Jacobian, in Joseph form.
    The sensor noise it assumes is :data:`EKF_MEASUREMENTS`; the road height
    is a random walk of :data:`EKF_ROAD_VELOCITY` times the period.

    Parameters
    ----------
    ctrl : NMPC
        From :func:`nmpc`: the filter runs on its model and period.
    needs : sequence of str, optional
        What ``m`` holds, in this order: names of :data:`EKF_MEASUREMENTS`
        (body and wheel velocity [m/s], body acceleration [m/s2], suspension
        deflection [m], damper force [N]). Default: all of them, in that
        dict's order.

    Returns
    -------
    casadi.Function
        Of ``xi`` (``nx + 1``: the NMPC's states, :attr:`NMPC.state_names`
        [SI], then the road height [m]), ``P`` (their ``(nx + 1) x (nx + 1)``
        covariance [SI squared]), ``u_prev`` (the command applied over the
        last period, in the damper's unit) and ``m``; compiled to machine
        code where a compiler is available.

    Raises
    ------
    TypeError
        ``ctrl`` is not an NMPC.
    ValueError
        ``needs`` is empty, repeats a name or names one the filter assumes
        no noise for.
    """
    if not isinstance(ctrl, NMPC):
        raise BadType(f"nmpc_ekf takes the NMPC of nmpc(car, damper), got {type(ctrl).__name__}")
    if needs is None:
        needs = tuple(EKF_MEASUREMENTS)
    elif isinstance(needs, str) or not all(isinstance(n, str) for n in needs):
        raise BadType(f"needs must be a sequence of measurement names, got {needs!r}"[:200])
    needs = tuple(needs)
    unknown = [n for n in needs if n not in EKF_MEASUREMENTS]
    if not needs or unknown or len(set(needs)) != len(needs):
        raise BadInput(f"needs must name each measurement once, from {', '.join(EKF_MEASUREMENTS)}; got "
                       f"{needs!r}"[:300])
    nx, T = ctrl.nx, ctrl.period
    dae = ctrl.model.dae
    g = dae.explicit_algebraic()
    out = dae.eliminate_algebraic(dae.output)
    x, u, zr = ca.SX.sym("x", nx), ca.SX.sym("u"), ca.SX.sym("z_r")
    inputs = {"command": u, "road_displacement": zr, "road_velocity": ca.SX(0)}
    uvec = ca.vertcat(*[inputs[n] for n in dae.input_names])
    p = ca.DM(dae.parameter_vector(None))
    names = {**{n: g[k] for k, n in enumerate(dae.algebraic_names)},
             **{n: out[k] for k, n in enumerate(dae.output_names)},
             **{n: dae.x[k] for k, n in enumerate(dae.state_names)}}
    source = {"body_velocity": "v_b", "wheel_velocity": "v_w", "body_acceleration": "body_acceleration",
              "suspension_deflection": "suspension_deflection", "damper_force": "mr_force",
              "suspension_velocity": "suspension_velocity"}
    h = ca.vertcat(*[names[source[n]] for n in needs])
    h = ca.substitute(ca.substitute(h, dae.p, p), ca.vertcat(dae.x, dae.u), ca.vertcat(x, uvec))
    xi = ca.vertcat(x, zr)
    hfun = ca.Function("ekf_measure", [xi, u], [h, ca.jacobian(h, xi)])
    R = ca.DM(np.diag([EKF_MEASUREMENTS[n] ** 2 for n in needs]))
    q = [(_EKF_PROCESS.get(n, _EKF_DAMPER_PROCESS)) ** 2 for n in ctrl.state_names] + [(EKF_ROAD_VELOCITY * T) ** 2]
    Q = ca.DM(np.diag(q))
    lift = np.array([1.0 if n in ("z_b", "z_w") else 0.0 for n in ctrl.state_names])
    interval = ctrl._interval()
    Xi, Pm, up, m = ca.MX.sym("xi", nx + 1), ca.MX.sym("P", nx + 1, nx + 1), ca.MX.sym("u"), ca.MX.sym("m", len(needs))
    x_pred, A, *_ = interval(Xi[:nx], up, ctrl._flat(Xi[nx], 2 * ctrl.substeps))
    Aa = ca.blockcat([[A, ca.DM(lift) - ca.mtimes(A, ca.DM(lift))], [ca.DM.zeros(1, nx), ca.DM.ones(1, 1)]])
    xi_pred = ca.vertcat(x_pred, Xi[nx])
    P_pred = ca.mtimes([Aa, Pm, Aa.T]) + Q
    y, Hj = hfun(xi_pred, up)
    S = ca.mtimes([Hj, P_pred, Hj.T]) + R
    K = ca.mtimes(P_pred, ca.solve(S, Hj).T)
    IKH = ca.DM.eye(nx + 1) - ca.mtimes(K, Hj)
    P_new = ca.mtimes([IKH, P_pred, IKH.T]) + ca.mtimes([K, R, K.T])
    xi_new = xi_pred + ca.mtimes(K, m - y)
    f = ca.Function("nmpc_ekf", [Xi, Pm, up, m], [xi_new, 0.5 * (P_new + P_new.T)])
    return native(f)


@dataclass(frozen=True)
class NMPCController(Controller):
    """The NMPC as a controller of the closed loop (named ``'nmpc'``, ``'nmpc-predicted'``, ``'nmpc-ekf'``,
    ``'nmpc-preview'``).

    The loop hands a controller's function the plant's states as its extra
    inputs (:meth:`~mrsuspension.control.laws.Controller.function`); with
    ``observer='model'`` the NMPC's plan starts from the model's states read
    there (an idealised observer, see the module notes) and the road height
    from the tyre deflection. A preview NMPC is handed the road's height and
    velocity at its stages by the loop (:attr:`preview_stages`). Its memory
    is the shifted warm start (and the observer's state). Run it with the car
    and damper it was built for: the loop checks the state's size and the
    command range.
    """

    nmpc: NMPC = field(default=None, repr=False, compare=False)
    observer: str = "model"

    @property
    def name(self) -> str:
        base = "nmpc" if self.observer == "model" else f"nmpc-{self.observer}"
        return base + "-preview" if self.nmpc is not None and self.nmpc.preview else base

    @property
    def preview_stages(self):
        """What the closed loop hands a preview NMPC: ``(offsets, count)``,
        the road's heights then its velocities at ``t_k + i T + o`` for ``i <
        count`` intervals and each stage offset ``o`` [s] within a period;
        ``None`` without preview."""
        ctrl = self.nmpc
        return (ctrl._within, ctrl.horizon) if ctrl is not None and ctrl.preview else None

    def function(self, ctx, extra=()):
        ctrl = self.nmpc
        if abs(ctx.period - ctrl.period) > 1e-12 * ctrl.period:
            raise BadInput(f"the NMPC was built for a period of {ctrl.period:g} s, the loop runs at "
                           f"{ctx.period:g} s: build it with nmpc(..., period={ctx.period:g})")
        if (ctx.command_min, ctx.command_max) != (ctrl.command_min, ctrl.command_max):
            raise BadInput(f"the NMPC was built for commands in [{ctrl.command_min:g}, {ctrl.command_max:g}], the "
                           f"loop's damper takes [{ctx.command_min:g}, {ctx.command_max:g}]: build it with the "
                           f"loop's damper")
        if len(extra) < 2 or extra[1].numel() < ctrl.nx:
            raise BadInput("the NMPC reads the plant's states, which this loop does not pass")
        from .feedback import ENERGY_STATES
        if extra[1].numel() != ctrl.nx + len(ENERGY_STATES):
            raise BadInput(f"the NMPC was built for a model of {ctrl.nx} states ({', '.join(ctrl.state_names)}), "
                           f"the loop's has {extra[1].numel() - len(ENERGY_STATES)}: run it with the car and "
                           f"damper it was built for")
        if ctrl.preview:
            n = 2 * ctrl.stage_offsets.size
            if ctx.preview is None or ctx.preview.numel() != n:
                raise BadInput(f"{self.name} reads the road ahead ({n} numbers), which this loop does not pass")
        needs = self.needs
        m = ca.MX.sym("m", len(needs))
        s = ca.MX.sym("s", self.n_state)
        p = ca.MX.sym("theta", len(self.parameters))
        nx, n0 = ctrl.nx, ctrl.n_state
        x_plant = extra[1][:nx]
        iz_w = ctrl.state_names.index("z_w")
        mem = s[:n0]
        if self.observer == "ekf":
            # the filter's state after the last sample, the last command, then its covariance
            ekf = nmpc_ekf(ctrl, needs)
            xi, u_prev = s[n0:n0 + nx + 1], s[n0 + nx + 1]
            P = ca.reshape(s[n0 + nx + 2:], nx + 1, nx + 1)
            xi, P = ekf(xi, P, u_prev, m)
            x, z_r = xi[:nx], xi[nx]
        else:
            z_r = x_plant[iz_w] - m[needs.index("tyre_deflection")]
            if self.observer == "model":
                x = x_plant
            else:
                # the car's states from the plant, the damper's from the last sample's one-step prediction
                car = ca.DM(ctrl._car_mask)
                x = car * x_plant + (1 - car) * s[n0:]
        u, s_next, _, force, _, _, _ = ctrl._rti(x, ctx.preview if ctrl.preview else z_r, mem)
        if self.observer == "predicted":
            s_next = ca.vertcat(s_next, ctrl._predict(x, u, z_r))
        elif self.observer == "ekf":
            s_next = ca.vertcat(s_next, xi, u, ca.vec(P))
        step = ca.Function("control_law", [m, s, p, *extra], [u, s_next, force],
                           ["m", "s", "p", *[f"extra{k}" for k in range(len(extra))]],
                           ["command", "s_next", "f_d"])
        s0 = ctrl._init(x_plant)
        if self.observer == "predicted":
            s0 = ca.vertcat(s0, x_plant)  # the run starts at rest, in a known state
        elif self.observer == "ekf":
            # at rest on a road whose height the first measurements tell (the tyre's static deflection)
            z_r0 = x_plant[iz_w] - ctrl.rest["tyre_deflection"]
            P0 = np.diag([1e-6 ** 2] * nx + [1e-6 ** 2])
            s0 = ca.vertcat(s0, x_plant, z_r0, ctrl.command_min, ca.DM(P0.ravel(order="F")))
        init = ca.Function("control_init", [m, p, *extra], [s0])
        return step, init


def nmpc_controller(ctrl: NMPC, observer: str = "model") -> NMPCController:
    """The NMPC as a closed-loop controller (its command is the damper's; no damper law is paired).

    Parameters
    ----------
    ctrl : NMPC
    observer : {'model', 'predicted', 'ekf'}
        Where the plan's starting state comes from. ``'model'`` (named
        ``'nmpc'``): the plant model's states, the road height from the tyre
        deflection (an idealised observer). ``'predicted'``
        (``'nmpc-predicted'``): the same, but the damper's internal states
        from the NMPC's own one-step prediction with the applied command.
        ``'ekf'`` (``'nmpc-ekf'``): an extended Kalman filter on the same
        model estimates every state and the road height from what a car
        measures (:data:`EKF_MEASUREMENTS`: the damper force and deflection,
        the body's acceleration and velocity, the wheel's velocity),
        started at the run's rest state.

    An NMPC built with ``preview=True`` (named ``'nmpc-preview'``) takes
    observer ``'model'`` only; the loop hands it the road's height and
    velocity at its stages (an ideal preview).

    ``desired_force`` in the loop's results is the damper force the model
    predicts at the next sample under the planned command.
    """
    if not isinstance(ctrl, NMPC):
        raise BadType(f"nmpc_controller takes the NMPC of nmpc(car, damper), got {type(ctrl).__name__}")
    if observer not in OBSERVERS:
        raise BadInput(f"observer must be one of {', '.join(map(repr, OBSERVERS))}, got {observer!r}"[:200])
    if ctrl.preview and observer != "model":
        # the filter and the one-step prediction run on the flat road's model (the filter estimates the
        # road height as a random walk); a preview of the road is not wired into either
        raise BadInput(f"observer must be 'model' for an NMPC with preview (nmpc-preview), got {observer!r}; "
                       f"build the NMPC without preview for observer {observer!r}")
    nx = ctrl.nx
    extra = {"model": 0, "predicted": nx, "ekf": nx + 2 + (nx + 1) ** 2}[observer]
    needs = tuple(EKF_MEASUREMENTS) if observer == "ekf" else ("tyre_deflection",)
    preview = 2 * ctrl.stage_offsets.size if ctrl.preview else 0
    system = SystemLaw("nmpc-preview" if ctrl.preview else "nmpc", (), needs, _unused_law,
                       n_state=ctrl.n_state + extra, symbolic="MX", preview=preview,
                       description=f"nonlinear MPC on the damper model, horizon {ctrl.horizon}"
                                   + (", road preview" if ctrl.preview else ""))
    layer = DamperLaw("command", (), (), 0, _unused_law, description="the NMPC's command")
    return NMPCController(system, layer, (), nmpc=ctrl, observer=observer)
