"""Group-held-out validation: fit damper models on one group of tests,
predict the others, and compare the models by what they predict.

A model that fits its own tests but predicts other strokes and frequencies
poorly is not a good model, so :func:`held_out` scores each candidate by
its NRMSE on the groups it was not fitted to. The fits are independent: they
run serially, on local processes or on a Dask cluster (``workers``,
``scheduler``, as :func:`~mrsuspension.compare.compare`), with the serial
run's results.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from .datasets import Dataset
from .parallel import check_parallel, run_tasks

__all__ = ["held_out", "Validation", "Candidate"]


@dataclass
class Candidate:
    """A model and how to fit it: the arguments of :func:`~mrsuspension.fit.fit`."""

    model: str
    initial: object = None
    fixed: object = None
    free: object = None
    bounds: dict | None = None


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
    """

    fits: list
    groups: dict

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
        head = f"{'model':28s} {'fitted to':10s} " + " ".join(f"{t:>{width}s}" for t in tests)
        lines = [head + f" {'held-out median':>16s}"]
        for f in self.fits:
            cells = []
            for t in tests:
                v = f["nrmse"].get(t, math.nan)
                cells.append(f"{v:{width}.1f}" if t in f["held_out"] else f"{'(' + format(v, '.1f') + ')':>{width}s}")
            med = float(np.median([f["nrmse"][t] for t in f["held_out"]]))
            flag = "" if f["success"] else "  (not converged: " + f["status"] + ")"
            lines.append(f"{f['label']:28s} {f['train']:10s} " + " ".join(cells) + f" {med:16.1f}{flag}")
        lines.append("")
        lines.append(f"{'model':28s} {'train median':>13s} {'held-out median':>16s} {'held-out max':>13s}")
        for label, s in sorted(self.scores().items(), key=lambda kv: kv[1]["held_out"]):
            lines.append(f"{label:28s} {s['train']:13.1f} {s['held_out']:16.1f} {s['held_out_max']:13.1f}"
                         + ("" if s["converged"] else "  (a fit did not converge)"))
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """The fits and scores as plain JSON-able data."""
        return {"groups": self.groups, "fits": self.fits, "scores": self.scores()}


def held_out(candidates, groups: dict, *, skip=0.0, max_iter: int = 200, max_step: float | None = None,
             workers: int = 1, scheduler=None, progress=None) -> Validation:
    """Fit every candidate to each group of tests and predict the other groups.

    Parameters
    ----------
    candidates : dict
        Label -> :class:`Candidate`, or a catalogue model name (fitted from
        its starting preset, :data:`mrsuspension.fit.STARTS`).
    groups : dict
        Group name -> list of :class:`~mrsuspension.datasets.Dataset`, for
        example the 10 mm / 1 Hz tests and the 5 mm / 3 Hz tests.
    skip : float or dict
        Seconds at each test's start left out, fitted or predicted [s]; a
        dict gives one per group.
    max_iter : int
        Ipopt's iteration limit per fit.
    max_step : float, optional
        Largest internal step [s] (default :data:`~mrsuspension.fit.DEFAULT_MAX_STEP`).
    workers, scheduler
        Local processes, or a Dask cluster, to run the fits in.
    progress : callable, optional
        ``progress(done, total)`` as fits finish.

    Returns
    -------
    Validation
    """
    from .fit import DEFAULT_MAX_STEP
    check_parallel(workers, scheduler)
    if not isinstance(groups, dict) or len(groups) < 2:
        raise ValueError("groups must be a dict of at least two named groups of tests (name -> list of Dataset)")
    for g, sets in groups.items():
        if not sets or not all(isinstance(d, Dataset) for d in sets):
            raise TypeError(f"groups[{g!r}] must be a non-empty list of Dataset")
    names = [d.name for sets in groups.values() for d in sets]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"groups: test names must be unique (results are by name), but {', '.join(twice)} "
                         f"appear more than once: give the tests distinct names")
    if not isinstance(candidates, dict) or not candidates:
        raise ValueError("candidates must be a dict: label -> Candidate or catalogue model name")
    cands = {k: Candidate(v) if isinstance(v, str) else v for k, v in candidates.items()}
    for k, c in cands.items():
        if not isinstance(c, Candidate):
            raise TypeError(f"candidates[{k!r}] must be a Candidate or a model name, got {type(c).__name__}")
    skips = skip if isinstance(skip, dict) else {g: float(skip) for g in groups}
    missing = set(groups) - set(skips)
    if missing:
        raise ValueError(f"skip: no value for group(s) {', '.join(sorted(missing))}")
    tasks = [(label, c, train, groups, skips, int(max_iter), float(max_step or DEFAULT_MAX_STEP))
             for label, c in cands.items() for train in groups]
    fits = run_tasks(_fit_group, tasks, workers=workers, scheduler=scheduler, progress=progress)
    return Validation(fits, {g: [d.name for d in sets] for g, sets in groups.items()})


def _fit_group(task) -> dict:
    """One candidate fitted to one group and scored on every test."""
    from .fit import FitError, fit, predict
    label, c, train, groups, skips, max_iter, max_step = task
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            r = fit(c.model, groups[train], initial=c.initial, fixed=c.fixed, free=c.free, bounds=c.bounds,
                    skip=skips[train], max_iter=max_iter, max_step=max_step)
        except FitError as exc:
            return {"label": label, "model": c.model, "train": train, "status": exc.status, "success": False,
                    "iterations": 0, "seconds": math.nan, "values": {},
                    "nrmse": {d.name: math.nan for sets in groups.values() for d in sets},
                    "held_out": [d.name for g, sets in groups.items() if g != train for d in sets]}
        scores = dict(r.nrmse)
        held = []
        for g, sets in groups.items():
            if g != train:
                scores.update(predict(r.damper, sets, skip=skips[g], max_step=max_step).nrmse)
                held += [d.name for d in sets]
    return {"label": label, "model": c.model, "train": train, "status": r.status, "success": r.success,
            "iterations": r.iterations, "seconds": r.wall_time,
            "values": dict(r.damper.parameters.valuesdict()), "nrmse": scores, "held_out": held}
