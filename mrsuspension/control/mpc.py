"""Model predictive control of the semi-active quarter car, on the LQR's linear model.

Two controllers solve the *same* finite-horizon problem:

* :class:`SemiActiveMPC` (factory :func:`mpc`): the fast one. The problem is
  condensed once into a dense, box-constrained QP in the forces and handed to
  a CasADi conic solver (``casadi.conic``, default the first available of
  :data:`SOLVER_PREFERENCE`); per control step only numbers change (the
  linear term from the measured state and road preview, the bounds, the
  warm start). In the closed loop (:func:`mpc_law`) the same QP is solved in
  C by a primal active-set method (:func:`box_qp_source`), so the loop's
  blocks compile whole to machine code.
* :class:`ControlMPC` (factory :func:`mpc_control`): the python-control
  baseline (``control.optimal.OptimalControlProblem`` solved by scipy's
  SLSQP), as users have it, made fair: the problem is built once, solved with
  a shifted warm start, forces scaled to kN, the bounds passed to SLSQP as
  variable bounds.

**Model.** The plant is :attr:`~mrsuspension.control.linear.LQRDesign.plant`
of :func:`~mrsuspension.control.linear.lqr`: the ideal active car in
relative states ``q = (z_b - z_w, z_b', z_w - z_r, z_w')`` [m, m/s, m, m/s],
inputs ``(F [N], z_r' [m/s])``, outputs ``y = (body_acceleration [m/s^2],
suspension_deflection [m], tyre_deflection [m])``. It is sampled with a zero
order hold at the period ``T`` (:func:`discretize`): ``q_{k+1} = A_d q_k +
b_F F_k + b_w w_k`` with ``w_k`` the road velocity, held over the period.

**Cost.** The LQR's continuous cost ``integral of y' W y + r F^2 dt``,
sampled exactly (Van Loan's method: the integral over each period of the
continuous cost under the held ``F_k`` and ``w_k``), giving the stage cost
``[q; F; w]' M_d [q; F; w]`` with cross terms; plus the terminal cost ``q_N'
P q_N`` from the discrete algebraic Riccati equation of that sampled problem
(the cost-to-go of the unconstrained infinite-horizon discrete LQR). With
inactive constraints the first move is therefore exactly the discrete LQR
``-K_d q`` for any horizon, which tends to the continuous LQR ``-K q`` of
:func:`~mrsuspension.control.linear.lqr` as ``T -> 0`` at first order in
``T``: on the thesis car the forces differ by about 2 % (rms, random states)
at 1 ms and 0.2 % at 0.1 ms; the tyre-deflection gain moves most (1.4 to
3.1 kN/m at 1 ms, a small gain on a small state). The discrete gain is the
right one for a controller sampled at ``T`` with a zero-order hold.

**Constraint** (``constraint='semi-active'``, the default). A damper only
dissipates: at the measured suspension velocity ``v = z_b' - z_w'`` [m/s]
the force has the sign of ``v`` (positive resists extension) and a magnitude
at most ``F_max``: ``0 <= F_k <= F_max`` if ``v >= 0``, else ``-F_max <= F_k
<= 0``. *Simplification:* the bound from the measured ``v`` is applied to
every step of the horizon (the predicted velocity's sign is not tracked,
which would make the problem a mixed-integer or nonconvex one), so the QP
stays a box-constrained dense QP whose box flips with the sign of ``v``.
``constraint='box'`` uses ``-F_max <= F_k <= F_max`` (an active actuator
with a force limit).

**Road preview.** ``step(q, v, road_preview)`` takes the predicted road
velocity over the horizon as a known disturbance; without it the road
velocity is predicted to be zero.

**Against clipped LQR in the loop** (``mpc+sfm`` and ``lqr+sfm`` of
:func:`~mrsuspension.control.comparison.compare`, which nearly agree). The MPC is
active beyond the LQR gain, but not by much, and by design: with the
Riccati terminal cost its first move is the discrete LQR's ``-K_d q``
wherever no bound binds over the horizon, and the semi-active box, taken
from the measured velocity's sign, mostly acts as a clip of that force.
Measured on the default passenger car over 10 s of ISO 8608 class C at
20 m/s (seeds 0 and 1, ``mpc+sfm``): the first move equals ``-K_d q`` at
about half the samples, is on the bound 0 at about a quarter, never reaches
``F_max`` (1600 N); it differs from ``-K_d q`` saturated into the box by
more than 1 N at 11-13 % of the samples (5 N rms, against 340 N rms of the
force), and from the clipped continuous LQR force by 10 N rms (7 N of them
the discretisation, ``K_d`` against ``K``). A horizon of one step is
exactly the saturated ``-K_d q`` (to 1e-12 N); the default 20 steps (20 ms,
short against the body's 0.8 s period) sees little of the bounds ahead:
100 steps move the first move by 23 N rms from 20, five times as far. SFM
then turns the MPC's and the clipped LQR's forces into the same command at
about 95 % of the samples, so the two rows differ by 0.02-0.3 % on the ride
metrics, inside their seeds' intervals. On the thesis setting (Spencer's
damper beside the car's ``c_b``) they agree more closely still (0.5-0.6 N
rms from the saturated ``-K_d q``, the same command at 99.7 % of the
samples). On the ideal device, which delivers the force itself, the
difference shows on the default car: ``mpc+ideal`` about 1.5 % better than
``lqr+ideal`` on the Wk-weighted acceleration, 1.3 % worse on the tyre
load. The nonlinear MPC of :mod:`~mrsuspension.control.nmpc` plans the MR
damper's command on its own model instead, with this MPC's cost and
terminal cost.
"""

from __future__ import annotations

import hashlib
import math
import os
import shlex
import tempfile
import time
import warnings
from dataclasses import dataclass

import casadi as ca
import control
import control.optimal
import numpy as np
import scipy.linalg
import scipy.optimize

from ..cache import BoundedCache
from ..checks import BadInput, BadType, MRSuspensionError, finite_number, positive_integer, positive_number, refuse_memory
from ..model.vehicle import QuarterCar
from ..simulation.native import native_available
from .linear import RELATIVE_STATES, LQRDesign, lqr

__all__ = ["MPCError", "mpc", "mpc_control", "mpc_law", "box_qp_source", "SemiActiveMPC", "ControlMPC", "discretize",
           "DiscreteModel",
           "available_solvers", "SOLVER_PREFERENCE", "CONSTRAINTS", "DEFAULT_HORIZON", "DEFAULT_PERIOD",
           "DEFAULT_FORCE_MAX", "FORCE_SCALE"]

class MPCError(MRSuspensionError, RuntimeError):
    """The MPC's optimiser failed, or none loads: its status, and no force.

    A ``RuntimeError`` (as before it had a type of its own), so code
    catching that still does; catch this to tell an MPC failure from a
    bug."""


#: Longest horizon [steps]: the condensed QP is dense, its set-up grows as
#: N^3 (about 70 N^3 flops) and every control period solves it; 500 steps is
#: half a second at 1 kHz, 25 times the default.
MAX_HORIZON = 500


def estimate_memory(horizon: int) -> float:
    """Bytes the dense condensed QP of ``horizon`` steps takes to build:
    the prediction map (``6N x 2N``), the stage weights (``6N x 6N``), their
    product and the Hessian, float64 (about 64 N^2 x 8 bytes)."""
    return 8.0 * 64 * float(horizon) ** 2 + 20e6


#: Default prediction horizon [steps].
DEFAULT_HORIZON = 20
#: Default control period [s].
DEFAULT_PERIOD = 1e-3
#: Default largest damper force [N]: about Spencer's MR damper at 2.25 V.
DEFAULT_FORCE_MAX = 1600.0
#: Newtons per unit of the decision variables (the solvers see forces in kN).
FORCE_SCALE = 1000.0
#: Constraint sets of the forces: ``'semi-active'`` (dissipative, sign of the
#: suspension velocity, magnitude <= ``F_max``) and ``'box'`` (``|F| <= F_max``).
CONSTRAINTS = ("semi-active", "box")
#: CasADi conic solvers that solve these dense QPs correctly, in order of
#: preference (fastest first on ~20-50 variable dense box QPs). ``qrqp`` (wrong
#: answers when warm-started across bound sign flips) and ``hpipm`` (crashes
#: without structure options) are deliberately left out.
SOLVER_PREFERENCE = ("daqp", "qpoases", "osqp", "proxqp", "highs", "ipqp")
_TERMINALS = ("riccati", "none")
#: Largest accepted natural KKT residual ``|x - clip(x - grad)|`` of the normalised QP [kN].
_KKT_TOL = 1e-5

SOLVER_OPTIONS = {
    "daqp": {},
    "qpoases": {"printLevel": "none", "sparse": False, "schur": False},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "polish": False,
                      "max_iter": 20000}, "warm_start_primal": True},
    "proxqp": {"proxqp": {"eps_abs": 1e-10, "verbose": False}},
    "highs": {"highs": {"output_flag": False}},
    "ipqp": {"print_iter": False, "print_header": False, "print_info": False},
}


def available_solvers() -> tuple[str, ...]:
    """The solvers of :data:`SOLVER_PREFERENCE` whose CasADi plugin loads here, in that order."""
    return tuple(s for s in SOLVER_PREFERENCE if _has_conic(s))


def _has_conic(name: str) -> bool:
    try:
        return bool(ca.has_conic(name))
    except Exception:  # pragma: no cover - a broken plugin
        return False


