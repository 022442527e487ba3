"""Time simulation of a quarter car with IDAS (or CVODES), through CasADi.

:func:`simulate` runs in a few steps: validate every argument (before any
work), build the model on its road, start from static equilibrium, integrate
segment by segment with the one :class:`~mrsuspension.simulation.stepper.Kernel`
(restarting exactly at road breakpoints and command changes, in chunks of
bounded size), and assemble a :class:`SimulationResult` with every named
state and signal, the solver's statistics and the metrics of
:mod:`mrsuspension.simulation.metrics`, which are accumulated while the run goes.

Memory is proportional to what is returned: about 150 bytes per output
sample when the signals are kept, a few bytes when only metrics are asked
for (``signals=False``). A run that would need more memory than the machine
has is refused before it starts.
"""

from __future__ import annotations

import math
import numbers
import os
import time
import warnings
import weakref
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..checks import MEMORY_SHARE, available_memory, finite_number, positive_number
from .series import TimeSeries
from ..dampers.base import Damper
from .stepper import SOLVERS, Kernel, SimulationError, check_solver_options, check_tolerances
from ..roads import SAMPLE_ABOVE_WAVES, Road, SumOfSines, check_road_step, sampled, segments, tabulation_error
from ..roads import road as road_by_name
from ..model.vehicle import QuarterCar, QuarterCarModel, RunParameters

__all__ = ["simulate", "SimulationResult", "SimulationError", "time_grid", "command_samples", "command_at",
           "estimate_memory", "signal_units", "output_steps"]

#: Output samples per kernel call: bounds the temporary arrays of a call.
CHUNK = 2048
#: Road samples times sines a run may sum to sample its road (about a minute of work).
_MAX_ROAD_WORK = 5e10
#: Highest road frequency a run takes, in units of its output rate 1/dt.
_ROAD_CONTENT = 5.0
#: Share of the contact-loss time above which a linear-tyre run warns.
CONTACT_LOSS_WARNING = 0.01


@dataclass
class SimulationResult(TimeSeries):
    """What :func:`simulate` returns.

    Attributes
    ----------
    t : ndarray or None
        Output times [s] (``None`` when the run kept no signals).
    states : dict of ndarray
        Every state by name (``z_b``, ``v_b``, ``z_w``, ``v_w`` and the
        damper's own).
    signals : dict of ndarray
        Every algebraic variable by name (``damper_force``,
        ``body_acceleration``, ``suspension_deflection``, ``tyre_force``:
        explicit functions of the states, evaluated from the error-controlled
        states at the output times), every output of the DAE (``mr_force``,
        ``wheel_acceleration``, ``suspension_velocity``, ``road_displacement``,
        ``road_velocity``, evaluated from the states), ``command`` (the samples as given: the value at
        ``t[k]`` holds over ``(t[k], t[k+1]]``) and ``command_applied`` (the
        command that produced the sample at ``t[k]``, i.e. ``command[k-1]``).
    units : dict of str
        Unit of each state and signal.
    stats : dict
        Solver statistics summed over the run (``nsteps``, ``nfevals``, ...),
        ``solver``, ``segments`` (pieces between restarts), ``calls``
        (integrator calls), ``batched_intervals`` (one-sample segments
        integrated in blocks inside CasADi, whose solver statistics CasADi
        does not report; absent when none), ``wall_time`` [s], ``rtol``,
        ``atol``; for
        sampled roads ``road_tabulation_error``; for commands outside the
        damper's identified range, ``command_outside_range`` (also a
        RuntimeWarning).
    model : QuarterCarModel
        The model simulated.
    road : Road
        The road simulated (a :class:`~mrsuspension.roads.Sampled` road when
        a many-sine road was sampled).
    equilibrium : dict
        The initial static equilibrium (``states``, ``signals``).
    parameters : dict
        Every parameter value used (SI), overrides included.
    metrics : dict
        Ride, handling and transient metrics (SI), see
        :mod:`mrsuspension.simulation.metrics`, accumulated during the run.
    status : str
        ``'success'``.
    """

    t: np.ndarray | None
    states: dict
    signals: dict
    units: dict
    stats: dict
    model: QuarterCarModel
    road: Road
    equilibrium: dict
    parameters: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    status: str = "success"

    @property
    def kept_signals(self) -> bool:
        """Whether the time series were kept (``simulate(..., signals=True)``)."""
        return self.t is not None

    KEEP_HINT = "this run kept only its metrics: simulate(..., signals=True) keeps the time series"

    def report(self) -> str:
        """The run in a few lines: car, damper, road, solver, then every
        metric with its unit (what ``mrsuspension simulate`` prints for one run)."""
        m = self.model
        head = (f"vehicle {m.car.name} ({m.car.tyre} tyre), damper {m.damper.name} ({m.damper.model}), "
                f"road {self.road.describe()}, {self.stats.get('solver', '').upper()} "
                f"{self.stats.get('nsteps', 0)} steps in {self.stats.get('wall_time', 0.0):.3f} s")
        return "\n".join([head, *self.metrics_rows()])

    def plot(self, label: str | None = None):
        """Body displacement (from equilibrium) and acceleration, suspension
        travel and damper force against time, with the road; needs the
        signals (``simulate(..., signals=True)``, the default). Returns the
        matplotlib Figure."""
        if self.t is None:
            raise ValueError(self.KEEP_HINT)
        from ..plotting import plot_simulation
        label = label or self.model.damper.name
        return plot_simulation({label: self}, f"{self.model.car.name} quarter car, {self.road.describe()}")


