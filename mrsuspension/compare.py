"""Controller comparison: every controller on the same roads, one table.

:func:`compare` runs each named controller on a quarter car over the same
road (and, for random roads, the same seeds) with
:func:`~mrsuspension.control.closed_loop.closed_loop`, and returns a
:class:`Comparison`: one run per (controller, road, seed) with its metrics,
and the change of each metric relative to the passive car on the same road
and seed.

Controller names
----------------
``passive``
    The passive suspension of thesis eq. 3.1 (the reference row).
``mr-constant``
    The MR damper held at ``command`` (default 0).
``active-lqr``
    The ideal active actuator with the LQR law of
    :func:`~mrsuspension.control.linear.lqr` (a reference: it reads the tyre
    deflection, and puts energy in).
``SYSTEM+DAMPER``
    A system controller (``skyhook``, ``groundhook``, ``hybrid``,
    ``modified-skyhook``, ``lqr``: clipped to the dissipative set, ``mpc``:
    the CasADi semi-active MPC of :mod:`~mrsuspension.control.mpc`,
    ``mpc-preview``: the same with the road ahead known over its horizon,
    ``mpc-control``: python-control's MPC, a slow baseline) and a
    damper controller (``hsf``, ``sfm``, ``sfm-thesis``, ``inverse``,
    ``ideal``: the ideal semi-active device), for example
    ``modified-skyhook+sfm`` or ``lqr+ideal``.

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
from dataclasses import dataclass, field

import numpy as np

from .checks import positive_integer
from .control.closed_loop import DEFAULT_PERIOD, INTEGRATIONS, closed_loop
from .control.laws import (DAMPER_LAWS, SYSTEM_LAWS, Controller, constant, controller, direct, lqr_law,
                           no_force)
from .dampers import Damper
from .integrate import DEFAULT_SUBSTEPS, SimulationError, check_tolerances
from .parallel import check_parallel, client_for, run_tasks
from .parameters import ParameterError
from .roads import Road, road as road_by_name
from .vehicle import QuarterCar

__all__ = ["compare", "Comparison", "Run", "DEFAULT_CONTROLLERS", "TABLE_METRICS", "PEAK_METRICS", "TRACE_SIGNALS",
           "controller_by_name", "controller_names"]

#: What :func:`compare` runs when no controllers are named.
DEFAULT_CONTROLLERS = ("passive", "mr-constant", "active-lqr", "skyhook+sfm", "modified-skyhook+sfm",
                       "groundhook+hsf", "hybrid+sfm", "lqr+sfm", "skyhook+ideal", "lqr+ideal",
                       "modified-skyhook+inverse", "mpc+sfm")

#: Metrics shown in the table (every metric is in the runs and the JSON).
TABLE_METRICS = ("body_acceleration_rms", "body_acceleration_wk_rms", "suspension_travel_rms",
                 "tyre_load_rms_ratio", "damping_energy", "energy_dissipated", "positive_work",
                 "command_range_violations")

#: The table's second block: peaks, transients and the command's range.
PEAK_METRICS = ("body_acceleration_peak", "suspension_travel_peak", "settling_time", "overshoot",
                "command_min", "command_max")

#: Metrics whose change relative to passive means nothing (signed, or counts).
#: energy_dissipated is the controllable device's alone: on the passive row
#: that device is the whole damper, on the others the car's C_b is beside it,
#: so its change would compare different things (damping_energy compares).
_NO_CHANGE = {"steady_state_error", "command_min", "command_max", "command_range_violations", "positive_work",
              "energy_dissipated"}


def controller_by_name(name: str, car: QuarterCar, damper: Damper, command: float = 0.0,
                       period: float = DEFAULT_PERIOD) -> tuple[Controller, Damper]:
    """The controller and the damper a comparison name runs.

    Returns
    -------
    (Controller, Damper)
        The damper is the given one, the passive car's, or an ideal device.

    Raises
    ------
    ValueError
        An unknown name, saying which exist.
    """
    from .presets import load_damper
    if name == "passive":
        return controller(no_force(), constant(0.0)), load_damper("passive")
    if name == "mr-constant":
        return controller(no_force(), constant(command)), damper
    if name == "active-lqr":
        from .control.linear import lqr  # python-control's import costs a second: only for the rows using it
        return controller(lqr_law(lqr(car).K, name="lqr"), direct("ideal-active")), None
    system, sep, layer = name.partition("+")
    systems = [*SYSTEM_LAWS, "lqr", "mpc", "mpc-preview", "mpc-control"]
    if not sep or system not in systems or layer not in DAMPER_LAWS or layer == "active":
        raise ValueError(f"unknown controller {name!r}: give passive, mr-constant, active-lqr or SYSTEM+DAMPER "
                         f"with SYSTEM one of {', '.join(systems)} and DAMPER one of "
                         f"{', '.join(k for k in DAMPER_LAWS if k != 'active')}")
    if system == "lqr":
        from .control.linear import lqr
        law = lqr_law(lqr(car).K, clip=True)
    elif system in ("mpc", "mpc-preview"):
        from .control.mpc import mpc, mpc_law
        law = mpc_law(mpc(car, period=period), preview=system == "mpc-preview")
    elif system == "mpc-control":
        from .control.mpc import mpc_control, mpc_control_law
        law = mpc_control_law(mpc_control(car, period=period))
    else:
        law = SYSTEM_LAWS[system]()
    return controller(law, DAMPER_LAWS[layer]()), damper


def controller_names() -> list[tuple[str, str]]:
    """Every controller name :func:`compare` runs, with what it is."""
    from .control.laws import DAMPER_LAWS as dl, SYSTEM_LAWS as sl
    out = [("passive", "the passive suspension of eq. 3.1 (the reference row)"),
           ("mr-constant", "the MR damper held at --command (default 0)"),
           ("active-lqr", "ideal active actuator with the LQR law (reads the tyre deflection)")]
    systems = {**{k: f"{k} (system law)" for k in sl}, "lqr": "LQR clipped to the dissipative set",
               "mpc": "the CasADi semi-active MPC (dense QP, daqp)",
               "mpc-preview": "the CasADi MPC with an ideal preview of the road velocity over its horizon",
               "mpc-control": "python-control's MPC (control.optimal; slow: a baseline for short runs)"}
    layers = {"hsf": "HSF, eq. 3.38", "sfm": "SFM, eq. 3.39-3.40, V_max = the damper's top",
              "sfm-thesis": "SFM as the thesis set it (12 V: outside Spencer's 0-2.25 V)",
              "inverse": "inverse of the damper model", "ideal": "the ideal semi-active device (no MR dynamics)"}
    for sysname, sysdesc in systems.items():
        for layer in dl:
            if layer == "active":
                continue
            out.append((f"{sysname}+{layer}", f"{sysdesc}; {layers.get(layer, layer)}"))
    return out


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


@dataclass
class Comparison:
    """What :func:`compare` returns: the runs and their changes relative to passive."""

    runs: list[Run]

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
            ok = k not in _NO_CHANGE and math.isfinite(v) and math.isfinite(b) and b != 0
            out[k] = 100.0 * (v - b) / abs(b) if ok else math.nan
        return out

    def to_dict(self) -> dict:
        """``{"runs": [{"controller", "road", "seed", "metrics", ["error"]}]}`` (JSON-ready)."""
        return {"runs": [r.to_dict() for r in self.runs]}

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

    def table(self, metrics=TABLE_METRICS, more=PEAK_METRICS) -> str:
        """The runs as text: each metric (mean over seeds) and its change
        relative to passive; ``metrics`` in a first block, ``more`` (peaks,
        transients, the command's range) in a second (``()``: none)."""
        names = list(dict.fromkeys(r.controller for r in self.runs))
        roads = list(dict.fromkeys(r.road for r in self.runs))
        lines = []
        for road, group in ((r, g) for r in roads for g in (metrics, more) if g):
            if group is metrics:
                lines.append(f"road: {road}")
            head = f"{'controller':25s}" + "".join(f"{_short(m):>19s}" for m in group)
            lines.append(head)
            lines.append("-" * len(head))
            for name in names:
                runs = [r for r in self.runs if r.controller == name and r.road == road]
                bad = [r for r in runs if r.error is not None]
                good = [r for r in runs if r.error is None]
                if not good:
                    lines.append(f"{name:25s} failed: {bad[0].error if bad else 'no run'}")
                    continue
                cells = []
                for m in group:
                    v = float(np.mean([r.metrics.get(m, math.nan) for r in good]))
                    rel = [self.relative(r).get(m, math.nan) for r in good]
                    ch = float(np.mean(rel)) if all(math.isfinite(x) for x in rel) else math.nan
                    shown = f"{v:10.4g}" if math.isfinite(v) else f"{'-':>10s}"  # none: a random road never settles
                    cells.append(f"{shown}{('(' + format(ch, '+.0f') + '%)') if math.isfinite(ch) else '':>9s}")
                lines.append(f"{name:25s}" + "".join(cells) + (f"  ({len(bad)} failed)" if bad else ""))
            lines.append("")
        lines.append("change: (controller - passive) / |passive| on the same road and seed; negative is a "
                     "reduction")
        return "\n".join(lines)


_SHORT = {"body_acceleration_rms": "acc rms [m/s2]", "body_acceleration_wk_rms": "acc Wk rms [m/s2]",
          "suspension_travel_rms": "travel rms [m]", "tyre_load_rms_ratio": "tyre load ratio",
          "energy_dissipated": "device [J]", "positive_work": "returned [J]",
          "damping_energy": "damping [J]",
          "command_range_violations": "out of range", "body_acceleration_peak": "acc peak [m/s2]",
          "suspension_travel_peak": "travel peak [m]", "settling_time": "settling [s]",
          "overshoot": "overshoot", "command_min": "command min", "command_max": "command max"}


def _short(metric: str) -> str:
    return _SHORT.get(metric, metric[:18])


#: The signals a run keeps with ``traces=True``.
TRACE_SIGNALS = ("body_acceleration", "suspension_deflection", "tyre_force", "command", "desired_force")


def _run(task) -> Run:
    """One run, in this process or a worker."""
    (name, car, damper, road, road_label, seed, duration, period, command, options, keep) = task
    wall = time.perf_counter()
    try:
        ctrl, plant = controller_by_name(name, car, damper, command, period)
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
            progress=None) -> Comparison:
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
        :func:`~mrsuspension.control.closed_loop.closed_loop`).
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

    Returns
    -------
    Comparison
    """
    if not isinstance(car, QuarterCar):
        raise TypeError(f"car must be a QuarterCar (mrsuspension.load_vehicle('thesis')), got {type(car).__name__}")
    if not isinstance(damper, Damper):
        raise TypeError(f"damper must be a Damper (mrsuspension.load_damper('spencer1997')), "
                        f"got {type(damper).__name__}")
    names = list(DEFAULT_CONTROLLERS if controllers is None else controllers)
    if not names or not all(isinstance(n, str) for n in names):
        raise ValueError(f"controllers must be a list of names, got {controllers!r}")
    for n in names:
        controller_by_name(n, car, damper, command)  # unknown names before any run
    if "passive" not in names:
        names.insert(0, "passive")
    seeds = positive_integer("seeds", seeds)
    workers = positive_integer("workers", workers)
    if integration not in INTEGRATIONS:
        raise ValueError(f"integration must be one of {', '.join(INTEGRATIONS)}, got {integration!r}")
    substeps = positive_integer("substeps", substeps)
    rtol, atol, _ = check_tolerances(rtol, atol, 200_000)
    check_parallel(workers, scheduler)
    client = client_for(scheduler) if scheduler is not None else None
    if isinstance(road, str):
        key = road
        randomised = key == "random" or key.lower().startswith("iso-")
        roads = [(road_by_name(key, speed=speed, seed=s), s) for s in (range(seeds) if randomised else [0])]
        default = 5.0 if key in ("bump", "step") else 10.0
    elif isinstance(road, Road):
        roads, default = [(road, 0)], 10.0
    else:
        raise TypeError(f"road must be a road name or a Road, got {type(road).__name__}")
    duration = default if duration is None else duration
    options = {"integration": integration, "substeps": int(substeps), "rtol": rtol, "atol": atol}
    first = roads[0][1]
    # the seed is the run's own field: one road label for all seeds, so the
    # table's means run over them
    tasks = [(n, car, damper, r, re.sub(r",? seed \d+$", "", r.describe()), s, duration, period, command, options,
              traces and s == first) for r, s in roads for n in names]
    try:
        runs = run_tasks(_run, tasks if client is None and workers == 1 else [_portable(t) for t in tasks],
                         workers=workers, scheduler=client, progress=progress)
    finally:
        if client is not None and client is not scheduler:
            client.close()
    return Comparison(runs)


def _portable(task):
    """The task with fresh copies of its objects (no cached CasADi symbols,
    which do not pickle)."""
    name, car, damper, road, *rest = task
    fresh = type(damper)(dict(damper.parameters.items()), command=damper.command, smoothing=damper.smoothing,
                         name=damper.name, source=damper.source)
    return (name, car, fresh, _fresh_road(road), *rest)


def _fresh_road(road):
    import copy
    new = copy.copy(road)
    for attr in ("_cached_function", "_block_phasors"):
        new.__dict__.pop(attr, None)
    return new