# -- discretisation -----------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class DiscreteModel:
    """The LQR plant sampled with a zero-order hold, with its exactly sampled cost.

    Attributes
    ----------
    period : float
        Sampling period ``T`` [s].
    A : ndarray, shape (4, 4)
        ``q_{k+1} = A q_k + B [F_k, w_k]``.
    B : ndarray, shape (4, 2)
        Input matrix of the force ``F`` [N] and the road velocity ``w`` [m/s].
    M : ndarray, shape (6, 6)
        Stage cost ``[q; F; w]' M [q; F; w]``: the integral over one period of
        ``y' W y + r F^2`` with ``F``, ``w`` held (Van Loan). Unit: that of the
        continuous cost times s.
    P : ndarray, shape (4, 4)
        Solution of the discrete Riccati equation of ``(A, B[:, :1], M)``: the
        infinite-horizon cost-to-go ``q' P q`` without road input.
    K : ndarray, shape (1, 4)
        Discrete LQR gain, ``F_k = -K q_k`` [N/m, N s/m, N/m, N s/m].
    """

    period: float
    A: np.ndarray
    B: np.ndarray
    M: np.ndarray
    P: np.ndarray
    K: np.ndarray


def discretize(design: LQRDesign, period: float = DEFAULT_PERIOD) -> DiscreteModel:
    """Sample an LQR design's plant and cost with a zero-order hold.

    Parameters
    ----------
    design : LQRDesign
        From :func:`~mrsuspension.control.linear.lqr`; its plant, weights and
        force weight are used.
    period : float
        Sampling period [s], > 0.

    Returns
    -------
    DiscreteModel

    Notes
    -----
    With ``z = [q; F; w]`` and ``z' = [[A, B], [0, 0]] z = Abar z`` over a
    period, Van Loan's ``expm([[-Abar', Mc], [0, Abar]] T) = [[., G12], [0,
    G22]]`` gives ``G22 = expm(Abar T)`` (so ``A_d``, ``B_d``) and the
    sampled cost ``M = G22' G12``, with ``Mc = [C D]' W [C D] + diag(0, 0, 0,
    0, r, 0)``.
    """
    if not isinstance(design, LQRDesign):
        raise BadType(f"design must be an LQRDesign (from lqr(car)), got {type(design).__name__}")
    T = positive_number("period", period, "s")
    P_ = design.plant
    A, B, C, D = (np.asarray(m, dtype=float) for m in (P_.A, P_.B, P_.C, P_.D))
    n, m = A.shape[0], B.shape[1]
    W = np.diag([design.weights[name] for name in P_.output_labels])
    CD = np.hstack([C, D])
    Mc = CD.T @ W @ CD
    Mc[n, n] += design.force_weight
    Abar = np.zeros((n + m, n + m))
    Abar[:n, :n], Abar[:n, n:] = A, B
    k = n + m
    big = np.zeros((2 * k, 2 * k))
    big[:k, :k], big[:k, k:], big[k:, k:] = -Abar.T, Mc, Abar
    E = scipy.linalg.expm(big * T)
    G12, G22 = E[:k, k:], E[k:, k:]
    Md = G22.T @ G12
    Md = 0.5 * (Md + Md.T)
    Ad, Bd = G22[:n, :n], G22[:n, n:]
    bF, Q, S, R = Bd[:, :1], Md[:n, :n], Md[:n, n:n + 1], Md[n:n + 1, n:n + 1]
    P = scipy.linalg.solve_discrete_are(Ad, bF, Q, R, s=S)
    P = 0.5 * (P + P.T)
    K = np.linalg.solve(R + bF.T @ P @ bF, bF.T @ P @ Ad + S.T)
    for a in (Ad, Bd, Md, P, K):
        a.setflags(write=False)
    return DiscreteModel(period=T, A=Ad, B=Bd, M=Md, P=P, K=K)


def _design(design_or_car) -> LQRDesign:
    if isinstance(design_or_car, LQRDesign):
        return design_or_car
    if isinstance(design_or_car, QuarterCar):
        return lqr(design_or_car)
    if isinstance(design_or_car, (str, os.PathLike)):  # a vehicle preset, as everywhere a car is taken
        from ..model.presets import load_vehicle
        return lqr(load_vehicle(design_or_car))
    raise BadType("design_or_car must be an LQRDesign (from lqr(car)), a QuarterCar or a vehicle preset name "
                    f"(for example 'passenger-car'), got {type(design_or_car).__name__}")


def _condense(dm: DiscreteModel, N: int, terminal: str):
    """Cost of the horizon as a quadratic form in ``v = [q0 (4); F (N) [N]; w (N) [m/s]]``.

    Returns ``G`` (symmetric, ``J = v' G v``)."""
    A, B, M, n = dm.A, dm.B, dm.M, 4
    bF, bw = B[:, :1], B[:, 1:]
    nv = n + 2 * N
    # L maps v to the trajectory [q_0 .. q_N; F; w]
    L = np.zeros((n * (N + 1) + 2 * N, nv))
    L[:n, :n] = np.eye(n)
    for k in range(1, N + 1):
        rows, prev = slice(n * k, n * (k + 1)), slice(n * (k - 1), n * k)
        L[rows] = A @ L[prev]
        L[rows, n + k - 1] += bF[:, 0]
        L[rows, n + N + k - 1] += bw[:, 0]
    L[n * (N + 1):, n:] = np.eye(2 * N)
    Mbig = np.zeros((L.shape[0], L.shape[0]))
    iF0, iw0 = n * (N + 1), n * (N + 1) + N
    for k in range(N):
        idx = [*range(n * k, n * (k + 1)), iF0 + k, iw0 + k]
        Mbig[np.ix_(idx, idx)] += M
    if terminal == "riccati":
        Mbig[n * N:n * (N + 1), n * N:n * (N + 1)] += dm.P
    G = L.T @ Mbig @ L
    return 0.5 * (G + G.T)


#: Sampled models and condensed costs built in this process (see :func:`_sampled`).
_SAMPLED = BoundedCache(16)


def _sampled(design: LQRDesign, period: float, N: int, terminal: str):
    """:func:`discretize` and :func:`_condense`, kept by the design's numbers:
    a comparison builds the same MPC for every run, and these small matrix
    products, through a multithreaded BLAS on a busy machine, took 20 to 70
    ms a build (measured), against about 2 ms for the rest of it."""
    P_ = design.plant
    key = (*(np.asarray(m, dtype=float).tobytes() for m in (P_.A, P_.B, P_.C, P_.D)),
           tuple(sorted(design.weights.items())), tuple(P_.output_labels), float(design.force_weight),
           float(period), int(N), terminal)
    hit = _SAMPLED.get(key)
    if hit is None:
        model = discretize(design, period)
        G = _condense(model, N, terminal)
        G.setflags(write=False)  # shared by every MPC built on these numbers
        hit = _SAMPLED[key] = (model, G)
    return hit


def _check_common(horizon, period, force_max, constraint, terminal):
    N = positive_integer("horizon", horizon, 1)
    refuse_memory(estimate_memory(N), f"an MPC of horizon {N} steps (a dense QP of {N} forces)",
                  "give a shorter horizon (the default is 20 steps)")
    if N > MAX_HORIZON:
        raise BadInput(f"horizon must be at most {MAX_HORIZON} steps (a dense QP solved every period; its set-up "
                       f"grows as the cube of the horizon), got {N}")
    T = positive_number("period", period, "s")
    fmax = positive_number("force_max", force_max, "N")
    if not isinstance(constraint, str) or constraint not in CONSTRAINTS:
        raise BadInput(f"constraint must be one of {', '.join(map(repr, CONSTRAINTS))}, got {constraint!r}"[:300])
    if not isinstance(terminal, str) or terminal not in _TERMINALS:
        raise BadInput(f"terminal must be one of {', '.join(map(repr, _TERMINALS))}, got {terminal!r}"[:300])
    return N, T, fmax


class _MPCBase:
    """State, checks and bounds shared by both MPCs."""

    def __init__(self, design_or_car, horizon, period, force_max, constraint, terminal):
        self.horizon, self.period, self.force_max = _check_common(horizon, period, force_max, constraint,
                                                                  terminal)
        self.constraint, self.terminal = constraint, terminal
        self.design = _design(design_or_car)
        self.model, G = _sampled(self.design, self.period, self.horizon, terminal)
        N, s = self.horizon, FORCE_SCALE
        iF, iqw = slice(4, 4 + N), np.r_[0:4, 4 + N:4 + 2 * N]
        self._G = G
        # objective in kN, normalised so that the largest Hessian diagonal is 1
        H = 2.0 * s * s * G[iF, iF]
        self._obj_scale = 1.0 / float(np.max(np.diag(H)))
        self._H = H * self._obj_scale
        self._Gq = 2.0 * s * self._obj_scale * G[iF, 0:4]
        self._Gw = 2.0 * s * self._obj_scale * G[iF, 4 + N:4 + 2 * N]
        self._Gc = G[np.ix_(iqw, iqw)]
        self._last = None  # previous solution [kN]

    def reset(self) -> None:
        """Forget the previous solution (the next step starts from zero force)."""
        self._last = None

    def _inputs(self, q, v_rel, road_preview):
        q = np.asarray(q, dtype=float)
        if q.shape != (4,) or not np.all(np.isfinite(q)):
            raise BadInput(f"q must be 4 finite numbers (states {', '.join(self.design.state_names)}; "
                             f"m, m/s, m, m/s), got shape {q.shape}")
        v = finite_number("v_rel", v_rel, "m/s")
        N = self.horizon
        if road_preview is None:
            w = np.zeros(N)
        else:
            w = np.asarray(road_preview, dtype=float).reshape(-1)
            if w.shape != (N,) or not np.all(np.isfinite(w)):
                raise BadInput(f"road_preview must be {N} finite road velocities [m/s] (one per horizon "
                                 f"step), got shape {np.shape(road_preview)}")
        return q, v, w

    def bounds(self, v_rel: float) -> tuple[float, float]:
        """Force bounds ``(lower, upper)`` [N] over the horizon at suspension velocity ``v_rel`` [m/s]."""
        f = self.force_max
        if self.constraint == "box":
            return -f, f
        return (0.0, f) if v_rel >= 0 else (-f, 0.0)

    def _on_bound(self, f0: float) -> bool:
        tol = 1e-6 * self.force_max
        return bool(abs(f0) >= self.force_max - tol or (self.constraint == "semi-active" and abs(f0) <= tol))

    def _guess(self, lo, hi):
        """The shifted previous solution clipped to ``[lo, hi]`` [kN] (zeros the first time)."""
        if self._last is None:
            return np.clip(np.zeros(self.horizon), lo, hi)
        x = np.concatenate([self._last[1:], self._last[-1:]])
        return np.clip(x, lo, hi)

    def cost(self, q, forces, road_preview=None) -> float:
        """The horizon cost of a force sequence (the QP's objective, unscaled).

        Parameters
        ----------
        q : array_like, shape (4,)
            Initial relative state [m, m/s, m, m/s].
        forces : array_like, shape (horizon,)
            Forces [N].
        road_preview : array_like, shape (horizon,), optional
            Road velocity [m/s] (default zero).

        Returns
        -------
        float
            ``sum_k [q_k; F_k; w_k]' M [q_k; F_k; w_k] (+ q_N' P q_N)``, the
            sampled continuous cost (unit of the LQR cost times s).
        """
        q, _, w = self._inputs(q, 0.0, road_preview)
        F = np.asarray(forces, dtype=float).reshape(-1)
        if F.shape != (self.horizon,):
            raise BadInput(f"forces must have shape ({self.horizon},), got {np.shape(forces)}")
        v = np.concatenate([q, F, w])
        return float(v @ self._G @ v)


