"""The sampled-data closed loop: a quarter car, a damper and a controller.

The controller runs at a fixed period ``T`` (default 1 ms, 1 kHz) with
zero-order hold. At each sample ``t_k`` it reads the measurements (plus
seeded sensor noise, if asked), computes a command, and the command is held
over ``[t_k, t_k + T)`` (after a delay of whole samples, if asked). The car
is integrated over each period by the integration kernel's exactly
restarted step (:meth:`~mrsuspension.integrate.Kernel.step_function`).

The whole loop is one CasADi graph: one period (measure, control, integrate)
is a CasADi function of the state, and ``mapaccum`` repeats it over a block
of samples, so a block of a thousand periods is one call with no Python in
between. The integration is the same adaptive IDAS integration as
:func:`~mrsuspension.simulate`, restarted at every sample, so the loop gives
up no accuracy for its speed: each period is integrated to the tolerances.

Energy: two quadrature states integrate the damper's power ``F v`` (``v``
the extension rate) and its positive part returned to the car,
``max(0, -F v)``, continuously, so ``energy_dissipated`` and
``positive_work`` are integrals to the tolerance, not sums over samples.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ..checks import positive_number
from ..dae import DAE, Variable
from ..dampers import Damper, damper as make_damper
from ..integrate import Kernel, SimulationError, check_tolerances
from ..metrics import MetricsAccumulator, lift_off_load
from ..roads import SAMPLE_ABOVE_WAVES, Road, SumOfSines, sampled
from ..vehicle import GRAVITY, QuarterCar, QuarterCarModel
from .laws import MEASUREMENTS, Controller, LawContext

__all__ = ["closed_loop", "ClosedLoopResult", "DEFAULT_PERIOD"]

#: Control period [s] (1 kHz).
DEFAULT_PERIOD = 1e-3

#: Periods per CasADi call: fixed sizes, so a run builds few graphs.
_BLOCKS = (1024, 128, 16, 1)

#: Where each measurement comes from: (kind, name in the DAE).
_SOURCES = {
    "body_velocity": ("state", "v_b"),
    "body_acceleration": ("algebraic", "body_acceleration"),
    "wheel_velocity": ("state", "v_w"),
    "suspension_deflection": ("algebraic", "suspension_deflection"),
    "suspension_velocity": ("output", "suspension_velocity"),
    "damper_force": ("output", "mr_force"),
}


@dataclass
class ClosedLoopResult:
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
        The ride metrics of :func:`~mrsuspension.metrics.metrics`, and
        ``command_min``, ``command_max``, ``command_range_violations``
        (samples outside the damper's identified range), ``energy_dissipated``
        [J] (net work absorbed by the damper), ``positive_work`` [J] (work it
        returned).
    controller : Controller
    model : QuarterCarModel
    stats : dict
        ``wall_time`` [s], ``calls`` (CasADi calls), ``period`` [s], ``rtol``, ``atol``.
    """

    t: np.ndarray
    states: dict
    signals: dict
    units: dict
    metrics: dict
    controller: Controller
    model: QuarterCarModel
    stats: dict

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self.states:
            return self.states[name]
        if name in self.signals:
            return self.signals[name]
        raise KeyError(f"{name!r}: not a state or signal of this run; it has "
                       f"{', '.join([*self.states, *self.signals])}")


def _energy_dae(dae: DAE) -> DAE:
    """``dae`` with two quadrature states: the damper's absorbed power and the
    power it returns."""
    g = dae.explicit_algebraic()
    out = ca.substitute(dae.output, dae.z, g) if dae.z.numel() else dae.output
    names = dae.output_names
    force, rate = out[names.index("mr_force")], out[names.index("suspension_velocity")]
    e = ca.SX.sym("e", 2)
    power = force * rate
    return replace(dae, x=ca.vertcat(dae.x, e), ode=ca.vertcat(dae.ode, power, ca.fmax(0, -power)),
                   states=dae.states + (Variable("energy_dissipated", "J", "net work absorbed by the damper"),
                                        Variable("positive_work", "J", "work returned by the damper")),
                   explicit=dae.explicit)


