"""Every damper model of the catalogue fitted to the measured sine tests and
compared by what it predicts on tests held out from its fit.

Each model is fitted to the 10 mm / 1 Hz group (five currents, 0-1 A) and
predicts the 5 mm / 3 Hz group, then the other way round (group-held-out
validation). The table ranks the models by their held-out median NRMSE: the
thesis's model comparison, on real measurements.

Run::

    python identification/recipes/compare_models.py --workers 2
    python identification/recipes/compare_models.py --models bingham modified-dahl
    python identification/recipes/compare_models.py --scheduler tcp://10.0.0.5:8786 --write

``--write`` writes ``identification/results/comparison.md`` and ``.json``,
and, for the models with no shipped preset of their own, a preset fitted to the
10 mm / 1 Hz group with its 5 mm / 3 Hz prediction as its validation, into
``models/dampers/sine-tests-<model>.toml`` (only where the fit converged).
``--write --presets-only`` writes the presets of the models given and leaves
the results alone::

    python identification/recipes/compare_models.py --models modified-bouc-wen-dahl --write --presets-only

Every candidate is a catalogue model, fitted from the recipe's own start
(below, not the model's default start) with the group's skip (:data:`SKIP`,
not the default 0). A staged candidate (``fix`` and ``then``) holds its hard
parameters in its early stages, each stage starting from the last one's
result; the last stage of every candidate (its only one if not staged) is
the model's defaults: it holds what the model declares (with its reason)
and frees everything else. The comparison's header says which candidate
held what in which stage (:func:`how_fitted`). A label
``model/variant`` (none at present) would be the model fitted another way;
it writes the model's preset where :data:`PRESETS` lists it.

Starting values (SI, command in amperes) come from the data, not from the
held-out group:

* the post-yield force (``|v| > 0.3 v_max``, all ten tests) fitted by linear
  least squares on ``sign v, u sign v, v, u v``: ``F ~ (114 + 930 u) sign v +
  (910 + 5680 u) v`` (Coulomb only: ``(161 + 1219 u) sign v``; with one viscous
  slope: ``(94 + 1219 u) sign v + 1307 v``; with one yield force:
  ``179 sign v + 22190 u v``);
* the post-yield force-displacement slope: about 800 N/m;
* after a reversal the force swings from +0.5 to -0.5 of its peak over 0.2-0.5
  mm of stroke, so an exponential (Dahl, LuGre bristle) law has an inverse
  deflection scale ``K ~ ln 3 / 0.3 mm ~ 4000 1/m``;
* Spencer's preset (``spencer1997``, volts rescaled to amperes by the fit) for
  the Bouc-Wen variants.

A fit may take further starts (:data:`EXTRA_STARTS`), each an earlier fit of
the same group, never of the group it predicts. Of a candidate's fits to one
group the recipe keeps the one with the lowest training cost (half the sum of
the fitted samples' squared residuals, each test's scaled by its force's
standard deviation: what the fit minimises), never the one that predicts best,
and the comparison says which start won and what each cost.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from mrsuspension.identify.data import sine_tests
from mrsuspension.identify.validation import Candidate, held_out
from mrsuspension.parallel import run_tasks

ROOT = Path(__file__).resolve().parents[2]
#: Seconds left out at each test's start: the stroke ramps up over about
#: 1.1-1.5 s (1 Hz) and 0.6-0.7 s (3 Hz) and the model starts at rest.
SKIP = {"10mm": 1.5, "5mm": 0.7}

FA, FB = 114.0, 930.0   # yield force at 0 A [N] and per A [N/A]
CA, CB = 910.0, 5680.0  # viscous slope at 0 A [N s/m] and per A [N s/(m A)]
K = 4000.0              # inverse deflection scale [1/m]
K0 = 800.0              # weak spring [N/m]

#: Spencer's values in amperes (the volts of spencer1997 times 2.25 V / 1 A),
#: with x0 = 0: the data's force offset was removed, so k1 x0 would only
#: fit an offset.
SPENCER_A = dict(c0a=2100.0, c0b=787.5, c1a=28300.0, c1b=663.75, k0=4690.0, k1=500.0, x0=0.0, alpha_a=14000.0,
                 alpha_b=156375.0, gamma=3.63e6, beta=3.63e6, A=301.0, n=2.0, eta=190.0)

CANDIDATES = {
    "bingham": Candidate("bingham", start={"c0": 1307.0, "fc": 94.0, "fc_b": 1219.0, "f0": 0.0}),
    "bingham-extended": Candidate(
        "bingham-extended", start={"c0": 1307.0, "c1": 2.0e4, "k1": 4.0e6, "k2": 4.0e6, "fc": 94.0,
                                     "fc_b": 1219.0, "f0": 0.0}),
    "bouc-wen": Candidate(
        "bouc-wen", start={"c0a": CA, "c0b": CB, "k0": K0, "x0": 0.0, "alpha_a": FA * K, "alpha_b": FB * K,
                             "gamma": 0.5 * K ** 2, "beta": 0.5 * K ** 2, "A": 1.0, "n": 2.0},
        ),
    "modified-bouc-wen": Candidate("modified-bouc-wen", start="spencer1997"),
    "modified-bouc-wen-shear-thinning": Candidate(
        "modified-bouc-wen-shear-thinning",
        start={**SPENCER_A, "c0c": -78.75, "c1c": -66.375, "alpha_c": -15637.5, "v_c": 0.03, "m": 0.5},
        # the command laws first, with the thinning held at its start; then the thinning too
        fix=["v_c", "m"], then=([],)),
    # the shear-thinning start with the field saturating at 1 A, held with the thinning in the first stage
    "modified-bouc-wen-saturating": Candidate(
        "modified-bouc-wen-saturating",
        start={**SPENCER_A, "c0c": -78.75, "c1c": -66.375, "alpha_c": -15637.5, "v_c": 0.03, "m": 0.5, "u_s": 1.0},
        fix=["v_c", "m", "u_s"], then=([],)),
    # the shear-thinning start with a small friction element (a quarter of the
    # 0 A yield force): first with its build-up stroke, its current law and the
    # dashpot's thinning held; then with the current law alone held; then
    # everything. Freeing the current law with the rest at once, the 10 mm fit
    # ran down a valley where the Bouc-Wen element turns rigid-plastic (gamma
    # 8.2e6 m^-2, 800 times the converged fits', a pre-yield stroke of 20 um:
    # z sits at its bound, so holding A no longer fixes the Bouc-Wen scale)
    # and the friction takes the rounding: 400 iterations, not converged. From
    # the fit with the law held (the model's default start is that fit) it
    # converges in 16.
    "modified-bouc-wen-dahl": Candidate(
        "modified-bouc-wen-dahl",
        start={**SPENCER_A, "c0c": -78.75, "c1c": -66.375, "alpha_c": -15637.5, "v_c": 0.03, "m": 0.5,
               "fd_a": FA / 4, "fd_b": 0.0, "rho_d": K},
        fix=["v_c", "m", "rho_d", "fd_b"], then=(["fd_b"], [])),
    "dahl": Candidate("dahl", start={"rho": K, "fc_a": 161.0, "fc_b": 1219.0}),
    "modified-dahl": Candidate(
        "modified-dahl", start={"c0a": CA, "c0b": CB, "fc_a": FA, "fc_b": FB, "k0": K0, "sigma": K, "f0": 0.0,
                                  "eta": 190.0}),
    "lugre": Candidate(
        "lugre", start={"sigma0a": FA * K, "sigma0b": FB * K, "sigma1": 500.0, "sigma2a": CA, "sigma2b": CB,
                          "g_c": 1.0 / K, "g_s": 1.1 / K, "v_s": 0.01}),
    "modified-lugre-1": Candidate(
        "modified-lugre-1", start={"sigma_a": FA * K, "sigma0": FB * K, "sigma1": 500.0, "sigma2": CA,
                                     "sigma_b": CB, "a0": 1.0 / FB}),
    # sigma2b free: with its default 0 the large-stroke force does not depend on the
    # command; z saturates at 1/(sigma0 a0) = 1/K with a0 = 1/179 N^-1: sigma0 = 179 K
    "modified-lugre-2": Candidate(
        "modified-lugre-2", start={"sigma0a": 179.0 * K, "sigma0b": 179.0 * K, "sigma1": 500.0, "sigma2a": 100.0,
                                     "sigma2b": 22190.0, "a0": 1.0 / 179.0}),
    "modified-lugre-3": Candidate(
        "modified-lugre-3", start={"f0": 0.0, "alpha": K, "beta_a": FA * K, "beta_b": FB * K, "gamma_a": CA,
                                     "gamma_b": CB, "delta_a": K0, "delta_b": 3000.0, "epsilon_a": 500.0,
                                     "epsilon_b": 500.0}),
}

#: The shear-thinning model's fit of the 10 mm group as the fit of commit
#: e82b5d4 found it (training cost 66.2, NRMSE 4.2-6.7 %): from the
#: recipe's start the fit since ends at cost 78.3 (4.4-6.9 %), and four
#: seeded starts spread a factor of three either way about that start
#: ended there too. Its other values are the model's defaults (A = 301,
#: n = 2, eta = 190 1/s, x0 = 0), as the recipe's start has them.
SHEAR_THINNING_10MM_E82B5D4 = {
    **SPENCER_A, "c0a": 14287.982797218743, "c0b": 103135.38192482675, "c0c": -40169.52866252484,
    "c1a": 20727.78045767334, "c1b": 0.0, "c1c": 538569.9945632392, "k0": 904.1669243344292, "k1": 0.0,
    "x0": 0.0, "f0": 0.4818881701886917, "alpha_a": 219.55122354910267, "alpha_b": 2608.9483576973967,
    "alpha_c": 1297.8973141492654, "v_c": 0.009051043813707867, "m": 0.15882705525597593,
    "gamma": 14167.49530557196, "beta": 4456.397779642078}

#: Further starts: label -> group -> [(name, starting values)], each an
#: earlier fit of that group (a fit of the other group would carry the
#: held-out tests into the start). Fitted on the candidate's defaults (its
#: last stage) and kept only if its training cost is lower.
EXTRA_STARTS = {
    "modified-bouc-wen-shear-thinning": {"10mm": [("earlier fit (e82b5d4)", SHEAR_THINNING_10MM_E82B5D4)]},
}

#: The name of a fit's own start in the comparison
OWN_START = "recipe's start"

#: Models with no shipped preset of their own (the thesis prints no parameters
#: for them, or none the models/ folder holds): their fits become presets, and
#: so the starting values a fit of that model takes by default.
#: A label ``model/variant`` writes the model's preset.
PRESETS = ("bouc-wen", "bingham-extended", "dahl", "modified-bouc-wen-shear-thinning",
           "modified-bouc-wen-saturating", "modified-bouc-wen-dahl",
           "modified-dahl", "lugre",
           "modified-lugre-1", "modified-lugre-2",
           "modified-lugre-3")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=list(CANDIDATES), choices=list(CANDIDATES), metavar="MODEL")
    ap.add_argument("--max-iter", type=int, default=200, help="Ipopt iterations per fit (default 200)")
    ap.add_argument("--workers", type=int, default=1, help="local processes to run the fits in (default 1)")
    ap.add_argument("--scheduler", default=None, help="a Dask scheduler address to run the fits on")
    ap.add_argument("--write", action="store_true", help="write the results and the presets")
    ap.add_argument("--overwrite", action="store_true", help="replace results and presets written before")
    ap.add_argument("--presets-only", action="store_true",
                    help="with --write: write the presets of the models fitted, not the results")
    args = ap.parse_args()
    tests = sine_tests()
    groups = {g: [d for d in tests if d.name.startswith(g)] for g in ("10mm", "5mm")}
    wall = time.perf_counter()
    v = held_out({k: CANDIDATES[k] for k in args.models}, groups, skip=SKIP, max_iter=args.max_iter,
                 workers=args.workers, scheduler=args.scheduler,
                 progress=lambda done, total: print(f"  {done}/{total} fits done, {time.perf_counter() - wall:.0f} s",
                                                    file=sys.stderr, flush=True))
    extra = [(label, train, name, start) for label in args.models
             for train, named in EXTRA_STARTS.get(label, {}).items() for name, start in named]
    if extra:
        tasks = [(CANDIDATES[label], train, name, start, groups, SKIP, args.max_iter)
                 for label, train, name, start in extra]
        done = run_tasks(_fit_from, tasks, workers=args.workers, scheduler=args.scheduler)
    else:
        done = []
    keep_cheapest(v, groups, [(label, train, name, row, result)
                              for (label, train, name, _), (row, result) in zip(extra, done)])
    table = v.table()
    print(table)
    for line in start_lines(v):
        print(line)
    print(f"\nbest by held-out median: {v.best()}; {time.perf_counter() - wall:.0f} s in all")
    if args.write:
        write(v, table, args.overwrite, results=not args.presets_only)
    return 0


def training_cost(row: dict, groups: dict) -> float:
    """What the fit minimises, from a fit's row: half the sum over its
    fitted samples of the squared residual scaled by the test's force's
    standard deviation, ``0.5 sum_i n_i (NRMSE_i / 100)**2``, ``n_i`` the
    samples after the group's skip (the fit's residual runs from the
    second sample)."""
    n = {d.name: int(np.count_nonzero(d.t[1:] - d.t[0] >= SKIP[g])) for g, sets in groups.items() for d in sets}
    return 0.5 * sum(n[k] * (e / 100.0) ** 2 for k, e in row["nrmse"].items() if k not in row["held_out"])


def _fit_from(task):
    """A candidate's fit to one group from a further start, on its defaults
    (its last stage), scored on every test as :func:`held_out` scores it:
    ``(row, (FitResult, Prediction of the held-out tests))``."""
    c, train, name, start, groups, skip, max_iter = task
    last = c.then[-1] if c.then else c.fix
    from mrsuspension.identify.fitting import fit, predict
    from mrsuspension.identify.result import Prediction
    from mrsuspension.identify.solver import FitError
    others = [d for g, sets in groups.items() if g != train for d in sets]
    row = {"label": None, "model": c.model, "train": train, "held_out": [d.name for d in others]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            r = fit(c.model, groups[train], start=start, fix=last, free=c.free, bounds=c.bounds, skip=skip[train],
                    max_iter=max_iter)
        except FitError as exc:
            return ({**row, "status": exc.status, "success": False, "iterations": 0, "seconds": 0.0, "values": {},
                     "nrmse": {}}, (None, None))
        scores, forces = dict(r.nrmse), []
        for g, sets in groups.items():
            if g != train:
                p = predict(r.damper, sets, skip=skip[g])
                scores.update(p.nrmse)
                forces += p.force
    prediction = Prediction(others, forces, {k: scores[k] for k in row["held_out"]},
                            min(skip[g] for g in groups if g != train))
    return ({**row, "status": r.status, "success": r.success, "iterations": r.iterations, "seconds": r.wall_time,
             "values": dict(r.damper.parameters.valuesdict()), "nrmse": scores}, (r, prediction))


def keep_cheapest(v, groups: dict, extra: list) -> None:
    """Give every fit in ``v`` its ``start`` and training ``cost``, and put
    in place of a fit each further start's fit of the same candidate and
    group that converged at a lower training cost (in place, so the table,
    the scores and the presets are the kept fits'). Each kept row's
    ``starts`` lists every start tried with its status and cost."""
    for f in v.fits:
        f["start"] = OWN_START
        f["cost"] = training_cost(f, groups) if f["success"] else None
        f["starts"] = [{"start": OWN_START, "status": f["status"], "success": f["success"], "cost": f["cost"]}]
    for label, train, name, row, result in extra:
        i = next(k for k, f in enumerate(v.fits) if f["label"] == label and f["train"] == train)
        row = {**row, "label": label, "start": name,
               "cost": training_cost(row, groups) if row["success"] else None}
        tried = v.fits[i]["starts"] + [{"start": name, "status": row["status"], "success": row["success"],
                                        "cost": row["cost"]}]
        if row["success"] and (v.fits[i]["cost"] is None or row["cost"] < v.fits[i]["cost"]):
            v.fits[i], v.results[i] = row, result
        v.fits[i]["starts"] = tried


def start_lines(v) -> list:
    """One line per fit that had more than one start: each start's cost, and which was kept."""
    out = []
    for f in v.fits:
        if len(f.get("starts", ())) > 1:
            each = "; ".join(f"{s['start']}: " + (f"{s['cost']:.2f}" if s["success"] else f"not converged ({s['status']})")
                             for s in f["starts"])
            out.append(f"{f['label']} fitted to {f['train']}: training cost from the {each}; kept: {f['start']}")
    return out


def how_fitted(v=None) -> list:
    """The comparison's paragraph on how its fits ran, from :data:`CANDIDATES`
    and :data:`EXTRA_STARTS` (of the fits in ``v``, or of every candidate),
    as markdown lines: the recipe's starts, skips and staged holds, not a
    fit from each model's default start."""
    labels = list(dict.fromkeys(f["label"] for f in v.fits)) if v is not None else list(CANDIDATES)
    named = [(k, CANDIDATES[k].start) for k in labels if isinstance(CANDIDATES[k].start, str)]
    staged, beyond = [], []
    for k in labels:
        c = CANDIDATES[k]
        *early, last = (c.fix, *c.then)
        early = [fix for fix in early if fix]
        off_defaults = bool(last or c.free or c.bounds)
        if early:
            staged.append(f"`{k}` first with " + ", then with ".join(
                ", ".join(f"`{p}`" for p in fix) + " held" for fix in early)
                + (", then as below" if off_defaults else ", then on its defaults"))
        if off_defaults:
            # a candidate whose last stage is not the defaults (none at present) says so
            beyond.append(f"`{k}` holding {', '.join(last or ()) or 'nothing more'}, freeing "
                          f"{', '.join(c.free or ()) or 'nothing more'}, bounds {c.bounds or 'the defaults'}")
    extra = [f"`{k}` fitted to {g} also from the start \"{name}\"" for k in labels
             for g, starts in EXTRA_STARTS.get(k, {}).items() for name, _ in starts]
    text = ("These are not fits from the models' default starts on their default settings. Each fit leaves out "
            + " and ".join(f"the first {s:g} s of each {g} test" for g, s in SKIP.items())
            + " (the amplitude ramps), and starts from values the recipe derives from the data by hand (its "
              "docstring gives them)"
            + ("; " + ", ".join(f"`{k}` from the `{n}` preset" for k, n in named) if named else "") + ". "
            + ("Some are fitted in stages, each stage from the last one's result: " + "; ".join(staged) + ". "
               if staged else "")
            + "The last stage of every fit (the only one of the others) holds only what the model's defaults "
              "hold (its own holds, such as `A` and `x0`, `eta` where no test's command changes within the "
              "test, and any flat direction the fit finds) and frees everything the defaults free"
            + (", except " + "; ".join(beyond) if beyond else "") + "."
            + (" Further starts, each an earlier fit of the same group fitted in that last stage alone: "
               + "; ".join(extra) + "; of a fit's starts the one with the lower training cost is kept."
               if extra else ""))
    out, line = [], ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > 100:
            out.append(line)
            line = word
        else:
            line = f"{line} {word}" if line else word
    return out + [line]


def write(v, table: str, overwrite: bool, results: bool = True) -> None:
    from mrsuspension.fileio import outputs
    out_dir = ROOT / "identification" / "results"
    out_dir.mkdir(exist_ok=True)
    lines = ["# Damper models compared on the measured sine tests", "",
             "Written by `python identification/recipes/compare_models.py --write`. Each model is fitted to one",
             "group of tests and predicts the other; NRMSE [%] per test, the fitted tests in brackets. The",
             "held-out error is what counts.", "", *how_fitted(v), "", "```", table, "```", "",
             *[f"{line}." for line in start_lines(v)], "",
             "| model | fitted to | start | status | iterations | seconds | training cost |",
             "|---|---|---|---|---|---|---|"]
    lines += [f"| {f['label']} | {f['train']} | {f['start']} | {f['status']} | {f['iterations']} | {f['seconds']:.0f} "
              f"| {'' if f['cost'] is None else format(f['cost'], '.2f')} |" for f in v.fits]
    if results:
        with outputs(overwrite) as out:
            out.write_bytes(out_dir / "comparison.md", ("\n".join(lines) + "\n").encode())
            out.write_bytes(out_dir / "comparison.json", (json.dumps(v.to_dict(), indent=1) + "\n").encode())
    for label in PRESETS:
        if not any(f["label"] == label for f in v.fits):
            continue
        result, held = v.result(label, "10mm")
        if result is None or not result.success:
            print(f"{label}: the 10 mm fit did not converge; no preset written", file=sys.stderr)
            continue
        model, _, variant = label.partition("/")
        variant = f" ({variant})" if variant else ""
        path = result.to_preset(ROOT / "models" / "dampers" / f"sine-tests-{model}.toml", overwrite=overwrite,
                                description=f"{model}{variant} fitted to the measured 10 mm / 1 Hz sine tests (0-1 A); "
                                            f"validated on the 5 mm / 3 Hz tests", held_out=held)
        print(f"wrote {path}")


if __name__ == "__main__":
    sys.exit(main())