# -- CasADi dense QP ----------------------------------------------------------------

class SemiActiveMPC(_MPCBase):
    """Semi-active MPC as a dense box-constrained QP, built once and solved by a CasADi conic solver.

    Use :func:`mpc` to make one. Decision variables: the forces ``F_0 ..
    F_{N-1}`` in kN. Objective: the horizon cost (module docstring),
    normalised so that the Hessian's largest diagonal entry is 1.

    Attributes
    ----------
    horizon : int
        ``N`` [steps].
    period : float
        ``T`` [s].
    force_max : float
        ``F_max`` [N].
    constraint : str
        ``'semi-active'`` or ``'box'``.
    terminal : str
        ``'riccati'`` (terminal cost ``q_N' P q_N``) or ``'none'``.
    solver : str
        CasADi conic plugin in use.
    design : LQRDesign
        The design whose plant and weights are used.
    model : DiscreteModel
        The sampled plant and cost.
    """

    def __init__(self, design_or_car, horizon=DEFAULT_HORIZON, period=DEFAULT_PERIOD,
                 force_max=DEFAULT_FORCE_MAX, *, constraint="semi-active", terminal="riccati", solver=None,
                 solver_options=None):
        _check_common(horizon, period, force_max, constraint, terminal)
        avail = available_solvers()
        if solver is None:
            if not avail:
                raise MPCError(f"none of the CasADi QP solvers {', '.join(SOLVER_PREFERENCE)} loads in this "
                                   "CasADi installation; install a CasADi build with daqp or qpOASES")
            solver = avail[0]
        elif solver not in SOLVER_PREFERENCE:
            raise BadInput(f"solver must be one of {', '.join(map(repr, SOLVER_PREFERENCE))} (CasADi conic "
                             f"plugins known to solve these QPs), got {solver!r}")
        elif solver not in avail:
            raise BadInput(f"solver {solver!r}: its CasADi plugin does not load here; available: "
                             f"{', '.join(avail) or 'none'}")
        if solver_options is not None and not isinstance(solver_options, dict):
            raise BadInput(f"solver_options must be a dict, got {type(solver_options).__name__}")
        super().__init__(design_or_car, horizon, period, force_max, constraint, terminal)
        self.solver, self.solver_options = solver, solver_options
        opts = {"error_on_fail": False, **SOLVER_OPTIONS.get(solver, {}), **(solver_options or {})}
        N = self.horizon
        H = ca.DM(self._H)
        self._qp = ca.conic("semi_active_mpc_qp", solver, {"h": H.sparsity(), "a": ca.Sparsity(0, N)}, opts)
        # The QP built once: one CasADi function of the numbers that change per step,
        # p = [q (4); w (N) [m/s]; lower, upper bound [kN]; x0 (N) [kN]] -> forces [kN].
        p = ca.MX.sym("p", 4 + N + 2 + N)
        g = ca.mtimes(ca.DM(self._Gq), p[:4]) + ca.mtimes(ca.DM(self._Gw), p[4:4 + N])
        sol = self._qp(h=H, g=g, lbx=ca.repmat(p[4 + N], N, 1), ubx=ca.repmat(p[5 + N], N, 1), x0=p[6 + N:])
        self._fun = ca.Function("semi_active_mpc", [p], [sol["x"]])
        # zero-copy evaluation: the function reads _arg and writes _res in place
        self._arg, self._res = np.zeros(4 + 2 * N + 2), np.zeros(N)
        self._buffer, self._eval = self._fun.buffer()
        self._buffer.set_arg(0, memoryview(self._arg))
        self._buffer.set_res(0, memoryview(self._res))

    def step(self, q, v_rel, road_preview=None):
        """Solve the horizon problem at the measured state and return the first force.

        Parameters
        ----------
        q : array_like, shape (4,)
            Measured relative state ``(z_b - z_w, z_b', z_w - z_r, z_w')``
            [m, m/s, m, m/s].
        v_rel : float
            Measured suspension velocity ``z_b' - z_w'`` [m/s]; its sign sets
            the semi-active bound over the whole horizon.
        road_preview : array_like, shape (horizon,), optional
            Predicted road velocity ``z_r'`` [m/s] at steps ``0 .. N-1``
            (held over each period). Default: zero (no preview).

        Returns
        -------
        force : float
            First move ``F_0`` [N] (positive resists extension).
        info : dict
            ``status`` (the solver's return status), ``success`` (True),
            ``solve_time`` [s] (wall time of the QP evaluation, CasADi call
            included), ``iterations`` (int, or None when the plugin does not
            report them), ``forces`` (ndarray, the planned ``F_0 .. F_{N-1}``
            [N]), ``bound_active`` (bool: ``F_0`` on a bound, ``0`` or ``+-F_max``
            within 1e-6 ``F_max``), ``bounds`` (lower, upper) [N],
            ``kkt_residual`` (projected-gradient optimality residual of the
            normalised QP).

        Raises
        ------
        ValueError
            Bad shapes or non-finite values.
        MPCError
            (a RuntimeError) The QP solver reports a failure, or its answer violates the bounds
            or the optimality conditions; the message gives its status. No
            force is returned then.

        Notes
        -----
        Not thread-safe: each instance owns one evaluation buffer.
        """
        q, v, w = self._inputs(q, v_rel, road_preview)
        lo_n, hi_n = self.bounds(v)
        lo, hi = lo_n / FORCE_SCALE, hi_n / FORCE_SCALE
        N, a = self.horizon, self._arg
        a[:4], a[4:4 + N], a[4 + N], a[5 + N] = q, w, lo, hi
        a[6 + N:] = self._guess(lo, hi)
        t0 = time.perf_counter()
        self._eval()
        st = self._buffer.stats()
        dt = time.perf_counter() - t0
        x = self._res.copy()
        status = st.get("return_status", "unknown")
        ok = bool(st.get("success", False)) and bool(np.all(np.isfinite(x)))
        kkt = math.inf
        if ok:
            # a box QP's optimality: the natural residual x - clip(x - grad) vanishes (in kN of the
            # normalised QP, whose Hessian has unit largest diagonal)
            grad = self._H @ x + self._Gq @ q + self._Gw @ w
            viol = max(lo - x.min(), x.max() - hi, 0.0)
            kkt = float(np.max(np.abs(x - np.clip(x - grad, lo, hi))))
            if viol > 1e-6 * (hi - lo) or kkt > _KKT_TOL:
                ok = False
                status = f"{status} (but bound violation {viol:.3g} kN, KKT residual {kkt:.3g} kN)"
        if not ok:
            self._last = None
            raise MPCError(f"SemiActiveMPC: QP solver {self.solver!r} failed (status {status!r}) at "
                               f"q={q.tolist()}, v_rel={v:g} m/s; no force returned")
        x = np.clip(x, lo, hi)
        self._last = x
        F = x * FORCE_SCALE
        it = st.get("iter_count")
        info = {"status": status, "success": True, "solve_time": dt,
                "iterations": int(it) if it is not None and it >= 0 else None, "forces": F,
                "bound_active": self._on_bound(F[0]), "bounds": (lo_n, hi_n), "kkt_residual": kkt}
        return float(F[0]), info


