"""Controller comparison: every controller on the same roads, one table.

:func:`compare` runs each named controller on a quarter car over the same
road (and, for random roads, the same seeds) with
:func:`~mrsuspension.control.feedback.closed_loop`, and returns a
:class:`Comparison`: one run per (controller, road, seed) with its metrics,
and the change of each metric relative to the passive car on the same road
and seed.

Controller names
----------------
``passive``
    The car's own passive suspension, its ``c_b`` (thesis eq. 3.1): the
    reference row.
``mr-constant``
    The MR damper held at ``command`` (default 0).
``active-lqr``
    The ideal active actuator with the LQR law of
    :func:`~mrsuspension.control.linear.lqr` (a reference: it reads the tyre
    deflection, and puts energy in).
``SYSTEM+DAMPER``
    A system controller (``skyhook``, ``groundhook``, ``hybrid``,
    ``modified-skyhook``, ``lqr``: clipped to the dissipative set, ``mpc``:
    the CasADi semi-active MPC of :mod:`~mrsuspension.control.mpc` (with
    ``sfm`` it nearly agrees with ``lqr+sfm``: its first move is the
    discrete LQR's wherever no bound binds, and SFM maps both forces to the
    same command at about 95 % of the samples; the module's notes give the
    measurements),
    ``mpc-preview``: the same with the road ahead known over its horizon,
    ``mpc-control``: python-control's MPC, a slow baseline) and a
    damper controller (``hsf``, ``sfm``, ``sfm-thesis``, ``inverse``,
    ``ideal``: the ideal semi-active device), for example
    ``modified-skyhook+sfm`` or ``lqr+ideal``.
``nmpc``
    The nonlinear MPC of :mod:`~mrsuspension.control.nmpc`: it plans the
    MR damper's command on the car with the damper's own model (its plan
    starts from the model's states, an idealised observer); no damper
    controller is paired with it.
``nmpc-predicted``
    The same, its plan starting from the damper's internal states as it
    predicted them at the previous sample (no estimator; the car's states
    are still read from the model).
``nmpc-ekf``
    The same, its plan starting from an extended Kalman filter's estimate
    on the same model, from what a car measures (damper force and
    deflection, body acceleration and velocity, wheel velocity).
``SYSTEM+DAMPER+kalman``
    ``SYSTEM+DAMPER`` reading a steady-state Kalman filter's estimates
    instead of the model's states (:mod:`~mrsuspension.control.estimation`):
    the filter, designed on the linear car for the run's ISO class and
    speed, reads simulated production sensors (body and wheel
    accelerometers, ride height, damper force: noise, offset, bandwidth;
    ``compare(..., sensors=...)`` for others), their noise seeded by the
    run's seed. For example ``skyhook+sfm+kalman`` beside ``skyhook+sfm``.

Runs are independent: with ``workers > 1`` they run in parallel processes on
this machine, and with ``scheduler`` on a Dask cluster (``dask.distributed``,
the optional extra ``mrsuspension[cluster]``), with results equal to the
serial run. A run that fails (a solver error, a bad setting) is reported
with its reason; the others finish.
"""

from __future__ import annotations

import math
import re
import time
import warnings
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from ..checks import BadInput, BadType, bounded_integer, finite_number, positive_integer, positive_number
from .feedback import (DEFAULT_PERIOD, INTEGRATIONS, check_periods, check_road_content, check_substeps,
                                  closed_loop, loop_values, refuse_if_too_large, warn_commandless)
from .estimation import ESTIMATED_SUFFIX
from ..dampers import Damper
from ..simulation.stepper import DEFAULT_SUBSTEPS, SimulationError, check_tolerances
from ..parallel import WORKER_MEMORY, check_parallel, client_for, run_tasks
from ..model.parameters import ParameterError
from ..roads import Road, road as road_by_name
from ..model.vehicle import QuarterCar, check_car_and_damper
from .registry import controller_by_name, controller_list, is_mr

__all__ = ["compare", "Comparison", "Run", "Stat", "interval", "TABLE_METRICS", "PEAK_METRICS", "TRACE_SIGNALS",
           "OBJECTIVES", "CONFIDENCE", "NO_CHANGE", "TABLE_NOTE", "RoadTable", "TableBlock", "TableRow"]

#: Most seeds of one comparison: the interval over 10 000 seeds is already 70
#: times narrower than over 2; more is a typing error, not a study.
MAX_SEEDS = 10_000


#: Metrics shown in the table (every metric is in the runs and the JSON).
TABLE_METRICS = ("body_acceleration_wk_rms", "suspension_travel_rms", "tyre_load_rms_ratio",
                 "body_acceleration_rms", "damping_energy", "positive_work", "energy_dissipated",
                 "command_range_violations")

