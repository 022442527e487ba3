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

from ..checks import BadInput, BadType, MRSuspensionError, finite_number, positive_integer, positive_number, refuse_memory
from ..model.vehicle import QuarterCar
from ..simulation.native import native_available
from .linear import LQRDesign, lqr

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
    raise BadType("design_or_car must be an LQRDesign (from lqr(car)) or a QuarterCar "
                    f"(for example load_vehicle('thesis')), got {type(design_or_car).__name__}")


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
_SAMPLED: dict = {}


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
        while len(_SAMPLED) > 16:
            _SAMPLED.pop(next(iter(_SAMPLED)))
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
        self.solver = solver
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
    design_or_car : LQRDesign or QuarterCar
        An LQR design (its plant, weights and force weight are used), or a car
        (then ``lqr(car)`` with the default weights).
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
    order = ("suspension_deflection", "body_velocity", "tyre_deflection", "wheel_velocity")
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
                     description=f"semi-active MPC, horizon {N}" + (", road preview" if preview else ""))


def box_qp_source(H: np.ndarray) -> str:
    """C of the dense box QP ``min 0.5 x' H x + g' x, lo <= x <= hi``, as the
    body of a CasADi ``Function.jit`` with inputs ``g`` (N) and ``b``
    (``lo, hi``) and output ``x`` (N).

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
    H : ndarray, shape (N, N)
        The Hessian (symmetric positive definite; the MPC's is normalised so
        that its largest diagonal is 1).

    Returns
    -------
    str
    """
    H = np.asarray(H, dtype=float)
    N = H.shape[0]
    L = np.linalg.cholesky(H)

    def table(a):
        return ", ".join(repr(float(v)) for v in a.reshape(-1))
    # every loop bound a literal: the compiler unrolls and vectorises the short ones
    return f"""{{
  static const casadi_real H[{N * N}] = {{{table(H)}}};
  static const casadi_real LH[{N * N}] = {{{table(L)}}};
  casadi_real L[{N * N}], y[{N}], r[{N}], lo = b[0], hi = b[1];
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


#: The QP nodes built in this process, by their Hessian's bytes: one compile each.
_QP_NODES: dict = {}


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
    body = box_qp_source(H)
    # the name carries the C's hash: graphs are cached by their serialisation,
    # which names the node but does not hold its C
    name = "mpc_box_qp_" + hashlib.sha256(body.encode()).hexdigest()[:16]
    N = controller.horizon
    cc = shlex.split(os.environ.get("CC", "cc"))
    dense = ca.Sparsity.dense
    # compiled here as well, so that a graph evaluated outside machine code
    # (the adaptive integration) can run it; in a private folder (0700),
    # removed once the library is loaded (a worker process ends without
    # running exit handlers, so none is left to clean up after it)
    with tempfile.TemporaryDirectory(prefix="mrsuspension-qp-") as folder:
        opts = {"compiler": "shell", "enable_fd": False, "jit_name": name, "jit_cleanup": False,
                "jit_options": {"compiler": shlex.join(cc), "linker": shlex.join(cc), "flags": ["-O2"],
                                "directory": folder + os.sep, "cleanup": False}}
        try:
            node = ca.Function.jit(name, body, ["g", "b"], ["x"], [dense(N, 1), dense(2, 1)], [dense(N, 1)], opts)
        except RuntimeError as exc:
            warnings.warn(f"compiling the MPC's QP solver failed ({str(exc)[-300:]}); the loop runs the conic "
                          f"solver {controller.solver!r} instead (slower, the same forces to its tolerance)",
                          RuntimeWarning, stacklevel=3)
            node = False
    _QP_NODES[H.tobytes()] = node
    return node or None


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
    order = ("suspension_deflection", "body_velocity", "tyre_deflection", "wheel_velocity")

    def law(m, p, ctx):
        # the closure holds the callback: CasADi keeps only a reference to it
        if abs(ctx.period - controller.period) > 1e-12 * controller.period:
            raise BadInput(f"the MPC was built for a period of {controller.period:g} s, the loop runs at "
                             f"{ctx.period:g} s: build it with mpc_control(..., period={ctx.period:g})")
        q = ca.vertcat(*[m[n] - ctx.rest.get(n, 0.0) for n in order])
        return step.function(q, m["suspension_velocity"])
    return SystemLaw("mpc-control", (), (*order, "suspension_velocity"), law, symbolic="MX",
                     description=f"python-control MPC (control.optimal), horizon {controller.horizon}")