def mpc(design_or_car, horizon: int = DEFAULT_HORIZON, period: float = DEFAULT_PERIOD,
        force_max: float = DEFAULT_FORCE_MAX, *, constraint: str = "semi-active", terminal: str = "riccati",
        solver: str | None = None, solver_options: dict | None = None) -> SemiActiveMPC:
    """Semi-active MPC of the quarter car as a CasADi dense QP (see :class:`SemiActiveMPC`).

    Parameters
    ----------
    design_or_car : LQRDesign, QuarterCar or str
        An LQR design (its plant, weights and force weight are used), or a car
        or a vehicle preset name (then ``lqr(car)`` with the default weights).
    horizon : int
        Prediction horizon ``N`` [steps], >= 1.
    period : float
        Control (sampling) period ``T`` [s], > 0.
    force_max : float
        Largest force magnitude ``F_max`` [N], > 0.
    constraint : {'semi-active', 'box'}
        Dissipative forces of at most ``F_max`` (sign of the measured
        suspension velocity, applied over the whole horizon), or ``|F| <=
        F_max``.
    terminal : {'riccati', 'none'}
        Terminal cost ``q_N' P q_N`` from the discrete Riccati equation (the
        unconstrained first move then equals the infinite-horizon discrete
        LQR), or none (a finite-horizon LQR).
    solver : str, optional
        CasADi conic plugin, one of :data:`SOLVER_PREFERENCE`. Default: the
        first of them that loads (:func:`available_solvers`).
    solver_options : dict, optional
        Extra options for ``casadi.conic`` (merged over the defaults).

    Returns
    -------
    SemiActiveMPC

    Raises
    ------
    ValueError
        ``horizon``, ``period``, ``force_max``, ``constraint``, ``terminal``
        or ``solver`` invalid (the message names it).
    TypeError
        ``design_or_car`` neither an LQRDesign nor a QuarterCar.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> from mrsuspension.control.mpc import mpc
    >>> ctrl = mpc(ms.load_vehicle("thesis"))
    >>> force, info = ctrl.step([0.01, 0.1, 0.0, 0.0], v_rel=0.1)
    >>> 0.0 <= force <= 1600.0
    True
    """
    return SemiActiveMPC(design_or_car, horizon, period, force_max, constraint=constraint, terminal=terminal,
                         solver=solver, solver_options=solver_options)


# -- python-control baseline -----------------------------------------------------------

class ControlMPC(_MPCBase):
    """The same MPC with ``control.optimal`` (scipy SLSQP): the baseline.

    Use :func:`mpc_control` to make one. The discrete model has inputs
    ``(F [kN], w [m/s])``; the road velocity is an input fixed by its bounds
    (``lb = ub``, the preview or zero), which scipy removes from the problem.
    The ``OptimalControlProblem`` is built once over ``N + 1`` time points
    (python-control's discrete convention: stage costs at ``0 .. N-1``,
    terminal cost at ``N``; the input at ``N`` acts on nothing); each
    :meth:`step` updates the bounds and calls ``compute_trajectory`` once
    with the shifted previous solution as ``initial_guess``. The objective is
    the same normalised one as :class:`SemiActiveMPC`'s.

    Attributes
    ----------
    problem : control.optimal.OptimalControlProblem
    """

    def __init__(self, design_or_car, horizon=DEFAULT_HORIZON, period=DEFAULT_PERIOD,
                 force_max=DEFAULT_FORCE_MAX, *, constraint="semi-active", terminal="riccati",
                 minimize_options=None):
        _check_common(horizon, period, force_max, constraint, terminal)
        if minimize_options is not None and not isinstance(minimize_options, dict):
            raise BadInput(f"minimize_options must be a dict, got {type(minimize_options).__name__}")
        super().__init__(design_or_car, horizon, period, force_max, constraint, terminal)
        dm, N, T = self.model, self.horizon, self.period
        scale = np.diag([1.0, 1.0, 1.0, 1.0, FORCE_SCALE, 1.0])
        Ms = self._obj_scale * (scale @ dm.M @ scale)
        Ps = self._obj_scale * dm.P
        B = dm.B @ np.diag([FORCE_SCALE, 1.0])
        sys = control.ss(dm.A, B, np.eye(4), np.zeros((4, 2)), dt=T, inputs=["force_kN", "road_velocity"],
                         states=list(self.design.state_names), name="quarter_car_zoh")

        def stage(x, u):
            z = np.concatenate([x, u])
            return z @ Ms @ z

        if terminal == "riccati":
            def terminal_cost(x, u):
                return x @ Ps @ x
        else:
            terminal_cost = None
        self._timepts = np.arange(N + 1) * T
        self.problem = control.optimal.OptimalControlProblem(
            sys, self._timepts, stage, terminal_cost=terminal_cost, trajectory_method="shooting",
            minimize_method="SLSQP", minimize_options=dict(minimize_options or {}),
            minimize_kwargs={"bounds": scipy.optimize.Bounds(np.zeros(2 * (N + 1)),
                                                                            np.zeros(2 * (N + 1)))})

    def step(self, q, v_rel, road_preview=None):
        """Solve the horizon problem with python-control and return the first force.

        Same arguments, return values and errors as
        :meth:`SemiActiveMPC.step`; ``info['status']`` is scipy's message,
        ``info['iterations']`` SLSQP's iteration count.
        """
        q, v, w = self._inputs(q, v_rel, road_preview)
        N = self.horizon
        lo_n, hi_n = self.bounds(v)
        lo, hi = lo_n / FORCE_SCALE, hi_n / FORCE_SCALE
        guess_f = self._guess(lo, hi)
        wfull = np.concatenate([w, [0.0]])
        # the problem is built once; only its variable bounds (numbers) change per step
        lb = np.concatenate([np.full(N + 1, lo), wfull])
        ub = np.concatenate([np.full(N + 1, hi), wfull])
        self.problem.minimize_kwargs["bounds"] = scipy.optimize.Bounds(lb, ub)
        guess = np.vstack([np.concatenate([guess_f, guess_f[-1:]]), wfull])
        t0 = time.perf_counter()
        res = self.problem.compute_trajectory(q, initial_guess=guess, print_summary=False, return_states=False)
        dt = time.perf_counter() - t0
        u = np.asarray(res.inputs, dtype=float).reshape(2, N + 1)[0, :N]
        if not res.success or not np.all(np.isfinite(u)):
            self._last = None
            raise MPCError(f"ControlMPC: SLSQP failed (status {getattr(res, 'status', None)!r}: "
                               f"{getattr(res, 'message', '')}) at q={q}, v_rel={v:g} m/s")
        u = np.clip(u, lo, hi)
        self._last = u
        F = u * FORCE_SCALE
        info = {"status": str(getattr(res, "message", "")), "success": True, "solve_time": dt,
                "iterations": int(res.nit) if getattr(res, "nit", None) is not None else None, "forces": F,
                "bound_active": self._on_bound(F[0]), "bounds": (lo_n, hi_n)}
        return float(F[0]), info


def mpc_control(design_or_car, horizon: int = DEFAULT_HORIZON, period: float = DEFAULT_PERIOD,
                force_max: float = DEFAULT_FORCE_MAX, *, constraint: str = "semi-active",
                terminal: str = "riccati", minimize_options: dict | None = None) -> ControlMPC:
    """The python-control baseline of :func:`mpc` (see :class:`ControlMPC`).

    Parameters
    ----------
    design_or_car, horizon, period, force_max, constraint, terminal
        As for :func:`mpc`.
    minimize_options : dict, optional
        Options of scipy's SLSQP (``ftol``, ``maxiter``, ...).

    Returns
    -------
    ControlMPC

    Raises
    ------
    ValueError, TypeError
        As for :func:`mpc`.
    """
    return ControlMPC(design_or_car, horizon, period, force_max, constraint=constraint, terminal=terminal,
                      minimize_options=minimize_options)



def mpc_law(controller: SemiActiveMPC, *, preview: bool = False):
    """The CasADi MPC as a system controller of the closed loop.

    ``F_d`` is the MPC's first move for the measured deviations from rest
    ``q = (suspension_deflection, body_velocity, tyre_deflection,
    wheel_velocity)`` and the measured suspension velocity (which sets the
    semi-active bound). With ``preview=True`` the loop hands it the road
    velocity at this sample and the next ``horizon - 1`` (an ideal preview
    sensor), as :meth:`SemiActiveMPC.step`'s ``road_preview``; without, the
    road ahead is taken as flat (zero velocity). The QP solve is a node of
    the loop's graph, and the law's memory is the last plan (the forces of
    the horizon [kN]). The closed loop's period must be the MPC's. The tyre
    deflection is read from the model (as for LQR).

    Where a C compiler is available (:func:`~mrsuspension.simulation.native.native_available`)
    the node is the QP solved in C by a primal active-set method
    (:func:`box_qp_source`, the solver of the exported controller, started
    from the unconstrained minimiser), so the loop's blocks compile whole to
    machine code. Elsewhere it is the MPC's own conic solver (daqp), warm
    started from the last plan shifted and clipped into the new bounds (as
    :meth:`SemiActiveMPC.step` is), in CasADi's interpreter. The QP is
    strictly convex, so both find its one solution: the C's to rounding
    (optimality residual below 1e-15 kN), daqp's to its tolerance (measured:
    up to 5e-7 kN, 0.5 mN of the first force, on the thesis car).

    Returns
    -------
    SystemLaw
        Named ``'mpc'``; compose it with a damper controller
        (``controller(mpc_law(m), sfm())``).
    """
    from .laws import SystemLaw
    if not isinstance(controller, SemiActiveMPC):
        raise BadType(f"mpc_law takes the CasADi MPC of mpc(...), got {type(controller).__name__}")
    N = controller.horizon
    order = RELATIVE_STATES
    f_max = controller.force_max / FORCE_SCALE
    node = _qp_node(controller)
    sym = ca.MX if node is None else ca.SX
    Gq, Gw = ca.DM(controller._Gq), ca.DM(controller._Gw)

    def law(m, p, ctx, s):
        if abs(ctx.period - controller.period) > 1e-12 * controller.period:
            raise BadInput(f"the MPC was built for a period of {controller.period:g} s, the loop runs at "
                             f"{ctx.period:g} s: build it with mpc(..., period={ctx.period:g})")
        q = ca.vertcat(*[m[n] - ctx.rest.get(n, 0.0) for n in order])
        v = m["suspension_velocity"]
        if controller.constraint == "box":
            lo, hi = -f_max, f_max
        else:
            lo, hi = ca.if_else(v >= 0, 0, -f_max), ca.if_else(v >= 0, f_max, 0)
        w = ctx.preview if preview else sym.zeros(N)
        if node is None:
            guess = ca.fmin(ca.fmax(ca.vertcat(s[1:], s[N - 1]), lo), hi)
            x = controller._fun(ca.vertcat(q, w, lo, hi, guess))
        else:
            g = ca.mtimes(Gq, q) + (ca.mtimes(Gw, w) if preview else 0)
            x = node(g, ca.vertcat(lo, hi))
        return x[0] * FORCE_SCALE, x
    return SystemLaw("mpc-preview" if preview else "mpc", (), (*order, "suspension_velocity"), law, n_state=N,
                     init=lambda m, p, ctx: sym.zeros(N), symbolic="MX" if node is None else "SX",
                     preview=N if preview else 0,
                     description=f"semi-active MPC, horizon {N}" + (", road preview" if preview else ""),
                     source=controller)