#: The table's second block: peaks, transients and the command's range.
PEAK_METRICS = ("body_acceleration_peak", "suspension_travel_peak", "settling_time", "overshoot",
                "command_min", "command_max")

#: Metrics whose change relative to passive means nothing (signed, or counts).
#: energy_dissipated is the controllable device's alone: on the passive row
#: that device is the whole damper, on the others the car's C_b is beside it,
#: so its change would compare different things (damping_energy compares).
NO_CHANGE = {"steady_state_error", "command_min", "command_max", "command_range_violations", "positive_work",
              "energy_dissipated"}


@dataclass
class Run:
    """One run of a comparison.

    Attributes
    ----------
    controller : str
    road : str
        The road's description.
    seed : int
    metrics : dict of float
        Empty when the run failed.
    error : str or None
        Why it failed.
    wall_time : float
        Seconds it took.
    traces : dict of ndarray or None
        With ``compare(..., traces=True)``, the first seed's time responses:
        ``t`` [s], ``body_acceleration`` [m/s^2], ``suspension_deflection``
        [m] (``z_b - z_w`` itself: at rest it is the static deflection, not
        0), ``tyre_force`` [N], ``command`` [damper unit] and
        ``desired_force`` [N].
    stats : dict
        The closed loop's statistics (integration, adaptive periods, ...).
    """

    controller: str
    road: str
    seed: int
    metrics: dict = field(default_factory=dict)
    error: str | None = None
    wall_time: float = 0.0
    traces: dict | None = field(default=None, repr=False)
    stats: dict = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict:
        out = {"controller": self.controller, "road": self.road, "seed": self.seed,
               "metrics": {k: (float(v) if v is not None and math.isfinite(float(v)) else None)
                           for k, v in self.metrics.items()}}
        if self.error is not None:
            out["error"] = self.error
        return out


#: Confidence level of the intervals over seeds.
CONFIDENCE = 0.95

#: The verdict's objectives: (objective, metric). Lower is better for each.
OBJECTIVES = (("comfort", "body_acceleration_wk_rms"), ("road holding", "tyre_load_rms_ratio"),
              ("suspension travel", "suspension_travel_rms"))

#: How the table shows a metric: (short name, unit shown, factor from SI, better).
_SPECS = {
    "body_acceleration_wk_rms": ("Wk acc rms", "m/s2", 1.0, "lower"),
    "body_acceleration_rms": ("acc rms", "m/s2", 1.0, "lower"),
    "suspension_travel_rms": ("travel rms", "mm", 1e3, "lower"),
    "tyre_load_rms_ratio": ("tyre load", "% static", 100.0, "lower"),
    "damping_energy": ("damping energy", "J", 1.0, "info"),
    "energy_dissipated": ("device energy", "J", 1.0, "info"),
    "positive_work": ("work returned", "J", 1.0, "0 = dissipative"),
    "command_range_violations": ("out of range", "samples", 1.0, "0 is right"),
    "body_acceleration_peak": ("acc peak", "m/s2", 1.0, "lower"),
    "suspension_travel_peak": ("travel peak", "mm", 1e3, "lower"),
    "settling_time": ("settling", "s", 1.0, "lower"),
    "overshoot": ("overshoot", "%", 100.0, "lower"),
    "command_min": ("command min", "{u}", 1.0, "info"),
    "command_max": ("command max", "{u}", 1.0, "info"),
}