def _check(controller, car, damper, road, duration, period, delay, noise, seed):
    if not isinstance(controller, Controller):
        raise TypeError("controller must be a Controller, for example "
                        "mrsuspension.control.laws.controller('modified-skyhook', 'sfm')")
    if not isinstance(car, QuarterCar):
        raise TypeError(f"car must be a QuarterCar (mrsuspension.load_vehicle('thesis')), got {type(car).__name__}")
    if controller.plant is None and not isinstance(damper, Damper):
        raise TypeError(f"damper must be a Damper (mrsuspension.load_damper('spencer1997')) for the "
                        f"{controller.name} controller, got {type(damper).__name__}")
    if not isinstance(road, Road):
        raise TypeError(f"road must be a Road (mrsuspension.bump(), mrsuspension.iso8608('C', 20, seed=1)), "
                        f"got {type(road).__name__}")
    duration = positive_number("duration", duration, "s")
    period = positive_number("period", period, "s")
    n = int(round(duration / period))
    if n < 1 or abs(n * period - duration) > 1e-9 * duration:
        raise ValueError(f"duration must be a whole number of control periods: {duration:g} s is "
                         f"{duration / period:.6g} periods of {period:g} s")
    if n > 10 ** 8:
        raise ValueError(f"{n} control periods is more than this loop keeps in memory (1e8): "
                         f"shorten duration or lengthen period")
    if isinstance(delay, (bool, np.bool_)) or not isinstance(delay, (int, np.integer)) or delay < 0:
        raise ValueError(f"delay must be a whole number of samples >= 0, got {delay!r}")
    noise = dict(noise or {})
    for k, v in noise.items():
        if k not in controller.needs:
            raise ValueError(f"noise: {k!r} is not a measurement of {controller.name}; it reads "
                             f"{', '.join(controller.needs)}")
        if not (isinstance(v, (int, float, np.number)) and not isinstance(v, (bool, np.bool_))
                and math.isfinite(float(v)) and v >= 0):
            raise ValueError(f"noise[{k!r}] must be a standard deviation >= 0 in {MEASUREMENTS[k][0]}, got {v!r}")
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    return n, period, int(delay), noise


