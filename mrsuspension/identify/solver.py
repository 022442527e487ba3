"""Ipopt on the least-squares problem of a fit: the Gauss-Newton Hessian with
damping that grows on rejected steps (:class:`Damping`), the stopping test
of a least-squares fit (a step within a hundredth of the standard errors,
:func:`step_in_stderr`), flat directions left out of it
(:func:`free_directions`), and what a failed fit raises (:class:`FitError`)."""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from .problem import LeastSquares
from ..checks import MRSuspensionError


#: Singular value of the residual Jacobian ``J`` with unit columns, relative
#: to the largest, below which a direction is called flat: a combination of
#: parameters whose columns cancel to 1e-5 (two parameters correlated to
#: 1 - 1e-10), which no data of this kind can resolve.
FLAT_DIRECTION = 1e-5


#: a fit's status when its own least-squares test stopped Ipopt (:func:`step_in_stderr`)
CONVERGED = "Converged_Step_Below_Stderr"


#: the fit has converged when its Gauss-Newton step is shorter than this many standard errors
STEP_TOLERANCE = 1e-2


def held_by_bounds(theta, r, J, lbx, ubx) -> tuple[np.ndarray, np.ndarray]:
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
    error in the metric of :func:`step_in_stderr`."""
    g = J.T @ r
    dof = max(1, r.size - theta.size)
    s = math.sqrt(float(r @ r) / dof)
    norms = np.linalg.norm(J, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        near = np.where(norms > 0, STEP_TOLERANCE * s / norms, np.inf)
        lower = np.isfinite(lbx) & (theta - lbx <= np.maximum(near, 1e-6 * np.maximum(1.0, np.abs(lbx)))) & (g > 0)
        upper = np.isfinite(ubx) & (ubx - theta <= np.maximum(near, 1e-6 * np.maximum(1.0, np.abs(ubx)))) & (g < 0)
    return lower, upper


def range_basis(J: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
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


def free_directions(theta, r, J, lbx, ubx) -> np.ndarray:
    """Which parameters (scaled) the fit still moves: not held by a bound
    (:func:`held_by_bounds`) and not pinned (equal bounds: a parameter held
    along a flat direction)."""
    lower, upper = held_by_bounds(theta, r, J, lbx, ubx)
    return ~(lower | upper | (lbx == ubx))


def step_in_stderr(theta, r, J, lbx, ubx) -> float:
    """Length of the Gauss-Newton step from ``theta`` in standard errors
    (``sqrt(g' (J'J)^+ g / s^2)``, ``s^2`` the residual variance), over the
    parameters not held at a bound (:func:`held_by_bounds`) nor pinned, and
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
    keep = free_directions(theta, r, J, lbx, ubx)
    if not np.any(keep):
        return 0.0
    dof = max(1, r.size - theta.size)
    s2 = float(r @ r) / dof
    if s2 <= 0:
        return math.inf
    # g' (J'J)^+ g is the squared length of r's projection on J's range
    sv, _, c, _ = range_basis(J[:, keep], r)
    if sv[0] <= 0:
        return 0.0
    return math.sqrt(float(np.sum(np.square(c[sv > FLAT_DIRECTION * sv[0]]))) / s2)


#: iterations over which a cost that changed by less than :data:`SETTLED`
#: (relative) ends the fit as converged
SETTLED_ITERATIONS = 5


SETTLED = 1e-10


#: a fit's status when its cost had stopped changing (:data:`SETTLED`)
SETTLED_STATUS = "Converged_Cost_Settled"


class Damping:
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
    equal to 9 digits, with the stopping test of :func:`step_in_stderr`);
    quadrupling instead of doubling, 65 and 105. Those counts, in the
    coordinates of the time, had every first rejected trial twice (Ipopt's
    second-order correction, now off: see :func:`fit`), and so counted
    twice in ``trials``: the doubling was a quadrupling per rejected trial.
    Counted once, on the same case in today's coordinates (:func:`to_theta`),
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


def ipopt_solver(ls: LeastSquares, n: int, lbx, ubx, options: dict, progress=None) -> ca.Function:
    """Ipopt on ``0.5 |r(theta)|^2`` with the exact gradient ``J' r`` and the
    Gauss-Newton Hessian ``J' J`` (damped, :class:`Damping`), both from
    :class:`LeastSquares`."""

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
        and the least-squares stopping test (:func:`step_in_stderr`)."""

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
            step = step_in_stderr(theta, r, J, lbx, ubx)
            self.converged = step < STEP_TOLERANCE
            # a cost that has stopped changing within a standard error of the
            # optimum: what is left lies along directions too curved for the
            # Gauss-Newton step to measure
            self.costs.append(cost)
            last = self.costs[-SETTLED_ITERATIONS - 1:]
            self.settled = (not self.converged and step < 1.0 and len(last) > SETTLED_ITERATIONS
                            and max(last) - min(last) <= SETTLED * abs(cost))
            return [1 if self.converged or self.settled else 0]  # nonzero: Ipopt stops

    damping = Damping()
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


class FitError(MRSuspensionError, RuntimeError):
    """Ipopt did not find a fit: its status, and what to try."""

    def __init__(self, status: str, advice: str):
        self.status, self.advice = status, advice
        super().__init__(f"the fit did not converge: Ipopt says {status!r}; {advice}")
