"""A controller comparison as a report folder: Markdown, JSON and figures.

:func:`write_report` writes what :func:`~mrsuspension.control.comparison.compare`
returns (best run with ``traces=True``) into a folder, for
``mrsuspension compare --report DIR``:

``report.md``
    For a suspension engineer: what was compared (vehicle and damper as
    given by ``title``, road, seeds, run length, control period,
    integration), the metrics table (mean over seeds, change against the
    passive car, failed runs with their reason), the semi-active checks
    (no command outside the damper's identified range, energy dissipated,
    work returned) and the figures with a caption each.
``comparison.json``
    ``Comparison.to_dict()`` as strict JSON, exactly as ``--json`` writes it.
``time-responses.png``, ``commands.png``
    Body acceleration and suspension travel of every controller, and the
    desired force and command of the controlled ones, on the first road and
    seed (only when the runs kept traces).
``relative-metrics.png``
    Grouped bars of each table metric's change against passive [%].
``trade-off.png``
    Comfort (Wk-weighted body acceleration RMS) against road holding
    (dynamic tyre load) and against suspension travel, one point per
    controller at its mean over seeds with the seeds' range as bars: the
    figure users read to see which law buys comfort with what.

Everything is checked before any work (:func:`check_report`), drawn in
memory, then written with :func:`mrsuspension.fileio.outputs`: all files
or none, existing ones replaced only with ``overwrite``. Figures are drawn
on :class:`matplotlib.figure.Figure` objects with the Agg renderer, without
pyplot's global state.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .control.comparison import TABLE_METRICS, Comparison, Run
from .fileio import check_folder, outputs
from .plotting import figure_bytes
from .simulation.metrics import METRIC_LABELS

__all__ = ["write_report", "check_report", "REPORT_FILES"]

#: The files of a report folder (a folder holds one report: all are checked).
REPORT_FILES = ("report.md", "comparison.json", "time-responses.png", "commands.png", "relative-metrics.png",
                "trade-off.png")

_LABEL = "report"


#: Short names for the bar chart's legend.
_LEGEND = {"body_acceleration_rms": "body acc. RMS", "body_acceleration_wk_rms": "Wk acc. RMS",
           "suspension_travel_rms": "travel RMS", "tyre_load_rms_ratio": "tyre load RMS",
           "damping_energy": "damping energy"}



# --------------------------------------------------------------------------
# checks


def check_report(directory, overwrite: bool = False) -> Path:
    """Check, before any work, that a report can be written into ``directory``.

    Parameters
    ----------
    directory : str or os.PathLike
        The report folder; it is created (with missing parents) if missing.
    overwrite : bool
        Whether existing report files (:data:`REPORT_FILES`) may be replaced.

    Returns
    -------
    pathlib.Path
        ``directory`` as given.

    Raises
    ------
    ValueError
        (an :class:`~mrsuspension.fileio.OutputPathError`) the path is empty,
        not a path, an existing file, lies under a file, or cannot be written.
    FileExistsError
        (an :class:`~mrsuspension.fileio.OutputExistsError`) a report file
        exists there and ``overwrite`` is false.
    """
    return check_folder(directory, _LABEL, overwrite, REPORT_FILES)


# --------------------------------------------------------------------------
# the report


def write_report(comparison: Comparison, directory, *, title: str | None = None,
                 overwrite: bool = False, out=None) -> list[Path]:
    """Write a controller comparison as a report folder.

    Parameters
    ----------
    comparison : Comparison
        From :func:`~mrsuspension.control.comparison.compare`; with ``traces=True`` the
        report has the time responses and commands too.
    directory : str or os.PathLike
        The folder; created (with missing parents) if missing.
    title : str, optional
        What was compared, e.g. ``"vehicle thesis, damper spencer1997
        (spencer)"``: the comparison itself does not record the car and
        damper.
    overwrite : bool
        Replace existing report files. Without it, any of
        :data:`REPORT_FILES` in the folder is refused.
    out : mrsuspension.fileio.Outputs, optional
        A transaction of other files (the command's ``--json``, say) to
        write the report in: its files are placed, and its folder kept,
        when that transaction commits, all or none with the others. By
        default the report is its own transaction.

    Returns
    -------
    list of pathlib.Path
        The files written (``directory / name``): ``report.md``,
        ``comparison.json``, then the figures.

    Raises
    ------
    TypeError
        ``comparison`` is not a Comparison.
    ValueError
        The comparison has no runs, or the folder cannot be used (see
        :func:`check_report`). Nothing is written.
    FileExistsError
        A report file exists and ``overwrite`` is false. Nothing is written.
    """
    if not isinstance(comparison, Comparison):
        raise TypeError(f"comparison must be a Comparison (from mrsuspension.control.comparison.compare), "
                        f"got {type(comparison).__name__}")
    if not comparison.runs:
        raise ValueError("comparison has no runs: nothing to report")
    if title is not None and not isinstance(title, str):
        raise TypeError(f"title must be a str or None, got {type(title).__name__}")
    folder = check_report(directory, overwrite)

    data = json.dumps(comparison.to_dict(), allow_nan=False).encode()
    figures = {}
    traced = _traced_runs(comparison)
    if traced:
        colours = _colours(_names(comparison))
        figures["time-responses.png"] = figure_bytes(_time_responses(traced, colours))
        controlled = [r for r in traced if r.controller != "passive"]
        if controlled:
            figures["commands.png"] = figure_bytes(_commands(controlled, colours))
    figures["relative-metrics.png"] = figure_bytes(_relative_metrics(comparison))
    figures["trade-off.png"] = figure_bytes(trade_off_figure(comparison))
    stale = [n for n in ("time-responses.png", "commands.png") if n not in figures and (folder / n).exists()]
    text = _markdown(comparison, title, traced, list(figures), stale).encode("utf-8")

    if out is None:
        with outputs(overwrite) as own:
            return _write_files(own, folder, text, data, figures)
    return _write_files(out, folder, text, data, figures)


def _write_files(out, folder: Path, text: bytes, data: bytes, figures: dict) -> list[Path]:
    out.mkdir(folder)  # removed again, if created, when the transaction does not commit
    written = [out.write_bytes(folder / "report.md", text), out.write_bytes(folder / "comparison.json", data)]
    written += [out.write_bytes(folder / name, png) for name, png in figures.items()]
    return written


# --------------------------------------------------------------------------
# grouping and numbers


def _family(run: Run) -> str:
    """The road without its seed: a random road's description ends with it."""
    suffix = f", seed {run.seed}"
    return run.road[:-len(suffix)] if run.road.endswith(suffix) else run.road


def _names(comparison: Comparison) -> list[str]:
    return list(dict.fromkeys(r.controller for r in comparison.runs))


def _families(comparison: Comparison) -> list[str]:
    return list(dict.fromkeys(_family(r) for r in comparison.runs))


def _rows(comparison: Comparison, family: str, name: str) -> list[Run]:
    return [r for r in comparison.runs if r.controller == name and _family(r) == family]


def _value(runs: list[Run], metric: str) -> float:
    """Mean over the runs (NaN if any lacks it or it is not finite)."""
    vals = [_float(r.metrics.get(metric)) for r in runs]
    return float(np.mean(vals)) if vals and all(math.isfinite(v) for v in vals) else math.nan


def _change(comparison: Comparison, runs: list[Run], metric: str) -> float:
    """Mean over the runs of the change against passive on the same road and seed [%]."""
    vals = [_float(comparison.relative(r).get(metric)) for r in runs]
    return float(np.mean(vals)) if vals and all(math.isfinite(v) for v in vals) else math.nan


def _float(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _is_active(name: str) -> bool:
    return name.startswith("active")


def _kind(name: str) -> str:
    if _is_active(name):
        return "active"
    if name == "passive":
        return "passive"
    if name == "mr-constant":
        return "MR, constant command"
    return "semi-active"


def _num(v: float) -> str:
    return "n/a" if not math.isfinite(v) else f"{v:.4g}"


def _pct(v: float) -> str:
    return "" if not math.isfinite(v) else f" ({v:+.1f} %)"


def _cell(text: str) -> str:
    """Text safe inside a Markdown table cell: one line, pipes escaped."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _line(text: str) -> str:
    return " ".join(str(text).split())


def _seconds(v: float) -> str:
    if v >= 1:
        return f"{v:g} s"
    return f"{v * 1e3:g} ms"


# --------------------------------------------------------------------------
# Markdown


def _markdown(comparison: Comparison, title, traced, figures, stale) -> str:
    runs = comparison.runs
    names = _names(comparison)
    families = _families(comparison)
    failed = [r for r in runs if r.error is not None]
    head = "Controller comparison" + (f": {_line(title)}" if title else "")
    md = [f"# {head}", ""]

    md += ["## What was compared", ""]
    md.append(f"- **Vehicle and damper:** {_line(title)}" if title else
              "- **Vehicle and damper:** not recorded in the comparison (pass `title=` to name them)")
    pd = getattr(comparison, "settings", {}).get("parallel_damping")
    if pd is not None:
        md.append("- **Damping:** " + ("the MR damper and the ideal devices act in parallel with the car's C_b "
                                       "(thesis eq. 3.2c): they can only add damping to the passive car" if pd else
                                       "the MR damper and the ideal devices replace the car's C_b, as in a "
                                       "production semi-active car (the thesis's car, eq. 3.2c, keeps C_b beside "
                                       "its MR damper); `passive` is the car with C_b alone"))
    for fam in families:
        seeds = sorted({r.seed for r in runs if _family(r) == fam})
        md.append(f"- **Road:** {_line(fam)}; seed{'s' if len(seeds) > 1 else ''} "
                  f"{', '.join(str(s) for s in seeds)}")
    md.append(f"- **Controllers:** {', '.join(f'`{n}`' for n in names)}; `passive` is the reference")
    md.append(f"- **Run length:** {_durations(runs, traced)}")
    md.append(f"- **Control period:** {_periods(runs)}")
    integ = _integration(runs)
    if integ:
        md.append(f"- **Integration:** {integ}")
    wall = sum(r.wall_time for r in runs)
    md.append(f"- **Runs:** {len(runs)}, {len(failed)} failed; {wall:.3g} s of computing")
    md.append("")

    md += ["## Metrics", ""]
    md.append("Mean over the seeds that ran. In brackets: the change against the passive car, "
              "(x - x_passive) / |x_passive| on the same road and seed, averaged over the seeds; negative is a "
              "reduction. Damping energy is the work absorbed by all the suspension's damping (the damper and, "
              "where it is kept, the car's C_b in parallel with it, eq. 3.2c), the figure that compares with the "
              "passive car. "
              "Device energy and work returned are the controllable damper's alone (the semi-active checks) "
              "and, like commands out of range, have no meaningful change against passive. Every metric of "
              "every run is in "
              "[comparison.json](comparison.json).")
    md.append("")
    for fam in families:
        if len(families) > 1:
            md += [f"### {_line(fam)}", ""]
        md += _metrics_table(comparison, fam, names)
        md.append("")
    if failed:
        md += ["### Failed runs", ""]
        for r in failed:
            md.append(f"- `{r.controller}` on {_line(_family(r))}, seed {r.seed}: {_line(r.error)}")
        md.append("")

    md += _checks(comparison, names)

    md += ["## Figures", ""]
    number = 0
    if not traced:
        md.append("No run kept its time responses, so there are no time-response or command figures: run "
                  "`compare(..., traces=True)` (the `--report` option does) to have them.")
        md.append("")
    elif "commands.png" not in figures:
        md.append("Only the passive car kept traces, so there is no command figure.")
        md.append("")
    if stale:
        md.append(f"Note: {' and '.join(stale)} in this folder {'are' if len(stale) > 1 else 'is'} from an "
                  f"earlier report, not from this comparison.")
        md.append("")
    first = traced[0] if traced else None
    where = f"{_line(first.road)}" if first else ""
    captions = {
        "time-responses.png": f"Body acceleration and suspension travel (from the static equilibrium) of every "
                              f"controller on {where}.",
        "commands.png": f"Desired force of the system controller and the command sent to the damper, for each "
                        f"controlled row, on {where}.",
        "relative-metrics.png": "Change of each table metric against the passive car [%], mean over seeds; "
                                "negative is a reduction.",
        "trade-off.png": "Comfort against road holding and against suspension travel: each controller at its mean "
                         "over seeds, the bars spanning its seeds' lowest and highest values; down and to the left "
                         "is better on both axes.",
    }
    for name in figures:
        number += 1
        md.append(f"![{name[:-4].replace('-', ' ')}]({name})")
        md.append("")
        md.append(f"*Figure {number}: {captions[name]}*")
        md.append("")
    if traced:
        missing = [n for n in names if n not in {r.controller for r in traced}]
        if missing:
            md.append(f"Not in the time-response figures (no traces, failed): {', '.join(f'`{n}`' for n in missing)}.")
            md.append("")
    return "\n".join(md)


def _durations(runs, traced) -> str:
    spans = sorted({round(float(r.traces["t"][-1] - r.traces["t"][0]), 9) for r in traced})
    if spans:
        return " / ".join(f"{s:g} s" for s in spans) + " simulated per run (from the traces)"
    est = sorted({round(r.stats["samples"] * r.stats["period"], 9) for r in runs
                  if "samples" in r.stats and "period" in r.stats})
    if est:
        return " / ".join(f"{s:g} s" for s in est) + " per run (samples × control period; no traces kept)"
    return "not recorded (no traces kept)"


def _periods(runs) -> str:
    periods = sorted({float(r.stats["period"]) for r in runs if "period" in r.stats})
    if not periods:
        return "not recorded in the runs"
    return ", ".join(f"{_seconds(p)} ({1 / p:g} Hz)" for p in periods) + ", zero-order hold"


def _integration(runs) -> str:
    kinds = list(dict.fromkeys(r.stats["integration"] for r in runs if "integration" in r.stats))
    if not kinds:
        return ""
    parts = []
    for kind in kinds:
        rs = [r for r in runs if r.stats.get("integration") == kind]
        if kind == "fixed":
            subs = sorted({r.stats["substeps"] for r in rs if "substeps" in r.stats})
            text = "fixed-step implicit"
            if subs:
                text += f", {'/'.join(str(s) for s in subs)} step{'s' if subs != [1] else ''} per period"
            fall: dict = {}
            for r in rs:
                if r.stats.get("adaptive_periods"):
                    fall[r.controller] = fall.get(r.controller, 0) + int(r.stats["adaptive_periods"])
            if fall:
                text += ("; periods integrated by the adaptive kernel instead (Newton did not converge), over "
                         "all seeds: " + ", ".join(f"`{n}` {k}" for n, k in fall.items()))
            parts.append(text)
        elif kind == "adaptive":
            tol = sorted({(r.stats.get("rtol"), r.stats.get("atol")) for r in rs}, key=str)
            parts.append("adaptive (IDAS)" + "".join(f", rtol {a:g}, atol {b:g}" for a, b in tol
                                                     if a is not None and b is not None))
        else:
            parts.append(str(kind))
    return "; ".join(parts)


def _metrics_table(comparison, family, names) -> list[str]:
    cols = ["controller", "seeds", *(METRIC_LABELS.get(m, m) for m in TABLE_METRICS), "notes"]
    out = ["| " + " | ".join(cols) + " |", "|" + "|".join([":---", "---:", *["---:"] * len(TABLE_METRICS), ":---"])
           + "|"]
    for name in names:
        runs = _rows(comparison, family, name)
        if not runs:
            continue
        good = [r for r in runs if r.error is None]
        bad = [r for r in runs if r.error is not None]
        cells = [f"`{_cell(name)}`", f"{len(good)}/{len(runs)}"]
        if not good:
            cells += ["failed"] * len(TABLE_METRICS)
            cells.append(_cell(f"failed: {bad[0].error}"))
        else:
            for m in TABLE_METRICS:
                v = _value(good, m)
                ch = _change(comparison, good, m) if name != "passive" else math.nan
                cells.append(_num(v) + _pct(ch))
            notes = []
            if name == "passive":
                notes.append("reference")
            elif comparison.passive(good[0]) is None:
                notes.append("no passive run on this road and seed: no change")
            if bad:
                notes.append(f"{len(bad)} of {len(runs)} seeds failed (see below)")
            cells.append(_cell("; ".join(notes)))
        out.append("| " + " | ".join(cells) + " |")
    return out


def _checks(comparison, names) -> list[str]:
    md = ["## Semi-active checks", ""]
    md.append("A passive or semi-active damper can only take energy out of the car, and its command must stay in "
              "the range the damper model was identified for. Checked on every run: commands out of range = 0 "
              "and energy dissipated > 0. Work returned is the energy the damper gave back during the run "
              "(F v < 0); an ideal semi-active device returns none, an MR damper model a little from its "
              "internal (spring, hysteresis) states. `active-lqr` is an active actuator: it may put energy in "
              "and is exempt.")
    md.append("")
    md.append("| controller | kind | commands out of range [samples] | energy dissipated [J], lowest | "
              "work returned [J], highest | returned / dissipated | result |")
    md.append("|:---|:---|---:|---:|---:|---:|:---|")
    failures = 0
    checked = 0
    for name in names:
        runs = [r for r in comparison.runs if r.controller == name]
        good = [r for r in runs if r.error is None]
        if not good:
            md.append(f"| `{_cell(name)}` | {_kind(name)} | | | | | not checked: every run failed |")
            continue
        viol = [_float(r.metrics.get("command_range_violations")) for r in good]
        energy = [_float(r.metrics.get("energy_dissipated")) for r in good]
        back = [_float(r.metrics.get("positive_work")) for r in good]
        total_viol = sum(viol) if all(math.isfinite(v) for v in viol) else math.nan
        low = min(energy) if all(math.isfinite(v) for v in energy) else math.nan
        high = max(back) if all(math.isfinite(v) for v in back) else math.nan
        ratio = max((b / e for b, e in zip(back, energy) if math.isfinite(b) and math.isfinite(e) and e > 0),
                    default=math.nan)
        if _is_active(name):
            result = "exempt (active)"
        else:
            checked += 1
            problems = []
            for r, v, e in zip(good, viol, energy):
                if not (math.isfinite(v) and v == 0):
                    problems.append(f"seed {r.seed}: {_num(v)} commands out of range")
                if not (math.isfinite(e) and e > 0):
                    problems.append(f"seed {r.seed}: energy dissipated {_num(e)} J, not > 0")
            result = "ok" if not problems else "**FAIL**: " + "; ".join(problems)
            failures += bool(problems)
        if len(good) < len(runs):
            result += f" ({len(runs) - len(good)} failed run{'s' if len(runs) - len(good) > 1 else ''} not checked)"
        ratio_text = "n/a" if not math.isfinite(ratio) else f"{100 * ratio:.2g} %"
        md.append(f"| `{_cell(name)}` | {_kind(name)} | {_num(total_viol)} | {_num(low)} | {_num(high)} | "
                  f"{ratio_text} | {_cell(result)} |")
    md.append("")
    if checked:
        md.append(f"{checked - failures} of {checked} passive and semi-active controllers pass."
                  if failures else f"All {checked} passive and semi-active controllers pass.")
        md.append("")
    return md


# --------------------------------------------------------------------------
# figures


def _figure(**kw):
    from matplotlib.figure import Figure
    return Figure(layout="constrained", **kw)


def _traced_runs(comparison: Comparison) -> list[Run]:
    """The runs with traces on the first traced road and seed."""
    runs = [r for r in comparison.runs if r.error is None and isinstance(r.traces, dict) and "t" in r.traces]
    if not runs:
        return []
    first = runs[0]
    return [r for r in runs if r.road == first.road and r.seed == first.seed]


def _series(run: Run, name: str):
    """``(t, y)`` of a trace, as a min/max envelope when long."""
    t, y = np.asarray(run.traces["t"], float), np.asarray(run.traces[name], float)
    if t.size <= 4000:
        return t, y
    from .plotting import Envelope
    env = Envelope(t.size, (name,))
    env.add(t, {name: y})
    return env.series(name)


def _colours(names):
    """A line style per controller, the same in every figure: ``passive``
    black, the others the ten distinct tab10 colours, dashed after ten."""
    from matplotlib import colormaps
    cmap = colormaps["tab10"]
    others = [n for n in names if n != "passive"]
    styles = {"passive": {"color": "k", "ls": "-", "lw": 1.6}}
    for k, n in enumerate(others):
        styles[n] = {"color": cmap(k % 10), "ls": ("-", "--", ":")[(k // 10) % 3], "lw": 1.1}
    return styles


def _time_responses(runs: list[Run], colours):
    fig = _figure(figsize=(11, 6.5))
    ax_a, ax_d = fig.subplots(2, 1, sharex=True)
    for r in runs:
        style = colours[r.controller]
        if "body_acceleration" in r.traces:
            ax_a.plot(*_series(r, "body_acceleration"), label=r.controller, **style)
        if "suspension_deflection" in r.traces:
            t, d = _series(r, "suspension_deflection")
            d0 = float(np.asarray(r.traces["suspension_deflection"])[0])  # runs start at the equilibrium
            ax_d.plot(t, 1e3 * (d - d0), label=r.controller, **style)
    ax_a.set_ylabel("body acceleration [m/s$^2$]")
    ax_d.set_ylabel("suspension travel from\nstatic equilibrium [mm]")
    ax_d.set_xlabel("time [s]")
    for ax in (ax_a, ax_d):
        ax.grid(True, alpha=0.3)
        ax.axhline(0, color="k", lw=0.5)
    fig.legend(*ax_a.get_legend_handles_labels(), loc="outside right upper", fontsize=8)
    fig.suptitle(f"Time responses: {runs[0].road}", fontsize=10)
    return fig


def _commands(runs: list[Run], colours):
    n = len(runs)
    fig = _figure(figsize=(11, 1.9 * n + 1.0))
    axes = fig.subplots(n, 2, sharex=True, squeeze=False)
    for (ax_f, ax_c), r in zip(axes, runs):
        c = colours[r.controller]["color"]
        t = np.asarray(r.traces["t"], float)
        fd = np.asarray(r.traces.get("desired_force", np.full(t.size, np.nan)), float)
        u = np.asarray(r.traces.get("command", np.full(t.size, np.nan)), float)
        force_command = _is_active(r.controller) or r.controller.endswith("+ideal") or \
            (fd.shape == u.shape and np.allclose(fd, u, rtol=1e-9, atol=1e-9, equal_nan=True) and np.any(fd != 0))
        ax_f.plot(*_series(r, "desired_force"), color=c, lw=1.1, label="desired force")
        ax_f.set_ylabel(f"{r.controller}\nforce [N]", fontsize=9)
        if force_command:
            ax_c.text(0.5, 0.5, "ideal device: the command is the force itself\n(the desired force, left)",
                      ha="center", va="center", transform=ax_c.transAxes, fontsize=9, color="0.3")
            ax_c.set_yticks([])
        elif u.size and t.size == u.size:
            # command[k] is held over [t_k, t_k+1)
            tt, uu = (t, u) if t.size <= 4000 else _series(r, "command")
            ax_c.step(tt, uu, where="post", color=c, lw=1.0)
            ax_c.set_ylabel("command\n[damper unit]", fontsize=9)
        for ax in (ax_f, ax_c):
            ax.grid(True, alpha=0.3)
    axes[0, 0].set_title("desired force of the system controller", fontsize=10)
    axes[0, 1].set_title("command sent to the damper (held over each period)", fontsize=10)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"Commands: {runs[0].road}", fontsize=10)
    return fig


def _relative_metrics(comparison: Comparison):
    from .control.comparison import NO_CHANGE
    metrics = [m for m in TABLE_METRICS if m not in NO_CHANGE]
    families = _families(comparison)
    names = [n for n in _names(comparison) if n != "passive"]
    fig = _figure(figsize=(max(8.0, 3.0 + 0.8 * len(names)), 4.2 * len(families)))
    axes = np.atleast_1d(fig.subplots(len(families), 1, squeeze=False)[:, 0])
    from matplotlib import colormaps
    colours = {m: colormaps["tab10"](k % 10) for k, m in enumerate(metrics)}
    width = 0.8 / max(1, len(metrics))
    for ax, fam in zip(axes, families):
        labels, labelled = [], set()
        for i, name in enumerate(names):
            runs = _rows(comparison, fam, name)
            good = [r for r in runs if r.error is None]
            labels.append(f"{name}\n(failed)" if runs and not good else name)
            for j, m in enumerate(metrics):
                ch = _change(comparison, good, m) if good else math.nan
                if math.isfinite(ch):
                    ax.bar(i + (j - (len(metrics) - 1) / 2) * width, ch, width, color=colours[m],
                           label=None if m in labelled else _LEGEND.get(m, m))
                    labelled.add(m)
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xticks(np.arange(len(names)))
        ax.set_xticklabels(labels, rotation=30 if len(names) > 4 else 0, ha="right" if len(names) > 4 else "center",
                           fontsize=9)
        ax.set_ylabel("change against passive [%]")
        ax.grid(True, axis="y", alpha=0.3)
        ax.set_title(fam if len(families) > 1 else f"Change against passive: {fam}", fontsize=10)
        if not labelled:
            ax.text(0.5, 0.5, "no change against passive to show\n(no passive run, or every run failed)",
                    ha="center", va="center", transform=ax.transAxes, color="0.3")
    handles = {}
    for ax in axes:
        for h, t in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(t, h)
    if handles:
        order = [_LEGEND.get(m, m) for m in metrics if _LEGEND.get(m, m) in handles]
        fig.legend([handles[t] for t in order], order, loc="outside right upper", fontsize=8)
    return fig



#: The trade-off figure's axes: (metric, label) for x; y is comfort.
_TRADE_OFF_X = (("tyre_load_rms_ratio", "dynamic tyre load RMS / static [-] (road holding)"),
                ("suspension_travel_rms", "suspension travel RMS [mm]"))


def trade_off_figure(comparison: Comparison):
    """Wk-weighted body acceleration against dynamic tyre load and against
    travel, a point per controller and road: the mean over seeds, with bars
    from the lowest to the highest seed's value on each axis."""
    families = _families(comparison)
    names = _names(comparison)
    colours = _colours(names)
    fig = _figure(figsize=(11.0, 4.6 * len(families)))
    axes = fig.subplots(len(families), 2, squeeze=False)
    markers = "osD^v<>"  # 7 against tab10's 10 colours: no two rows share colour and marker
    for row, fam in zip(axes, families):
        for ax, (xm, xlabel) in zip(row, _TRADE_OFF_X):
            scale = 1e3 if xm == "suspension_travel_rms" else 1.0
            shown = 0
            for k, name in enumerate(names):
                good = [r for r in _rows(comparison, fam, name) if r.error is None]
                pairs = [(r.metrics.get(xm, math.nan) * scale, r.metrics.get("body_acceleration_wk_rms", math.nan))
                         for r in good]
                pairs = [(x, y) for x, y in pairs if math.isfinite(x) and math.isfinite(y)]
                if not pairs:
                    continue
                xs, ys = np.array(pairs).T
                x, y = float(np.mean(xs)), float(np.mean(ys))
                style = colours[name]
                ax.errorbar(x, y, xerr=[[x - xs.min()], [xs.max() - x]], yerr=[[y - ys.min()], [ys.max() - y]],
                            fmt=("*" if name == "passive" else markers[k % len(markers)]), color=style["color"],
                            ms=11 if name == "passive" else 7, capsize=2, lw=0.8, label=name)
                shown += 1
            ax.set_xlabel(xlabel)
            ax.set_ylabel("Wk-weighted body acceleration RMS [m/s²] (comfort)")
            ax.grid(True, alpha=0.3)
            ax.set_title(fam if len(families) > 1 else f"Trade-off: {fam}", fontsize=10)
            if not shown:
                ax.text(0.5, 0.5, "no run to show (every run failed)", ha="center", va="center",
                        transform=ax.transAxes, color="0.3")
    handles = {}
    for ax in axes.ravel():
        for h, t in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(t, h)
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="outside right upper", fontsize=8)
    return fig
