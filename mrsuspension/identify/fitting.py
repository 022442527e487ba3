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

import math
import time
import warnings
from dataclasses import dataclass

import numpy as np

from ..checks import BadInput, BadType, positive_integer, positive_number, renamed
from ..dampers import Damper, damper as make_damper
from ..dampers.base import CommandSpec
from .data import DatasetError, as_datasets, check as check_dataset
from ..parallel import check_parallel, run_tasks
from ..model.parameters import ParameterError
from .problem import LINEAR_SHARE, LeastSquares, StrokeSimulation, dp_dtheta, run_all, substeps_for, to_theta
from ..ipopt import check_ipopt_options
from .solver import CONVERGED, FLAT_DIRECTION, SETTLED_STATUS, free_directions, held_by_bounds, ipopt_solver, range_basis
from .result import FitResult, Prediction, command_unit, nrmse, steady_and_ramps
from .solver import FitError

__all__ = ["fit", "predict", "fit_start", "default_start", "FitResult", "Prediction", "nrmse", "FitError",
           "DEFAULT_MAX_STEP", "STARTS"]

#: Largest internal step [s] of the simulation along a measured stroke: the
#: Bouc-Wen state crosses its range in ``2 z_max / (A |v|)``, about 0.6 ms at
#: the measured tests' 70 mm/s, so steps of 0.25 ms resolve it.
DEFAULT_MAX_STEP = 2.5e-4


#: The preset a fit of each model starts from when no ``initial`` is given.
STARTS = {"modified-bouc-wen": "spencer1997", "bingham": "thesis-bingham"}


# -- the simulation of one test ---------------------------------------------------------------------


# -- fitting ----------------------------------------------------------------------------------------


def _command_spec(datasets) -> CommandSpec:
    unit = command_unit(datasets)
    kind = {"A": "current", "V": "voltage", "": "none"}[unit]
    if kind == "none":
        return CommandSpec("none", 0.0, 0.0)
    lo = float(min(np.min(d.command) for d in datasets))
    hi = float(max(np.max(d.command) for d in datasets))
    return CommandSpec(kind, lo, hi)


def default_start(model: str) -> str | None:
    """The preset a fit of ``model`` starts from when no ``start`` is given.

    Parameters
    ----------
    model : str
        A catalogue model (``'modified-bouc-wen'``, ``'bingham'``, ...).

    Returns
    -------
    str or None
        The model's preset in :data:`STARTS`, else the shipped preset
        ``sine-tests-<model>`` fitted to the measured sine tests, else None
        (a fit of that model needs ``start=``).

    Raises
    ------
    ValueError
        ``model`` is not in the catalogue.

    Examples
    --------
    >>> from mrsuspension.identify.fitting import default_start
    >>> default_start("modified-bouc-wen"), default_start("dahl")
    ('spencer1997', 'sine-tests-dahl')
    """
    _check_model(model)
    if model in STARTS:
        return STARTS[model]
    from ..model.presets import models_dir
    fitted = f"sine-tests-{model}"
    return fitted if (models_dir() / "dampers" / f"{fitted}.toml").is_file() else None


