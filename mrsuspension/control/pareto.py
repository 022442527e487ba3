"""Pareto fronts of controller families: the trade-off between two ride metrics.

:func:`front` traces, for one controller family (a law and its tunable
parameters), the set of parameter values at which one objective cannot be
improved without making the other worse, by ε-constraints:

1. the two ends: :func:`~mrsuspension.control.tuning.tune` for objective A
   alone and for objective B alone;
2. between them, ``points - 2`` levels of B spread evenly from the A-end's
   value of B to the B-end's, and at each level A minimised with B held
   at the level (each tune starting from the parameters interpolated
   between the two ends, where B takes the level somewhere).

Below the A-end's value the limit on B binds wherever A has one minimum,
so B is held *at* each level (an equality, ``tune(..., equal=[B])``): as an
inequality, on the objective's flat stretch near the A-end, the solve
stopped short of the limit once A changed by less than ``tol`` (one seed of
1 s, skyhook on the ideal device: c_sky 5220 instead of 4720 N s/m). A
level where the constrained optimum lies off the level gives a point that
another dominates, and is flagged so.

Every point is a whole tuning, with the homotopy over smoothing widths for
a switching law, and its values are those of the *exact* law at the tuned
parameters (what :func:`tune` reports as ``tuned_exact``). The points of
one stage are independent: they run serially, on local processes
(``workers``) or on a Dask cluster (``scheduler``), as
:func:`~mrsuspension.control.comparison.compare`'s runs do. :func:`fronts` traces
several families at once, all their points in the same two batches, and
the passive car and the ideal active LQR on the same roads are the
reference points.

A local optimiser on a sampled loop's rough metric can end at a point that
another point of the same front beats in both objectives; such a point is
kept in :attr:`FrontResult.points`, marked ``dominated``, and left out of
:attr:`FrontResult.front`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..checks import BadInput, BadType, bounded_integer, positive_integer
from ..simulation.stepper import DEFAULT_SUBSTEPS
from ..fileio import json_ready
from ..parallel import check_parallel, client_for, run_tasks
from .feedback import DEFAULT_PERIOD, closed_loop
from ..model.vehicle import QuarterCar
from .laws import Controller
from .tuning import MAX_POINTS, OBJECTIVES, TUNABLE_METRICS, check_tuning, tune

__all__ = ["front", "fronts", "FrontResult", "plot_fronts", "FRONT_FAMILIES", "REFERENCES", "MAX_POINTS",
           "dominated"]

#: The families a comparison of fronts traces: the skyhook family and LQR on
#: the MR damper through SFM (one damper controller, so the fronts compare
#: the system laws), and skyhook on the ideal semi-active device, the
#: reference front (the gap to it is the price of the real damper).
FRONT_FAMILIES = ("skyhook+sfm", "groundhook+sfm", "hybrid+sfm", "lqr+sfm", "skyhook+ideal")

#: Reference points: the passive car and the ideal active LQR.
REFERENCES = ("passive", "active-lqr")

def _objective(spec) -> tuple[str, str]:
    """``(label, metric)`` of one objective given by name or metric."""
    if not isinstance(spec, str):
        raise BadType(f"objectives must be two names ('comfort', 'road-holding', 'travel' or a metric), got "
                      f"{spec!r}"[:200])
    metric = OBJECTIVES.get(spec, spec)
    if metric not in TUNABLE_METRICS:
        raise BadInput(f"objectives: {spec!r} is not one of {', '.join([*OBJECTIVES, *TUNABLE_METRICS])}"[:400])
    return spec, metric


def objective_pair(objectives) -> list[tuple[str, str]]:
    """A front's two objectives (``"comfort:road-holding"`` or two names)
    as ``[(name, metric), (name, metric)]``, refused unless they are two
    different tunable metrics."""
    if isinstance(objectives, str):
        if objectives.count(":") != 1:
            raise BadInput(f"objectives must read 'A:B' (two of {', '.join([*OBJECTIVES, *TUNABLE_METRICS])}), "
                           f"for example 'comfort:road-holding'; got {objectives!r}"[:400])
        objectives = [s.strip() for s in objectives.split(":")]
    try:
        pair = list(objectives)
    except TypeError:
        raise BadType(f"objectives must be two names, e.g. ('comfort', 'road-holding'), got "
                      f"{type(objectives).__name__}") from None
    if len(pair) != 2:
        raise BadInput(f"objectives: a front is between two objectives, got {len(pair)}: {pair!r}"[:300])
    a, b = (_objective(s) for s in pair)
    if a[1] == b[1]:
        raise BadInput(f"objectives: {a[0]!r} and {b[0]!r} are the same metric ({a[1]}); a front needs two "
                       f"different ones, e.g. comfort:road-holding")
    return [a, b]


def dominated(values: np.ndarray) -> np.ndarray:
    """Which points another point dominates (no worse in both objectives,
    better in one; both minimised).

    Parameters
    ----------
    values : array_like, shape (n, 2)

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    v = np.asarray(values, dtype=float)
    out = np.zeros(len(v), dtype=bool)
    for i in range(len(v)):
        others = np.delete(v, i, axis=0)
        out[i] = bool(np.any(np.all(others <= v[i], axis=1) & np.any(others < v[i], axis=1)))
    return out