def signal_units(model: QuarterCarModel) -> dict[str, str]:
    """``{name: unit}`` of every state and signal a run of ``model`` returns
    (the keys of ``on_chunk``'s values and of a result's time series)."""
    from ..model.vehicle import ROAD_SIGNALS

    units = model.dae.units()
    names = model.dae.state_names + model.dae.algebraic_names + model.dae.output_names
    out = {n: units[n] for n in names}
    out.update({v.name: v.unit for v in ROAD_SIGNALS})
    out["command"] = out["command_applied"] = model.damper.command.unit
    return out


# -- grids and commands ---------------------------------------------------------

def output_steps(duration, dt) -> int:
    """Number of output steps of ``duration`` at ``dt``, checked, without building anything.

    ``duration`` must be a whole number of steps to the precision of the
    numbers given (a float32 ``dt`` is taken at float32 precision).
    """
    d = positive_number("duration", duration, "s")
    h = positive_number("dt", dt, "s")
    ratio = d / h
    if not math.isfinite(ratio) or ratio > 1e15:
        raise ValueError(f"duration / dt = {ratio:.3g} output steps is far beyond what any machine can hold: "
                         f"use a larger dt or a shorter duration")
    n = int(round(ratio))
    if n < 1:
        raise ValueError(f"duration ({d:g} s) must be at least one dt ({h:g} s)")
    eps = max(np.finfo(np.result_type(v)).eps if isinstance(v, np.floating) else 2.2e-16 for v in (duration, dt))
    if abs(n * h - d) > max(1e-9 * max(1.0, d), 8 * eps * d):
        raise ValueError(f"duration ({d:g} s) must be a whole number of output steps dt ({h:g} s)")
    return n


def time_grid(duration: float, dt: float = 1e-3, t0: float = 0.0) -> np.ndarray:
    """Uniform output grid ``t0, t0 + dt, ..., t0 + duration`` [s].

    Examples
    --------
    >>> import mrsuspension as ms
    >>> ms.time_grid(0.004, dt=1e-3)
    array([0.   , 0.001, 0.002, 0.003, 0.004])
    """
    n = output_steps(duration, dt)
    return finite_number("t0", t0, "s") + float(dt) * np.arange(n + 1)


def command_samples(command, t: np.ndarray) -> np.ndarray:
    """Command value on each output interval, zero-order hold.

    ``command`` is a number, an array with one value per output time, or a
    callable ``c(t)``. The value at ``t[k]`` holds over ``(t[k], t[k+1]]``.
    A constant comes back as a read-only view (no memory per sample).

    Raises
    ------
    ValueError
        Not a number, array of numbers or callable; wrong length; NaN or Inf.
    """
    if command is None or isinstance(command, (str, bytes, bool, np.bool_, dict, set)):
        raise ValueError(f"command must be a number, a callable of t, or an array of numbers; got {command!r}")
    if callable(command):
        c = np.array([_command_value(command(tk), tk) for tk in t], dtype=float)
    elif isinstance(command, numbers.Real):
        if isinstance(command, int) and abs(command) > 1e300:
            raise ValueError("command must be a finite number (V or A), got an integer too large for a float")
        c = np.broadcast_to(np.float64(command), t.shape)
    else:
        try:
            arr = np.asarray(command)
        except (ValueError, TypeError):
            raise ValueError("command must be a number, a callable of t, or an array of numbers, one per "
                             "output time") from None
        if arr.dtype == bool or arr.dtype.kind not in "iuf":
            raise ValueError(f"command must hold numbers (not booleans or {arr.dtype}), one per output time")
        c = arr.astype(float, copy=False)
        if c.ndim == 0:
            c = np.broadcast_to(c, t.shape)
        elif c.shape != t.shape:
            raise ValueError(f"command must be a number, a callable of t, or an array of {t.size} values "
                             f"(one per output time); got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("command contains NaN or Inf")
    return c


def _command_value(value, tk):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"command(t) must return a number; at t = {tk:g} s it returned {value!r}")
    try:
        return float(value)  # NaN and Inf are refused below, with the array's
    except OverflowError:
        raise ValueError(f"command(t) must return a number; at t = {tk:g} s it returned an integer too "
                         f"large for a float") from None