def closed_loop(car: QuarterCar, damper: Damper | None, controller: Controller, road: Road, *,
                duration: float, period: float = DEFAULT_PERIOD, delay: int = 0, noise: dict | None = None,
                seed: int = 0, command0: float | None = None, rtol: float = 1e-6, atol: float = 1e-9,
                max_steps: int = 200_000, parameters: dict | None = None) -> ClosedLoopResult:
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
    rtol, atol, max_steps
        Solver settings (see :func:`~mrsuspension.simulate`).
    parameters : dict, optional
        Overrides of car and damper parameters [SI].

    Returns
    -------
    ClosedLoopResult

    Raises
    ------
    ValueError, TypeError
        Bad arguments, before any work.
    SimulationError
        The solver failed (with its status and the time).
    """
    wall = time.perf_counter()
    n, period, delay, noise = _check(controller, car, damper, road, duration, period, delay, noise, seed)
    rtol, atol, max_steps = check_tolerances(rtol, atol, max_steps)
    if controller.plant is not None:
        damper = make_damper(controller.plant)
    model = QuarterCarModel(car, damper)
    model.check_parameters(dict(parameters) if parameters else None)
    spec = damper.command
    lo = spec.min if spec.identified else (0.0 if spec.kind != "force" else -math.inf)
    hi = spec.max if spec.identified else (0.0 if spec.kind == "none" else math.inf)
    u0 = float(command0) if command0 is not None else (lo if math.isfinite(lo) else 0.0)
    t0 = 0.0
    grid = t0 + period * np.arange(n + 1)
    # breakpoints from t0 on: one at t0 (the bump starts there) switches piece at once
    bps = [b for b in road.breakpoints if t0 <= b < grid[-1]]
    for b in bps:
        k = int(round((b - t0) / period))
        if abs(grid[k] - b) > 1e-9 * period:
            raise ValueError(f"the road has a breakpoint at t = {b:g} s, between control samples of period "
                             f"{period:g} s: choose a period that divides it")
    solver_road = sampled(road) if isinstance(road, SumOfSines) and len(road.amplitudes) > SAMPLE_ABOVE_WAVES else road
    eq = model.equilibrium(u0, t0, parameters, road_height=road.height_before(t0))
    p_model = np.asarray(model.dae.parameter_vector(parameters), dtype=float)

    needs = controller.needs
    rng = np.random.default_rng(seed) if noise else None
    sigma = np.array([float(noise.get(nm, 0.0)) for nm in needs])

    nx_plant = len(model.dae.state_names)
    x = np.r_[eq["x"], 0.0, 0.0]  # car and damper, then the two energy quadratures
    piece = road.piece_before(t0) if hasattr(road, "piece_before") else 0
    loops: dict = {}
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
    page, page_end = (solver_road.page(t0, float(grid[-1])) if hasattr(solver_road, "page")
                      else (solver_road, math.inf))
    while k < n:
        ta = float(grid[k])
        if ta in bps:
            piece += 1
            jump = road.jump(piece - 1)
            if jump != 0.0:
                x[:nx_plant] = model.jump(x[:nx_plant], jump, parameters)
        if not ta < page_end:
            page, page_end = solver_road.page(ta, float(grid[-1]))
        built = loops.get(id(page))
        if built is None:
            built = _Loop(model, page, controller, period, rtol, atol, max_steps, lo, hi, delay)
            loops.clear()  # one page at a time
            loops[id(page)] = built
        p = np.r_[p_model, piece]
        built.set_rest(rest)
        if rest is None:
            rest = built.rest_values(ta, x, p, u_prev)
            built.set_rest(rest)
            s = built.init_state(ta, x, p, u_prev, theta)
            z, y = built.kernel.signals(grid[:1], x.reshape(-1, 1), np.zeros((built.kernel.nz, 1)), p, [u_prev])
            sig = np.empty((z.shape[0] + y.shape[0], n + 1))
            sig[:, 0] = np.r_[z[:, 0], y[:, 0]]
            sig_names = built.dae.algebraic_names + built.dae.output_names
        # the samples up to the next breakpoint or page end, in fixed-size blocks
        stop = n
        nxt = [b for b in bps if b > ta]
        if nxt:
            stop = min(stop, int(round((nxt[0] - t0) / period)))
        if math.isfinite(page_end):
            stop = min(stop, max(k + 1, int(math.floor((page_end - t0) / period + 1e-9))))
        m = next(b for b in _BLOCKS if b <= stop - k)
        eta = (rng.standard_normal((len(needs), m)) * sigma[:, None]) if rng is not None else np.zeros((len(needs), m))
        X0 = np.r_[x, s, buf, u_prev]
        X, out = built.run(m, X0, grid[k:k + m], p, theta, eta)
        calls += 1
        xs[:, k + 1:k + m + 1] = X[:x.size]
        applied[k:k + m] = out[0]
        desired[k:k + m] = out[1]
        # the signals at the block's samples, from the states and the command
        # held up to each (at a breakpoint: the left limit)
        z, y = built.kernel.signals(grid[k + 1:k + m + 1], X[:x.size], np.zeros((built.kernel.nz, m)), p,
                                    out[0].reshape(1, -1))
        sig[:, k + 1:k + m + 1] = np.vstack([z, y])
        x = X[:x.size, -1].copy()
        s = X[x.size:x.size + n_law_state, -1]
        buf = X[x.size + n_law_state:x.size + n_law_state + delay, -1]
        u_prev = float(X[-1, -1])
        k += m

    signals = {nm: sig[j] for j, nm in enumerate(sig_names)}
    signals["command"] = np.r_[applied, applied[-1]]
    signals["desired_force"] = np.r_[desired, desired[-1]]
    names = list(model.dae.state_names) + ["energy_dissipated", "positive_work"]
    states = {nm: xs[j] for j, nm in enumerate(names)}
    units = {**model.dae.units(), "energy_dissipated": "J", "positive_work": "J", "command": spec.unit,
             "desired_force": "N"}
    metrics = _metrics(model, road, grid, states, signals, eq, parameters, atol)
    outside = (applied < lo - 1e-12) | (applied > hi + 1e-12) if spec.identified else np.zeros(n, dtype=bool)
    metrics.update(command_min=float(applied.min()), command_max=float(applied.max()),
                   command_range_violations=int(outside.sum()),
                   energy_dissipated=float(xs[-2, -1] - xs[-2, 0]), positive_work=float(xs[-1, -1] - xs[-1, 0]))
    stats = {"wall_time": time.perf_counter() - wall, "calls": calls, "period": period, "rtol": rtol, "atol": atol,
             "samples": n, "delay": delay}
    return ClosedLoopResult(grid, states, signals, units, metrics, controller, model, stats)


class _Loop:
    """The closed loop's graph on one road page: a period as a CasADi
    function, repeated with ``mapaccum`` in blocks."""

    def __init__(self, model, page, controller: Controller, period, rtol, atol, max_steps, lo, hi, delay):
        dae = _energy_dae(model.on_road(page))
        self.dae, self.controller, self.period, self.delay = dae, controller, period, delay
        self.kernel = Kernel(dae, rtol=rtol, atol=atol, max_steps=max_steps, max_step=model.car.max_step)
        self.lo, self.hi = lo, hi
        g = dae.explicit_algebraic()
        t, x, p, u = dae.t, dae.x, dae.p, dae.u
        out = ca.substitute(dae.output, dae.z, g) if dae.z.numel() else dae.output
        pick = []
        for name in controller.needs:
            if name == "tyre_deflection":
                pick.append(x[dae.state_names.index("z_w")] - out[dae.output_names.index("road_displacement")])
                continue
            kind, key = _SOURCES[name]
            pick.append({"state": lambda: x[dae.state_names.index(key)],
                         "algebraic": lambda: g[dae.algebraic_names.index(key)],
                         "output": lambda: out[dae.output_names.index(key)]}[kind]())
        self.measure = ca.Function("measure", [t, x, p, u], [ca.vertcat(*pick) if pick else ca.SX(0, 1)])
        force = out[dae.output_names.index("mr_force")]
        filt = [k for k, v in enumerate(dae.state_names) if v == "u_filtered"]

        def force_at(c):
            # the model's force at this state with command c (its filter set to c)
            f = ca.substitute(force, u, c)
            return ca.substitute(f, x[filt[0]], c) if filt else f
        self._force_at, self._t, self._x, self._p = force_at, t, x, p
        self._rest = {}
        self._built = {}

    def set_rest(self, rest: dict | None) -> None:
        self._rest = rest or {}

    def rest_values(self, t, x, p, u) -> dict:
        m = np.asarray(self.measure(t, x, p, [u])).ravel()
        return dict(zip(self.controller.needs, m.tolist()))

    def _law(self):
        if self.controller.system.symbolic == "MX":
            # a law calling CasADi functions is built in MX: the plant's
            # symbols are then MX too, and no model inverse is offered
            if self.controller.damper.name == "inverse":
                raise ValueError(f"{self.controller.name}: the inverse damper controller works with the "
                                 f"symbolic system laws only; use sfm, hsf or ideal")
            extra = (ca.MX.sym("t"), ca.MX.sym("x", self._x.numel()), ca.MX.sym("p", self._p.numel()))
            ctx = LawContext(self.period, self.lo, self.hi, self._rest, None)
            return self.controller.function(ctx, extra)
        ctx = LawContext(self.period, self.lo, self.hi, self._rest, self._force_at)
        return self.controller.function(ctx, (self._t, self._x, self._p))

    def init_state(self, t, x, p, u, theta) -> np.ndarray:
        _, init = self._law()
        m = self.measure(t, x, p, [u])
        return np.asarray(init(m, theta, t, x, p)).ravel()

    def _block(self, m: int) -> ca.Function:
        hit = self._built.get(m)
        if hit is not None:
            return hit
        law, _ = self._law()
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
        u, s_next, f_d = law(meas, s, theta, t, x, p)
        if d:
            held, buf_next = buf[0], ca.vertcat(buf[1:], u)
        else:
            held, buf_next = u, ca.MX(0, 1)
        x_end, _ = step(x, ca.MX.zeros(self.dae.z.numel()), p, t, held)
        one = ca.Function("period", [X, t, p, theta, eta], [ca.vertcat(x_end, s_next, buf_next, held),
                                                            ca.vertcat(held, f_d)])
        many = one.mapaccum("periods", m)
        self._built[m] = many
        return many

    def run(self, m, X0, times, p, theta, eta):
        F = self._block(m)
        try:
            X, out = self.kernel.call(F, (X0, times.reshape(1, -1), p, theta, eta), float(times[0]))
        except SimulationError:
            if m == 1:
                raise
            # again period by period, so the error says when
            one = self._block(1)
            Xk = X0
            for j in range(m):
                Xk, _ = self.kernel.call(one, (Xk, times[j:j + 1].reshape(1, -1), p, theta, eta[:, j:j + 1]),
                                         float(times[j]))
            raise
        return np.asarray(X), np.asarray(out)


def _metrics(model, road, grid, states, signals, eq, parameters, atol) -> dict:
    values = {**model.car.parameters.valuesdict(), **(parameters or {})}
    acc = MetricsAccumulator(
        z_b_eq=float(eq["states"]["z_b"]), d_eq=float(eq["signals"]["suspension_deflection"]), road=road,
        z_r0=float(road.height_before(float(grid[0]))), t0=float(grid[0]),
        static_load=(values["m_b"] + values["m_w"]) * GRAVITY, atol=atol,
        label=f"damper {model.damper.name!r}", lift_off_load=lift_off_load(model.car))
    acc.add(grid, states["z_b"], states["v_b"], signals["body_acceleration"], signals["suspension_deflection"],
            signals["tyre_force"])
    return acc.result(stacklevel=4)