# -- one point: a tuning, in this process or a worker ----------------------------

def _point(task) -> dict:
    """One tuning of a front; what the front keeps of it (picklable)."""
    from ..interrupt import check
    check()  # (tune checks again at every evaluation)
    ctrl = task["controller"]
    if isinstance(ctrl, str):
        from .tuning import resolve_controller
        ctrl, _ = resolve_controller(ctrl, task["car"], task["damper"])
    if task["start"]:
        ctrl = ctrl.with_values(**task["start"])
    cons = dict(task["constraints"])
    if task["level"] is not None:
        cons[task["bound"]] = task["level"]
    r = tune(task["car"], task["damper"], ctrl, task["roads"], task["objective"], constraints=cons or None,
             parameters=task["parameters"], equal=[task["bound"]] if task["level"] is not None else (),
             **task["options"])
    check()
    d = r.to_dict()
    runs = [p["tuned_exact"] for p in r.per_road]
    values = {k: float(np.mean([m[k] for m in runs])) for k in TUNABLE_METRICS}
    met = all(c["satisfied"] for c in r.constraints if not c["equal"])
    return {"parameters": {k: v["tuned"] for k, v in r.parameters.items()}, "values": values,
            "success": bool(r.success), "status": r.status, "constraints_met": bool(met),
            "iterations": r.iterations, "evaluations": r.evaluations,
            "gradient_evaluations": r.gradient_evaluations, "simulated_seconds": r.simulated_seconds,
            "seconds": r.seconds, "tune": d}


def portable(task) -> dict:
    """The task with fresh copies of its damper and roads (no cached CasADi
    objects, which do not pickle), as compare sends its runs."""
    from .comparison import fresh_road, portable as fresh
    damper = task["damper"]
    copies = [fresh((None, task["car"], damper, r)) if damper is not None else (None, None, None, fresh_road(r))
              for r in task["roads"]]
    return {**task, "damper": copies[0][2], "roads": [c[3] for c in copies]}


# -- results ---------------------------------------------------------------------