def command_at(cmd: np.ndarray, grid: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Zero-order-hold command at ``times`` (the value of the last grid time at or before)."""
    k = np.searchsorted(grid, times, side="right") - 1
    return cmd[np.clip(k, 0, grid.size - 1)]


def _grid(duration, dt, t) -> np.ndarray:
    if t is None:
        return time_grid(5.0 if duration is None else duration, dt)
    if duration is not None:
        raise ValueError("give either duration or t, not both")
    try:
        raw = np.asarray(t)
        if raw.dtype.kind not in "iuf":
            raise TypeError
        grid = raw.astype(float).ravel()
    except (TypeError, ValueError):
        raise ValueError("t must be an array of real output times [s]") from None
    if grid.size < 2 or not np.all(np.isfinite(grid)) or np.any(np.diff(grid) <= 0):
        raise ValueError("t must hold at least two finite, strictly increasing times [s]")
    return grid


# -- memory -------------------------------------------------------------------

def estimate_memory(samples: int, signals: int, keep: bool = True) -> float:
    """Bytes a run of ``samples`` output times needs: every signal (float64)
    when kept, else the time grid and the command only."""
    per_sample = 8 * (signals + 1) if keep else 16
    return float(samples) * per_sample + 50e6  # kernel, chunk buffers and the model


def _refuse_if_too_large(samples: int, signals: int, keep: bool) -> None:
    need = estimate_memory(samples, signals, keep)
    have = available_memory()
    if have is not None and need > MEMORY_SHARE * have:
        what = f"{signals + 1} signals" if keep else "its time grid and command"
        raise MemoryError(
            f"this run has {samples:.4g} output samples and would need about {need / 1e9:.3g} GB "
            f"({what}, 8 bytes per value), but the machine has {have / 1e9:.3g} GB available: "
            f"use a larger dt or a shorter duration"
            + (", or keep only the metrics (signals=False)" if keep else ""))


# -- the run ------------------------------------------------------------------

@dataclass
class _Run:
    """Validated arguments of one run: nothing here has done any work yet."""

    grid: np.ndarray
    cmd: np.ndarray
    rtol: float
    atol: float
    max_steps: int
    solver: str
    parameters: RunParameters  # the overrides, checked once
    initial: dict
    road_step: object
    keep: bool
    on_chunk: object
    outside: list = field(default_factory=list)
    solver_options: dict = field(default_factory=dict)


def simulate(model, damper: Damper | None = None, road=None, *, duration: float | None = None,
             dt: float = 1e-3, t: np.ndarray | None = None, command=0.0, rtol: float = 1e-6,
             atol: float = 1e-9, solver: str = "idas", max_steps: int = 200_000,
             parameters: dict | None = None, initial: dict | None = None,
             parallel_damping: bool | None = None, road_step="auto", signals: bool = True,
             on_chunk=None, solver_options: dict | None = None) -> SimulationResult:
    """Simulate a quarter car with a damper over a road.

    Parameters
    ----------
    model : QuarterCarModel or QuarterCar
        A composed model, or a car (then give ``damper`` and ``road``).
    damper : Damper or str, optional
        Damper (or damper preset name), when ``model`` is a car.
    road : Road or str, optional
        Road, or a road name (``'bump'``, ``'iso-C'``, ... see
        :func:`mrsuspension.roads.road`); with a model, only if the model
        has none.
    duration : float, optional
        Length of the run [s] (default 5 s) on a grid of step ``dt``; or
        give the grid itself as ``t``.
    dt : float
        Output step [s].
    t : array, optional
        Output times [s], increasing; the run starts at ``t[0]``.
    command : float, array or callable
        Damper command (V or A as the damper declares): constant, one value
        per output time, or ``c(t)``; held constant over each output interval
        (zero-order hold). The solver restarts exactly at every change of
        the command, however many: each change costs a restart, about 15
        solver steps and 0.17 ms (measured on the thesis car with Spencer's
        damper, 2-core PC), so a command that changes at every 1 ms sample
        takes about 15 times as long as a constant one. Each restart's error
        is within the tolerance; a thousand of them add up to more than one
        uninterrupted run's, still of the tolerance's order (see
        :mod:`mrsuspension.simulation.stepper`). Runs of such one-sample segments are
        integrated inside CasADi, a block at a time.
    rtol, atol : float
        Solver tolerances (states are in m and m/s).
    solver : {'idas', 'cvodes'}
        IDAS integrates the DAE with its algebraic signals. CVODES integrates
        the states only and evaluates the signals afterwards from them
        (possible when the damper has no algebraic variables of its own).
    max_steps : int
        Maximum solver steps between two output times.
    solver_options : dict, optional
        Further options of CasADi's IDAS/CVODES integrator (``max_order``,
        ``max_step_size``, ``newton_scheme`` ...), as its documentation
        names them; checked before any work. The tolerances, ``max_steps``
        and the output grid are this function's own arguments.
    parameters : dict, optional
        Parameter values overriding the model's (SI).
    initial : dict, optional
        Initial states by name; default is the static equilibrium at the
        first command value.
    parallel_damping : bool, optional
        See :class:`~mrsuspension.model.vehicle.QuarterCarModel`.
    road_step : 'auto', float or None
        When the road is a sum of many sines (random and ISO roads), sample
        it (:func:`mrsuspension.roads.sampled`) with this knot step [s]
        (``'auto'``: 1/40 of the period of its highest frequency), so each
        solver call costs one lookup, not hundreds of sines. The interpolant's
        largest errors against the exact road are reported in
        ``stats['road_tabulation_error']``. ``None`` keeps the exact sum.
    signals : bool
        Keep every time series (default). ``False`` keeps only the metrics,
        accumulated as the run goes: memory then does not grow with the run.
    on_chunk : callable, optional
        ``on_chunk(t, values)`` is called with each chunk of consecutive
        samples as the run goes (``values``: ``{name: array}``, every state
        and signal), for example to stream them to a file.

    Returns
    -------
    SimulationResult

    Raises
    ------
    SimulationError
        The solver failed; the message carries its status, time and advice.
    ValueError, ParameterError, TypeError
        Bad arguments (raised before any work).
    MemoryError
        The run would need more memory than the machine has (raised before
        any work, with the estimate and what to change).

    Examples
    --------
    The thesis car with Spencer's damper at 1 V over the 5 cm bump:

    >>> import mrsuspension as ms
    >>> res = ms.simulate(ms.load_vehicle("thesis"), ms.load_damper("spencer1997"), ms.bump(),
    ...                   duration=2.0, command=1.0)
    >>> res["z_b"].shape, res.units["z_b"], res.units["damper_force"]
    ((2001,), 'm', 'N')
    >>> print(f"{1e3 * res['z_b'].max():.1f} mm")
    61.5 mm
    """
    model, road = _resolve(model, damper, road, parallel_damping)
    run = _validate(model, road, duration=duration, dt=dt, t=t, command=command, rtol=rtol, atol=atol,
                    solver=solver, max_steps=max_steps, parameters=parameters, initial=initial,
                    road_step=road_step, keep=signals, on_chunk=on_chunk, solver_options=solver_options)
    wall = time.perf_counter()
    road, tab_error = _sample_road(model, road, run)
    start = _start(model, road, run)
    store = _Store(model, road, run, start)
    stats = _integrate(model, road, run, start, store)
    stats.update(solver=run.solver, wall_time=time.perf_counter() - wall, rtol=run.rtol, atol=run.atol)
    return store.result(stats, tab_error)


def _resolve(model, damper, road, parallel_damping) -> tuple[QuarterCarModel, Road]:
    """The model and road objects from what the caller gave (names accepted)."""
    if isinstance(road, str):
        road = road_by_name(road)
    if road is not None and not isinstance(road, Road):
        raise TypeError(f"road must be a Road (for example mrsuspension.bump()) or a road name, "
                        f"got {type(road).__name__}")
    if isinstance(model, (str, os.PathLike)):  # a vehicle preset's name or path
        from ..model.presets import as_vehicle
        model = as_vehicle(model, "model")
    if isinstance(model, QuarterCar):
        if damper is not None:
            from ..model.presets import as_damper
            damper = as_damper(damper)
        if damper is None or road is None:
            raise ValueError("simulate(car, damper, road): give a damper and a road with a car")
        return QuarterCarModel(model, damper, road, parallel_damping=parallel_damping), road
    if not isinstance(model, QuarterCarModel):
        raise TypeError(f"model must be a QuarterCarModel, a QuarterCar or a vehicle preset name (for example "
                        f"'thesis'), got {type(model).__name__}")
    if damper is not None:
        raise ValueError("give a damper and road only with a QuarterCar, not with a QuarterCarModel")
    if road is not None and model.road is not None:
        raise ValueError("give a damper and road only with a QuarterCar, not with a QuarterCarModel "
                         "that has its road")
    road = road if road is not None else model.road
    if road is None:
        raise ValueError("the model has no road: give one, simulate(model, road=mrsuspension.bump())")
    return model, road


def _validate(model, road, *, duration, dt, t, command, rtol, atol, solver, max_steps, parameters, initial,
              road_step, keep, on_chunk, solver_options=None) -> _Run:
    """Check every argument; raise before any work."""
    if not isinstance(solver, str) or solver not in SOLVERS:
        raise ValueError(f"solver must be 'idas' or 'cvodes', got {solver!r}")
    solver_options = check_solver_options(solver, solver_options)
    rtol, atol, max_steps = check_tolerances(rtol, atol, max_steps)
    if not isinstance(keep, (bool, np.bool_)):
        raise ValueError(f"signals must be True or False, got {keep!r}")
    if on_chunk is not None and not callable(on_chunk):
        raise ValueError(f"on_chunk must be a callable on_chunk(t, values), got {on_chunk!r}")
    if not (road_step is None or (isinstance(road_step, str) and road_step == "auto")):
        positive_number("road_step", road_step, "s")
    # the size of the run before its grid exists
    samples = (output_steps(5.0 if duration is None else duration, dt) + 1) if t is None else None
    if samples is not None:
        _refuse_if_too_large(samples, len(model.dae.state_names) + len(model.dae.algebraic_names)
                             + len(model.dae.output_names) + 4, bool(keep))
    grid = _grid(duration, dt, t)
    if samples is None:
        _refuse_if_too_large(grid.size, len(model.dae.state_names) + len(model.dae.algebraic_names)
                             + len(model.dae.output_names) + 4, bool(keep))
    cmd = command_samples(command, grid)
    if solver == "cvodes" and model.dae.explicit_algebraic() is None:
        raise ValueError(f"solver 'cvodes' needs a model without implicit algebraic variables; "
                         f"{model.damper.model} has {', '.join(model.damper.algebraic_names)}: use 'idas'")
    parameters = model.resolve_parameters(parameters)  # checked once; the run reads this value
    if initial is not None and not isinstance(initial, Mapping):
        raise ValueError(f"initial must be a dict {{state name: value}}, got {type(initial).__name__}")
    initial = dict(initial or {})
    unknown = set(initial) - set(model.dae.state_names)
    if unknown:
        raise ValueError(f"initial: unknown state(s) {', '.join(sorted(map(str, unknown)))}; "
                         f"states are: {', '.join(model.dae.state_names)}")
    for k, v in initial.items():
        initial[k] = finite_number(f"initial: state {k!r}", v, model.dae.units()[k] or "1")
    _check_road(road, road_step, grid)
    outside = model.damper.command.warn_outside(np.unique(cmd), f"damper {model.damper.name!r}")
    return _Run(grid, cmd, rtol, atol, max_steps, solver, parameters, initial, road_step, bool(keep),
                on_chunk, outside, solver_options)


def _samples_road(road, road_step) -> bool:
    """Whether this run samples the road: a sum of many sines by default, any
    sum of sines when a step is given."""
    if not isinstance(road, SumOfSines) or road_step is None:
        return False
    return road_step != "auto" or len(road.amplitudes) > SAMPLE_ABOVE_WAVES


def _check_road(road, road_step, grid) -> None:
    """Refuse a road the output grid cannot follow, and a sampling step that
    is too coarse (a different road) or absurdly fine (hours of sampling)."""
    span = float(grid[-1] - grid[0])
    dt = span / (grid.size - 1)
    if road_step is not None and road_step != "auto" and not isinstance(road, SumOfSines):
        raise ValueError(f"road_step applies to roads that are sums of sines (random, ISO 8608); "
                         f"the {road.name} road is evaluated exactly: leave road_step at 'auto'")
    if not isinstance(road, SumOfSines):
        return
    fmax = road.max_frequency()
    if fmax * dt > _ROAD_CONTENT:
        raise ValueError(f"the road's highest frequency, {fmax:.4g} Hz, is {fmax * dt:.3g} times the output "
                         f"rate 1/dt: the output cannot show it and a quarter car is not a model for it. Lower "
                         f"the speed or the output step dt")
    if not _samples_road(road, road_step):
        return
    step = 1.0 / (40 * fmax) if road_step == "auto" else check_road_step(road, road_step)
    knots = span / step
    if step * fmax < 1e-3 or knots * len(road.amplitudes) > _MAX_ROAD_WORK:
        raise ValueError(f"road_step = {step:.3g} s would sample the road {knots:.3g} times over the run "
                         f"({1 / (step * fmax):.3g} knots per period of its highest frequency, {fmax:.4g} Hz): "
                         f"use road_step='auto' ({1 / (40 * fmax):.3g} s)")


#: The sampled form of each road (kept while the road lives): runs of several
#: models on one road (a damper and its passive baseline) share its pages.
_SAMPLED: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _sample_road(model, road, run: _Run):
    """A many-sine road as a sampled one (kept with the road, so the pages and
    kernels built for it serve the next run too), and its error over this run."""
    if not _samples_road(road, run.road_step):
        return road, None
    step = None if run.road_step == "auto" else float(run.road_step)
    cache = _SAMPLED.setdefault(road, {})
    if step not in cache:
        cache[step] = sampled(road, step)
    out = cache[step]
    return out, tabulation_error(road, out, run.grid[0], run.grid[-1])


def _kernel(model: QuarterCarModel, road: Road, run: _Run) -> Kernel:
    """The model's kernel on this road (or page of a sampled road), built once
    and kept with the model for the last few roads."""
    cache = model.__dict__.setdefault("_kernels", [])
    key = (run.solver, run.rtol, run.atol, run.max_steps, tuple(sorted(run.solver_options.items())))
    for known, k, kernel in cache:
        if known is road and k == key:
            return kernel
    # two: the road of the last run and the page in use, not every page of a long run
    del cache[1:]
    kernel = Kernel(model.on_road(road), solver=run.solver, rtol=run.rtol, atol=run.atol, max_steps=run.max_steps,
                    max_step=model.car.max_step, options=run.solver_options)
    cache.insert(0, (road, key, kernel))
    return kernel


@dataclass
class _Start:
    x: np.ndarray
    z: np.ndarray
    equilibrium: dict
    p_model: np.ndarray
    piece: int


def _start(model: QuarterCarModel, road: Road, run: _Run) -> _Start:
    """Static equilibrium at the first command on the road just before ``t0``
    (a sample at a breakpoint is the left limit), then the initial overrides."""
    t0 = float(run.grid[0])
    advice = "check that the road height, the command and the parameters are physical (the springs must hold the car up)"
    try:
        eq = model.equilibrium(float(run.cmd[0]), t0, run.parameters, road_height=road.height_before(t0))
    except RuntimeError as exc:
        raise SimulationError("EQUILIBRIUM_FAIL", t0, advice, str(exc)) from None
    if not (np.all(np.isfinite(eq["x"])) and np.all(np.isfinite(eq["z"]))):
        raise SimulationError("EQUILIBRIUM_FAIL", t0, advice, "the static equilibrium is not finite")
    x = eq["x"].copy()
    names = model.dae.state_names
    for k, v in run.initial.items():
        x[names.index(k)] = float(v)
    p_model = run.parameters.vector
    return _Start(x, eq["z"].copy(), eq, p_model, road.piece_before(t0))


class _Store:
    """Where the samples go: the run's arrays (if kept), the metrics, the
    caller's ``on_chunk``."""

    def __init__(self, model, road, run, start):
        from .metrics import MetricsAccumulator

        dae = model.on_road(road.page(float(run.grid[0]), float(run.grid[-1]))[0])
        self.model, self.road, self.run, self.start = model, road, run, start
        self.names = dae.state_names + dae.algebraic_names + dae.output_names
        self.units = dae.units()
        n = run.grid.size
        self.data = np.empty((len(self.names) + 1, n)) if run.keep else None
        self.idx = {name: k for k, name in enumerate(self.names)}
        eq = start.equilibrium
        self.metrics = MetricsAccumulator.of_run(model, road, eq, float(run.grid[0]), run.parameters, atol=run.atol)

    def put(self, i0: int, x, z, y) -> None:
        """Samples ``i0 .. i0 + n - 1`` (columns of ``x``, ``z``, ``y``)."""
        n = x.shape[1]
        block = np.vstack([x, z, y]) if self.data is None else None
        if self.data is not None:
            nx, nz = x.shape[0], z.shape[0]
            self.data[:nx, i0:i0 + n] = x
            self.data[nx:nx + nz, i0:i0 + n] = z
            self.data[nx + nz:-1, i0:i0 + n] = y
            block = self.data[:-1, i0:i0 + n]
        t = self.run.grid[i0:i0 + n]
        row = self.idx
        self.metrics.add(t, block[row["z_b"]], block[row["v_b"]], block[row["body_acceleration"]],
                         block[row["suspension_deflection"]], block[row["tyre_force"]])
        if self.run.on_chunk is not None:
            values = {name: block[k] for k, name in enumerate(self.names)}
            cmd = self.run.cmd
            values["command"] = np.asarray(cmd[i0:i0 + n])
            values["command_applied"] = np.asarray(cmd[np.maximum(np.arange(i0, i0 + n) - 1, 0)])
            self.run.on_chunk(t, values)

    def result(self, stats: dict, tab_error) -> SimulationResult:
        run, model = self.run, self.model
        if tab_error is not None:
            stats["road_tabulation_error"] = tab_error
        if run.outside:
            stats["command_outside_range"] = run.outside
        units = dict(self.units)
        units["command"] = units["command_applied"] = model.damper.command.unit
        states, signals = {}, {}
        if self.data is not None:
            nx = len(model.dae.state_names)
            states = {name: self.data[k] for k, name in enumerate(self.names[:nx])}
            signals = {name: self.data[nx + k] for k, name in enumerate(self.names[nx:])}
            signals["command"] = run.cmd
            # what produced the sample at t[k]: the command held over (t[k-1], t[k]]
            applied = self.data[-1]
            applied[0] = run.cmd[0]
            applied[1:] = run.cmd[:-1]
            signals["command_applied"] = applied
        used = dict(zip(model.dae.parameter_names, self.start.p_model.tolist()))
        metrics = self.metrics.result(stacklevel=3)  # the warning points at the caller of simulate
        if model.car.tyre == "linear" and metrics.get("tyre_contact_loss", 0.0) > CONTACT_LOSS_WARNING:
            warnings.warn(
                f"damper {model.damper.name!r}: the dynamic tyre load exceeded the static load (the linear tyre "
                f"pulled the wheel down) for {100 * metrics['tyre_contact_loss']:.1f} % of the run: the wheel "
                f"would leave the road there. A tyre that cannot pull: QuarterCar(..., tyre='unilateral')",
                RuntimeWarning, stacklevel=3)
        return SimulationResult(run.grid if self.data is not None else None, states, signals, units, stats, model,
                                self.road, self.start.equilibrium, used, metrics)