def interval(values, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Mean and half-width of its two-sided t-interval.

    Parameters
    ----------
    values : sequence of float
        One value per seed (NaN values are left out).
    confidence : float
        Coverage of the interval (default 0.95).

    Returns
    -------
    (mean, half_width)
        ``half_width = t_{(1+c)/2, n-1} s / sqrt(n)`` with ``s`` the sample
        standard deviation; NaN with fewer than two values (no spread to
        estimate), and both NaN with none.
    """
    from scipy.stats import t as student
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if x.size == 0:
        return math.nan, math.nan
    mean = float(x.mean())
    if x.size < 2:
        return mean, math.nan
    return mean, float(student.ppf(0.5 + confidence / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))


@dataclass
class Stat:
    """A metric of one controller on one road, over its seeds.

    Attributes
    ----------
    n : int
        Seeds that ran.
    mean, half_width : float
        Mean over the seeds and its 95 % t-interval's half-width [SI]
        (NaN with one seed).
    change, change_half_width : float
        Mean over the seeds of the change against the passive car on the
        same seed, ``100 (x_s - passive_s) / |passive_s|`` [%], and its
        interval: paired, so the road's seed-to-seed spread, common to both
        cars, drops out. NaN where the change means nothing.
    """

    n: int
    mean: float
    half_width: float
    change: float
    change_half_width: float

    def to_dict(self) -> dict:
        return {k: (float(v) if isinstance(v, float) and math.isfinite(v) else (v if isinstance(v, int) else None))
                for k, v in self.__dict__.items()}


@dataclass
class Comparison:
    """What :func:`compare` returns: the runs and their changes relative to passive.

    Attributes
    ----------
    runs : list of Run
    settings : dict
        What was run: ``vehicle``, ``damper``, ``damper_model``,
        ``parallel_damping``, ``road``, ``speed`` [m/s], ``duration`` [s],
        ``seeds``, ``command`` and ``command_unit`` (mr-constant's),
        ``period`` [s]. Empty for a comparison built from runs alone.
    """

    runs: list[Run]
    settings: dict = field(default_factory=dict)

    def passive(self, run: Run) -> Run | None:
        """The passive run on the same road and seed."""
        return next((r for r in self.runs if r.controller == "passive" and r.road == run.road
                     and r.seed == run.seed and r.error is None), None)

    def relative(self, run: Run) -> dict:
        """``100 (x - x_passive) / |x_passive|`` [%] of each metric (NaN where meaningless)."""
        ref = self.passive(run)
        out = {}
        for k, v in run.metrics.items():
            b = ref.metrics.get(k, math.nan) if ref is not None else math.nan
            ok = k not in NO_CHANGE and math.isfinite(v) and math.isfinite(b) and b != 0
            out[k] = 100.0 * (v - b) / abs(b) if ok else math.nan
        return out

    # -- statistics over seeds -------------------------------------------------
    def controllers(self) -> list[str]:
        """Controller names in run order."""
        return list(dict.fromkeys(r.controller for r in self.runs))

    def roads(self) -> list[str]:
        """Road labels in run order."""
        return list(dict.fromkeys(r.road for r in self.runs))

    def _good(self, controller: str, road: str) -> list[Run]:
        return [r for r in self.runs if r.controller == controller and r.road == road and r.error is None]

    def stat(self, controller: str, road: str, metric: str) -> Stat:
        """``metric`` of ``controller`` on ``road`` over its seeds (see :class:`Stat`)."""
        good = self._good(controller, road)
        mean, hw = interval([r.metrics.get(metric, math.nan) for r in good])
        change, chw = interval([self.relative(r).get(metric, math.nan) for r in good])
        if any(not math.isfinite(self.relative(r).get(metric, math.nan)) for r in good):
            change, chw = math.nan, math.nan  # a seed without its passive pair: no paired change
        return Stat(len(good), mean, hw, change, chw)

    def difference(self, a: str, b: str, road: str, metric: str) -> tuple[float, float, int]:
        """Paired difference ``a - b`` of ``metric`` over the seeds both ran:
        mean, half-width of its 95 % interval [SI], and the number of seeds."""
        ra = {r.seed: r.metrics.get(metric, math.nan) for r in self._good(a, road)}
        rb = {r.seed: r.metrics.get(metric, math.nan) for r in self._good(b, road)}
        both = sorted(set(ra) & set(rb))
        mean, hw = interval([ra[s] - rb[s] for s in both])
        return mean, hw, len(both)

    def verdict(self, road: str) -> list[dict]:
        """The best controller per objective (:data:`OBJECTIVES`) on ``road``.

        Returns
        -------
        list of dict
            Per objective: ``objective``, ``metric``, ``best`` (lowest
            mean), ``best_mr`` (lowest among the controllers of the real MR
            damper), ``tied_with_best`` (controllers whose paired difference
            to ``best`` has a 95 % interval containing 0: not told apart by
            these seeds), ``tied_with_best_mr`` (the same for ``best_mr``)
            and ``within_noise_of_passive`` (controllers whose paired
            difference to passive has an interval containing 0: the same
            test as the ties). With one seed no interval exists: the tie
            lists are then ``None``.
        """
        names = [n for n in self.controllers() if self._good(n, road)]
        out = []
        for objective, metric in OBJECTIVES:
            means = {n: self.stat(n, road, metric).mean for n in names}
            ranked = sorted((n for n in names if math.isfinite(means[n])), key=lambda n: means[n])
            if not ranked:
                continue
            mr = [n for n in ranked if is_mr(n)]
            seeds = min(len(self._good(n, road)) for n in ranked)

            def tied(ref):
                if ref is None or seeds < 2:
                    return None
                out = []
                for n in ranked:
                    if n == ref:
                        continue
                    d, hw, _ = self.difference(n, ref, road, metric)
                    if math.isfinite(hw) and abs(d) <= hw:
                        out.append(n)
                return out

            # the same statistic as the ties (the paired difference), so a
            # controller tied with a best passive is within its noise too
            noise = tied("passive") if "passive" in ranked else None
            out.append({"objective": objective, "metric": metric, "best": ranked[0],
                        "best_mr": mr[0] if mr else None, "tied_with_best": tied(ranked[0]),
                        "tied_with_best_mr": tied(mr[0] if mr else None), "within_noise_of_passive": noise})
        return out

    def summary(self) -> dict:
        """Means, 95 % intervals, paired changes and the verdict, per road
        (JSON-ready): ``{"confidence", "settings", "roads": {road:
        {"seeds", "controllers": {name: {"failed", "metrics": {metric:
        Stat}}}, "verdict"}}}``."""
        roads = {}
        for road in self.roads():
            ctrl = {}
            for name in self.controllers():
                runs = [r for r in self.runs if r.controller == name and r.road == road]
                good = [r for r in runs if r.error is None]
                metrics = sorted({k for r in good for k in r.metrics})
                ctrl[name] = {"failed": len(runs) - len(good),
                              "metrics": {m: self.stat(name, road, m).to_dict() for m in metrics}}
            roads[road] = {"seeds": sorted({r.seed for r in self.runs if r.road == road}), "controllers": ctrl,
                           "verdict": self.verdict(road)}
        settings = {k: v for k, v in self.settings.items()}
        return {"confidence": CONFIDENCE, "settings": settings, "roads": roads}

    def to_dict(self, summary: bool = False) -> dict:
        """``{"runs": [{"controller", "road", "seed", "metrics", ["error"]}]}`` (JSON-ready); with
        ``summary=True`` also ``"summary"``: :meth:`summary`."""
        out = {"runs": [r.to_dict() for r in self.runs]}
        if summary:
            out["summary"] = self.summary()
        return out

    def to_dataframe(self):
        """One row per run: controller, road, seed, error, every metric and its change [%]."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("to_dataframe needs pandas: pip install 'mrsuspension[tables]'") from None
        rows = []
        for r in self.runs:
            row = {"controller": r.controller, "road": r.road, "seed": r.seed, "error": r.error, **r.metrics}
            row.update({f"{k}_change_%": v for k, v in self.relative(r).items()})
            rows.append(row)
        return pd.DataFrame(rows)

    # -- the text table -------------------------------------------------------
    def report(self) -> str:
        """The comparison as text (:meth:`table`): what ``mrsuspension compare`` prints."""
        return self.table()

    def plot(self):
        """Comfort against road holding and against suspension travel, a
        point per controller at its mean over seeds with the seeds' range
        (the report's ``trade-off.png``). Returns the matplotlib Figure."""
        from ..report import trade_off_figure
        return trade_off_figure(self)

    def table(self, metrics=TABLE_METRICS, more=PEAK_METRICS, width: int = 120) -> str:
        """The comparison as text, at most ``width`` characters a line.

        Per road: a header (road, duration, speed, seeds, mr-constant's
        command), then blocks of at most three metrics each: ``metrics``
        first (by default the verdict's three objectives lead), ``more``
        after (``()``: none). Each cell is the mean over the
        seeds with its 95 % t-interval, and the paired change against
        passive with its interval; each column says its unit and which
        direction is better. Then the verdict (:meth:`verdict`), and
        :data:`TABLE_NOTE`. It pads the cells of :meth:`table_cells` into
        columns.
        """
        lines = []
        for part in self.table_cells(metrics, more):
            lines += part.header
            for block in part.blocks:
                lines += _padded(block)
                lines.append("")
            lines += part.verdict
            lines.append("")
        lines += TABLE_NOTE
        return "\n".join(_wrap(line, width) for line in lines)

    def table_cells(self, metrics=TABLE_METRICS, more=PEAK_METRICS) -> list[RoadTable]:
        """What :meth:`table` shows, as text not yet laid out: per road its
        header lines, its blocks of cells and its verdict lines.

        :meth:`table` pads these cells into columns, and ``mrsuspension
        compare`` on a terminal lays the same cells out with rich, so both
        show the same numbers formatted once.

        Parameters
        ----------
        metrics, more : sequence of str
            As for :meth:`table`.

        Returns
        -------
        list of RoadTable
            One per road, in run order.
        """
        names = self.controllers()
        unit = self.settings.get("command_unit", "")
        out = []
        for road in self.roads():
            blocks = []
            for group in (metrics, more):
                group = [m for m in group if any(math.isfinite(r.metrics.get(m, math.nan)) for r in self.runs
                                                 if r.road == road)]  # none: a random road never settles
                if "energy_dissipated" in group and "damping_energy" in group and all(
                        abs(r.metrics["energy_dissipated"] - r.metrics["damping_energy"])
                        <= 1e-9 * max(1.0, abs(r.metrics["damping_energy"]))
                        for r in self.runs if r.road == road and r.error is None and "damping_energy" in r.metrics):
                    group.remove("energy_dissipated")  # the damper is all the damping: the same column twice
                if "command_min" in group and "command_max" in group:
                    group[group.index("command_min")] = _RANGE
                    group.remove("command_max")
                blocks += [self._block(road, names, group[k:k + 3], unit) for k in range(0, len(group), 3)]
            out.append(RoadTable(road, self._header(road), blocks, self._verdict_lines(road)))
        return out

    def _header(self, road: str) -> list[str]:
        st = self.settings
        seeds = sorted({r.seed for r in self.runs if r.road == road})
        seed_text = (f"seed {seeds[0]}" if len(seeds) == 1 else
                     f"seeds {seeds[0]}-{seeds[-1]} ({len(seeds)})" if seeds == list(range(seeds[0], seeds[-1] + 1))
                     else f"seeds {', '.join(map(str, seeds))}")
        label = re.sub(r", (\d+) waves", r" (a sum of \1 cosines, ISO band 0.011-2.83 cycles/m)", road)
        out = [f"road: {label}"]
        parts = []
        if "duration" in st:
            parts.append(f"{st['duration']:g} s per run")
        if "speed" in st and ("ISO" in road or "random" in road) and "m/s" not in road:
            parts.append(f"{st['speed']:g} m/s")
        parts.append(seed_text)
        if "command" in st and "mr-constant" in self.controllers():
            parts.append(f"mr-constant at {st['command']:g} {st.get('command_unit', '')}".rstrip())
        if "period" in st:
            parts.append(f"control period {1e3 * st['period']:g} ms")
        out.append(", ".join(parts))
        if "parallel_damping" in st:
            out.append("the MR damper and the ideal devices act in parallel with the car's c_b (thesis eq. 3.2c)"
                       if st["parallel_damping"] else
                       "the MR damper and the ideal devices replace the car's c_b; passive is the car with c_b alone")
        return out

    def _block(self, road, names, group, unit) -> TableBlock:
        rows = []
        for name in names:
            runs = [r for r in self.runs if r.controller == name and r.road == road]
            bad = [r for r in runs if r.error is not None]
            if len(bad) == len(runs):
                rows.append(TableRow(name, None, f"failed: {bad[0].error if bad else 'no run'}"))
                continue
            cells = []
            for m in group:
                if m == _RANGE:
                    good = [r for r in runs if r.error is None]
                    lo = min(r.metrics.get("command_min", math.nan) for r in good)
                    hi = max(r.metrics.get("command_max", math.nan) for r in good)
                    # the ideal devices' command is their force
                    u = "N" if name == "active-lqr" or name.endswith("+ideal") else (unit or "")
                    cells.append(("-",) if name == "passive" else (f"{lo:.4g} to {hi:.4g} {u}".rstrip(),))
                    continue
                st = self.stat(name, road, m)
                factor = _SPECS.get(m, ("", "", 1.0))[2]
                value = _pm(st.mean * factor, st.half_width * factor)
                change = f"({_pm(st.change, st.change_half_width, signed=True)}%)" if math.isfinite(st.change) else ""
                if len(value) > 15:  # a tiny mean and interval (0.00003+-0.00008): in powers of ten
                    value = f"{st.mean * factor:.2g}+-{st.half_width * factor:.1g}"
                cells.append((value, change))
            rows.append(TableRow(name, cells, f"({len(bad)} failed)" if bad else ""))
        return TableBlock([_head(m, unit) for m in group], rows)

    def _verdict_lines(self, road) -> list[str]:
        out = ["verdict (lowest mean is best; tyre load: dynamic tyre load rms / static load; 'tied': the paired "
               "95 % interval of the difference contains 0)"]
        for v in self.verdict(road):
            text = f"  {v['objective']}, {_SPECS[v['metric']][0]}: best {v['best']}"
            if v["tied_with_best"]:
                text += f" (tied: {', '.join(v['tied_with_best'])})"
            if v["best_mr"] is not None and v["best_mr"] != v["best"]:
                text += f"; best with the MR damper {v['best_mr']}"
                if v["tied_with_best_mr"]:
                    mr_tied = [n for n in v["tied_with_best_mr"] if is_mr(n)]
                    if mr_tied:
                        text += f" (tied: {', '.join(mr_tied)})"
            if v["within_noise_of_passive"]:
                text += f"; not told apart from passive: {', '.join(v['within_noise_of_passive'])}"
            elif v["within_noise_of_passive"] is None and ("ISO" in road or "random" in road):
                text += "; one seed: no interval, nothing is known to be within the noise"
            out.append(text)
        return out


class TableRow(NamedTuple):
    """One controller's row of a :class:`TableBlock`.

    Attributes
    ----------
    name : str
        The controller.
    cells : list of tuple of str, or None
        Per column: ``(value, change)`` (the mean +- half-width in the
        column's unit, and the paired change against passive as
        ``"(-12+-7%)"``, ``""`` where it means nothing), or ``(text,)`` for
        the command range. None when every run failed.
    note : str
        ``"failed: REASON"`` when every run failed, ``"(K failed)"`` when
        some did, else ``""``.
    """

    name: str
    cells: list | None
    note: str


class TableBlock(NamedTuple):
    """A block of the table: a few metric columns for every controller.

    Attributes
    ----------
    heads : list of tuple of str
        Per column: its name with the unit (``"travel rms [mm]"``) and which
        way is better (``"lower is better"``).
    rows : list of TableRow
    """

    heads: list
    rows: list


class RoadTable(NamedTuple):
    """One road of :meth:`Comparison.table_cells`.

    Attributes
    ----------
    road : str
    header : list of str
        The road, the run's settings and the damping layout, a line each.
    blocks : list of TableBlock
        At most three metric columns each.
    verdict : list of str
        :meth:`Comparison.verdict` as lines.
    """

    road: str
    header: list
    blocks: list
    verdict: list


#: What the table's cells mean: the lines after the last road.
TABLE_NOTE = ("cells: mean over the seeds +- half-width of its 95 % t-interval; (change): the mean of "
              "(x - passive) / |passive|",
              "on the same seed, with its paired 95 % interval; negative is a reduction. One seed: no "
              "interval. A metric no run",
              "has (a random road never settles) is left out. Every metric of every run: --json.")


def _padded(block: TableBlock) -> list[str]:
    """``block`` as padded text columns: 24 + 3 x 32 = 120 characters."""
    col = 32
    head1 = f"{'controller':24s}" + "".join(f"{h[0]:>{col}s}" for h in block.heads)
    head2 = f"{'':24s}" + "".join(f"{h[1]:>{col}s}" for h in block.heads)
    out = [head1, head2, "-" * len(head1)]
    for row in block.rows:
        if row.cells is None:
            out.append(f"{row.name:24s} {row.note}")
            continue
        cells = "".join(f"{c[0]:>{col}s}" if len(c) == 1 else f" {c[0]:>15s} {c[1]:>15s}" for c in row.cells)
        out.append(f"{row.name:24s}" + cells + (f" {row.note}" if row.note else ""))
    return out


#: The pseudo-metric of the table's command column: command_min to command_max.
_RANGE = "command range"


def _head(metric: str, unit: str) -> tuple[str, str]:
    """A column's two header lines: name and unit, and which way is better."""
    if metric == _RANGE:
        return "command range", "min to max over seeds"
    spec = _SPECS.get(metric)
    if spec is None:
        return metric[:22], ""
    shown = spec[1].replace("{u}", unit or "command")
    better = {"lower": "lower is better", "info": "information"}.get(spec[3], spec[3])
    return f"{spec[0]} [{shown}]", better


def _pm(mean: float, hw: float, signed: bool = False) -> str:
    """``mean+-hw`` rounded to the interval's precision (its leading one or
    two digits); without an interval the mean to 4 significant digits (a
    change: to a whole per cent)."""
    sign = "+" if signed else ""
    if not math.isfinite(mean):
        return "-"
    if not math.isfinite(hw):
        return f"{mean:+.0f}" if signed else f"{mean:.4g}"
    if hw == 0:
        return f"{mean:{sign}.0f}+-0" if signed else f"{mean:.4g}+-0"
    exp = math.floor(math.log10(hw))
    digits = 2 if hw / 10 ** exp < 2 else 1  # 0.012, 0.03: one digit unless it is a 1
    dec = max(0, digits - 1 - exp)
    if mean != 0:  # a tight interval: no more than 4 significant digits of the mean
        dec = min(dec, max(0, 3 - math.floor(math.log10(abs(mean)))))
    return f"{mean:{sign}.{dec}f}+-{hw:.{dec}f}"


def _wrap(line: str, width: int) -> str:
    """``line`` broken at spaces into lines of at most ``width`` characters
    (continuations indented); a table row fits by construction."""
    if len(line) <= width:
        return line
    import textwrap
    return "\n".join(textwrap.wrap(line, width, subsequent_indent="    ", break_long_words=True))


#: The signals a run keeps with ``traces=True``.
TRACE_SIGNALS = ("body_acceleration", "suspension_deflection", "tyre_force", "command", "desired_force")


def _run(task) -> Run:
    """One run, in this process or a worker."""
    (name, car, damper, road, road_label, seed, duration, period, command, options, keep) = task
    wall = time.perf_counter()
    options = dict(options)
    design = options.pop("estimator", {})
    try:
        ctrl, plant = controller_by_name(name, car, damper, command, period, **design)
        if name.endswith(ESTIMATED_SUFFIX):
            ctrl = ctrl.with_values(sensor_seed=seed)  # each seed its own sensor noise
        res = closed_loop(car, plant, ctrl, road, duration=duration, period=period, **options)
        traces = {"t": res.t, **{k: res[k] for k in TRACE_SIGNALS}} if keep else None
        stats = {k: v for k, v in res.stats.items() if k != "wall_time"}
        return Run(name, road_label, seed, res.metrics, None, time.perf_counter() - wall, traces, stats)
    except (SimulationError, ValueError, ParameterError, TypeError, RuntimeError) as exc:
        # RuntimeError: CasADi's own (a controller's callback failing, say); the
        # run is reported with it and the others go on
        return Run(name, road_label, seed, {}, f"{type(exc).__name__}: {exc}", time.perf_counter() - wall)


def compare(car: QuarterCar, damper: Damper, road: str | Road = "iso-C", *, speed: float = 20.0,
            duration: float | None = None, seeds: int = 1, controllers=None, command: float = 0.0,
            period: float = DEFAULT_PERIOD, integration: str = "fixed", substeps: int = DEFAULT_SUBSTEPS,
            rtol: float = 1e-6, atol: float = 1e-9, workers: int = 1, scheduler=None, traces: bool = False,
            progress=None, parallel_damping: bool | None = None, sensors=None) -> Comparison:
    """Run controllers on the same roads and compare them.

    Parameters
    ----------
    car : QuarterCar
    damper : Damper
        The MR damper the semi-active controllers command.
    road : str or Road
        A road name (``bump``, ``step``, ``random``, ``iso-A`` .. ``iso-H``)
        or a Road. Random roads (``random``, ISO) are run with each seed.
    speed : float
        Speed for ISO roads [m/s].
    duration : float, optional
        Run length [s] (default 5 for bump and step, 10 otherwise).
    seeds : int
        Number of seeds of a random road (0, 1, ..., seeds - 1).
    controllers : sequence of str, optional
        Names (see the module notes); default :data:`DEFAULT_CONTROLLERS`.
        ``passive`` is added if missing: it is the reference.
    command : float
        The ``mr-constant`` command [the damper's unit].
    period : float
        Control period [s].
    integration, substeps, rtol, atol
        How each period is integrated (see
        :func:`~mrsuspension.control.feedback.closed_loop`). The default,
        one fixed step per period, gives each run's RMS ride metrics within
        0.5 % of an exact run for the semi-active controllers (they switch)
        and 0.1 % for passive, a constant command and active LQR, far inside
        the seeds' intervals; ``substeps=8`` within 0.02 %.
    workers : int
        Processes to run in on this machine (1: in this one). Results equal
        the serial run's.
    scheduler : str or distributed.Client, optional
        Run on a Dask cluster instead: the scheduler's address
        (``'tcp://10.0.0.5:8786'``) or a connected ``distributed.Client``.
        Needs ``pip install 'mrsuspension[cluster]'``. Results equal the
        serial run's (each worker compiles the loop for its own machine).
    traces : bool
        Keep the first seed's time responses in each run (for plots and
        :func:`~mrsuspension.report.write_report`).
    progress : callable, optional
        ``progress(done, total)`` after each run.
    parallel_damping : bool, optional
        ``True``: the MR damper (and the ideal devices) act in parallel with
        the car's ``c_b`` (thesis eq. 3.2c), so they can only add damping to
        the passive car; ``False``: they replace it, as in a production
        semi-active car. Default: the car's own
        :attr:`~mrsuspension.model.vehicle.QuarterCar.parallel_damping`. The LQR
        and MPC designs use the same setting; the ``passive`` row is always
        the car with its ``c_b`` alone.
    sensors : optional
        The sensors of the ``...+kalman`` rows (see
        :func:`~mrsuspension.control.estimation.sensor_set`; default the
        production set). Their filter is designed for the road's ISO class
        (class C for other roads) at ``speed``.

    Returns
    -------
    Comparison

    Examples
    --------
    >>> import mrsuspension as ms
    >>> c = ms.compare("passenger-car", "spencer1997-passenger-car", "bump",
    ...                controllers=["passive", "skyhook+sfm"], duration=1.0)
    >>> passive, sky = (run.metrics["body_acceleration_wk_rms"] for run in c.runs)
    >>> round(100 * (sky / passive - 1))   # % change of Wk comfort against passive
    -8
    """
    from ..model.presets import as_damper, as_vehicle  # a preset's name is read
    car = as_vehicle(car, "car")
    damper = as_damper(damper, "damper")
    check_car_and_damper(car, damper)
    if parallel_damping is not None:
        if not isinstance(parallel_damping, (bool, np.bool_)):
            raise BadType(f"parallel_damping must be True (the MR damper adds to the car's c_b), False (it "
                          f"replaces c_b) or None (the car's setting), got {parallel_damping!r}")
        car = replace(car, parallel_damping=bool(parallel_damping))
    names = controller_list(controllers)
    # every size and number before any work (no design, no road, no run)
    seeds = bounded_integer("seeds", seeds, 1, MAX_SEEDS, "each seed is a run of every controller")
    workers = positive_integer("workers", workers)
    if not isinstance(integration, str) or integration not in INTEGRATIONS:
        raise BadInput(f"integration must be one of {', '.join(INTEGRATIONS)}, got {integration!r}")
    substeps = check_substeps(substeps)
    speed = positive_number("speed", speed, "m/s")
    command = finite_number("command", command, damper.command.unit or "the damper's unit")
    rtol, atol, _ = check_tolerances(rtol, atol, 200_000)
    check_parallel(workers, scheduler)
    if progress is not None and not callable(progress):
        raise BadType(f"progress must be a callable progress(done, total), got {progress!r}"[:200])
    if isinstance(road, str):
        key = road
        randomised = key == "random" or key.lower().startswith("iso-")
        default = 5.0 if key in ("bump", "step") else 10.0
    elif isinstance(road, Road):
        key, randomised, default = None, False, 10.0
    else:
        raise BadType(f"road must be a road name or a Road, got {type(road).__name__}")
    if seeds > 1 and not randomised:
        what = f"the {key} road" if key is not None else "a Road given as an object"
        raise BadInput(f"seeds = {seeds}: {what} is the same for every seed (only the random and ISO 8608 roads "
                       f"are seeded), so each seed would repeat the same runs; give seeds=1 or a random road")
    duration = default if duration is None else duration
    n, period = check_periods(duration, period)
    duration = float(duration)
    for nm in names:
        controller_by_name(nm, car, damper, command, check_only=True)  # unknown names before any run
    if "passive" not in names:
        names.insert(0, "passive")
    if isinstance(road, str):
        first_road = road_by_name(key, speed=speed, seed=0)  # a bad name or speed, before the seeds are made
    else:
        first_road = road
    check_road_content(first_road, period)
    from ..model.vehicle import QuarterCarModel
    total = len(names) * seeds
    at_once = 1 if scheduler is not None else min(workers, total)
    # each worker process is an interpreter of its own; traces keep the first
    # seed's time responses of every controller
    kept = len(names) * (len(TRACE_SIGNALS) + 1) * 8.0 * (n + 1) if traces else 0.0
    refuse_if_too_large(n, loop_values(QuarterCarModel(car, damper)), runs=at_once,
                        advice="shorten duration, lengthen period" + (" or give fewer workers" if at_once > 1 else "")
                        + (" (traces: the report keeps every controller's time responses)" if traces else ""),
                        extra=kept + (at_once * WORKER_MEMORY if at_once > 1 else 0.0))
    warn_commandless(damper, names, stacklevel=3)
    client = client_for(scheduler) if scheduler is not None else None
    if isinstance(road, str):
        roads = [(first_road, 0)] + [(road_by_name(key, speed=speed, seed=s), s) for s in range(1, seeds)]
    else:
        roads = [(road, 0)]
    options = {"integration": integration, "substeps": int(substeps), "rtol": rtol, "atol": atol}
    if any(nm.endswith(ESTIMATED_SUFFIX) for nm in names):
        from .estimation import sensor_set
        iso = key[-1].upper() if key is not None and key.lower().startswith("iso-") else "C"
        options["estimator"] = {"sensors": sensor_set(sensors), "road_class": iso, "speed": float(speed)}
    first = roads[0][1]
    # the seed is the run's own field: one road label for all seeds, so the
    # table's means run over them
    tasks = [(n, car, damper, r, re.sub(r",? seed \d+$", "", r.describe()), s, duration, period, command, options,
              traces and s == first) for r, s in roads for n in names]
    try:
        with warnings.catch_warnings():
            # said once above, not once per run
            warnings.filterwarnings("ignore", message=".*takes no command.*", category=RuntimeWarning)
            runs = run_tasks(_run, tasks if client is None and workers == 1 else [portable(t) for t in tasks],
                             workers=workers, scheduler=client, progress=progress)
    finally:
        if client is not None and client is not scheduler:
            client.close()
    settings = {"vehicle": car.name, "damper": damper.name, "damper_model": damper.model,
                "parallel_damping": bool(car.parallel_damping), "road": road if isinstance(road, str) else road.describe(),
                "speed": float(speed), "duration": float(duration), "seeds": len(roads), "command": float(command),
                "command_unit": damper.command.unit, "period": float(period)}
    return Comparison(runs, settings)


def portable(task):
    """The task with fresh copies of its objects (no cached CasADi symbols,
    which do not pickle)."""
    name, car, damper, road, *rest = task
    fresh = type(damper)(dict(damper.parameters.items()), command=damper.command, smoothing=damper.smoothing,
                         name=damper.name, source=damper.source)
    return (name, car, fresh, fresh_road(road), *rest)


def fresh_road(road):
    import copy
    new = copy.copy(road)
    for attr in ("_cached_function", "_block_phasors"):
        new.__dict__.pop(attr, None)
    return new