@dataclass
class FrontResult:
    """What :func:`front` returns: one family's traced front.

    Attributes
    ----------
    name : str
        The family (``'skyhook+sfm'``).
    objectives : list of dict
        The two objectives, A then B: ``{"name", "metric", "unit"}``.
    points : list of dict
        Every traced point, from the A-end to the B-end: ``kind``
        (``'A-optimum'``, ``'epsilon'``, ``'B-optimum'``), ``level`` (the
        limit on B [its unit], ``None`` at the ends), ``parameters``
        (``{name: value}``), the two objectives' exact values under their
        names, ``values`` (every tunable metric, mean over the roads, exact
        law), ``success`` and ``status`` (Ipopt's), ``level_error``
        (B's exact value over the level, minus 1; a switching law is
        tuned smoothed, so its exact B is off the level by up to about
        1 %), ``constraints_met`` (the exact law within the other limits
        given), ``dominated`` (another point of
        this front is no worse in both objectives and better in one), and
        the tuning's cost (``iterations``, ``evaluations``,
        ``simulated_seconds``, ``seconds``).
    references : dict
        ``{"passive": {A: value, B: value, "values": {...}}, "active-lqr": ...}``
        on the same roads (empty if not asked for).
    ends : dict
        The two ends' whole :meth:`~mrsuspension.control.tuning.TuneResult.to_dict`,
        ``{"A": ..., "B": ...}``.
    controller : Controller or None
        The family's controller at its starting values (:meth:`at` gives
        it at a point's parameters).
    conflict : bool
        Whether the objectives conflict for this family (the A-end's B is
        above the B-end's); if not, no level lies between the ends, and the
        B-end is dominated by the A-end or equal to it.
    seconds, simulated_seconds : float
        Wall time of the whole front and simulated time of all its runs [s].
    settings : dict
    """

    name: str
    objectives: list
    points: list
    references: dict
    ends: dict
    controller: Controller | None = None
    conflict: bool = True
    seconds: float = 0.0
    simulated_seconds: float = 0.0
    settings: dict = field(default_factory=dict)

    @property
    def labels(self) -> tuple[str, str]:
        return self.objectives[0]["name"], self.objectives[1]["name"]

    @property
    def front(self) -> list[dict]:
        """The points no other point dominates, by increasing A."""
        a, _ = self.labels
        return sorted((p for p in self.points if not p["dominated"]), key=lambda p: p[a])

    def at(self, i: int) -> Controller:
        """The controller at point ``i``'s parameters (of :attr:`points`)."""
        if self.controller is None:
            raise BadInput(f"{self.name}: this result holds no controller (read from JSON?)")
        return self.controller.with_values(**self.points[i]["parameters"])

    def to_dataframe(self):
        """Every traced point as a row of a pandas DataFrame, in
        :attr:`points` order: ``kind``, the controller's parameters [SI],
        the two objectives (their exact values), every tunable metric
        [SI], ``dominated``, ``success``, ``iterations`` and
        ``simulated_seconds`` [s]. Needs pandas."""
        from ..checks import import_pandas
        pd = import_pandas("to_dataframe")
        a, b = self.labels
        rows = [{"kind": p["kind"], **p["parameters"], a: p[a], b: p[b], **p["values"],
                 **{k: p[k] for k in ("dominated", "success", "iterations", "simulated_seconds")}}
                for p in self.points]
        return pd.DataFrame(rows).rename_axis("point")

    def to_dict(self) -> dict:
        """JSON-ready. The A-end's tuning in the command line's ``--json``
        keys (``controller``, ``objective``, ``parameters``, ``constraints``,
        ...; ``evaluations``, ``gradient_evaluations``, ``seconds`` and
        ``simulated_seconds`` are the whole front's), and ``front``: the
        non-dominated points by increasing A, each ``{"parameters", A, B}``
        (A and B the objectives' names, their exact values), beside
        ``points`` (every traced point, with its flags), ``objectives``,
        ``references`` and ``ends``."""
        a, b = self.labels
        out = dict(self.ends["A"])
        out.update({
            "controller": self.name,
            "evaluations": int(sum(p["evaluations"] for p in self.points)),
            "gradient_evaluations": int(sum(p["gradient_evaluations"] for p in self.points)),
            "simulated_seconds": self.simulated_seconds, "seconds": self.seconds,
            "objectives": [dict(o) for o in self.objectives],
            "front": [{"parameters": dict(p["parameters"]), a: p[a], b: p[b]} for p in self.front],
            "points": [{k: v for k, v in p.items()} for p in self.points],
            "references": {k: dict(v) for k, v in self.references.items()},
            "conflict": self.conflict, "ends": dict(self.ends), "front_settings": dict(self.settings)})
        return json_ready(out)

    def gap(self, reference: "FrontResult", at: str = "B") -> list[dict]:
        """How far this front lies from ``reference`` (the ideal semi-active
        device's, say: the price of the real damper), point by point.

        With ``at='B'``, for each non-dominated point of this front,
        ``reference``'s A at the same B, read off its non-dominated points
        by linear interpolation in B (a front of few points is a coarse
        curve; the gap is as coarse), and this point's A over it, minus 1:
        ``+0.10`` is 10 % worse in A than the reference at equal B. With
        ``at='A'`` the same with the objectives' roles swapped (B compared
        at equal A). ``None`` where the point lies outside the reference's
        range (two fronts in different regions have nothing to compare).

        Parameters
        ----------
        reference : FrontResult
            A front of the same two objectives.
        at : {'B', 'A'}
            The objective held equal.

        Returns
        -------
        list of dict
            ``{A: value, B: value, "reference": the reference's value of the
            compared objective or None, "gap": relative or None}`` for each
            non-dominated point, by increasing A, with A and B the
            objectives' names.
        """
        if not isinstance(reference, FrontResult):
            raise BadType(f"reference must be a FrontResult (of front()), got {type(reference).__name__}")
        if at not in ("A", "B"):
            raise BadInput(f"at must be 'A' or 'B' (the objective held equal), got {at!r}"[:200])
        if [o["metric"] for o in reference.objectives] != [o["metric"] for o in self.objectives]:
            raise BadInput(f"reference: its objectives {reference.labels} are not this front's {self.labels}")
        a, b = self.labels
        held, compared = (b, a) if at == "B" else (a, b)
        ref = sorted(((p[held], p[compared]) for p in reference.front), key=lambda q: q[0])
        rh, rc = (np.array([q[i] for q in ref]) for i in (0, 1))
        out = []
        for p in self.front:
            inside = rh.size > 0 and rh[0] <= p[held] <= rh[-1]
            value = float(np.interp(p[held], rh, rc)) if inside else None
            out.append({a: p[a], b: p[b], "reference": value,
                        "gap": None if value is None else p[compared] / value - 1.0})
        return out

    def report(self) -> str:
        """A table of the traced points: parameters, both objectives and
        their change against passive, and the flags."""
        a, b = self.labels
        ua, ub = (o["unit"] for o in self.objectives)
        ref = self.references.get("passive")
        names = list(self.points[0]["parameters"]) if self.points else []
        head = ["#", "kind", *names, f"{a} [{ua}]", f"{b} [{ub}]"]
        rows = []
        for i, p in enumerate(self.points):
            cells = [str(i), p["kind"], *(f"{p['parameters'][n]:.4g}" for n in names)]
            for lab in (a, b):
                v = p[lab]
                cells.append(f"{v:.4g}" + (f" ({100 * (v / ref[lab] - 1):+.1f} %)" if ref else ""))
            flags = [w for w, on in (("dominated", p["dominated"]), ("not converged", not p["success"]),
                                     ("limit missed", not p["constraints_met"])) if on]
            rows.append(cells + ([", ".join(flags)] if flags else []))
        width = [max(len(r[j]) for r in [head, *rows] if j < len(r)) for j in range(len(head))]
        lines = [f"{self.name}: front {a} vs {b}, {len(self.front)} of {len(self.points)} points non-dominated"
                 + ("" if self.conflict else " (the objectives do not conflict for this family)"),
                 "  ".join(h.rjust(w) for h, w in zip(head, width))]
        for r in rows:
            lines.append("  ".join(c.rjust(w) for c, w in zip(r, width)) + ("  " + r[-1] if len(r) > len(head)
                                                                            else ""))
        for k, v in self.references.items():
            lines.append(f"{k}: {a} {v[a]:.4g} {ua}, {b} {v[b]:.4g} {ub}")
        lines.append(f"{sum(p['iterations'] for p in self.points)} iterations, {self.simulated_seconds:.4g} s "
                     f"simulated, {self.seconds:.3g} s")
        return "\n".join(lines)

    summary = report

    def plot(self, ax=None, references: bool = True):
        """This front (and the reference points) on ``ax``, or on a new
        figure; returns the figure."""
        return plot_fronts([self], ax=ax, references=references)