def _edges(grid: np.ndarray, cmd: np.ndarray, road: Road):
    """Restart times: road breakpoints in ``[t0, t_end)`` and command changes.

    A breakpoint within rounding of an output time is taken at that time.
    Returns the sorted edges (``t0`` and ``t_end`` included) and the road's
    segments (:func:`~mrsuspension.roads.segments`) by their start times,
    among the edges.
    """
    t0, t1 = grid[0], grid[-1]

    def at(b):
        k = int(np.clip(np.searchsorted(grid, b), 0, grid.size - 1))
        near = [j for j in (k - 1, k) if 0 <= j < grid.size and abs(grid[j] - b) <= 1e-12 * max(1.0, abs(b))]
        return float(grid[near[0]]) if near else float(b)
    stretches = {s.start: s for s in segments(road, t0, t1, at)}
    changes = grid[np.flatnonzero(cmd[1:-1] != cmd[:-2]) + 1] if grid.size > 2 else np.zeros(0)
    edges = np.unique(np.r_[t0, list(stretches), changes, t1])
    return edges, stretches


class _Pending:
    """Samples integrated but not yet evaluated: short segments (a command
    changing at every sample) are evaluated and stored a batch at a time,
    one call for many instead of one each."""

    BATCH = 1024

    def __init__(self, store: _Store):
        self.store, self.parts, self.count = store, [], 0

    def add(self, kernel, i, times, x, z, p, u) -> None:
        """Samples ``i ..`` at ``times``: states, solver unknowns, the
        parameters and the held inputs (one column, or one per sample)."""
        if self.parts and self.parts[-1][0] is not kernel:
            self.flush()
        self.parts.append((kernel, i, times, x, z, p, u))
        self.count += times.size
        if self.count >= self.BATCH:
            self.flush()

    def flush(self) -> None:
        if not self.parts:
            return
        kernel, i0 = self.parts[0][0], self.parts[0][1]
        t = np.concatenate([q[2] for q in self.parts])
        x = np.hstack([q[3] for q in self.parts])
        z = np.hstack([q[4] for q in self.parts])

        def columns(k):  # parameters (k = 5) or inputs (k = 6), one column per sample
            return np.hstack([q[k] if np.ndim(q[k]) == 2 and np.shape(q[k])[1] == q[2].size
                              else np.repeat(np.reshape(q[k], (-1, 1)), q[2].size, axis=1) for q in self.parts])
        if len(self.parts) == 1 and np.ndim(self.parts[0][6]) == 1:
            p, u = self.parts[0][5], self.parts[0][6]
        else:
            p, u = columns(5), columns(6)
        z, y = kernel.signals(t, x, z, p, u)
        self.store.put(i0, x, z, y)
        self.parts, self.count = [], 0