def box_qp_source(H: np.ndarray | None = None, horizon: int | None = None) -> str:
    """C of the dense box QP ``min 0.5 x' H x + g' x, lo <= x <= hi``, as the
    body of a CasADi ``Function.jit`` with inputs ``g`` (N) and ``b``
    (``lo, hi``) and output ``x`` (N); with ``H`` not given, of the QP of
    any ``H``, an input ``h`` (N x N, before ``g``) factored at each call
    (the tuner's QP, whose Hessian moves with the MPC's weights; a non
    positive pivot of that factor gives NaN).

    First the unconstrained minimiser ``-H^-1 g`` (by the constant Cholesky
    factor of ``H``): where it lies in the box it is the answer (about half
    the samples of ``mpc+sfm`` on ISO C: 52 % over 5 s of the default
    setting). Otherwise a primal active-set method, the one of the exported
    MPC (:mod:`~mrsuspension.control.export`), starts from it clipped into
    the box, the clipped variables its working set (36 % of the samples then
    take one iteration, 9.5 % two, 2.2 % more, at most 7; from the last plan
    shifted instead, as the export starts, 3.9 iterations a sample on
    average against 0.6: after the suspension velocity changes sign that
    plan puts every force on the bound 0, freed one per iteration). Each iteration holds
    the working set's variables on their bounds and minimises over the
    others by a Cholesky solve of the free block; a step that leaves the box
    stops at the first bound it meets, which joins the set; otherwise the held
    variable whose gradient points furthest into the box is freed, and when
    none does, ``x`` is the minimiser. ``H`` must be positive definite, so the
    minimiser is unique. Where the method does not finish in ``4 N + 20``
    iterations (or a pivot is not positive) every ``x`` is NaN: the loop
    hands that period to its adaptive integration, which stops with a
    :class:`~mrsuspension.SimulationError` at it (not seen: at most 7
    iterations were measured).

    Parameters
    ----------
    H : ndarray, shape (N, N), optional
        The Hessian (symmetric positive definite; the MPC's is normalised so
        that its largest diagonal is 1).
    horizon : int, optional
        ``N``, where ``H`` is not given.

    Returns
    -------
    str
    """
    if H is None:
        N = positive_integer("horizon", horizon, 1)
        H_decl = ""
    else:
        H = np.asarray(H, dtype=float)
        N = H.shape[0]
        L = np.linalg.cholesky(H)

        def table(a):
            return ", ".join(repr(float(v)) for v in a.reshape(-1))
        H_decl = f"""  static const casadi_real H[{N * N}] = {{{table(H)}}};
  static const casadi_real LH[{N * N}] = {{{table(L)}}};
"""
    # every loop bound a literal: the compiler unrolls and vectorises the short ones
    text = f"""{{
{H_decl}  casadi_real L[{N * N}], y[{N}], r[{N}], lo = b[0], hi = b[1];
  int held[{N}], f[{N}], it, a, c, k, nf, done = 0;
  /* the unconstrained minimiser -H^-1 g by the constant factor: where it
     is inside the box, it is the answer */
  for (a = 0; a < {N}; ++a) {{
    casadi_real sum = -g[a];
    for (k = 0; k < a; ++k) sum -= LH[a * {N} + k] * y[k];
    y[a] = sum / LH[a * {N} + a];
  }}
  for (a = {N} - 1; a >= 0; --a) {{
    casadi_real sum = y[a];
    for (k = a + 1; k < {N}; ++k) sum -= LH[k * {N} + a] * y[k];
    y[a] = sum / LH[a * {N} + a];
    if (y[a] < lo || y[a] > hi) done = -1;
  }}
  if (!done) {{ for (k = 0; k < {N}; ++k) x[k] = y[k]; done = 1; }}
  else done = 0;
  if (!done) for (k = 0; k < {N}; ++k) {{
    x[k] = y[k];
    if (x[k] <= lo) {{ x[k] = lo; held[k] = -1; }}
    else if (x[k] >= hi) {{ x[k] = hi; held[k] = 1; }}
    else held[k] = 0;
  }}
  for (it = 1; it <= {4 * N + 20} && !done; ++it) {{
    casadi_real alpha = 1.0, worst = 1e-12;
    int block = -1, side = 0, freed = -1, pivot = 1;
    nf = 0;
    for (k = 0; k < {N}; ++k) if (!held[k]) f[nf++] = k;
    for (a = 0; a < nf; ++a) {{
      r[a] = -g[f[a]];
      for (k = 0; k < {N}; ++k) if (held[k]) r[a] -= H[f[a] * {N} + k] * x[k];
    }}
    if (nf == {N}) for (k = 0; k < {N * N}; ++k) L[k] = LH[k];
    else for (a = 0; a < nf && pivot; ++a) {{
      for (c = 0; c <= a; ++c) {{
        casadi_real sum = H[f[a] * {N} + f[c]];
        for (k = 0; k < c; ++k) sum -= L[a * {N} + k] * L[c * {N} + k];
        if (a == c) {{
          if (!(sum > 0.0)) {{ pivot = 0; break; }}
          L[a * {N} + a] = sqrt(sum);
        }} else {{
          L[a * {N} + c] = sum / L[c * {N} + c];
        }}
      }}
    }}
    if (!pivot) break;
    for (a = 0; a < nf; ++a) {{
      casadi_real sum = r[a];
      for (k = 0; k < a; ++k) sum -= L[a * {N} + k] * y[k];
      y[a] = sum / L[a * {N} + a];
    }}
    for (a = nf - 1; a >= 0; --a) {{
      casadi_real sum = y[a];
      for (k = a + 1; k < nf; ++k) sum -= L[k * {N} + a] * y[k];
      y[a] = sum / L[a * {N} + a];
    }}
    for (a = 0; a < nf; ++a) {{
      casadi_real d = y[a] - x[f[a]], t;
      if (y[a] < lo && d < 0.0) {{
        t = (lo - x[f[a]]) / d;
        if (t < alpha) {{ alpha = t; block = a; side = -1; }}
      }} else if (y[a] > hi && d > 0.0) {{
        t = (hi - x[f[a]]) / d;
        if (t < alpha) {{ alpha = t; block = a; side = 1; }}
      }}
    }}
    if (block >= 0) {{
      for (a = 0; a < nf; ++a) x[f[a]] += alpha * (y[a] - x[f[a]]);
      x[f[block]] = side < 0 ? lo : hi;
      held[f[block]] = side;
      continue;
    }}
    for (a = 0; a < nf; ++a) x[f[a]] = y[a];
    for (k = 0; k < {N}; ++k) {{
      casadi_real grad, wrong;
      if (!held[k]) continue;
      grad = g[k];
      for (c = 0; c < {N}; ++c) grad += H[k * {N} + c] * x[c];
      wrong = held[k] < 0 ? -grad : grad;
      if (wrong > worst) {{ worst = wrong; freed = k; }}
    }}
    if (freed < 0) done = 1;
    else held[freed] = 0;
  }}
  if (!done) for (k = 0; k < {N}; ++k) x[k] = NAN;
}}
"""
    if H is None:
        # the factor of the fixed QP's constant H, computed from the input
        # (symmetric: its row-major and column-major layouts agree); a pivot
        # that is not positive is taken as 1, so the method runs on numbers,
        # and its answer is NaN
        factor = f"""
  const casadi_real *H = h;
  casadi_real LH[{N * N}];
  int bad = 0;
  for (a = 0; a < {N}; ++a) for (c = 0; c <= a; ++c) {{
    casadi_real sum = H[a * {N} + c];
    for (k = 0; k < c; ++k) sum -= LH[a * {N} + k] * LH[c * {N} + k];
    if (a == c) {{
      if (!(sum > 0.0)) {{ bad = 1; sum = 1.0; }}
      LH[a * {N} + a] = sqrt(sum);
    }} else {{
      LH[a * {N} + c] = sum / LH[c * {N} + c];
    }}
  }}
  for (a = 0; a < {N}; ++a) for (c = a + 1; c < {N}; ++c) LH[a * {N} + c] = 0.0;"""
        first = f"  int held[{N}], f[{N}], it, a, c, k, nf, done = 0;"
        text = text.replace(first, first + factor, 1)
        text = text.replace(f"  if (!done) for (k = 0; k < {N}; ++k) x[k] = NAN;",
                            f"  if (!done || bad) for (k = 0; k < {N}; ++k) x[k] = NAN;", 1)
    return text