def plot_fronts(results, ax=None, references: bool = True):
    """Fronts of several families in one figure, A across and B up, with
    the passive car and the ideal active LQR marked (from the first result
    that has them); dominated points are left out.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from ..plotting import pyplot
    from ..simulation.metrics import METRIC_LABELS
    results = [results] if isinstance(results, FrontResult) else list(results)
    if not results or not all(isinstance(r, FrontResult) for r in results):
        raise BadType("plot_fronts takes a FrontResult or a list of them")
    if len({tuple(r.labels) for r in results}) != 1:
        raise BadInput("plot_fronts: the fronts must be between the same two objectives")
    if ax is None:
        fig, ax = pyplot().subplots(figsize=(7.0, 5.0))
    else:
        fig = ax.figure
    a, b = results[0].labels
    for r in results:
        pts = r.front
        ax.plot([p[a] for p in pts], [p[b] for p in pts], "o-", ms=4, label=r.name)
    if references:
        refs = next((r.references for r in results if r.references), {})
        for (name, v), marker in zip(refs.items(), ("s", "^", "D", "v")):
            ax.plot([v[a]], [v[b]], marker, color="black", mfc="none" if name == "passive" else "black", ms=8,
                    ls="none", label=name)
    oa, ob = results[0].objectives
    ax.set_xlabel(METRIC_LABELS.get(oa["metric"], f"{oa['metric']} [{oa['unit']}]"))
    ax.set_ylabel(METRIC_LABELS.get(ob["metric"], f"{ob['metric']} [{ob['unit']}]"))
    ax.set_title(f"Pareto fronts: {a} against {b} (exact laws)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


# -- the fronts ------------------------------------------------------------------

def front(car, damper, controller, roads, objectives=("comfort", "road-holding"), points: int = 15, *,
          constraints=None, parameters=None, duration: float = 3.0, period: float = DEFAULT_PERIOD,
          substeps: int = DEFAULT_SUBSTEPS, smoothing=None, max_iter: int = 50, tol: float = 1e-5,
          parallel_damping: bool | None = None, references: bool = True, workers: int = 1, scheduler=None,
          progress=None) -> FrontResult:
    """Trace a controller family's Pareto front between two ride metrics.

    Parameters
    ----------
    car : QuarterCar
    damper : Damper or None
        The controlled damper (ignored for an ideal device's controller).
    controller : Controller or str
        The family: a controller whose declared parameters are tuned (its
        values are the start of both ends) or a comparison name
        (``'skyhook+sfm'``). With ``workers > 1`` or ``scheduler``, a name
        (a controller's law does not travel to another process).
    roads : Road or sequence of Road
        Each objective is the mean over them (seeds of an ISO road).
    objectives : pair of str, or str ``'A:B'``
        Two of ``'comfort'``, ``'road-holding'``, ``'travel'`` or
        :data:`~mrsuspension.control.tuning.TUNABLE_METRICS`, different.
    points : int
        Points of the front, its two ends included (2 to :data:`MAX_POINTS`).
    constraints : optional
        Limits every point also meets (as for :func:`tune`; not on A or B).
    parameters, duration, period, substeps, smoothing, max_iter, tol, parallel_damping
        As for :func:`~mrsuspension.control.tuning.tune`, for every point.
    references : bool
        Also run the passive car and the ideal active LQR on the roads.
    workers : int
        Local processes to run a stage's points in (1: in this one).
    scheduler : str or distributed.Client, optional
        Run them on a Dask cluster instead.
    progress : callable, optional
        ``progress(done, total)`` as points finish (``total`` is the most
        there can be: the interior points are skipped if the objectives do
        not conflict).

    Returns
    -------
    FrontResult

    Raises
    ------
    ValueError, TypeError
        Bad arguments, before any run.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> car = ms.load_vehicle("passenger-car")
    >>> mr = ms.load_damper("spencer1997-passenger-car")
    >>> roads = [ms.iso8608("C", 20.0, seed=k) for k in range(3)]
    >>> f = ms.front(car, mr, "skyhook+sfm", roads, ("comfort", "road-holding"), points=7)  # doctest: +SKIP
    >>> print(f.report()); f.plot()                                                          # doctest: +SKIP
    """
    from ..model.presets import as_damper, as_vehicle  # a preset's name is read
    car = as_vehicle(car, "car")
    damper = as_damper(damper, "damper") if damper is not None else None
    return fronts(car, damper, [controller], roads, objectives, points, constraints=constraints,
                  parameters=parameters, duration=duration, period=period, substeps=substeps, smoothing=smoothing,
                  max_iter=max_iter, tol=tol, parallel_damping=parallel_damping, references=references,
                  workers=workers, scheduler=scheduler, progress=progress)[0]


def fronts(car, damper, controllers, roads, objectives=("comfort", "road-holding"),
           points: int = 15, *, constraints=None, parameters=None, duration: float = 3.0,
           period: float = DEFAULT_PERIOD, substeps: int = DEFAULT_SUBSTEPS, smoothing=None, max_iter: int = 50,
           tol: float = 1e-5, parallel_damping: bool | None = None, references: bool = True, workers: int = 1,
           scheduler=None, progress=None) -> list[FrontResult]:
    """The fronts of several families (:data:`FRONT_FAMILIES`, say), as
    :func:`front` traces one, with the reference points run once and every
    family's points in the same two batches (the ends, then the levels
    between them), so that workers stay busy across families.

    Parameters
    ----------
    controllers : sequence of Controller or str
        The families, each at most once.
    car, damper, roads, objectives, points, ...
        As for :func:`front`.

    Returns
    -------
    list of FrontResult
        One per family, in order; each one's ``seconds`` is the wall time
        of all of them.

    Examples
    --------
    Skyhook on the ideal semi-active device and through SFM on the MR
    damper, three points each on one second of ISO C (about 6 s):

    >>> import mrsuspension as ms
    >>> road = ms.iso8608("C", 20.0, seed=0)
    >>> ideal, mr = ms.fronts("passenger-car", "spencer1997-passenger-car", ["skyhook+ideal", "skyhook+sfm"],
    ...                       [road], points=3, duration=1.0)
    >>> len(ideal.points), len(mr.points)
    (3, 3)
    """
    from ..model.presets import as_damper, as_vehicle  # a preset's name is read
    car = as_vehicle(car, "car")
    damper = as_damper(damper, "damper") if damper is not None else None
    wall = time.perf_counter()
    pair = objective_pair(objectives)
    (la, ma), (lb, mb) = pair
    points = bounded_integer("points", points, 2, MAX_POINTS, "each point is a whole tuning")
    if isinstance(controllers, (str, Controller)):
        controllers = [controllers]
    try:
        controllers = list(controllers)
    except TypeError:
        raise BadType(f"controllers must be a list of names or Controllers, got {type(controllers).__name__}") \
            from None
    if not controllers:
        raise BadInput("controllers: give at least one controller family, e.g. ['skyhook+sfm']")
    labels = [c if isinstance(c, str) else getattr(c, "name", repr(c)) for c in controllers]
    repeated = sorted({n for n in labels if labels.count(n) > 1})
    if repeated:
        raise BadInput(f"controllers: {', '.join(map(repr, repeated))} given more than once")
    workers = positive_integer("workers", workers)
    check_parallel(workers, scheduler)
    remote = workers > 1 or scheduler is not None
    if remote and not all(isinstance(c, str) for c in controllers):
        raise BadInput("controllers: with workers > 1 or a scheduler give each controller by name "
                       "('skyhook+sfm'): a Controller's law does not travel to another process")
    if progress is not None and not callable(progress):
        raise BadType(f"progress must be a callable progress(done, total), got {progress!r}"[:200])
    if parallel_damping is not None:
        if not isinstance(parallel_damping, (bool, np.bool_)):
            raise BadType(f"parallel_damping must be True (the MR damper adds to the car's c_b), False (it "
                          f"replaces c_b) or None (the car's setting), got {parallel_damping!r}")
        if not isinstance(car, QuarterCar):
            raise BadType(f"car must be a QuarterCar (mrsuspension.load_vehicle('passenger-car')), got "
                          f"{type(car).__name__}")
        # as compare: the car's own setting, so that the LQR designs see it too
        car = replace(car, parallel_damping=bool(parallel_damping))
    if not isinstance(references, bool):
        raise BadType(f"references must be True or False, got {references!r}")
    from .tuning import constraint_list
    extra = constraint_list(constraints)
    clash = [m for m, _ in extra if m in (ma, mb)]
    if clash:
        raise BadInput(f"constraints: {', '.join(clash)} is one of the front's objectives; constrain the others")
    # every family's every argument before any run (each point is a tune of
    # the same arguments, with B's level as one constraint more)
    families = []
    for c in controllers:
        ctrl, _, rds, _, _, names, _, _, _, per, dur, *_ = check_tuning(
            car, damper, c, roads, ma, [*extra, (mb, 1.0)], parameters, duration, period, max_iter, tol,
            smoothing)
        families.append({"given": c, "controller": ctrl, "names": names})
    roads, period, duration = rds, per, dur
    options = {"duration": duration, "period": period, "substeps": substeps, "smoothing": smoothing,
               "max_iter": max_iter, "tol": tol}
    client = client_for(scheduler) if scheduler is not None else None
    total = len(families) * points
    done = [0]

    def batch(tasks):
        def step(k, n):
            done[0] += 1
            if progress is not None:
                progress(done[0], total)
        sent = [portable(t) for t in tasks] if remote else tasks
        return run_tasks(_point, sent, workers=workers, scheduler=client, progress=step)

    try:
        def task(f, objective, level, start):
            return {"controller": f["given"], "car": car, "damper": damper, "roads": roads,
                    "objective": objective, "bound": mb, "level": level, "start": start,
                    "constraints": extra, "parameters": parameters, "options": options}
        refs = _references(car, damper, roads, pair, duration, period, substeps) if references else {}
        ends = batch([task(f, m, None, None) for f in families for m in (ma, mb)])
        interior = []
        plans = []
        for j, f in enumerate(families):
            pa, pb = ends[2 * j], ends[2 * j + 1]
            top, bottom = pa["values"][mb], pb["values"][mb]
            conflict = top > bottom * (1 + 1e-6)
            levels = [bottom + (top - bottom) * (1 - i / (points - 1)) for i in range(1, points - 1)] \
                if conflict else []
            # each level starts on the segment between the ends, as far
            # along it as the level lies between their values of B: B takes
            # every level somewhere on that segment, so the start is near
            # the level set (from the A-end, where B(k) is not monotone, the
            # solve of lqr+sfm's levels went the other way, to k's bound)
            starts = [{n: pa["parameters"][n] + i / (points - 1) * (pb["parameters"][n] - pa["parameters"][n])
                       for n in f["names"]} for i in range(1, len(levels) + 1)]
            plans.append((conflict, levels, len(interior)))
            interior += [task(f, ma, lv, st) for lv, st in zip(levels, starts)]
            if not conflict:
                done[0] += points - 2
        mids = batch(interior) if interior else []
    finally:
        if client is not None and client is not scheduler:
            client.close()
    out = []
    seconds = time.perf_counter() - wall
    for j, f in enumerate(families):
        conflict, levels, first = plans[j]
        pa, pb = ends[2 * j], ends[2 * j + 1]
        raw = [("A-optimum", None, pa), *(("epsilon", lv, mids[first + i]) for i, lv in enumerate(levels)),
               ("B-optimum", None, pb)]
        pts = []
        for kind, level, r in raw:
            p = {"kind": kind, "level": level, "parameters": r["parameters"], la: r["values"][ma],
                 lb: r["values"][mb], "level_error": None if level is None else r["values"][mb] / level - 1}
            p.update({k: r[k] for k in ("values", "success", "status", "constraints_met", "iterations",
                                        "evaluations", "gradient_evaluations", "simulated_seconds", "seconds")})
            pts.append(p)
        flags = dominated([[p[la], p[lb]] for p in pts]) if pts else []
        for p, flag in zip(pts, flags):
            p["dominated"] = bool(flag)
        simulated = sum(r[2]["simulated_seconds"] for r in raw)
        out.append(FrontResult(
            name=labels[j], objectives=[{"name": la, "metric": ma, "unit": TUNABLE_METRICS[ma]},
                                        {"name": lb, "metric": mb, "unit": TUNABLE_METRICS[mb]}],
            points=pts, references=refs, ends={"A": pa["tune"], "B": pb["tune"]},
            controller=f["controller"], conflict=conflict, seconds=seconds,
            simulated_seconds=simulated,
            settings={"points": points, "roads": len(roads), "duration": duration, "period": period,
                      "method": "epsilon-constraint", "constraints": [f"{m}<={v}" for m, v in extra]}))
    return out


def _references(car, damper, roads, pair, duration, period, substeps) -> dict:
    """The passive car and the ideal active LQR on the same roads: ``{name:
    {A: value, B: value, "values": {metric: mean}}}``."""
    from .registry import controller_by_name
    out = {}
    for name in REFERENCES:
        c, d = controller_by_name(name, car, damper)
        runs = [closed_loop(car, d, c, r, duration=duration, period=period, substeps=substeps).metrics
                for r in roads]
        values = {k: float(np.mean([m[k] for m in runs])) for k in TUNABLE_METRICS}
        out[name] = {pair[0][0]: values[pair[0][1]], pair[1][0]: values[pair[1][1]], "values": values}
    return out