#: Consecutive one-sample segments of one length are integrated inside CasADi
#: in blocks of these sizes (fewer go one by one).
_BLOCKS = (256, 64, 16)


def _one_sample_run(segs, s, grid, bps, page_end) -> int:
    """How many segments from ``s`` on are one output interval each, of one
    length, with no road breakpoint and on one page of the road."""
    ta, tb, i_lo, i_hi = segs[s]
    if i_hi - i_lo != 1 or grid[i_lo] != tb or tb > page_end:
        return 0
    length = tb - ta
    e = s
    while e + 1 < len(segs):
        a, b, lo, hi = segs[e + 1]
        if a in bps or hi - lo != 1 or grid[lo] != b or b > page_end or abs((b - a) - length) > 1e-9 * length:
            break
        e += 1
    return e - s + 1


def _integrate(model, road, run: _Run, start: _Start, store: _Store) -> dict:
    """Integrate segment by segment, in chunks, restarting at every edge."""
    grid, cmd = run.grid, run.cmd
    stats: dict = {}
    piece = start.piece
    page, page_end = road.page(float(grid[0]), float(grid[-1]))
    kernel = _kernel(model, page, run)
    x = start.x.copy()
    z_guess = start.z.copy()
    # the first sample: every signal at the start state, on the start piece
    p = np.r_[start.p_model, piece]
    z0, _ = kernel.start(float(grid[0]), x, p, [cmd[0]], z_guess)
    z0, y0 = kernel.signals(grid[:1], x.reshape(-1, 1), z0.reshape(-1, 1), p, [cmd[0]])
    store.put(0, x.reshape(-1, 1), z0, y0)
    z_guess = z0[:, 0]
    pending = _Pending(store)
    edges, stretches = _edges(grid, cmd, road)
    bps = {ta for ta, st in stretches.items() if st.jumps}  # the restarts at a road breakpoint
    segs = [(float(ta), float(tb), int(np.searchsorted(grid, ta, side="right")),
             int(np.searchsorted(grid, tb, side="right"))) for ta, tb in zip(edges[:-1], edges[1:])]
    s = 0
    while s < len(segs):
        ta, tb, i_lo, i_hi = segs[s]
        stretch = stretches.get(ta)
        if stretch is not None:  # the road's next stretch: its piece, and the physics of a jump
            piece = stretch.piece
            for jump in stretch.jumps:
                if jump != 0.0:
                    x = model.jump(x, jump, run.parameters)
        p = np.append(start.p_model, piece)
        if not ta < page_end:  # the next page of a sampled road, and its kernel
            page, page_end = road.page(ta, float(grid[-1]))
            kernel = _kernel(model, page, run)
        # a command changing at every sample: many restarts in one call
        n = _one_sample_run(segs, s, grid, bps, page_end)
        block = next((b for b in _BLOCKS if b <= n), 0)
        if block:
            ts = np.array([ta] + [segs[k][1] for k in range(s, s + block)])
            u = np.asarray(cmd[i_lo - 1:i_lo - 1 + block], dtype=float).reshape(1, -1)
            xs, zs = kernel.steps(ts, x, p, u, z_guess)
            pending.add(kernel, i_lo, ts[1:], xs, zs, p, u)
            x, z_guess = xs[:, -1], zs[:, -1]
            stats["batched_intervals"] = stats.get("batched_intervals", 0) + block
            stats["calls"] = stats.get("calls", 0) + 1
            s += block
            continue
        u = np.array([cmd[i_lo - 1]], dtype=float)  # the command held over this segment
        t_a, i = ta, i_lo
        while True:
            if not t_a < page_end or (i < i_hi and grid[i] > page_end):
                # the next output lies past this page: the next page, from here
                page, page_end = road.page(t_a, float(grid[-1]))
                kernel = _kernel(model, page, run)
            # the next chunk: outputs after t_a, at most CHUNK, within the page
            j = min(i_hi, i + CHUNK, int(np.searchsorted(grid, page_end, side="right")))
            times = grid[i:j]
            end = None
            if j == i_hi and (times.size == 0 or times[-1] < tb) and tb <= page_end:
                end = tb  # the segment ends between outputs (a breakpoint)
            if times.size == 0 and end is None:
                end = float(page_end)  # a page shorter than one output step
            pts = np.concatenate(([t_a], times) if end is None else ([t_a], times, [end]))
            xs, zs, _ = kernel.integrate(pts, x, p, u, z_guess, stats, signals=False)
            if times.size:
                pending.add(kernel, i, times, xs[:, :times.size], zs[:, :times.size], p, u)
            x, z_guess, t_a, i = xs[:, -1], zs[:, -1], float(pts[-1]), j
            if i >= i_hi and t_a >= tb:
                break
        s += 1
    pending.flush()
    stats["segments"] = len(edges) - 1
    return stats