def box_qp_linearization_source(weights: "MPCWeights") -> str:
    """C of the MPC's QP as a function of its parameters ``theta``
    (:class:`MPCWeights`) and the state ``q``, with its derivative: the
    body of a ``Function.jit`` with inputs ``th`` (13), ``q`` (4), ``b``
    (``lo, hi``) and outputs ``x`` (N) and ``J`` (``N x 17``, ``dx/dq`` then
    ``dx/dtheta``).

    ``H(theta)`` and ``g = G_q(theta) q`` from the linear maps of
    :class:`MPCWeights`, ``x`` by the active-set method of
    :func:`box_qp_source` on that ``H``; then, with the active set held
    (the forces on a bound), the free forces ``f`` satisfy ``H_ff x_f +
    H_fb x_b + g_f = 0``, so ``dx_f = -H_ff^-1 (dH x + dg)_f`` and ``dx_b =
    0``: one Cholesky factor of ``H_ff`` and 17 solves. The formula is
    :func:`held_solve`'s derivative, here in loops of C (the same
    expressions written out, differentiated for each of a tuner's
    directions, took minutes to compile)."""
    N = weights.horizon
    nt = weights._Hb.shape[1]

    def table(a):
        return ", ".join(repr(float(v)) for v in np.asarray(a).reshape(-1))
    inner = box_qp_source(horizon=N)
    return f"""{{
  static const casadi_real H0[{N * N}] = {{{table(weights._H0)}}};
  static const casadi_real Hb[{N * N * nt}] = {{{table(weights._Hb.T)}}};
  static const casadi_real G0[{N * 4}] = {{{table(weights._Gq0)}}};
  static const casadi_real Gb[{N * 4 * nt}] = {{{table(weights._Gqb.T)}}};
  casadi_real hbuf[{N * N}], gbuf[{N}], Gq[{N * 4}], Lf[{N * N}], r[{N}], lo = b[0], hi = b[1];
  const casadi_real *h = hbuf, *g = gbuf;
  int fr[{N}], nf = 0, i, j, c, k, bad = 0;
  for (i = 0; i < {N * N}; ++i) {{
    casadi_real v = H0[i];
    for (c = 0; c < {nt}; ++c) v += th[c] * Hb[c * {N * N} + i];
    hbuf[i] = v;
  }}
  for (i = 0; i < {N * 4}; ++i) {{
    casadi_real v = G0[i];
    for (c = 0; c < {nt}; ++c) v += th[c] * Gb[c * {N * 4} + i];
    Gq[i] = v;
  }}
  for (i = 0; i < {N}; ++i) gbuf[i] = Gq[i * 4] * q[0] + Gq[i * 4 + 1] * q[1] + Gq[i * 4 + 2] * q[2] + Gq[i * 4 + 3] * q[3];
  /* the QP's solution on this H */
{inner}
  /* its derivative on the active set it ends with */
  for (k = 0; k < {N}; ++k) {{
    if (!(x[k] == x[k])) bad = 1;
    if (x[k] > lo && x[k] < hi) fr[nf++] = k;
  }}
  for (i = 0; i < nf && !bad; ++i) for (j = 0; j <= i; ++j) {{
    casadi_real sum = hbuf[fr[i] * {N} + fr[j]];
    for (k = 0; k < j; ++k) sum -= Lf[i * {N} + k] * Lf[j * {N} + k];
    if (i == j) {{
      if (!(sum > 0.0)) {{ bad = 1; break; }}
      Lf[i * {N} + i] = sqrt(sum);
    }} else {{
      Lf[i * {N} + j] = sum / Lf[j * {N} + j];
    }}
  }}
  for (k = 0; k < {N * (4 + nt)}; ++k) J[k] = bad ? NAN : 0.0;
  for (c = 0; c < {4 + nt} && !bad; ++c) {{
    /* (dH x + dg)_f for a unit step of q_c or of theta_(c - 4) */
    for (i = 0; i < nf; ++i) {{
      int row = fr[i];
      casadi_real v;
      if (c < 4) v = Gq[row * 4 + c];
      else {{
        const casadi_real *Hc = Hb + (c - 4) * {N * N}, *Gc = Gb + (c - 4) * {N * 4};
        v = Gc[row * 4] * q[0] + Gc[row * 4 + 1] * q[1] + Gc[row * 4 + 2] * q[2] + Gc[row * 4 + 3] * q[3];
        for (k = 0; k < {N}; ++k) v += Hc[row * {N} + k] * x[k];
      }}
      r[i] = -v;
    }}
    for (i = 0; i < nf; ++i) {{
      casadi_real sum = r[i];
      for (k = 0; k < i; ++k) sum -= Lf[i * {N} + k] * r[k];
      r[i] = sum / Lf[i * {N} + i];
    }}
    for (i = nf - 1; i >= 0; --i) {{
      casadi_real sum = r[i];
      for (k = i + 1; k < nf; ++k) sum -= Lf[k * {N} + i] * r[k];
      r[i] = sum / Lf[i * {N} + i];
    }}
    for (i = 0; i < nf; ++i) J[c * {N} + fr[i]] = r[i];
  }}
}}
"""


#: The QP nodes built in this process, by their Hessian's bytes: one compile each.
_QP_NODES = BoundedCache(32)


def _qp_node(controller: SemiActiveMPC):
    """The controller's QP as a C node (:func:`box_qp_source`) a compiled
    graph embeds, or ``None`` where no C compiler is available (or building
    it failed: then the conic solver's node, with a warning)."""
    if not native_available():
        return None
    H = np.ascontiguousarray(controller._H, dtype=float)
    hit = _QP_NODES.get(H.tobytes())  # the C is a function of H alone (writing it takes 13 ms)
    if hit is not None:
        return hit or None
    N, dense = controller.horizon, ca.Sparsity.dense
    node = _compiled_qp(box_qp_source(H), "mpc_box_qp_", {"g": dense(N, 1), "b": dense(2, 1)}, {"x": dense(N, 1)},
                        controller.solver)
    _QP_NODES[H.tobytes()] = node
    return node or None


def _compiled_qp(body: str, prefix: str, ins: dict, outs: dict, solver: str):
    """The C of :func:`box_qp_source` as a CasADi node, its inputs and
    outputs ``{name: sparsity}`` (``False`` where compiling it failed, with a
    warning)."""
    # the name carries the C's hash: graphs are cached by their serialisation,
    # which names the node but does not hold its C
    name = prefix + hashlib.sha256(body.encode()).hexdigest()[:16]
    cc = shlex.split(os.environ.get("CC", "cc"))
    # compiled here as well, so that a graph evaluated outside machine code
    # (the adaptive integration) can run it; in a private folder (0700),
    # removed once the library is loaded (a worker process ends without
    # running exit handlers, so none is left to clean up after it)
    with tempfile.TemporaryDirectory(prefix="mrsuspension-qp-") as folder:
        opts = {"compiler": "shell", "enable_fd": False, "jit_name": name, "jit_cleanup": False,
                "jit_options": {"compiler": shlex.join(cc), "linker": shlex.join(cc), "flags": ["-O2"],
                                "directory": folder + os.sep, "cleanup": False}}
        try:
            return ca.Function.jit(name, body, list(ins), list(outs), list(ins.values()), list(outs.values()), opts)
        except RuntimeError as exc:
            warnings.warn(f"compiling the MPC's QP solver failed ({str(exc)[-300:]}); the loop runs the conic "
                          f"solver {solver!r} instead (slower, the same forces to its tolerance)",
                          RuntimeWarning, stacklevel=4)
            return False


class _ControlMPCStep:
    """python-control's MPC step as a CasADi callback: ``(q, v_rel) -> F``.

    A Python call per sample, so a loop with it runs at the speed of
    ``compute_trajectory`` (tens of milliseconds per step): it is the
    baseline, not a controller to sweep with. Its warm start is the
    ControlMPC's own (the previous solution, shifted).
    """

    def __init__(self, controller: "ControlMPC"):
        import casadi as ca

        class Step(ca.Callback):
            def __init__(self, mpc):
                ca.Callback.__init__(self)
                self.mpc = mpc
                self.construct("control_mpc_step", {"enable_fd": False})

            def get_n_in(self):
                return 2

            def get_n_out(self):
                return 1

            def get_sparsity_in(self, i):
                return ca.Sparsity.dense(4, 1) if i == 0 else ca.Sparsity.dense(1, 1)

            def get_sparsity_out(self, i):
                return ca.Sparsity.dense(1, 1)

            def eval(self, arg):
                q = np.asarray(arg[0], dtype=float).ravel()
                force, _ = self.mpc.step(q, float(arg[1]))
                return [force]

        self.function = Step(controller)


def mpc_control_law(controller: "ControlMPC"):
    """python-control's MPC (:func:`mpc_control`) as a system controller of the closed loop.

    The same measurements and deviations from rest as :func:`mpc_law`; each
    sample calls :meth:`ControlMPC.step` once (through a CasADi callback),
    so the loop runs at python-control's speed. For comparing the two MPCs
    in the loop on short runs.

    Returns
    -------
    SystemLaw
        Named ``'mpc-control'``.
    """
    import casadi as ca

    from .laws import SystemLaw
    if not isinstance(controller, ControlMPC):
        raise BadType(f"mpc_control_law takes the python-control MPC of mpc_control(...), "
                        f"got {type(controller).__name__}")
    controller.reset()
    step = _ControlMPCStep(controller)
    order = RELATIVE_STATES

    def law(m, p, ctx):
        # the closure holds the callback: CasADi keeps only a reference to it
        if abs(ctx.period - controller.period) > 1e-12 * controller.period:
            raise BadInput(f"the MPC was built for a period of {controller.period:g} s, the loop runs at "
                             f"{ctx.period:g} s: build it with mpc_control(..., period={ctx.period:g})")
        q = ca.vertcat(*[m[n] - ctx.rest.get(n, 0.0) for n in order])
        return step.function(q, m["suspension_velocity"])
    return SystemLaw("mpc-control", (), (*order, "suspension_velocity"), law, symbolic="MX",
                     description=f"python-control MPC (control.optimal), horizon {controller.horizon}")


# -- the weights as parameters: a tuner's MPC --------------------------------------------