def fit_start(model: str, datasets, start=None) -> Damper:
    """The damper a fit of ``model`` on ``datasets`` starts from.

    The same damper :func:`fit` starts from with the same ``start``, before
    it applies its holds (a Bouc-Wen start's preload is then moved into
    ``f0``, the same force): ``start`` on the data's command, whose kind is
    the tests' command unit and whose range runs from their lowest to their
    highest command. A start in another command unit has its
    per-unit-command terms rescaled so the top of each range gives the same
    force. :func:`predict` of it scores the start on the tests.

    Parameters
    ----------
    model : str
        A catalogue model (``'modified-bouc-wen'``, ``'bingham'``, ...).
    datasets : Dataset or list of Dataset
        The tests the fit would fit.
    start : str, Damper or dict, optional
        As :func:`fit`'s: a preset name, a Damper of the model, or
        ``{name: value}`` [SI]. Default: :func:`default_start`.

    Returns
    -------
    Damper

    Raises
    ------
    ValueError
        An unknown model, a Damper of another model, or no ``start`` for a
        model without a default one.
    TypeError
        ``datasets`` not Datasets, or ``start`` of another type.

    Examples
    --------
    Spencer's damper, identified in volts, as the start of a fit of the
    shipped tests (in amperes, 0 to 1 A): its per-volt terms become per
    ampere, scaled by 2.25 V / 1 A.

    >>> import mrsuspension as ms
    >>> from mrsuspension.identify.fitting import fit_start
    >>> d = fit_start("modified-bouc-wen", ms.sine_tests())
    >>> d.command.kind, d.command.max, d.parameters["c0b"].value   # A, N s/(m A)
    ('current', 1.0, 787.5)
    """
    _check_model(model)
    sets = as_datasets(datasets)
    initial = default_start(model) if start is None else start
    spec = _command_spec(sets)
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
        Default (:func:`default_start`): the model's preset in
        :data:`STARTS`, else the shipped preset ``sine-tests-<model>``
        fitted to the measured sine tests. :func:`fit_start` gives the
        damper the fit starts from. (The CLI's ``--start``.)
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
    >>> mr = ms.load_damper("spencer1997")
    >>> tests = [ms.synthetic(mr, amplitude=0.01, frequency=2.0, command=c, cycles=2, noise=5.0, seed=k)
    ...          for k, c in enumerate([0.0, 2.0])]
    >>> shape = ["gamma", "beta", "n", "A", "x0", "eta", "k0", "k1", "c1a", "c1b", "f0"]
    >>> r = ms.fit("modified-bouc-wen", tests, start={**mr.parameters.valuesdict(), "c0a": 3000.0}, fix=shape)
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
    extra_ipopt = check_ipopt_options(ipopt_options)
    if progress is not None and not callable(progress):
        raise BadType(f"progress must be a callable progress(iteration, cost, seconds), got {progress!r}")
    damper = fit_start(model, sets, initial)
    names = list(damper.parameters)
    for d in sets:
        check_dataset(d, min_samples=4 * len(names), damper=damper)
        if np.count_nonzero(d.t - d.t[0] >= skip) < 2 * len(names):
            raise DatasetError(f"{d.where}: skip = {skip:g} s leaves too few samples to fit")
        if substeps_for(d, max_step) * d.n > MAX_STAGES:
            raise BadInput(f"max_step = {max_step:g} s gives {substeps_for(d, max_step) * d.n:.3g} internal steps "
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
    lbx = to_theta(np.array([lo[i] for i in free_idx]), scales)
    ubx = to_theta(np.array([hi[i] for i in free_idx]), scales)
    problem = _Problem(model, dict(damper.parameters.valuesdict()), damper.command, damper.smoothing, sets, masks,
                       p0, free_idx, scales, lbx, ubx, opts, max_step)
    ls = problem.least_squares()
    _scale_zero_starts(ls, p0, free_idx, scales, lo, hi, lbx, ubx)
    x0s = _starting_points(to_theta(p0[free_idx], scales), lbx, ubx, starts, seed)
    if scheduler is None and workers == 1:
        solver = ipopt_solver(ls, len(free_idx), lbx, ubx, opts, progress)
        tried = [problem.solve(solver, x0, progress) for x0 in x0s]
    else:
        tried = run_tasks(_solve_start, [(problem, x0) for x0 in x0s], workers=workers, scheduler=scheduler)
    best = None
    for t in tried:
        if np.isfinite(t["cost"]) and (best is None or t["cost"] < best["cost"]):
            best = t
    ok = {"Solve_Succeeded", "Solved_To_Acceptable_Level", CONVERGED, SETTLED_STATUS}
    if best is None:
        raise FitError(tried[-1]["status"], "start from other values (start=), use more starts (starts=), free "
                       "fewer parameters (fix=), or check the data's units and sign convention")
    th = best["theta"]
    # flat directions: hold the parameter that leads each at its start value
    # and fit again from here, until none is left (each round is short: the
    # rest has converged, and the stopping test leaves flat directions out)
    start_theta = np.clip(to_theta(p0[free_idx], scales), lbx, ubx)
    free_names_all = [names[i] for i in free_idx]
    rounds = 0
    while True:
        th = np.clip(th, lbx, ubx)
        rv, Jv, _ = ls.at(th)
        moving = free_directions(th, rv, Jv, lbx, ubx)
        cols = np.flatnonzero(moving)
        if cols.size == 0:
            break
        sv, Vt, _, _ = range_basis(Jv[:, cols], rv)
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
            solver = ipopt_solver(ls, len(free_idx), lbx, ubx, opts, progress)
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
    at_lower, at_upper = held_by_bounds(th, rv, Jv, lbx, ubx)
    th = _onto_bounds(th, at_lower, at_upper, lbx, ubx)
    p_fit = ls.params(th)
    try:
        fitted = damper.with_values(**{k: float(p_fit[i]) for i, k in enumerate(names)})
    except ParameterError as exc:  # a condition no bound expresses (Bouc-Wen's beta + gamma > 0)
        raise FitError(best["status"], f"it ended at parameters the model does not accept ({exc}); bound the "
                       f"parameters involved (bounds=), hold some of them (fix=) or start elsewhere (start=)") from None
    # statistics from the Gauss-Newton matrix at the optimum
    rv, Jv, steps_converged = ls.at(th)
    if not steps_converged:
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
    sv, Vt, _, norms = range_basis(Jv, rv)
    inv = np.zeros_like(sv)
    kept = sv > 1e-14 * sv[0]
    inv[kept] = 1.0 / sv[kept] ** 2
    cov_scaled = s2 * (Vt.T * inv) @ Vt / np.outer(norms, norms)
    dp = dp_dtheta(th, scales)[stat]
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
                      + f" (singular value {d['singular_value']:.1e} of the largest): hold one of them (fix=)",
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

    def least_squares(self) -> LeastSquares:
        damper = make_damper(self.model, dict(self.values), command=self.command, smoothing=self.smoothing)
        sims = [StrokeSimulation(damper, d, self.max_step) for d in self.datasets]
        return LeastSquares(sims, self.masks, self.p0, self.free, self.scales)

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
    return problem.solve(ipopt_solver(ls, len(problem.free), problem.lbx, problem.ubx, problem.options), x0)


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
        raise BadInput(f"{', '.join(both)}: both in fix= and in free=; name each parameter in one of them")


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
    theta0 = to_theta(p0[free_idx], scales)
    _, J, _ = ls.at(np.clip(theta0, lbx, ubx))
    norms = np.linalg.norm(J, axis=0)
    others = [norms[j] for j in range(len(free_idx)) if j not in zero and norms[j] > 0]
    target = float(np.median(others)) if others else 1.0
    for j in zero:
        if norms[j] > 0:
            scales[j] *= target / norms[j]
    lbx[:] = to_theta(np.array([lo[i] for i in free_idx]), scales)
    ubx[:] = to_theta(np.array([hi[i] for i in free_idx]), scales)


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
    :func:`range_basis`) whose singular value is below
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

    Examples
    --------
    >>> import mrsuspension as ms
    >>> tests = ms.sine_tests()
    >>> p = ms.predict("sine-tests-modified-bouc-wen-shear-thinning", tests[:1])
    >>> round(p.median_nrmse, 1)   # %
    13.4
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
    sims = [StrokeSimulation(damper, d, max_step) for d in sets]
    return _prediction(sims, p, [f for f, _, _ in run_all(sims, p, None)], skip)


def _prediction(sims, p, forces, skip: float) -> Prediction:
    """The :class:`Prediction` of simulated ``forces`` (each test's at
    ``t_1 .. t_n`` [N], by ``sims`` at the parameters ``p``)."""
    sets = [s.dataset for s in sims]
    out, scores, steady, ramps = [], {}, {}, {}
    for d, sim, f in zip(sets, sims, forces):
        force = np.r_[sim.first_force(p), f]
        keep = d.t - d.t[0] >= skip
        out.append(force)
        scores[d.name] = nrmse(force[keep], d.force[keep])
        steady[d.name], ramps[d.name] = steady_and_ramps(d, force, keep)
    return Prediction(sets, out, scores, float(skip), steady, ramps)
