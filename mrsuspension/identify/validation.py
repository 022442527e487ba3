"""Group-held-out validation: fit damper models on one group of tests,
predict the others, and compare the models by what they predict.

A model that fits its own tests but predicts other strokes and frequencies
poorly is not a good model, so :func:`held_out` scores each candidate by
its NRMSE on the groups it was not fitted to. The fits are independent: they
run serially, on local processes or on a Dask cluster (``workers``,
``scheduler``, as :func:`~mrsuspension.control.comparison.compare`), with the serial
run's results.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..checks import BadInput, BadType
from .data import Dataset
from ..parallel import check_parallel, run_tasks

__all__ = ["held_out", "held_out_in_time", "Validation", "Candidate"]


@dataclass
class Candidate:
    """A model and how to fit it: the arguments of :func:`~mrsuspension.identify.fitting.fit`
    (``start``, ``fix``, ``free``, ``bounds``), and optional later stages
    (``then``). ``initial`` and ``fixed`` are the former names of ``start``
    and ``fix``."""

    model: str
    start: object = None
    fix: object = None
    free: object = None
    bounds: dict | None = None
    #: Later stages: each a ``fix`` argument, fitted from the previous
    #: stage's result (free the hard parameters once the others are close).
    then: tuple = ()
    initial: object = field(default=None, repr=False)
    fixed: object = field(default=None, repr=False)

    def __post_init__(self):
        from ..checks import renamed
        self.start = renamed(self.start, self.initial, "start", "initial")
        self.fix = renamed(self.fix, self.fixed, "fix", "fixed")
        self.initial = self.fixed = None


@dataclass
class Validation:
    """What :func:`held_out` returns.

    Attributes
    ----------
    fits : list of dict
        One per (candidate, training group): ``label``, ``model``, ``train``
        (group name), ``status``, ``success``, ``iterations``, ``seconds``,
        ``values`` (every parameter, SI), ``nrmse`` (test name -> NRMSE [%]
        on every test, fitted or held out) and ``held_out`` (the names of
        the tests not fitted).
    groups : dict
        Group name -> test names.
    results : list
        Per fit: ``(FitResult, Prediction of the held-out tests)``, or
        ``(None, None)`` where the fit failed.
    """

    fits: list
    groups: dict
    results: list = field(default_factory=list, repr=False)

    def result(self, label: str, train: str):
        """The :class:`~mrsuspension.identify.fitting.FitResult` of ``label`` fitted to the
        group ``train``, and the :class:`~mrsuspension.identify.fitting.Prediction` of the
        tests held out from it (None, None when that fit failed)."""
        for f, r in zip(self.fits, self.results):
            if f["label"] == label and f["train"] == train:
                return r
        raise KeyError(f"no fit of {label!r} to group {train!r}")

    def scores(self) -> dict:
        """Candidate label -> ``{"train": median NRMSE on the fitted tests,
        "held_out": median over every held-out test, "held_out_max": worst
        held-out test, "converged": every fit converged}`` [%]."""
        out: dict = {}
        for label in dict.fromkeys(f["label"] for f in self.fits):
            rows = [f for f in self.fits if f["label"] == label]
            train = [v for f in rows for k, v in f["nrmse"].items() if k not in f["held_out"]]
            held = [v for f in rows for k, v in f["nrmse"].items() if k in f["held_out"]]
            out[label] = {"train": float(np.median(train)), "held_out": float(np.median(held)),
                          "held_out_max": float(np.max(held)), "converged": all(f["success"] for f in rows)}
        return out

    def best(self) -> str:
        """The candidate with the lowest held-out median NRMSE."""
        s = self.scores()
        return min(s, key=lambda k: s[k]["held_out"])

    def table(self) -> str:
        """NRMSE [%] per candidate and test, one row per fit: held-out tests
        are the ones that count; fitted tests are in brackets."""
        tests = [t for names in self.groups.values() for t in names]
        width = max(8, *(len(t) for t in tests))
        lw = max(5, *(len(f["label"]) for f in self.fits))
        head = f"{'model':{lw}s} {'fitted to':10s} " + " ".join(f"{t:>{width}s}" for t in tests)
        lines = [head + f" {'held-out median':>16s}"]
        for f in self.fits:
            cells = []
            for t in tests:
                v = f["nrmse"].get(t, math.nan)
                cells.append(f"{v:{width}.1f}" if t in f["held_out"] else f"{'(' + format(v, '.1f') + ')':>{width}s}")
            med = float(np.median([f["nrmse"][t] for t in f["held_out"]]))
            flag = "" if f["success"] else "  (not converged: " + f["status"] + ")"
            lines.append(f"{f['label']:{lw}s} {f['train']:10s} " + " ".join(cells) + f" {med:16.1f}{flag}")
        lines.append("")
        lines.append(f"{'model':{lw}s} {'train median':>13s} {'held-out median':>16s} {'held-out max':>13s}")
        for label, s in sorted(self.scores().items(), key=lambda kv: kv[1]["held_out"]):
            lines.append(f"{label:{lw}s} {s['train']:13.1f} {s['held_out']:16.1f} {s['held_out_max']:13.1f}"
                         + ("" if s["converged"] else "  (a fit did not converge)"))
        return "\n".join(lines)

    def report(self) -> str:
        """The comparison as text: :meth:`table`."""
        return self.table()

    def plot(self):
        """Each candidate's NRMSE [%] per test, one panel per training group:
        a bar per candidate and test, the held-out tests (the ones that
        count) solid, the fitted ones hatched. Returns a matplotlib Figure
        (no pyplot state)."""
        from matplotlib.figure import Figure
        labels = list(dict.fromkeys(f["label"] for f in self.fits))
        tests = [t for names in self.groups.values() for t in names]
        fig = Figure(figsize=(max(6.0, 0.45 * len(tests) * max(1, len(labels)) + 2), 2.8 * len(self.groups)),
                     layout="constrained")
        axes = fig.subplots(len(self.groups), 1, squeeze=False)[:, 0]
        width = 0.8 / max(1, len(labels))
        for ax, train in zip(axes, self.groups):
            for k, label in enumerate(labels):
                row = next((f for f in self.fits if f["label"] == label and f["train"] == train), None)
                if row is None:
                    continue
                for j, t in enumerate(tests):
                    held = t in row["held_out"]
                    ax.bar(j + (k - (len(labels) - 1) / 2) * width, row["nrmse"].get(t, math.nan), width,
                           color=f"C{k}", alpha=1.0 if held else 0.35, hatch=None if held else "//",
                           label=label if j == 0 else None)
            ax.set_xticks(range(len(tests)), tests, rotation=30, ha="right", fontsize=8)
            ax.set_ylabel("NRMSE [%]")
            ax.set_title(f"fitted to {train} (hatched: fitted tests; solid: held out)", fontsize=9, loc="left")
            ax.grid(axis="y", alpha=0.3)
        axes[0].legend(fontsize=8)
        return fig

    def to_dict(self) -> dict:
        """The fits and scores as plain JSON-able data."""
        return {"groups": self.groups, "fits": self.fits, "scores": self.scores()}

    def to_dataframe(self):
        """One row per fit and test: ``model`` (the candidate), ``train``
        (the group fitted), ``test``, ``nrmse`` [%], ``held_out`` (whether
        the test was not fitted: the rows that count). Needs pandas."""
        from ..checks import import_pandas
        pd = import_pandas("Validation.to_dataframe")
        return pd.DataFrame([{"model": f["label"], "train": f["train"], "test": t, "nrmse": float(v),
                              "held_out": t in f["held_out"]} for f in self.fits for t, v in f["nrmse"].items()])


def held_out(candidates, groups: dict, *, skip=0.0, max_iter: int = 200, max_step: float | None = None,
             workers: int = 1, scheduler=None, progress=None) -> Validation:
    """Fit every candidate to each group of tests and predict the other groups.

    Parameters
    ----------
    candidates : dict
        Label -> :class:`Candidate`, or a catalogue model name (fitted from
        its starting preset, :data:`mrsuspension.identify.fitting.STARTS`).
    groups : dict
        Group name -> list of :class:`~mrsuspension.identify.data.Dataset`, for
        example the 10 mm / 1 Hz tests and the 5 mm / 3 Hz tests.
    skip : float or dict
        Seconds at each test's start left out, fitted or predicted [s]; a
        dict gives one per group.
    max_iter : int
        Ipopt's iteration limit per fit.
    max_step : float, optional
        Largest internal step [s] (default :data:`~mrsuspension.identify.fitting.DEFAULT_MAX_STEP`).
    workers, scheduler
        Local processes, or a Dask cluster, to run the fits in.
    progress : callable, optional
        ``progress(done, total)`` as fits finish.

    Returns
    -------
    Validation

    Examples
    --------
    Bingham's model fitted to one shipped 10 mm test and to one 5 mm test,
    each scored on the other (NRMSE in %, a fitted test's own in brackets):

    >>> import mrsuspension as ms
    >>> tests = {d.name: d for d in ms.sine_tests()}
    >>> groups = {"10 mm": [tests["10mm1Hz0A"]], "5 mm": [tests["5mm3Hz0A"]]}
    >>> v = ms.held_out({"Bingham": "bingham"}, groups)
    >>> [(f["train"], f["success"], round(f["nrmse"][f["held_out"][0]])) for f in v.fits]
    [('10 mm', True, 26), ('5 mm', True, 20)]
    """
    from .fitting import DEFAULT_MAX_STEP
    check_parallel(workers, scheduler)
    if not isinstance(groups, dict) or len(groups) < 2:
        raise BadInput("groups must be a dict of at least two named groups of tests (name -> list of Dataset)")
    for g, sets in groups.items():
        if not sets or not all(isinstance(d, Dataset) for d in sets):
            raise BadType(f"groups[{g!r}] must be a non-empty list of Dataset")
    names = [d.name for sets in groups.values() for d in sets]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise BadInput(f"groups: test names must be unique (results are by name), but {', '.join(twice)} "
                         f"appear more than once: give the tests distinct names")
    if not isinstance(candidates, dict) or not candidates:
        raise BadInput("candidates must be a dict: label -> Candidate or catalogue model name")
    cands = {k: Candidate(v) if isinstance(v, str) else v for k, v in candidates.items()}
    for k, c in cands.items():
        if not isinstance(c, Candidate):
            raise BadType(f"candidates[{k!r}] must be a Candidate or a model name, got {type(c).__name__}")
    skips = skip if isinstance(skip, dict) else {g: float(skip) for g in groups}
    missing = set(groups) - set(skips)
    if missing:
        raise BadInput(f"skip: no value for group(s) {', '.join(sorted(missing))}")
    tasks = [(label, c, train, groups, skips, int(max_iter), float(max_step or DEFAULT_MAX_STEP))
             for label, c in cands.items() for train in groups]
    done = run_tasks(_fit_group, tasks, workers=workers, scheduler=scheduler, progress=progress)
    return Validation([row for row, _ in done], {g: [d.name for d in sets] for g, sets in groups.items()},
                      [result for _, result in done])


def _fit_group(task) -> dict:
    """One candidate fitted to one group and scored on every test."""
    from .fitting import FitError, fit, predict
    label, c, train, groups, skips, max_iter, max_step = task
    others = [d for g, sets in groups.items() if g != train for d in sets]
    held = [d.name for d in others]
    iterations, seconds = 0, 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            r = None
            for fix in (c.fix, *c.then):
                # what the candidate frees stays free in every stage that does not fix it (only in the
                # first, a later stage held it again by the model's default and never fitted it)
                free = [k for k in (c.free or ()) if k not in (fix or ())] or None
                r = fit(c.model, groups[train], start=c.start if r is None else r.damper, fix=fix,
                        free=free, bounds=c.bounds, skip=skips[train], max_iter=max_iter, max_step=max_step)
                iterations, seconds = iterations + r.iterations, seconds + r.wall_time
        except FitError as exc:
            return ({"label": label, "model": c.model, "train": train, "status": exc.status, "success": False,
                     "iterations": iterations, "seconds": seconds, "values": {},
                     "nrmse": {d.name: math.nan for sets in groups.values() for d in sets}, "held_out": held},
                    (None, None))
        scores = dict(r.nrmse)
        # one prediction per held-out group (its tests on threads), over the group's skip
        forces = []
        for g, sets in groups.items():
            if g != train:
                p = predict(r.damper, sets, skip=skips[g], max_step=max_step)
                scores.update(p.nrmse)
                forces += p.force
    from .fitting import Prediction
    prediction = Prediction(others, forces, {k: scores[k] for k in held},
                            min(skips[g] for g in groups if g != train))
    return ({"label": label, "model": c.model, "train": train, "status": r.status, "success": r.success,
             "iterations": iterations, "seconds": seconds, "values": dict(r.damper.parameters.valuesdict()),
             "nrmse": scores, "held_out": held}, (r, prediction))


def held_out_in_time(model: str, datasets, fraction: float = 0.7, **fit_arguments):
    """Fit the first part of each test and predict the rest: validation on
    one long test (a random-excitation test, say), where there is no other
    group to hold out.

    Each test is cut at ``fraction`` of its duration
    (:meth:`~mrsuspension.identify.data.Dataset.split`); the fit sees the first
    parts only. The rest of each test is scored on the whole test simulated
    from its start (the rest begins in mid-motion, where the damper's state
    is not its rest state), so the held-out error is that of the samples the
    fit never saw.

    Parameters
    ----------
    model : str
        A catalogue model.
    datasets : Dataset or list of Dataset
    fraction : float
        Share of each test's duration fitted, ``0 < fraction < 1`` (default
        0.7).
    **fit_arguments
        Passed to :func:`~mrsuspension.identify.fitting.fit` (``start``, ``fix``, ``free``,
        ``skip``, ...).

    Returns
    -------
    result : FitResult
        The fit of the first parts.
    prediction : Prediction
        The fitted damper on the whole tests, its NRMSE over each test's
        rest only (``prediction.nrmse``, :attr:`Prediction.median_nrmse`).

    Examples
    --------
    Bingham's model fitted to the first 70 % of a shipped test, scored on
    the last 30 % (NRMSE in %):

    >>> import mrsuspension as ms
    >>> test = [d for d in ms.sine_tests() if d.name == "10mm1Hz0A"]
    >>> result, prediction = ms.held_out_in_time("bingham", test)
    >>> result.success, round(prediction.nrmse["10mm1Hz0A"])
    (True, 13)
    """
    from .data import as_datasets
    from .fitting import Prediction, fit, predict
    sets = as_datasets(datasets)
    parts = [d.split(fraction) for d in sets]
    result = fit(model, [first for first, _ in parts], **fit_arguments)
    forces, scores = [], {}
    for d, (_, rest) in zip(sets, parts):
        p = predict(result.damper, d, skip=float(rest.t[0] - d.t[0]))
        forces += p.force
        scores[d.name] = p.nrmse[d.name]
    return result, Prediction(sets, forces, scores, 0.0)