def reweighted(controller: SemiActiveMPC, weights) -> SemiActiveMPC:
    """The same MPC (plant, horizon, period, bounds, terminal cost, solver)
    at other output weights of its LQR design's cost.

    Parameters
    ----------
    controller : SemiActiveMPC
    weights : dict
        ``{output: weight}`` for outputs of its design (``body_acceleration``
        [s^4/m^2], ``suspension_deflection``, ``tyre_deflection`` [1/m^2]);
        the others keep the design's, and so does the force weight.

    Returns
    -------
    SemiActiveMPC
    """
    if not isinstance(controller, SemiActiveMPC):
        raise BadType(f"reweighted takes the CasADi MPC of mpc(...), got {type(controller).__name__}")
    design = controller.design
    w = dict(design.weights)
    for k, v in dict(weights).items():
        if k not in w:
            raise BadInput(f"weights: {k!r} is not an output of the MPC's cost; it has {', '.join(w)}")
        w[k] = positive_number(f"weights[{k!r}]", v, "its unit")
    P_ = design.plant
    A, B, C, D = (np.asarray(m, dtype=float) for m in (P_.A, P_.B, P_.C, P_.D))
    b_f, d_f = B[:, :1], D[:, :1]
    W = np.diag([w[n] for n in P_.output_labels])
    K, _, poles = control.lqr(A, b_f, C.T @ W @ C, d_f.T @ W @ d_f + design.force_weight, C.T @ W @ d_f)
    K, poles = np.array(K, dtype=float).reshape(1, 4), np.array(poles)
    K.setflags(write=False)
    poles.setflags(write=False)
    new = LQRDesign(K=K, state_names=design.state_names, plant=P_, poles=poles, weights=w,
                    force_weight=design.force_weight)
    return SemiActiveMPC(new, controller.horizon, controller.period, controller.force_max,
                         constraint=controller.constraint, terminal=controller.terminal, solver=controller.solver,
                         solver_options=controller.solver_options)


def _sampled_cost(A, B, Mc, T):
    """The stage cost ``M`` of :func:`discretize` for the continuous cost
    matrix ``Mc`` (Van Loan), linear in ``Mc``."""
    n, m = A.shape[0], B.shape[1]
    k = n + m
    Abar = np.zeros((k, k))
    Abar[:n, :n], Abar[:n, n:] = A, B
    big = np.zeros((2 * k, 2 * k))
    big[:k, :k], big[:k, k:], big[k:, k:] = -Abar.T, Mc, Abar
    E = scipy.linalg.expm(big * T)
    Md = E[k:, k:].T @ E[:k, k:]
    return 0.5 * (Md + Md.T)


#: The terminal cost's entries a tuner's MPC law takes as parameters, ``(a, b)`` with ``a <= b``.
_P_ENTRIES = tuple((a, b) for a in range(4) for b in range(a, 4))


