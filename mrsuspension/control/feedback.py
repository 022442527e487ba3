"""The sampled-data closed loop: a quarter car, a damper and a controller.

The controller runs at a fixed period ``T`` (default 1 ms, 1 kHz) with
zero-order hold. At each sample ``t_k`` it reads the measurements (plus
seeded sensor noise, if asked), computes a command, and the command is held
over ``[t_k, t_k + T)`` (after a delay of whole samples, if asked).

The whole loop is one CasADi graph: one period (measure, control, integrate)
is a CasADi function of the state, and ``mapaccum`` repeats it over a block
of samples, so a block of a thousand periods is one call with no Python in
between.

Two ways to integrate a period (``integration=``):

``'fixed'`` (default)
    ``substeps`` steps of an L-stable, second-order implicit Runge-Kutta
    method (:func:`~mrsuspension.simulation.stepper.fixed_step`), its Newton
    iteration solved to convergence inside the graph, the road entering as
    its exact values at the stages (a sum of sines sampled a page at a time,
    by one inverse FFT where its frequencies are a uniform grid). Where a C
    compiler is available (:mod:`~mrsuspension.simulation.native`) each block of
    periods is compiled whole, the loop over its periods in machine code,
    and called on numpy arrays without conversions; each stage's Newton
    steps solve with an LU on its Jacobian's sparsity pattern (up to four,
    with ``fast_newton``'s stopping rule, and ``fast_newton`` after them
    where they are not enough). The compiled
    blocks are cached and shared by every run of the same model and
    controller. This module writes the period (measure, control, step) and
    reads the road at its stages
    (:func:`~mrsuspension.simulation.stepper.stage_times`); the simulation
    layer compiles, keeps and calls its blocks
    (:mod:`~mrsuspension.simulation.blocks`) and says which periods'
    Newton iterations converged
    (:func:`~mrsuspension.simulation.stepper.converged`). What it gives
    up: the error is not controlled. Measured against the adaptive loop at
    rtol 1e-10 (itself within 1e-6 of the states' ranges of an independent
    scipy loop written from the equations), for every controller of
    :data:`~mrsuspension.control.comparison.DEFAULT_CONTROLLERS`, on the default
    setting (``passenger-car``, ``spencer1997-passenger-car``) and the
    thesis's (``thesis``, ``spencer1997``), over 10 s of ISO 8608 class C
    at 20 m/s and 5 s of the bump, at one step per 1 ms period, without
    delay or noise:

    * the semi-active controllers, each of which switches (HSF and SFM
      between command levels, the ideal device and clipped LQR at the edge
      of what dissipates, the inverse at the ends of the range): the RMS
      ride metrics and the dissipated energies within 0.5 % (at most 0.237 %
      measured over 10 s, 0.29 % over 2 s), the peaks within 1 % (0.60 %),
      the car's states within 5e-2 of their range (2.6e-2); HSF's and SFM's
      commands equal the reference's at 93 % of the samples or more (94.4 %
      over 10 s, 93.7 % over 2 s);
    * the rows without a switch (passive, a constant command, active
      LQR): within 0.1 % (0.07 %), 0.1 % (0.06 %) and 2e-3 (1.2e-3);
    * the Bouc-Wen state ``z`` only to a large share of its range (up to
      0.7): near a velocity reversal the exact solution crosses the whole
      hysteresis in tens of microseconds, and a step can overshoot its
      bound by up to about 30 %; the returned work ``positive_work``, a
      small difference of large numbers, to about 13 %.

    A switching law's error is not a smooth function of the step: a state
    error flips a command now and then, after which the two runs take
    slightly different paths, so ``substeps=2`` does not quarter it (0.24 %
    to 0.11 % on the worst RMS metric, measured). ``substeps=8`` is the
    setting to check such a result with: the RMS metrics and energies
    within 0.02 % (0.011 %) and the peaks within 0.05 % (0.023 %), at two
    to six times the time per run. Without switching the error is second
    order: each doubling of ``substeps`` quarters it. These errors lie far
    inside a comparison's seed-to-seed intervals (about 1 % on the
    Wk-weighted acceleration over five seeds). The damper's ``smoothing``
    of ``|.|`` (1 mm/s) is a model choice, not a step error: against 0.01
    mm/s, both integrated exactly, it moves a switching controller's RMS
    metrics by up to 0.08 % and a peak by up to 0.7 %, the ideal device's
    (its force ramps in over the smoothing) by up to 0.2 % and 0.25 %; at
    0.1 mm/s the MR damper is within 1e-6 of the limit, the ideal device
    within 3e-4. Where the Newton iteration does not converge (a
    Coulomb-like force, as in Bingham's model or the ideal device,
    switching within the step), that period alone is integrated by the
    adaptive kernel: the run's ``stats['adaptive_periods']`` counts them.
``'adaptive'``
    The kernel's IDAS, restarted exactly at every sample
    (:meth:`~mrsuspension.simulation.stepper.Kernel.step_function`): each period is
    integrated to ``rtol``/``atol``, at about a tenth of the speed. For
    checking a result.

Energy: two quadrature states integrate the damper's power ``F v`` (``v``
the extension rate) and its positive part returned to the car,
``max(0, -F v)``, with the states, so ``energy_dissipated`` and
``positive_work`` are integrals over the period, not sums over samples.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np
from threadpoolctl import threadpool_limits

from ..checks import (BadInput, BadType, bounded_integer, positive_integer, positive_number, refuse_memory)
from ..model.dae import DAE, Variable
from ..dampers import Damper, damper as make_damper
from ..simulation.stepper import (DEFAULT_SUBSTEPS, Kernel, SimulationError, check_solver_options, check_tolerances,
                                  converged, fixed_step, stage_times)
from ..simulation.blocks import CACHE, buffered_call, compiled_blocks
from ..simulation.metrics import WK_PARAMETERS, MetricsAccumulator
from ..simulation.native import native, native_available
from ..simulation.series import TimeSeries
from ..roads import SAMPLE_ABOVE_WAVES, Road, SumOfSines, sampled, segments
from ..model.vehicle import QuarterCar, QuarterCarModel
from .laws import MEASUREMENTS, Controller, LawContext

__all__ = ["closed_loop", "ClosedLoopResult", "DEFAULT_PERIOD", "INTEGRATIONS"]

#: Control period [s] (1 kHz).
DEFAULT_PERIOD = 1e-3

#: How each period is integrated: ``'fixed'`` (implicit Runge-Kutta steps,
#: the default) or ``'adaptive'`` (the kernel's IDAS, to the tolerances).
INTEGRATIONS = ("fixed", "adaptive")

#: Periods per CasADi call: fixed sizes, so a run builds few graphs.
BLOCK_SIZES = (1024, 128, 16, 1)

#: Most Newton steps of a stage in the compiled blocks, each with an LU on the
#: stage Jacobian's pattern, stopping where fast_newton would
#: (:func:`~mrsuspension.simulation.stepper.fixed_step`'s ``newton_steps``);
#: ``fast_newton`` continues where they are not enough. A period measured
#: 2.48, 2.37 and 2.35 us at 2, 3 and 5 steps, 4.13 us by fast_newton alone
#: (CPU time at load 10), 2.24 us at 4 with the stopping rule's residual
#: reused for the step's.
NEWTON_STEPS = 4

#: Periods of road nodes computed at once (a sum of sines: one inverse FFT
#: each): 16 s at 1 kHz, 0.8 MB per substep.
_ROAD_PAGE = 16384

#: Most fixed steps per period: the period's graph (and its compile) grows
#: with them, 11 s to build at 100 (measured), minutes beyond.
MAX_SUBSTEPS = 100

#: Longest delay [samples]: the delay line is part of the loop's state, kept
#: for each of a block's periods.
MAX_DELAY = 10_000

#: Most control periods in one run.
MAX_PERIODS = 10 ** 8

#: Road content a period can follow: the road's highest frequency times the
#: period (as simulate refuses against its output step).
_ROAD_CONTENT = 5.0

#: Bytes the loop keeps per sample besides its values (the metrics' temporaries;
#: a 200 s run measured 278 B per sample in all, this estimate 298).
_PER_SAMPLE_EXTRA = 8 * 16

#: Where each measurement comes from: (kind, name in the DAE).
_SOURCES = {
    "body_velocity": ("state", "v_b"),
    "body_acceleration": ("algebraic", "body_acceleration"),
    "wheel_velocity": ("state", "v_w"),
    "suspension_deflection": ("algebraic", "suspension_deflection"),
    "suspension_velocity": ("output", "suspension_velocity"),
    "damper_force": ("output", "mr_force"),
    "wheel_acceleration": ("output", "wheel_acceleration"),
}


@dataclass
class ClosedLoopResult(TimeSeries):
    """What :func:`closed_loop` returns.

    Attributes
    ----------
    t : ndarray
        Sample times ``t_0 .. t_n`` [s].
    states : dict of ndarray
        Every state of the car and damper at the samples (the energy
        quadratures ``energy_dissipated`` and ``positive_work`` too) [SI].
    signals : dict of ndarray
        Every algebraic variable and output at the samples; ``command``
        (``command[k]`` is held over ``[t_k, t_{k+1})``; the last repeats),
        ``desired_force`` [N] (the system controller's ``F_d``).
    units : dict of str
    metrics : dict of float
        The ride metrics of :func:`~mrsuspension.simulation.metrics.metrics`, and
        ``command_min``, ``command_max``, ``command_range_violations``
        (samples outside the damper's identified range), ``energy_dissipated``
        [J] (net work absorbed by the controllable damper), ``damping_energy``
        [J] (by all the suspension's damping, the car's parallel ``C_b``
        included: the figure to compare with a passive car), ``positive_work`` [J] (work it
        returned).
    controller : Controller
    model : QuarterCarModel
    stats : dict
        ``wall_time`` [s], ``calls`` (CasADi calls), ``period`` [s],
        ``samples``, ``delay``, ``integration``; for ``'fixed'``:
        ``substeps``, ``native`` (compiled to machine code) and
        ``adaptive_periods`` (periods the adaptive kernel integrated because
        the Newton iteration did not converge); for ``'adaptive'``: ``rtol``,
        ``atol``.
    equilibrium : dict or None
        The static equilibrium the run starts from (``states``,
        ``signals``), at the first command.

    ``r["name"]``, :meth:`to_dict`, :meth:`to_dataframe` read the samples as
    a simulation's result does (:class:`~mrsuspension.simulation.series.TimeSeries`).
    """

    t: np.ndarray
    states: dict
    signals: dict
    units: dict
    metrics: dict
    controller: Controller
    model: QuarterCarModel
    stats: dict
    equilibrium: dict | None = None

    def report(self) -> str:
        """The run in a few lines: controller, car, damper, period and
        integration, then every metric with its unit."""
        m, s = self.model, self.stats
        head = (f"{self.controller.name} on vehicle {m.car.name}, damper {m.damper.name} ({m.damper.model}): "
                f"{len(self.t) - 1} periods of {s.get('period', 0.0) * 1e3:g} ms, {s.get('integration', '')} "
                f"integration, {s.get('wall_time', 0.0):.3f} s")
        return "\n".join([head, *self.metrics_rows()])

    def plot(self, label: str | None = None):
        """Body displacement (from the equilibrium) and acceleration,
        suspension travel and damper force against time, with the road.
        Returns the matplotlib Figure."""
        from ..plotting import plot_simulation
        return plot_simulation({label or self.controller.name: self},
                               f"{self.model.car.name} quarter car, {self.controller.name}")

    @property
    def measurements(self) -> dict:
        """The controller's measurements by name (``controller.needs``), at
        the samples ``t_0 .. t_{n-1}`` the law was evaluated on [SI]: what
        an exported controller's harness reads (``mrsuspension export``).
        Without the sensor noise, which the run does not keep."""
        from .export import measurements
        return measurements(self)


#: The loop's energy quadratures, after the model's states.
ENERGY_STATES = ("energy_dissipated", "positive_work", "damping_energy")


def _energy_dae(dae: DAE) -> DAE:
    """``dae`` with three quadrature states: the controllable damper's
    absorbed power, the power it returns, and the power absorbed by all of
    the suspension's damping (the damper and the car's parallel ``C_b``:
    the figure that compares with the passive car's damper)."""
    g = dae.explicit_algebraic()
    out = dae.eliminate_algebraic(dae.output)
    names = dae.output_names
    force, rate = out[names.index("mr_force")], out[names.index("suspension_velocity")]
    total = g[dae.algebraic_names.index("damper_force")]
    e = ca.SX.sym("e", 3)
    power = force * rate
    return replace(dae, x=ca.vertcat(dae.x, e), ode=ca.vertcat(dae.ode, power, ca.fmax(0, -power), total * rate),
                   states=dae.states + (Variable("energy_dissipated", "J", "net work absorbed by the damper"),
                                        Variable("positive_work", "J", "work returned by the damper"),
                                        Variable("damping_energy", "J",
                                                 "work absorbed by the suspension's damping, parallel C_b "
                                                 "included")),
                   explicit=dae.explicit)


def _check(controller, car, damper, road, duration, period, delay, noise, seed, substeps=DEFAULT_SUBSTEPS):
    if not isinstance(controller, Controller):
        raise BadType("controller must be a Controller, for example "
                      "mrsuspension.control.laws.controller('modified-skyhook', 'sfm')")
    if not isinstance(car, QuarterCar):
        raise BadType(f"car must be a QuarterCar (mrsuspension.load_vehicle('thesis')), got {type(car).__name__}")
    if controller.plant is None and not isinstance(damper, Damper):
        raise BadType(f"damper must be a Damper (mrsuspension.load_damper('spencer1997')) for the "
                      f"{controller.name} controller, got {type(damper).__name__}")
    if not isinstance(road, Road):
        raise BadType(f"road must be a Road (mrsuspension.bump(), mrsuspension.iso8608('C', 20, seed=1)), "
                      f"got {type(road).__name__}")
    n, period = check_periods(duration, period)
    check_road_content(road, period)
    delay = check_delay(delay, n)
    if noise is not None and not isinstance(noise, dict):
        raise BadType(f"noise must be a dict of standard deviations by measurement, for example "
                      f"{{'damper_force': 20.0}} [N], or None; got {noise!r}"[:300])
    noise = dict(noise or {})
    for k, v in noise.items():
        if k not in controller.needs:
            raise BadInput(f"noise: {k!r} is not a measurement of {controller.name}; it reads "
                           f"{', '.join(controller.needs)}")
        if not (isinstance(v, (int, float, np.number)) and not isinstance(v, (bool, np.bool_))
                and math.isfinite(float(v)) and v >= 0):
            raise BadInput(f"noise[{k!r}] must be a standard deviation >= 0 in {MEASUREMENTS[k][0]}, got {v!r}")
    positive_integer("seed", seed, minimum=0)
    check_substeps(substeps)
    return n, period, int(delay), noise


def check_periods(duration, period) -> tuple[int, float]:
    """``(number of periods, period)``: ``duration`` a whole number of
    periods, at most :data:`MAX_PERIODS`, and the period short enough for
    the ride metrics (ISO 2631-1's Wk filter needs a sampling rate above
    200 Hz). :class:`~mrsuspension.checks.BadInput` otherwise."""
    duration = positive_number("duration", duration, "s")
    period = positive_number("period", period, "s")
    f2 = WK_PARAMETERS["f2"]
    if not 0.5 / period > f2:
        raise BadInput(f"period must be shorter than {0.5 / f2 * 1e3:g} ms: the ride metrics' Wk filter needs a "
                       f"sampling rate above {2 * f2:g} Hz; got period = {period:g} s")
    ratio = duration / period
    if not ratio < 2 * MAX_PERIODS:
        raise BadInput(f"duration {duration:g} s in periods of {period:g} s is {ratio:.3g} control periods, more "
                       f"than a run takes ({MAX_PERIODS:.0e}): shorten duration or lengthen period")
    n = int(round(ratio))
    if n < 1 or abs(n * period - duration) > 1e-9 * duration:
        raise BadInput(f"duration must be a whole number of control periods: {duration:g} s is "
                       f"{ratio:.6g} periods of {period:g} s")
    if n > MAX_PERIODS:
        raise BadInput(f"{n} control periods is more than a run takes ({MAX_PERIODS:.0e}): "
                       f"shorten duration or lengthen period")
    return n, period


def check_road_content(road, period: float) -> None:
    """Refuse a road whose highest frequency the control period cannot
    follow (an ISO road at an absurd speed), as simulate refuses one its
    output step cannot."""
    if isinstance(road, SumOfSines):
        fmax = road.max_frequency()
        if fmax * period > _ROAD_CONTENT:
            raise BadInput(f"the road's highest frequency, {fmax:.4g} Hz, is {fmax * period:.3g} times the control "
                           f"rate 1/period: the loop cannot follow it and a quarter car is not a model for it. "
                           f"Lower the speed or the period")


def check_delay(delay, n: int) -> int:
    """A delay of whole samples, fewer than the run's ``n`` samples and at
    most :data:`MAX_DELAY`."""
    d = positive_integer("delay (whole samples)", delay, minimum=0)
    if d > MAX_DELAY:
        raise BadInput(f"delay must be at most {MAX_DELAY} samples (the delay line is part of the loop's state), "
                       f"got {_shown_int(d)}")
    if d >= n:
        raise BadInput(f"delay = {d} samples is not shorter than the run ({n} samples): no computed command "
                       f"would ever be applied")
    return d


def check_substeps(substeps) -> int:
    return bounded_integer("substeps", substeps, 1, MAX_SUBSTEPS,
                           "each fixed step adds to the period's compiled graph; for an error-controlled "
                           "run use integration='adaptive'")


def _shown_int(d: int) -> str:
    return str(d) if d < 10 ** 30 else "an integer of %d digits" % len(str(d))


def estimate_memory(n: int, values: int, delay: int = 0) -> float:
    """Bytes a run of ``n`` periods keeps: ``values`` float64 per sample
    (states, signals, command, desired force) and the metrics' temporaries,
    and a block's worth of the loop's state with its delay line."""
    return float(n + 1) * (8 * values + _PER_SAMPLE_EXTRA) + 3 * 8 * BLOCK_SIZES[0] * (values + delay) + 50e6


def loop_values(model) -> int:
    """Values a run keeps per sample for ``model`` (a QuarterCarModel)."""
    dae = model.dae
    return (len(dae.state_names) + len(ENERGY_STATES) + len(dae.algebraic_names) + len(dae.output_names)
            + 2 + 2)  # the road's two inputs, the command and the desired force


def command_range(spec) -> tuple[float, float]:
    """``(lo, hi)``: the commands a law clips to, in the damper's unit, from
    its :class:`~mrsuspension.dampers.base.CommandSpec`: the identified range;
    without one, ``[0, inf)`` (``(-inf, inf)`` for a force command, as an
    ideal device takes); ``(0, 0)`` for a damper that takes no command."""
    if spec.identified:
        return spec.min, spec.max
    return (0.0 if spec.kind != "force" else -math.inf), (0.0 if spec.kind == "none" else math.inf)


def refuse_if_too_large(n: int, values: int, delay: int = 0, runs: int = 1, advice: str | None = None,
                        extra: float = 0.0) -> None:
    """``MemoryError`` before any work if ``runs`` runs at once of ``n``
    periods (and ``extra`` bytes kept besides) would need more memory than
    the machine has."""
    need = runs * estimate_memory(n, values, delay) + extra
    what = (f"{runs} runs at once of {n:.4g} control periods" if runs > 1 else
            f"a run of {n:.4g} control periods")
    refuse_memory(need, f"{what} ({values} values per sample, 8 bytes each)",
                  advice or "shorten duration or lengthen period")


def closed_loop(car: QuarterCar, damper: Damper | None, controller: Controller, road: Road, *,
                duration: float, period: float = DEFAULT_PERIOD, delay: int = 0, noise: dict | None = None,
                seed: int = 0, command0: float | None = None, integration: str = "fixed",
                substeps: int = DEFAULT_SUBSTEPS, rtol: float = 1e-6, atol: float = 1e-9,
                max_steps: int = 200_000, parameters: dict | None = None,
                parallel_damping: bool | None = None, solver_options: dict | None = None) -> ClosedLoopResult:
    """Run a sampled-data closed loop: car, damper, controller, road.

    Parameters
    ----------
    car : QuarterCar
    damper : Damper or None
        The controlled damper. Ignored (may be ``None``) for controllers of
        an ideal device (``...+ideal``, ``...+active``), which command that
        device instead.
    controller : Controller
        From :func:`~mrsuspension.control.laws.controller`.
    road : Road
    duration : float
        Run length [s], a whole number of periods.
    period : float
        Control period [s] (default 1 ms). Road breakpoints must fall on
        samples.
    delay : int
        Samples between computing a command and applying it (default 0).
    noise : dict, optional
        Standard deviation of white Gaussian sensor noise per measurement,
        ``{'damper_force': 20.0}`` [unit of the measurement].
    seed : int
        Seed of the noise.
    command0 : float, optional
        Command held before the first sample, at which the car starts in
        equilibrium (default: the damper's lowest, or 0).
    integration : {'fixed', 'adaptive'}
        ``'fixed'`` (default): ``substeps`` steps of an L-stable implicit
        Runge-Kutta method per period (:func:`~mrsuspension.simulation.stepper.fixed_step`),
        compiled to native code where a C compiler is available
        (:mod:`~mrsuspension.simulation.native`); second order, not error-controlled:
        with a semi-active controller (they switch) the RMS ride metrics
        within 0.5 % of an exact run, the peaks within 1 %; passive, a
        constant command and active LQR within 0.1 % (the module's
        docstring gives what was measured, and for the states).
        ``'adaptive'``: the kernel's IDAS restarted at every sample, to
        ``rtol``/``atol``; about ten times slower, for checking a result.
    substeps : int
        Steps per period (``'fixed'``; default 1: 1 ms at 1 kHz). 8 checks a
        switching law's result: its RMS metrics within 0.02 %, peaks 0.05 %.
    rtol, atol, max_steps
        Solver settings of ``'adaptive'`` (see :func:`~mrsuspension.simulate`);
        ``atol`` also sets the metrics' rounding floor.
    solver_options : dict, optional
        More options of the adaptive integrator (IDAS, as CasADi's
        ``integrator`` names them: ``max_order``, ``linear_solver``...), for
        ``'adaptive'`` and for the periods the fixed step hands to it;
        checked before any work as :func:`~mrsuspension.simulate` checks them.
    parameters : dict, optional
        Overrides of car and damper parameters [SI].
    parallel_damping : bool, optional
        Whether the controlled device (the damper, or the ideal device of an
        ``...+ideal``/``...+active`` controller) acts in parallel with the
        car's ``c_b`` (``True``, thesis eq. 3.2c) or replaces it
        (``False``). Default: the car's own
        :attr:`~mrsuspension.model.vehicle.QuarterCar.parallel_damping`. It sets
        the plant only: a controller designed on the car (LQR, MPC) should
        be designed on the same setting (``dataclasses.replace(car,
        parallel_damping=...)``, as :func:`~mrsuspension.control.comparison.compare`
        does).

    Returns
    -------
    ClosedLoopResult

    Raises
    ------
    ValueError, TypeError
        Bad arguments, before any work.
    SimulationError
        The solver failed (with its status and the time), or the fixed-step
        states became NaN or infinite.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> r = ms.closed_loop("passenger-car", "spencer1997-passenger-car", ms.controller("skyhook+sfm"),
    ...                    ms.bump(), duration=1.0)
    >>> round(r.metrics["body_acceleration_wk_rms"], 3)   # m/s^2
    0.973
    """
    from ..model.presets import as_damper, as_vehicle  # a preset's name is read
    car = as_vehicle(car, "car")
    damper = as_damper(damper, "damper") if damper is not None else None
    # The loop's only BLAS work (the road's block products, the Wk filter) is
    # too small to gain from threads, and idle BLAS threads spin on the second
    # core after each product, taking it from the integration: one thread here
    # (restored on return) measured 10 % less wall time and half the CPU.
    with threadpool_limits(1, user_api="blas"):
        return _closed_loop(car, damper, controller, road, duration, period, delay, noise, seed, command0,
                            integration, substeps, rtol, atol, max_steps, parameters, parallel_damping,
                            solver_options)


def _closed_loop(car, damper, controller, road, duration, period, delay, noise, seed, command0, integration,
                 substeps, rtol, atol, max_steps, parameters, parallel_damping, solver_options) -> ClosedLoopResult:
    wall = time.perf_counter()
    n, period, delay, noise = _check(controller, car, damper, road, duration, period, delay, noise, seed, substeps)
    if parallel_damping is not None and not isinstance(parallel_damping, (bool, np.bool_)):
        raise BadType(f"parallel_damping must be True (the device adds to the car's c_b), False (it replaces "
                        f"c_b) or None (the car's setting), got {parallel_damping!r}")
    rtol, atol, max_steps = check_tolerances(rtol, atol, max_steps)
    options = check_solver_options("idas", solver_options)
    if not isinstance(integration, str) or integration not in INTEGRATIONS:
        raise BadInput(f"integration must be one of {', '.join(INTEGRATIONS)}, got {integration!r}")
    substeps = check_substeps(substeps)
    if controller.plant is not None:
        damper = make_damper(controller.plant)
    else:
        warn_commandless(damper, [controller.name], stacklevel=4)
    model = QuarterCarModel(car, damper, parallel_damping=parallel_damping)
    parameters = model.resolve_parameters(parameters)  # checked once; every reader below takes this value
    refuse_if_too_large(n, loop_values(model), delay)
    spec = damper.command
    lo, hi = command_range(spec)  # the loops read it from the model's damper too
    u0 = float(command0) if command0 is not None else (lo if math.isfinite(lo) else 0.0)
    t0 = 0.0
    grid = t0 + period * np.arange(n + 1)

    def on_sample(b):
        """A breakpoint as the sample it falls on: a time such as 0.7 s is not
        bit-equal to 700 * 1e-3, and an exact comparison would skip it."""
        k = int(round((b - t0) / period))
        if abs(grid[k] - b) > 1e-9 * period:
            raise BadInput(f"the road has a breakpoint at t = {b:g} s, between control samples of period "
                           f"{period:g} s: choose a period that divides it")
        return grid[k]
    # the road's stretches between its breakpoints, each to the sample it ends
    # on (the breakpoints checked here, before any work)
    stretches = [(int(round((s.end - t0) / period)), s) for s in segments(road, t0, float(grid[-1]), on_sample)]
    fixed = integration == "fixed"
    if fixed:
        built = FixedLoop(model, road, controller, period, int(substeps), delay=delay)
        built.horizon = float(grid[-1])
    # the adaptive kernel's road (also the fixed loop's fallback)
    solver_road = (sampled(road) if isinstance(road, SumOfSines) and len(road.amplitudes) > SAMPLE_ABOVE_WAVES
                   else road)
    eq = model.equilibrium(u0, t0, parameters, road_height=road.height_before(t0))
    p_model = parameters.vector

    needs = controller.needs
    draws = _NoiseSequence(np.random.default_rng(seed), len(needs)) if noise else None
    sigma = np.array([float(noise.get(nm, 0.0)) for nm in needs])

    def noise_at(k0, m):
        """The sensor noise of samples ``k0 .. k0 + m - 1``: the same for a
        sample however the run is cut into blocks."""
        return draws.take(k0, m) * sigma[:, None] if draws is not None else np.zeros((len(needs), m))

    nx_plant = len(model.dae.state_names)
    x = np.r_[eq["x"], np.zeros(len(ENERGY_STATES))]  # car and damper, then the energy quadratures
    loops: dict = {}  # the adaptive loop on the page in use
    calls = 0
    n_law_state = controller.n_state
    xs = np.empty((x.size, n + 1))
    xs[:, 0] = x
    applied = np.empty(n)
    desired = np.empty(n)
    s = None
    u_prev = u0
    buf = np.full(delay, u0)
    theta = np.array([q.value for q in controller.parameters], dtype=float)
    rest = None
    k = 0
    fallbacks = 0
    cap = BLOCK_SIZES[0]  # largest block: smaller for a while after a fallback, so little is recomputed
    page_end = math.inf  # the fixed loop reads the road itself: no pages

    def adaptive_loop(ta):
        """The adaptive kernel's loop on the road page that holds ``ta``, and
        the time [s] the page holds up to (built once per page: the adaptive
        run and a fixed run with many fallbacks reuse it)."""
        hit = loops.get("page")
        if hit is not None and hit[1] <= ta < hit[2]:
            return hit[0], hit[2]
        pg, end = solver_road.page(ta, float(grid[-1]))
        made = AdaptiveLoop(model, pg, controller, period, rtol, atol, max_steps, delay=delay, road=road,
                            options=options)
        loops["page"] = (made, getattr(pg, "start", -math.inf), end)
        return made, end

    for k_end, stretch in stretches:
        piece = stretch.piece  # at a road breakpoint: the next piece, and the physics of a jump
        for jump in stretch.jumps:
            if jump != 0.0:
                x[:nx_plant] = model.jump(x[:nx_plant], jump, parameters)
        while k < k_end:
            ta = float(grid[k])
            if not fixed:
                built, page_end = adaptive_loop(ta)
            p = built.parameters(p_model, piece)
            built.set_rest(rest)
            if rest is None:
                rest = built.rest_values(ta, x, p, u_prev, piece)
                built.set_rest(rest)
                s = built.init_state(ta, x, p, u_prev, theta, piece)
                sig0, sig_names = built.first_signals(ta, x, p, u_prev, piece)
                sig = np.empty((sig0.size, n + 1))
                sig[:, 0] = sig0
            # the samples up to the stretch's or the page's end, in fixed-size blocks
            stop = k_end
            if math.isfinite(page_end):
                stop = min(stop, max(k + 1, int(math.floor((page_end - t0) / period + 1e-9))))
            m = next(b for b in BLOCK_SIZES if b <= min(stop - k, cap))
            eta = noise_at(k, m)
            X0 = np.r_[x, s, buf, u_prev]
            X, out, sig_block, good = built.run(m, X0, grid[k:k + m + 1], p, theta, eta, piece)
            calls += 1
            if good < m:
                # the fixed step's Newton iteration did not converge in period k + good
                # (a Coulomb-like force switching within the step can make it cycle):
                # the periods before it stand, and the adaptive kernel integrates that
                # one period from the same state, with the same controller
                if good:
                    X0 = X[:, good - 1]
                slow, _ = adaptive_loop(float(grid[k + good]))
                slow.set_rest(rest)
                X1, out1, sig1, _ = slow.run(1, X0, grid[k + good:k + good + 2], slow.parameters(p_model, piece), theta,
                                             eta[:, good:good + 1], piece)
                X = np.hstack([X[:, :good], X1])
                out = np.hstack([out[:, :good], out1])
                sig_block = np.hstack([sig_block[:, :good], sig1])
                m = good + 1
                fallbacks += 1
                calls += 1
                cap = BLOCK_SIZES[-2]
            elif cap < BLOCK_SIZES[0]:
                cap = BLOCK_SIZES[BLOCK_SIZES.index(cap) - 1]
            xs[:, k + 1:k + m + 1] = X[:x.size]
            applied[k:k + m] = out[0]
            desired[k:k + m] = out[1]
            sig[:, k + 1:k + m + 1] = sig_block
            x = X[:x.size, -1].copy()
            s = X[x.size:x.size + n_law_state, -1]
            buf = X[x.size + n_law_state:x.size + n_law_state + delay, -1]
            u_prev = float(X[-1, -1])
            k += m

    signals = {nm: sig[j] for j, nm in enumerate(sig_names)}
    signals["command"] = np.r_[applied, applied[-1]]
    signals["desired_force"] = np.r_[desired, desired[-1]]
    names = list(model.dae.state_names) + list(ENERGY_STATES)
    states = {nm: xs[j] for j, nm in enumerate(names)}
    units = {**model.dae.units(), **{k: "J" for k in ENERGY_STATES}, "command": spec.unit,
             "desired_force": "N"}
    metrics = _metrics(model, road, grid, states, signals, eq, parameters, atol)
    outside = (applied < lo - 1e-12) | (applied > hi + 1e-12) if spec.identified else np.zeros(n, dtype=bool)
    metrics.update(command_min=float(applied.min()), command_max=float(applied.max()),
                   command_range_violations=int(outside.sum()),
                   **{k: float(states[k][-1] - states[k][0]) for k in ENERGY_STATES})
    stats = {"wall_time": time.perf_counter() - wall, "calls": calls, "period": period, "samples": n,
             "delay": delay, "integration": integration}
    if fixed:
        stats.update(substeps=int(substeps), native=built.native, adaptive_periods=fallbacks)
    else:
        stats.update(rtol=rtol, atol=atol)
    return ClosedLoopResult(grid, states, signals, units, metrics, controller, model, stats, equilibrium=eq)


#: Damper controllers that command the real damper (not an ideal device).
_COMMANDING = ("sfm", "sfm-thesis", "hsf", "inverse")


def warn_commandless(damper, names, stacklevel: int = 2) -> None:
    """Warn once that semi-active controllers among ``names`` drive a
    damper that takes no command (``passive``, ``thesis-bingham``): their
    runs are that damper's passive run."""
    if not isinstance(damper, Damper):
        return
    semi = [nm for nm in names if nm == "mr-constant" or nm.partition("+")[2] in _COMMANDING]
    semi = [nm for nm in semi if nm != "mr-constant"]
    if semi and not takes_command(damper):
        import warnings
        warnings.warn(f"damper {damper.name!r} ({damper.model}) takes no command: {', '.join(semi)} "
                      f"{'runs' if len(semi) == 1 else 'run'} it as a passive damper, the same as without "
                      f"control. Give a controllable damper (spencer1997) to compare controllers",
                      RuntimeWarning, stacklevel=stacklevel)


def takes_command(damper: Damper) -> bool:
    """Whether the command changes the damper's force at its parameter
    values: not for a damper of command kind 'none' (``passive``), nor for
    one whose command gain is 0 (``thesis-bingham``, ``fc_b = 0``). Checked
    by the Jacobian of its equations at a few stroke states."""
    if damper.command.kind == "none":
        return False
    dae = damper.dae()
    expr = ca.vertcat(dae.ode, dae.alg, dae.output)
    u = dae.u[0]
    if not ca.depends_on(expr, u):
        return False
    jac = ca.Function("dcommand", [dae.x, dae.z, dae.p, dae.u], [ca.jacobian(expr, u)])
    p = np.asarray(dae.parameter_vector(None), dtype=float)
    spec = damper.command
    c = 0.5 * (spec.min + spec.max) if spec.identified else 1.0
    for x, v, s in ((0.0, 0.1, 0.0), (0.01, -0.05, 0.3), (-0.005, 0.02, -0.2)):
        J = np.asarray(jac(np.full(dae.x.numel(), s), np.zeros(dae.z.numel()), p, [c, x, v]), dtype=float)
        if not np.all(np.isfinite(J)) or np.any(J != 0):
            return True
    return False


def _delayed(buf, u, d: int):
    """The command applied now and the delay line's next contents: with a
    delay of ``d`` samples the line holds the last ``d`` commands, oldest
    first."""
    if d == 0:
        return u, ca.MX(0, 1)
    return buf[0], (ca.vertcat(buf[1:d], u) if d > 1 else u)


class _NoiseSequence:
    """Standard normal draws for each sample in turn, ``n_channels`` per
    sample, drawn sample by sample in chunks and kept from the oldest sample
    still asked for: a sample's noise does not depend on the blocks the run
    is cut into (nor on a period redone after a fallback)."""

    _CHUNK = 1024

    def __init__(self, rng: np.random.Generator, n_channels: int):
        self.rng, self.nc = rng, n_channels
        self.start = 0
        self.buf = np.zeros((0, n_channels))

    def take(self, k0: int, m: int) -> np.ndarray:
        if k0 > self.start:  # the samples before k0 are done
            self.buf = self.buf[k0 - self.start:]
            self.start = k0
        while self.start + len(self.buf) < k0 + m:
            self.buf = np.vstack([self.buf, self.rng.standard_normal((self._CHUNK, self.nc))])
        return self.buf[k0 - self.start:k0 - self.start + m].T


def _preview(road: Road, t_start: float, period: float, m: int, n: int, stages=None) -> np.ndarray:
    """The road velocity a preview law sees at each of ``m`` samples from
    ``t_start``: ``n x m``, column ``k`` the velocity at ``t_k + j period``,
    ``j = 0 .. n - 1`` [m/s] (``0 x m`` for a law without preview).

    With ``stages = (offsets, count)`` (a controller's ``preview_stages``,
    the nonlinear MPC's), column ``k`` is instead the road's heights [m],
    then its velocities [m/s], at ``t_k + i period + o`` for ``i = 0 ..
    count - 1`` and each offset ``o`` [s] in turn (``n = 2 count
    len(offsets)``)."""
    if n == 0:
        return np.zeros((0, m))

    def grid(t0, count):
        if isinstance(road, SumOfSines):
            z, v = road.sample(t0, period, count)
        else:
            z, v = road(t0 + period * np.arange(count))
        return np.asarray(z, dtype=float).reshape(-1), np.asarray(v, dtype=float).reshape(-1)
    if stages is None:
        _, v = grid(t_start, m + n - 1)
        return v[np.arange(n)[:, None] + np.arange(m)[None, :]]
    offsets, count = stages
    if n != 2 * count * len(offsets):
        raise ValueError(f"a preview of {n} numbers cannot hold {count} x {len(offsets)} heights and velocities")
    ahead = np.empty((2, count, len(offsets), m))
    at = np.arange(count)[:, None] + np.arange(m)[None, :]
    for j, o in enumerate(offsets):
        z, v = grid(t_start + o, m + count - 1)
        ahead[0, :, j], ahead[1, :, j] = z[at], v[at]
    return ahead.reshape(n, m)


def _measurements(dae: DAE, controller: Controller, t, x, p, u) -> ca.Function:
    """The controller's measurements as a function of ``(t, x, p, u)``."""
    g = dae.explicit_algebraic()
    out = dae.eliminate_algebraic(dae.output)
    pick = []
    for name in controller.needs:
        if name == "tyre_deflection":
            # the road is an input of the open model, an output of one closed on a road
            zr = (u[dae.input_names.index("road_displacement")] if "road_displacement" in dae.input_names
                  else out[dae.output_names.index("road_displacement")])
            pick.append(x[dae.state_names.index("z_w")] - zr)
            continue
        kind, key = _SOURCES[name]
        pick.append({"state": lambda: x[dae.state_names.index(key)],
                     "algebraic": lambda: g[dae.algebraic_names.index(key)],
                     "output": lambda: out[dae.output_names.index(key)]}[kind]())
    return ca.Function("measure", [t, x, p, u], [ca.vertcat(*pick) if pick else ca.SX(0, 1)])


def _force_at(dae: DAE):
    """``c -> SX``: the damper's force at the present state with command ``c``
    (its command filter, if any, set to ``c``), for the inverse controller."""
    out = dae.eliminate_algebraic(dae.output)
    force = out[dae.output_names.index("mr_force")]
    command = dae.u[dae.input_names.index("command")]
    filt = [k for k, v in enumerate(dae.state_names) if v == "u_filtered"]

    def at(c):
        f = ca.substitute(force, command, c)
        return ca.substitute(f, dae.x[filt[0]], c) if filt else f
    return at


class Loop:
    """The sampled-data loop of one car, damper and controller: what both
    ways of integrating a period share.

    A loop measures the car (:func:`_measurements`), builds the controller's
    law on the damper's command range and the run's rest measurements
    (:meth:`_control_law`), and advances the loop's state ``X`` (car and
    damper, the energy quadratures, the law's memory, the delay line, the
    last command) a block of periods per call (:meth:`run`). A subclass
    integrates the periods: :class:`FixedLoop` by compiled implicit steps,
    :class:`AdaptiveLoop` by the kernel's IDAS. A run asks, in order,
    :meth:`parameters`, :meth:`rest_values`, :meth:`set_rest`,
    :meth:`init_state` and :meth:`first_signals` at its first sample, then
    :meth:`run` block after block.

    What a consumer that builds its own periods on the loop (the tuner's
    sensitivity periods) reads: :attr:`measure` (the measurements as a
    function of ``(t, x, p, u)``), ``t_symbol``, ``x_symbol`` and
    ``p_symbol`` (the model's symbols those functions are in),
    :attr:`rest_input` (the run's rest measurements as the graph takes
    them), and on a :class:`FixedLoop` also ``law`` and ``law_init`` (the
    law and its memory's start as CasADi functions), ``signals`` (the
    signals at a time), :meth:`FixedLoop.road_at` and ``structure_key``
    (what identifies its compiled graph).

    The law clips its command to the damper's range, :func:`command_range`
    of the model's damper (``lo``, ``hi``). Callers that hand the range
    as well (``lo, hi`` after the loop's own arguments, as before the loop
    read it from the model) must hand the same.
    """

    def __init__(self, model: QuarterCarModel, dae: DAE, road: Road, controller: Controller, period: float,
                 delay: int, lo=None, hi=None):
        self.dae, self.road, self.controller = dae, road, controller
        self.period, self.delay = period, delay
        self.lo, self.hi = command_range(model.damper.command)
        for name, given, own in (("lo", lo, self.lo), ("hi", hi, self.hi)):
            if given is not None and given != own:
                raise BadInput(f"{name} = {given!r} is not the damper's command range [{self.lo:g}, {self.hi:g}] "
                               f"{model.damper.command.unit}: the loop reads the range from the model's damper; "
                               f"leave {name} out")
        self._stages = getattr(controller, "preview_stages", None)  # a law's own preview layout
        self.n_preview = controller.system.preview
        t, x, p, u = dae.t, dae.x, dae.p, dae.u
        self.t_symbol, self.x_symbol, self.p_symbol = t, x, p
        self.measure = _measurements(dae, controller, t, x, p, u)
        # a law calling CasADi functions (a QP solver) is built in MX: the
        # plant's symbols are then MX too, and no model inverse is offered
        self._mx = controller.system.symbolic == "MX"
        if self._mx and controller.damper.name == "inverse":
            raise BadInput(f"{controller.name}: the inverse damper controller works with the "
                           f"symbolic system laws only; use sfm, hsf or ideal")
        self._force_at = None if self._mx else _force_at(dae)
        self.set_rest(None)

    # what the subclasses differ in -------------------------------------------
    def _inputs(self, t: float, u: float, piece: int) -> list[float]:
        """The DAE's inputs at ``t`` with command ``u`` held."""
        raise NotImplementedError

    def _rest_form(self, rest: dict) -> object:
        """The rest measurements as the law reads them."""
        raise NotImplementedError

    def _initial(self, m, theta, t, x, p, ahead) -> object:
        """The law's memory at the first sample (its init function's value)."""
        raise NotImplementedError

    def _advance(self, m, X0, grid, p, theta, eta, piece, ahead):
        """:meth:`run` after the preview is read."""
        raise NotImplementedError

    def first_signals(self, t, x, p, u, piece):
        """Every signal at the first sample: ``(values, names)``."""
        raise NotImplementedError

    # what they share ---------------------------------------------------------
    def parameters(self, p_model, piece) -> np.ndarray:
        """The DAE's parameter vector on road piece ``piece``: the model's
        (:class:`AdaptiveLoop`'s DAE, closed on the road, takes the piece
        as one more)."""
        return p_model

    def set_rest(self, rest: dict | None) -> None:
        """The measurements at the run's starting equilibrium (LQR regulates
        deviations from them), by name; ``None``: not known yet."""
        self.rest_input = self._rest_form(rest or {})

    def rest_values(self, t, x, p, u, piece) -> dict:
        """The controller's measurements at state ``x`` with command ``u``,
        by name: the rest values a run hands to :meth:`set_rest`."""
        m = np.asarray(self.measure(t, x, p, self._inputs(t, u, piece))).ravel()
        return dict(zip(self.controller.needs, m.tolist()))

    def init_state(self, t, x, p, u, theta, piece) -> np.ndarray:
        """The law's memory at the first sample, from its measurements there."""
        m = self.measure(t, x, p, self._inputs(t, u, piece))
        ahead = _preview(self.road, t, self.period, 1, self.n_preview, self._stages)
        return np.asarray(self._initial(m, theta, t, x, p, ahead)).ravel()

    def _control_law(self, rest, preview, smoothing, inputs: tuple) -> tuple[ca.Function, ca.Function]:
        """The controller's ``(step, init)`` functions on this loop's context,
        taking ``(t, x, p, *inputs)`` after the measurements, memory and
        parameters (:meth:`~mrsuspension.control.laws.Controller.function`)."""
        extra = ((ca.MX.sym("t"), ca.MX.sym("x", self.x_symbol.numel()), ca.MX.sym("p", self.p_symbol.numel())) if self._mx
                 else (self.t_symbol, self.x_symbol, self.p_symbol))
        ctx = LawContext(self.period, self.lo, self.hi, rest, self._force_at, preview, smoothing)
        return self.controller.function(ctx, (*extra, *inputs))

    def run(self, m, X0, grid, p, theta, eta, piece):
        """``m`` periods from ``grid[0]`` (``grid``: the ``m + 1`` samples):
        ``(X, out, signals, good)``, the loop's state after each period, the
        command applied and ``F_d`` over each, the signals at ``grid[1:]``,
        and how many periods stand (fewer than ``m`` where the fixed step's
        Newton iteration did not converge)."""
        ahead = _preview(self.road, float(grid[0]), self.period, m, self.n_preview, self._stages)
        return self._advance(m, X0, grid, p, theta, eta, piece, ahead)


class FixedLoop(Loop):
    """The closed loop's graph with fixed implicit steps: the road enters as
    its values at the substep nodes, computed in numpy per block, so one
    graph serves the whole run (no road pages, no lookup tables).

    Everything that differs between runs of one model and controller (car,
    damper and controller parameters, the rest measurements, the road) is an
    input, so the graph, and its native code, are built once per process and
    shared by every run with the same structure: its blocks of
    :data:`BLOCK_SIZES` periods are the simulation layer's
    (:func:`~mrsuspension.simulation.blocks.compiled_blocks`), kept by the
    structure key :attr:`_key`.
    """

    def __init__(self, model, road, controller: Controller, period, substeps, lo=None, hi=None, delay=0,
                 smoothing=False):
        dae = _energy_dae(model.dae)  # inputs: command, road_displacement, road_velocity
        if dae.explicit_algebraic() is None:
            raise BadInput(f"damper {model.damper.name!r} has implicit algebraic variables: use "
                             f"integration='adaptive'")
        super().__init__(model, dae, road, controller, period, delay, lo, hi)
        self.substeps = substeps
        t, x, p, u = dae.t, dae.x, dae.p, dae.u
        g = dae.explicit_algebraic()
        out = dae.eliminate_algebraic(dae.output)
        # the road's two inputs last, as the outputs of a model closed on the road
        road_in = [dae.input_names.index("road_displacement"), dae.input_names.index("road_velocity")]
        self.signal_names = dae.algebraic_names + dae.output_names + ["road_displacement", "road_velocity"]
        self.signals = ca.Function("signals", [t, x, p, u], [ca.vertcat(g, out, u[road_in])])
        self.horizon = None  # the run's end [s], if known: how far a page of road nodes reaches
        self._page = None
        # how the road is read at the nodes: a sum of sines by its fast uniform
        # sampler, a smooth road (a sampled or tabulated one too) by its own
        # numeric evaluation, a road of pieces with the piece chosen explicitly
        # (a period ending on a breakpoint reads the left limit)
        self._road_fn = None
        if road.breakpoints and not isinstance(road, SumOfSines):
            ts, pc = ca.SX.sym("t"), ca.SX.sym("piece")
            self._road_fn = ca.Function("road", [ts, pc], [ca.vertcat(*road.symbolic(ts, pc))])
        # the rest measurements are an input of the law (one graph for every
        # run); with smoothing, the switching laws' width [N] is one more input
        # of the law and the period (a tuner's homotopy changes it between runs
        # of one compiled graph); without, the exact laws as always
        sym = ca.MX if self._mx else ca.SX
        rest = sym.sym("rest", len(controller.needs))
        ahead = sym.sym("preview", self.n_preview)
        self.smoothing = bool(smoothing)
        width = sym.sym("smoothing") if self.smoothing else None
        self.law, self.law_init = self._control_law({n: rest[k] for k, n in enumerate(controller.needs)},
                                                  ahead if self.n_preview else None, width,
                                                  (rest, ahead, *([width] if self.smoothing else [])))
        self.structure_key = None
        if not self._mx:
            model_fn = ca.Function("m", [t, x, dae.z, p, u], [dae.ode, dae.alg, dae.output, self.measure(t, x, p, u)])
            self.structure_key = (model_fn.serialize(), self.law.serialize(), self.law_init.serialize(), period, substeps, delay,
                         self.smoothing)
        self._blocks = None
        self._step_native = False  # a law with a QP solver: whether the plant's step alone compiled

    @property
    def native(self) -> bool:
        if self._mx:
            return self._step_native
        return self._blocks is not None and self._blocks.native

    def _rest_form(self, rest: dict) -> np.ndarray:
        # an input of the compiled graph, in the controller's order
        needs = self.controller.needs
        return np.array([rest[n] for n in needs], dtype=float) if rest else np.zeros(len(needs))

    def _inputs(self, t, u, piece) -> list[float]:
        return [u, *self.road_at(t, piece)]

    def _initial(self, m, theta, t, x, p, ahead):
        return self.law_init(m, theta, t, x, p, self.rest_input, ahead)

    def road_at(self, t: float, piece: int) -> list[float]:
        if self._road_fn is None:
            return [float(v) for v in self.road(t)]
        return np.asarray(self._road_fn(t, piece)).ravel().tolist()

    def _road_many(self, t: np.ndarray, piece: int) -> tuple[np.ndarray, np.ndarray]:
        if self._road_fn is None:
            z, v = self.road(t)
        else:
            z, v = np.asarray(self._road_fn(t.reshape(1, -1), piece))
        return np.asarray(z, dtype=float).reshape(-1), np.asarray(v, dtype=float).reshape(-1)

    def first_signals(self, t, x, p, u, piece):
        sig = np.asarray(self.signals(t, x, p, self._inputs(t, u, piece))).ravel()
        return sig, self.signal_names

    def nodes(self, t_start: float, m: int, piece: int) -> np.ndarray:
        """The road at the nodes of ``m`` periods from ``t_start``:
        ``2 (2 substeps + 1) x m``, rows ``z_r, z_r'`` per node. Node 0 is
        the sample (where the controller measures), then the stage times
        ``(j + gamma) h`` and ``(j + 1) h`` of each substep ``j``; the last
        is the period's end, as a left limit: the piece is the period's."""
        ns = self.substeps
        h = self.period / ns
        n_end = m * ns + 1  # t_start + i h: samples and stage ends
        if isinstance(self.road, SumOfSines):
            # two uniform grids of step h: the steps' bounds and their first stages
            za, va = self.road.sample_uniform(t_start, h, n_end)
            zg, vg = self.road.sample_uniform(float(stage_times(t_start, h, 1)[1][0, 0]), h, m * ns)
        else:
            bounds, stages = stage_times(t_start, h, m * ns)
            za, va = self._road_many(bounds, piece)
            zg, vg = self._road_many(np.ascontiguousarray(stages[:, 0]), piece)
        # filled as m x rows and returned transposed: a block's columns are
        # then one piece of memory, what the compiled block reads
        out = np.empty((m, 2 * (2 * ns + 1)))
        first = np.arange(m) * ns
        out[:, 0], out[:, 1] = za[first], va[first]
        for j in range(ns):
            out[:, 2 + 4 * j], out[:, 3 + 4 * j] = zg[first + j], vg[first + j]
            out[:, 4 + 4 * j], out[:, 5 + 4 * j] = za[first + j + 1], va[first + j + 1]
        return out.T

    def _block_nodes(self, t_start: float, m: int, piece: int) -> np.ndarray:
        """:meth:`nodes` of a block, for a sum of sines from a page of
        :data:`_ROAD_PAGE` periods computed at once (the run's end, ``horizon``,
        bounds it): one inverse FFT per page instead of a road evaluation
        per block."""
        if not isinstance(self.road, SumOfSines):
            return self.nodes(t_start, m, piece)
        page = self._page
        if page is not None:
            at = (t_start - page[0]) / self.period
            k = int(round(at))
            if abs(at - k) < 1e-6 and 0 <= k and k + m <= page[1].shape[1]:
                return page[1][:, k:k + m]
        left = m if self.horizon is None else int(round((self.horizon - t_start) / self.period))
        R = self.nodes(t_start, max(m, min(_ROAD_PAGE, left)), piece)
        self._page = (t_start, R)
        return R[:, :m]

    def _block(self, m: int) -> ca.Function:
        """The block of ``m`` periods. Where native code is available every
        size of :data:`BLOCK_SIZES` is compiled whole, into one library: a
        block is then one call of machine code, its loop over the periods in
        C, not CasADi's interpreter stepping a ``mapaccum`` around a
        compiled period (what runs otherwise, and for a law with a QP solver,
        whose plant step alone compiles)."""
        if self._blocks is None:
            whole = not self._mx and native_available()
            steps = NEWTON_STEPS if whole else None
            key = None if self.structure_key is None else ("closed-loop", *self.structure_key, steps)
            self._blocks = compiled_blocks(key, lambda: self.period_function(steps), BLOCK_SIZES,
                                           [f"closed_loop_block_{b}" for b in BLOCK_SIZES], whole=whole,
                                           compiled=not self._mx, name="periods", cache=_GRAPHS)
        return self._blocks[m]

    def period_function(self, newton_steps: int | None = None) -> ca.Function:
        """One period as a symbolic CasADi function (not compiled):
        ``(X, t, p, theta, eta, R, rest, preview[, smoothing]) -> (X_next,
        (command, F_d, residual), signals at the period's end)``, ``X`` the
        loop's state (car and damper, energies, the law's memory, the delay
        line, the last command) and ``theta`` the controller's parameters,
        so derivatives with respect to them follow by CasADi's AD."""
        dae, ns, d = self.dae, self.substeps, self.delay
        step = fixed_step(dae, self.period, ns, newton_steps=newton_steps)
        nx, nsl = dae.x.numel(), self.controller.n_state
        X = ca.MX.sym("X", nx + nsl + d + 1)
        t = ca.MX.sym("t")
        p = ca.MX.sym("p", dae.p.numel())
        theta = ca.MX.sym("theta", len(self.controller.parameters))
        eta = ca.MX.sym("eta", len(self.controller.needs))
        R = ca.MX.sym("R", 2 * (2 * ns + 1))
        rest = ca.MX.sym("rest", len(self.controller.needs))
        ahead = ca.MX.sym("preview", self.n_preview)
        x, s, buf, u_prev = X[:nx], X[nx:nx + nsl], X[nx + nsl:nx + nsl + d], X[-1]
        meas = self.measure(t, x, p, ca.vertcat(u_prev, R[0], R[1])) + eta
        width = [ca.MX.sym("smoothing")] if self.smoothing else []
        u, s_next, f_d = self.law(meas, s, theta, t, x, p, rest, ahead, *width)
        held, buf_next = _delayed(buf, u, d)
        U = ca.vertcat(ca.repmat(held, 1, 2 * ns), ca.reshape(R[2:], 2, 2 * ns))
        if self._mx:  # a law with a QP solver inside does not compile: the plant's step alone does
            step = native(step)
            self._step_native = step.is_a("External")
        x_end, residual = step(x, p, t, U)
        sig_end = self.signals(t + self.period, x_end, p, ca.vertcat(held, R[-2], R[-1]))
        return ca.Function("closed_loop_period", [X, t, p, theta, eta, R, rest, ahead, *width],
                           [ca.vertcat(x_end, s_next, buf_next, held), ca.vertcat(held, f_d, residual), sig_end])

    def _advance(self, m, X0, grid, p, theta, eta, piece, ahead):
        F = self._block(m)
        times = grid[:-1]
        R = self._block_nodes(float(times[0]), m, piece)
        X, out, sig = buffered_call(F, (X0, times, p, theta, eta, R, self.rest_input, ahead))
        bad = ~converged(out[2], X)
        good = int(np.argmax(bad)) if bad.any() else m
        return X, out[:2], sig, good


#: Where the compiled blocks are kept: the simulation layer's one cache (a
#: name of this module so that a benchmark can hand the loop a cache of its
#: own, to time a first build).
_GRAPHS = CACHE


class AdaptiveLoop(Loop):
    """The closed loop's graph on one road page: a period as a CasADi
    function, repeated with ``mapaccum`` in blocks."""

    def __init__(self, model, page, controller: Controller, period, rtol, atol, max_steps, lo=None, hi=None,
                 delay=0, road=None, smoothing=None, options=None):
        dae = _energy_dae(model.on_road(page))
        # the exact road (not its page) for a preview law
        super().__init__(model, dae, page if road is None else road, controller, period, delay, lo, hi)
        self.kernel = Kernel(dae, rtol=rtol, atol=atol, max_steps=max_steps, max_step=model.car.max_step,
                             options=options or {})
        self._built = {}
        self.smoothing = smoothing  # a number: the smoothed switching laws at that width (a tuner's fallback)

    def parameters(self, p_model, piece) -> np.ndarray:
        return np.r_[p_model, piece]

    def _rest_form(self, rest: dict) -> dict:
        return rest  # constants of the law's graph, built with them

    def _inputs(self, t, u, piece) -> list[float]:
        return [u]  # the road is inside the DAE

    def first_signals(self, t, x, p, u, piece):
        z, y = self.kernel.signals([t], x.reshape(-1, 1), np.zeros((self.kernel.nz, 1)), p, [u])
        return np.r_[z[:, 0], y[:, 0]], self.dae.algebraic_names + self.dae.output_names

    def _law_functions(self):
        ahead = (ca.MX if self._mx else ca.SX).sym("preview", self.n_preview)
        return self._control_law(self.rest_input, ahead, None if self._mx else self.smoothing, (ahead,))

    def _initial(self, m, theta, t, x, p, ahead):
        _, init = self._law_functions()
        return init(m, theta, t, x, p, ahead)

    def _block(self, m: int) -> ca.Function:
        hit = self._built.get(m)
        if hit is not None:
            return hit
        law, _ = self._law_functions()
        step = self.kernel.step_function(self.period)
        nx = self.dae.x.numel()
        ns, d = self.controller.n_state, self.delay
        nm = len(self.controller.needs)
        X = ca.MX.sym("X", nx + ns + d + 1)
        t = ca.MX.sym("t")
        p = ca.MX.sym("p", self.dae.p.numel())
        theta = ca.MX.sym("theta", len(self.controller.parameters))
        eta = ca.MX.sym("eta", nm)
        x, s, buf, u_prev = X[:nx], X[nx:nx + ns], X[nx + ns:nx + ns + d], X[-1]
        meas = self.measure(t, x, p, u_prev) + eta
        ahead = ca.MX.sym("preview", self.n_preview)
        u, s_next, f_d = law(meas, s, theta, t, x, p, ahead)
        held, buf_next = _delayed(buf, u, d)
        x_end, _ = step(x, ca.MX.zeros(self.dae.z.numel()), p, t, held)
        one = ca.Function("period", [X, t, p, theta, eta, ahead], [ca.vertcat(x_end, s_next, buf_next, held),
                                                            ca.vertcat(held, f_d)])
        many = one.mapaccum("periods", m)
        self._built[m] = many
        return many

    def _advance(self, m, X0, grid, p, theta, eta, piece, ahead):
        F = self._block(m)
        times = grid[:-1]
        try:
            X, out = self.kernel.call(F, (X0, times.reshape(1, -1), p, theta, eta, ahead), float(times[0]))
        except SimulationError:
            if m == 1:
                raise
            # again period by period, so the error says when
            one = self._block(1)
            Xk = X0
            for j in range(m):
                Xk, _ = self.kernel.call(one, (Xk, times[j:j + 1].reshape(1, -1), p, theta, eta[:, j:j + 1],
                                               ahead[:, j:j + 1]),
                                         float(times[j]))
            raise
        X, out = np.asarray(X), np.asarray(out)
        # the signals at the block's samples, from the states and the command
        # held up to each (at a breakpoint: the left limit)
        z, y = self.kernel.signals(grid[1:], X[:self.dae.x.numel()],
                                   np.zeros((self.kernel.nz, m)), p, out[0].reshape(1, -1))
        return X, out, np.vstack([z, y]), m


def _metrics(model, road, grid, states, signals, eq, parameters, atol) -> dict:
    acc = MetricsAccumulator.of_run(model, road, eq, float(grid[0]), parameters, atol=atol)
    acc.add(grid, states["z_b"], states["v_b"], signals["body_acceleration"], signals["suspension_deflection"],
            signals["tyre_force"])
    return acc.result(stacklevel=4)