class MPCWeights:
    """An MPC's QP as a function of its output weights, with exact
    derivatives: what :func:`~mrsuspension.control.tuning.tune` needs to move them.

    The sampled stage cost is linear in the weights (Van Loan's integral is
    linear in the continuous cost), the condensed QP's ``H``, ``G_q``,
    ``G_w`` linear in the stage cost and the terminal cost ``P``, so the QP
    is ``H = H_0 + sum_j theta_j H_j`` (the same for ``G_q``) in ``theta =
    (w_1, w_2, w_3, P_ab for a <= b)``: the three weights and the ten
    entries of ``P``, the discrete Riccati solution, which depends on the
    weights nonlinearly (:meth:`terminal`, with its derivative by implicit
    differentiation). The normalisation is the built MPC's (a constant:
    the QP's solution does not depend on it).

    :meth:`law` is the MPC's law on ``theta``. Its QP's solution ``x`` has
    the derivative of the optimality conditions with the active set held
    (``D`` the free forces' 0/1 diagonal, ``x_b`` the bounds of the others):
    ``(D H D + I - D) x = -D (g + H (I - D) x_b) + (I - D) x_b``
    (:func:`held_solve`), exact wherever the active set does not change
    (almost everywhere: ``x`` is continuous and piecewise smooth in ``theta``
    and ``q``). Solution and derivative come from :meth:`linearization`
    (the C of :func:`box_qp_linearization_source`), handed to the law
    through its ``preview`` input, so that the law's derivative never
    differentiates the solver.

    Measured (passenger car, default MPC, 1 s of ISO C at 20 m/s, two cores
    at a load of about 1.5): the C node's derivative equals the formula's
    written out to 1e-15 relative, and its forces daqp's to 7e-10 N; the
    loop's gradient by the weights equals central differences to 2e-8 to
    2e-6 relative (``mpc+ideal``, log-steps 1e-4 and 1e-5); the tuning
    loop with two weights (twelve directions: the weights and ``P``'s
    entries) costs 72 us per period against the plain loop's 3.7 us, and
    its library compiles once in 20 s (the same expressions written out in
    CasADi's SX, differentiated per direction, took 394 s).
    """

    def __init__(self, controller: SemiActiveMPC):
        if not isinstance(controller, SemiActiveMPC):
            raise BadType(f"MPCWeights takes the CasADi MPC of mpc(...), got {type(controller).__name__}")
        if controller.terminal != "riccati":
            raise BadInput("tuning the MPC's weights needs its Riccati terminal cost (terminal='riccati')")
        self.controller = c = controller
        design, dm, N = c.design, c.model, c.horizon
        self.outputs = tuple(design.plant.output_labels)
        self.weights0 = {o: float(design.weights[o]) for o in self.outputs}
        self.force_weight = float(design.force_weight)
        P_ = design.plant
        A, B, C, D = (np.asarray(m, dtype=float) for m in (P_.A, P_.B, P_.C, P_.D))
        CD = np.hstack([C, D])
        T = c.period
        parts = []
        for i in range(len(self.outputs)):
            parts.append(_sampled_cost(A, B, np.outer(CD[i], CD[i]), T))
        Mr = np.zeros((6, 6))
        Mr[4, 4] = 1.0
        self._M_parts, self._M_force = parts, _sampled_cost(A, B, Mr, T) * self.force_weight
        self.A, self.bF = dm.A, dm.B[:, :1]
        s, scale = FORCE_SCALE, c._obj_scale
        iF = slice(4, 4 + N)

        def qp(M, P):
            G = _condense(_Parts(dm.A, dm.B, M, P), N, "riccati")
            return 2.0 * s * s * scale * G[iF, iF], 2.0 * s * scale * G[iF, 0:4]
        zero4 = np.zeros((4, 4))
        H0, Gq0 = qp(self._M_force, zero4)
        Hs, Gqs = [], []
        for M in parts:
            H, Gq = qp(M, zero4)
            Hs.append(H)
            Gqs.append(Gq)
        for a, b in _P_ENTRIES:
            E = np.zeros((4, 4))
            E[a, b] = E[b, a] = 1.0
            H, Gq = qp(np.zeros((6, 6)), E)
            Hs.append(H)
            Gqs.append(Gq)
        # H and G_q as linear maps of theta: columns of the flattened parts
        self._H0, self._Hb = H0.reshape(-1), np.stack([h.reshape(-1) for h in Hs], axis=1)
        self._Gq0, self._Gqb = Gq0.reshape(-1), np.stack([g.reshape(-1) for g in Gqs], axis=1)
        self.horizon = N
        self.names = tuple(f"w_{o}" for o in self.outputs) + tuple(f"_mpc_P{a}{b}" for a, b in _P_ENTRIES)
        self._node = None

    def stage_cost(self, weights) -> np.ndarray:
        """The sampled stage cost ``M`` at the weights (``{output: weight}``, the others at the design's)."""
        w = dict(self.weights0, **dict(weights))
        return self._M_force + sum(w[o] * M for o, M in zip(self.outputs, self._M_parts))

    def terminal(self, weights) -> tuple[np.ndarray, np.ndarray]:
        """``(P, dP)``: the discrete Riccati solution of the stage cost at the
        weights, and its derivative by the log of each output's weight,
        ``(3, 4, 4)`` in :attr:`outputs` order.

        With ``K = (R + b'Pb)^-1 (b'PA + S')`` and ``A_c = A - b K``, the
        Riccati equation's derivative is the Stein equation ``dP = A_c' dP
        A_c + dQ - dS K - K' dS' + K' dR K``, ``(dQ, dS, dR)`` the blocks of
        ``w_i M_i``."""
        w = dict(self.weights0, **dict(weights))
        M = self.stage_cost(w)
        A, b = self.A, self.bF
        Q, S, R = M[:4, :4], M[:4, 4:5], M[4:5, 4:5]
        P = scipy.linalg.solve_discrete_are(A, b, Q, R, s=S)
        P = 0.5 * (P + P.T)
        K = np.linalg.solve(R + b.T @ P @ b, b.T @ P @ A + S.T)
        Ac = A - b @ K
        dP = np.empty((len(self.outputs), 4, 4))
        for i, (o, Mi) in enumerate(zip(self.outputs, self._M_parts)):
            dM = w[o] * Mi
            dQ, dS, dR = dM[:4, :4], dM[:4, 4:5], dM[4:5, 4:5]
            rhs = dQ - dS @ K - K.T @ dS.T + K.T @ dR @ K
            X = scipy.linalg.solve_discrete_lyapunov(Ac.T, rhs)
            dP[i] = 0.5 * (X + X.T)
        return P, dP

    def theta(self, weights) -> tuple[np.ndarray, np.ndarray]:
        """``(theta, dtheta)``: the law's parameters (:attr:`names`) at the
        weights and their derivative by the logs of the weights, ``(13, 3)``."""
        w = dict(self.weights0, **dict(weights))
        P, dP = self.terminal(w)
        k = len(self.outputs)
        th = np.r_[[w[o] for o in self.outputs], [P[a, b] for a, b in _P_ENTRIES]]
        d = np.zeros((th.size, k))
        for i, o in enumerate(self.outputs):
            d[i, i] = w[o]
            d[k:, i] = [dP[i, a, b] for a, b in _P_ENTRIES]
        return th, d

    def qp(self, th):
        """``(H, G_q)`` of the normalised QP at ``theta`` (numbers, or CasADi expressions)."""
        N = self.horizon
        if isinstance(th, (ca.SX, ca.MX)):
            H = ca.DM(self._H0) + ca.mtimes(ca.DM(self._Hb), th)
            Gq = ca.DM(self._Gq0) + ca.mtimes(ca.DM(self._Gqb), th)
            # flattened row-major: reshape is column-major, so the transposes
            return ca.reshape(H, N, N).T, ca.reshape(Gq, 4, N).T
        th = np.asarray(th, dtype=float)
        return (self._H0 + self._Hb @ th).reshape(N, N), (self._Gq0 + self._Gqb @ th).reshape(N, 4)

    def _bounds(self, v, sym):
        f_max = self.controller.force_max / FORCE_SCALE
        if self.controller.constraint == "box":
            return sym(-f_max), sym(f_max)
        return ca.if_else(v >= 0, 0, -f_max), ca.if_else(v >= 0, f_max, 0)

    def law(self):
        """The MPC as a system law on ``theta`` (parameters :attr:`names`,
        fixed), the QP's solution read from its ``preview`` input with its
        derivative: ``(x0, J, q0, theta0)`` of :meth:`linearization` at the
        same measurements and parameters, and ``x = x0 + J [q - q0; theta -
        theta0]``, whose value is ``x0`` (the differences are exactly zero)
        and whose derivative is ``J``'s: exact wherever the active set holds
        (:func:`held_solve`). A NaN there gives NaN forces. Its value is the
        built MPC's law's at the weights of ``theta`` to rounding; its
        memory, the plan, as the MPC law's."""
        from ..model.parameters import Parameter
        from .laws import SystemLaw
        N, nt = self.horizon, len(self.names)
        th0, _ = self.theta({})
        units = {"body_acceleration": "s^4/m^2"}
        params = tuple(Parameter(n, float(v), units.get(n[2:], "1/m^2") if n.startswith("w_") else "",
                                 min=0.0 if n.startswith("w_") else -math.inf, max=math.inf, fixed=True,
                                 description="output weight of the MPC's cost" if n.startswith("w_") else
                                 "entry of the MPC's terminal cost (from the weights)")
                       for n, v in zip(self.names, th0))
        names = self.names

        def law(m, p, ctx, s):
            if abs(ctx.period - self.controller.period) > 1e-12 * self.controller.period:
                raise BadInput(f"the MPC was built for a period of {self.controller.period:g} s, the loop runs "
                               f"at {ctx.period:g} s")
            q = ca.vertcat(*[m[n] - ctx.rest.get(n, 0.0) for n in RELATIVE_STATES])
            th = ca.vertcat(*[p[n] for n in names])
            a = ctx.preview
            x0, J = a[:N], ca.reshape(a[N:N + N * (4 + nt)], N, 4 + nt)
            q0, t0 = a[N + N * (4 + nt):N + N * (4 + nt) + 4], a[N + N * (4 + nt) + 4:]
            x = x0 + ca.mtimes(J, ca.vertcat(q - q0, th - t0))
            return x[0] * FORCE_SCALE, x
        return SystemLaw("mpc", params, (*RELATIVE_STATES, "suspension_velocity"), law, n_state=N,
                         init=lambda m, p, ctx: ca.SX.zeros(N), preview=self.size, source=self,
                         description=f"semi-active MPC, horizon {N}, differentiable in its weights")

    @property
    def size(self) -> int:
        """Length of :meth:`linearization`'s output: ``x0``, ``J``, ``q0``, ``theta0``."""
        return self.horizon * (5 + len(self.names)) + 4 + len(self.names)

    def linearization(self, needs, parameters) -> ca.Function:
        """``(m, theta, rest) -> (x0, J, q0, theta0)`` stacked: the QP's
        solution at the measurements ``m`` (in ``needs`` order), the
        controller's parameters (``parameters``, names, :attr:`names`
        among them) and the rest values, its derivative ``J`` by ``(q,
        theta)`` on its active set (``N x 17``, column by column), and the
        point itself; NaN where the solver failed. Solved by the C of
        :func:`box_qp_linearization_source`, or without a compiler by daqp
        and :func:`held_solve`'s derivative."""
        N, nt = self.horizon, len(self.names)
        m = ca.SX.sym("m", len(needs))
        th = ca.SX.sym("theta", len(parameters))
        rest = ca.SX.sym("rest", len(needs))
        at = {n: k for k, n in enumerate(needs)}
        q = ca.vertcat(*[m[at[n]] - rest[at[n]] for n in RELATIVE_STATES])
        t = ca.vertcat(*[th[list(parameters).index(n)] for n in self.names])
        lo, hi = self._bounds(m[at["suspension_velocity"]], ca.SX)
        point = ca.Function("mpc_point", [m, th, rest], [q, t, ca.vertcat(lo, hi)])
        M, TH, R = ca.MX.sym("m", len(needs)), ca.MX.sym("theta", len(parameters)), ca.MX.sym("rest", len(needs))
        qm, tm, bm = point(M, TH, R)
        node = self._solver()
        if node is not None:
            x, J = node(tm, qm, bm)
        else:  # daqp's answer, and the held set's derivative written out
            H, Gq = self.qp(tm)
            qp = ca.conic("mpc_weights_qp", self.controller.solver,
                          {"h": ca.Sparsity.dense(N, N), "a": ca.Sparsity(0, N)},
                          {"error_on_fail": False, **SOLVER_OPTIONS.get(self.controller.solver, {})})
            x = qp(h=H, g=ca.mtimes(Gq, qm), lbx=ca.repmat(bm[0], N, 1), ubx=ca.repmat(bm[1], N, 1))["x"]
            xs, bs, qs, ts = ca.SX.sym("x", N), ca.SX.sym("b", 2), ca.SX.sym("q", 4), ca.SX.sym("t", nt)
            tol = 1e-9 * (1.0 + ca.fmax(ca.fabs(bs[0]), ca.fabs(bs[1])))
            held = ca.if_else(xs <= bs[0] + tol, -1, ca.if_else(xs >= bs[1] - tol, 1, 0)) + 0 * xs
            Hs, Gs = self.qp(ts)
            held_sym = ca.SX.sym("h", N)
            xh = held_solve(Hs, ca.mtimes(Gs, qs), bs[0], bs[1], held_sym)
            jac = ca.Function("mpc_held_jacobian", [qs, ts, bs, held_sym], [ca.jacobian(xh, ca.vertcat(qs, ts))])
            to_held = ca.Function("mpc_held", [xs, bs], [held])
            J = jac(qm, tm, bm, to_held(x, bm))
        return ca.Function("mpc_linearization", [M, TH, R], [ca.vertcat(x, ca.vec(J), qm, tm)])

    def _solver(self):
        """The C node of :func:`box_qp_linearization_source` (``None``
        without a C compiler, or where building it failed)."""
        if self._node is None:
            node = False
            if native_available():
                N, nt, dense = self.horizon, len(self.names), ca.Sparsity.dense
                body = box_qp_linearization_source(self)
                key = hashlib.sha256(body.encode()).hexdigest()
                node = _GENERIC_NODES.get(key)
                if node is None:
                    node = _GENERIC_NODES[key] = _compiled_qp(
                        body, "mpc_box_qp_linearized_", {"th": dense(nt, 1), "q": dense(4, 1), "b": dense(2, 1)},
                        {"x": dense(N, 1), "J": dense(N, 4 + nt)}, self.controller.solver)
            self._node = node
        return self._node or None


#: The linearised QP nodes built in this process, by their C's hash.
_GENERIC_NODES = BoundedCache(16)


@dataclass(frozen=True)
class _Parts:
    """A sampled model's matrices as :func:`_condense` reads them."""
    A: np.ndarray
    B: np.ndarray
    M: np.ndarray
    P: np.ndarray


def held_solve(H, g, lo, hi, held):
    """The box QP's solution on a given active set, as a CasADi expression:
    ``(D H D + I - D) x = -D (g + H (I - D) x_b) + (I - D) x_b`` with ``D =
    diag(1 - held^2)`` (the free forces) and ``x_b = (lo + hi)/2 + held (hi
    - lo)/2`` (the bounds of the held ones), solved by an LDL' factor of
    the (positive definite) matrix written out, so that its derivative is
    an expression too. Equals the QP's solution where ``held`` is its
    active set; exact derivatives by ``H``, ``g``."""
    N = held.numel()
    free = 1 - held * held
    xb = (lo + hi) / 2 + held * (hi - lo) / 2
    fixed = 1 - free
    Hx = ca.mtimes(H, fixed * xb)
    rhs = -free * (g + Hx) + fixed * xb
    K = [[None] * N for _ in range(N)]
    for i in range(N):
        for j in range(i + 1):
            K[i][j] = free[i] * free[j] * H[i, j] + (fixed[i] if i == j else 0)
    # LDL': K = L diag(d) L'
    Lf = [[None] * N for _ in range(N)]
    d = [None] * N
    for j in range(N):
        dj = K[j][j] - sum((Lf[j][k] * Lf[j][k] * d[k] for k in range(j)), ca.SX(0) if isinstance(H, ca.SX) else 0)
        d[j] = dj
        for i in range(j + 1, N):
            v = K[i][j] - sum((Lf[i][k] * Lf[j][k] * d[k] for k in range(j)), 0)
            Lf[i][j] = v / dj
    y = [None] * N
    for i in range(N):
        y[i] = rhs[i] - sum((Lf[i][k] * y[k] for k in range(i)), 0)
    x = [None] * N
    for i in reversed(range(N)):
        x[i] = y[i] / d[i] - sum((Lf[k][i] * x[k] for k in range(i + 1, N)), 0)
    return ca.vertcat(*x)
