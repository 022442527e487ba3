"""Controllers: symbolic laws from measurements to a damper command.

Two layers, as in the thesis (section 3.6):

* a **system controller** (:class:`SystemLaw`) gives the force the
  suspension should exert, ``F_d`` [N], from the car's motion: skyhook
  (eq. 3.41), groundhook, hybrid, modified skyhook (eq. 3.42, corrected),
  LQR;
* a **damper controller** (:class:`DamperLaw`) turns ``F_d`` into a command
  within the damper's range: HSF (eq. 3.38), SFM (eq. 3.39-3.40), an
  inverse of the damper model, or the ideal devices' ``direct`` command.

:func:`controller` composes one of each into a :class:`Controller`: its
parameters (value, bounds, fixed flag) and one CasADi function from the
sampled measurements to the command. The closed loop
(:mod:`~mrsuspension.control.feedback`) calls that function inside its
graph, so a whole run is one symbolic expression.

Sign convention (the library's): a damper force is positive when it resists
extension; the body feels ``-F``, the wheel ``+F``. Skyhook's force on the
body, ``-c_sky v_b``, is then ``F_d = c_sky v_b``.

Measurements are what a car's sensors give, sampled at the control period:
``body_velocity``, ``body_acceleration``, ``wheel_velocity``,
``wheel_acceleration``, ``suspension_deflection``, ``suspension_velocity`` and ``damper_force``
(the force of the controllable device, from a force sensor in series with
it). Two laws read more than a car measures, and say so: LQR reads the tyre
deflection (``tyre_deflection``), and the inverse controller reads the
damper model's internal states.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import casadi as ca

from ..checks import BadInput, BadType
from ..model.parameters import Parameter, ParameterError, as_number

__all__ = ["MEASUREMENTS", "TUNING_RANGES", "SMOOTHING_DAMPING", "SMOOTHING_TIME",
           "SystemLaw", "DamperLaw", "Controller", "LawContext", "controller",
           "skyhook", "groundhook", "hybrid", "modified_skyhook", "lqr_law",
           "hsf", "sfm", "sfm_thesis", "inverse", "direct", "no_force", "constant", "SYSTEM_LAWS",
           "DAMPER_LAWS"]

#: Measurement name -> (unit, what it is).
MEASUREMENTS: dict[str, tuple[str, str]] = {
    "body_velocity": ("m/s", "absolute vertical velocity of the body, z_b'"),
    "body_acceleration": ("m/s^2", "absolute vertical acceleration of the body, z_b''"),
    "wheel_velocity": ("m/s", "absolute vertical velocity of the wheel, z_w'"),
    "wheel_acceleration": ("m/s^2", "absolute vertical acceleration of the wheel, z_w''"),
    "suspension_deflection": ("m", "z_b - z_w, positive in extension"),
    "suspension_velocity": ("m/s", "z_b' - z_w'"),
    "damper_force": ("N", "force of the controllable damper (force sensor), positive resisting extension"),
    "tyre_deflection": ("m", "z_w - z_r (not measured in a car: idealised access for LQR)"),
}


@dataclass(frozen=True)
class LawContext:
    """What a law may use besides its measurements and parameters.

    Attributes
    ----------
    period : float
        Control period [s].
    command_min, command_max : float
        The damper's command range (its identified range), in its unit.
    rest : dict of float
        Each measurement at the run's starting equilibrium (LQR regulates
        deviations from it).
    force_at : callable or None
        ``force_at(command) -> SX``: the damper model's force at the present
        sampled state with ``command`` applied (a command filter set to it),
        for the inverse controller; ``None`` where the plant has no model.
    preview : symbol or None
        For a law with ``preview > 0``: the road velocity ``z_r'`` [m/s] at
        this sample and the next ``preview - 1`` (a preview sensor or a
        road map ahead of the wheel).
    smoothing : float, symbol or None
        ``None`` (the default, every run): the exact switching laws. A
        force width ``w`` [N] (a number or a CasADi symbol): the switching
        laws' sign and step functions become ``tanh`` of their arguments
        over ``w`` (velocities over ``w /`` :data:`SMOOTHING_DAMPING`, the
        force's rate over ``w /`` :data:`SMOOTHING_TIME`), so a law's command is a
        smooth function of its parameters and a tuner can differentiate it
        (:mod:`~mrsuspension.control.tuning`); the exact law is the limit
        ``w -> 0``.
    """

    period: float
    command_min: float
    command_max: float
    rest: dict = field(default_factory=dict)
    force_at: Callable | None = None
    preview: object = None
    smoothing: object = None


@dataclass(frozen=True)
class SystemLaw:
    """A system controller: the desired force ``F_d`` [N] from measurements.

    Attributes
    ----------
    name : str
        Catalogue name (``'skyhook'``...).
    parameters : tuple of Parameter
    needs : tuple of str
        Measurements it reads (names of :data:`MEASUREMENTS`).
    law : callable
        ``law(m, p, ctx) -> SX``: ``m`` and ``p`` dicts of symbols.
    dissipative_clip : bool
        Clip ``F_d`` to the dissipative set (``F_d v >= 0``, else 0) before
        the damper layer (the clipped-optimal use of an active law).
    """

    name: str
    parameters: tuple[Parameter, ...]
    needs: tuple[str, ...]
    law: Callable = field(repr=False)
    dissipative_clip: bool = False
    description: str = ""
    #: Size of its memory; a law with memory is ``law(m, p, ctx, s) -> (F_d, s_next)``.
    n_state: int = 0
    init: Callable = field(repr=False, default=lambda m, p, ctx: [])
    #: ``'MX'`` for a law that calls CasADi functions (an MPC's QP solver).
    symbolic: str = "SX"
    #: Samples of road velocity ahead it reads from ``ctx.preview`` (0: none).
    preview: int = 0
    #: What the law was built from, for a tool that rebuilds or differentiates
    #: it (an MPC law's :class:`~mrsuspension.control.mpc.SemiActiveMPC`,
    #: whose weights a tuner moves); ``None`` for the expression laws.
    source: object = field(default=None, repr=False, compare=False)


@dataclass(frozen=True)
class DamperLaw:
    """A damper controller: a command from ``F_d`` and measurements.

    Attributes
    ----------
    name : str
    parameters : tuple of Parameter
    needs : tuple of str
    n_state : int
        Size of its memory (SFM keeps the last sampled force).
    law : callable
        ``law(f_d, m, s, p, ctx) -> (command, s_next)``.
    init : callable
        ``init(m, p, ctx) -> s0``: its memory at the first sample.
    plant : str or None
        The device it commands when it is not the given damper: the
        ``'ideal-semi-active'`` or ``'ideal-active'`` reference.
    """

    name: str
    parameters: tuple[Parameter, ...]
    needs: tuple[str, ...]
    n_state: int
    law: Callable = field(repr=False)
    init: Callable = field(repr=False, default=lambda m, p, ctx: ca.SX(0, 1))
    plant: str | None = None
    description: str = ""
    #: Parameters the layer declares once its damper's command range is
    #: known (:meth:`Controller.on_damper`): ``v_max`` of SFM and HSF, at
    #: the range's top and bounded by the range.
    command_parameters: tuple[str, ...] = ()
    #: Integer settings, name -> (value, what it is): fixed when the law is
    #: built (SFM's number of levels ``n``), so no gradient can move them.
    integers: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Controller:
    """A system controller and a damper controller, composed.

    Build with :func:`controller`. The law is evaluated at each control
    sample; its command is held until the next one.

    Attributes
    ----------
    system : SystemLaw
    damper : DamperLaw
    parameters : tuple of Parameter
        Both layers' parameters (names are unique across them).
    """

    system: SystemLaw
    damper: DamperLaw
    parameters: tuple[Parameter, ...]

    @property
    def name(self) -> str:
        return f"{self.system.name}+{self.damper.name}"

    @property
    def needs(self) -> tuple[str, ...]:
        """Measurements read by either layer, in :data:`MEASUREMENTS` order."""
        want = set(self.system.needs) | set(self.damper.needs)
        return tuple(n for n in MEASUREMENTS if n in want)

    @property
    def plant(self) -> str | None:
        return self.damper.plant

    @property
    def n_state(self) -> int:
        """Size of the controller's memory (system layer, then damper layer)."""
        return self.system.n_state + self.damper.n_state

    def parameter_values(self) -> dict[str, float]:
        return {p.name: p.value for p in self.parameters}

    def with_values(self, **values) -> "Controller":
        """The same controller with other parameter values (checked against the bounds)."""
        known = {p.name: p for p in self.parameters}
        unknown = set(values) - set(known)
        if unknown:
            raise ParameterError(f"controller {self.name}: unknown parameter(s) {', '.join(sorted(unknown))}; "
                                 f"it has: {', '.join(known) or 'none'}")
        new = []
        for p in self.parameters:
            if p.name in values:
                v = as_number(values[p.name], f"controller {self.name}: {p.name!r}", unit=p.unit or "1",
                              finite=True)
                if not (p.min <= v <= p.max):
                    raise ParameterError(f"controller {self.name}: {p.name} = {v:g} is outside "
                                         f"[{p.min:g}, {p.max:g}] {p.unit}")
                p = replace(p, value=v)
            new.append(p)
        return replace(self, parameters=tuple(new))

    def on_damper(self, command_min: float, command_max: float) -> "Controller":
        """The controller with the parameters its damper layer declares from
        the damper's command range (in the damper's unit).

        SFM's and HSF's ``v_max`` (the largest command; the law uses the
        range's top without it) becomes a parameter at ``command_max``,
        bounded by ``[command_min, command_max]`` and fixed: the law's
        numbers do not change, and a tuner moves it only when it is named.
        A ``v_max`` given to the layer (``sfm(v_max=...)``) is kept as it
        is, and so is everything for a range that is not finite and
        non-empty (a damper without an identified range).
        """
        lo, hi = float(command_min), float(command_max)
        have = {p.name for p in self.parameters}
        add = [n for n in self.damper.command_parameters if n not in have]
        if not add or not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            return self
        declared = tuple(Parameter(n, hi, "command unit", min=lo, max=hi, fixed=True, description="largest command")
                         for n in add)
        ns = len(self.system.parameters)
        damper = replace(self.damper, parameters=declared + tuple(self.damper.parameters))
        # the layer's own parameters keep their values (with_values may have set them)
        return replace(self, damper=damper, parameters=self.parameters[:ns] + declared + self.parameters[ns:])

    def not_tunable(self, name: str) -> str | None:
        """Why ``name`` is not a parameter a tuner can move, or ``None`` if
        this says nothing about it (an unknown name is the caller's to refuse).

        Examples
        --------
        >>> why = controller("skyhook", "sfm").not_tunable("n")
        >>> why.split(":")[0]
        "n is SFM's number of levels N (here 6), an integer"
        """
        if name in self.damper.integers:
            value, what = self.damper.integers[name]
            big = name.upper()
            return (f"{name} is {what} (here {value}), an integer: gradients cannot tune it; tune it by running "
                    f"tune for each {big} (the layer built with {name}={big})")
        if name in self.damper.command_parameters and name not in {p.name for p in self.parameters}:
            return (f"{name} of {self.damper.name} is declared from the damper's command range when the controller "
                    f"meets a damper: give it a value ({self.damper.name}(v_max=...)) or build the controller with "
                    f"Controller.on_damper(command_min, command_max)")
        return None

    def function(self, ctx: LawContext, extra: tuple[ca.SX, ...] = ()) -> tuple[ca.Function, ca.Function]:
        """The law as CasADi functions.

        Returns
        -------
        step : casadi.Function
            ``(m, s, p, *extra) -> (command, s_next, f_d)``, ``m`` the
            measurements in :attr:`needs` order, ``p`` the parameters.
        init : casadi.Function
            ``(m, p, *extra) -> s0``.

        ``extra`` are symbols the context's ``force_at`` depends on (the
        plant's states and parameters), passed through as inputs.
        """
        names = self.needs
        sym = ca.MX if self.system.symbolic == "MX" else ca.SX
        m = sym.sym("m", len(names))
        md = {n: m[k] for k, n in enumerate(names)}
        p = sym.sym("theta", len(self.parameters))
        pd = {q.name: p[k] for k, q in enumerate(self.parameters)}
        ns = self.system.n_state
        s = sym.sym("s", self.n_state)
        if ns:
            f_d, s_sys = self.system.law(md, pd, ctx, s[:ns])
        else:
            f_d, s_sys = self.system.law(md, pd, ctx), []
        if self.system.dissipative_clip:
            w = ctx.smoothing
            if w is None:
                f_d = ca.if_else(f_d * md["suspension_velocity"] >= 0, f_d, 0)
            else:  # H(F_d v) = (1 + sgn(F_d) sgn(v)) / 2
                f_d = f_d * (1 + _sign(f_d, w) * _sign(md["suspension_velocity"], w, SMOOTHING_DAMPING)) / 2
        u, s_dmp = self.damper.law(f_d, md, s[ns:], pd, ctx)
        parts = ([s_sys] if ns else []) + ([s_dmp] if self.damper.n_state else [])
        s_next = ca.vertcat(*parts) if parts else sym(0, 1)
        step = ca.Function("control_law", [m, s, p, *extra], [u, s_next, f_d],
                           ["m", "s", "p", *[f"extra{k}" for k in range(len(extra))]], ["command", "s_next", "f_d"])
        parts0 = ([self.system.init(md, pd, ctx)] if ns else []) + \
            ([self.damper.init(md, pd, ctx)] if self.damper.n_state else [])
        s0 = ca.vertcat(*parts0) if parts0 else sym(0, 1)
        init = ca.Function("control_init", [m, p, *extra], [s0])
        return step, init


def _needs_of(layer_needs, clip: bool) -> tuple[str, ...]:
    return tuple(layer_needs) + (("suspension_velocity",) if clip and "suspension_velocity" not in layer_needs
                                 else ())


def controller(system: SystemLaw | str, damper: DamperLaw | str | None = None, **values) -> Controller:
    """Compose a system controller and a damper controller.

    Parameters
    ----------
    system : SystemLaw or str
        For example ``skyhook()`` or ``'modified-skyhook'``; or both layers
        in one name as ``compare`` writes them, ``'skyhook+sfm'`` (then no
        ``damper``).
    damper : DamperLaw or str
        For example ``sfm()`` or ``'hsf'``.
    **values : float
        Parameter values of either layer (``c_sky=4000``...).

    Examples
    --------
    >>> c = controller("modified-skyhook", "sfm", c_sky=5000.0)
    >>> c.name
    'modified-skyhook+sfm'
    >>> controller("skyhook+hsf").name
    'skyhook+hsf'
    """
    if damper is None:
        if not (isinstance(system, str) and system.count("+") == 1):
            raise BadInput(f"controller: give a damper controller, or one name SYSTEM+DAMPER such as "
                           f"'skyhook+sfm', got {system!r}")
        system, damper = system.split("+")
    if isinstance(system, str):
        system = _by_name(system, SYSTEM_LAWS, "system controller")
    if isinstance(damper, str):
        damper = _by_name(damper, DAMPER_LAWS, "damper controller")
    if not isinstance(system, SystemLaw):
        raise BadType(f"system must be a SystemLaw or one of {', '.join(SYSTEM_LAWS)}, got {system!r}")
    if not isinstance(damper, DamperLaw):
        raise BadType(f"damper must be a DamperLaw or one of {', '.join(DAMPER_LAWS)}, got {damper!r}")
    if system.dissipative_clip:
        system = replace(system, needs=_needs_of(system.needs, True))
    names = [p.name for p in system.parameters] + [p.name for p in damper.parameters]
    if len(set(names)) != len(names):
        raise ParameterError(f"{system.name}+{damper.name}: the layers share parameter names {names}")
    c = Controller(system, damper, tuple(system.parameters) + tuple(damper.parameters))
    return c.with_values(**values) if values else c


def _by_name(name, table, what):
    if name not in table:
        raise BadInput(f"unknown {what} {name!r}; choose one of {', '.join(table)}")
    return table[name]()


def _param(name, value, unit, lo=0.0, hi=math.inf, description=""):
    return Parameter(name, float(value), unit, min=lo, max=hi, description=description)


#: Damping [N s/m] that turns a smoothing force width into the velocity
#: width of the dissipative clip: 100 N smooths velocities over 1 cm/s.
SMOOTHING_DAMPING = 1.0e4

#: Time [s] that turns a smoothing force width into the width of a force's
#: rate (SFM's ``F F' <= 0``): 100 N smooths rates over 10 kN/s, about the
#: force change of 10 ms on ISO C.
SMOOTHING_TIME = 1.0e-2

#: Ranges a tuner searches by default, where a parameter's own bounds are
#: unbounded (``c_sky`` >= 0): wide enough for any passenger or heavy car
#: (skyhook optima lie at a few kN s/m), narrow enough to keep a run stable.
TUNING_RANGES: dict[str, tuple[float, float]] = {
    "c_sky": (0.0, 3.0e4), "c_gnd": (0.0, 3.0e4), "c_hyb": (0.0, 3.0e4), "alpha": (0.0, 1.0),
    "k": (0.0, 5.0),
}


def _sign(x, width, scale=1.0):
    """``sgn(x)``, or its smooth form ``tanh(x scale / width)`` when a width is given."""
    return ca.sign(x) if width is None else ca.tanh(x * scale / width)


# -- system controllers ---------------------------------------------------------

def skyhook(c_sky: float = 5000.0) -> SystemLaw:
    """Skyhook (Karnopp 1974, thesis eq. 3.41): ``F_d = c_sky z_b'`` [N].

    A damper from the body to a fixed point in the sky: the body feels
    ``-c_sky z_b'``. ``c_sky`` [N s/m]; 5000 is the thesis's value.
    """
    return SystemLaw("skyhook", (_param("c_sky", c_sky, "N s/m", description="skyhook damping"),),
                     ("body_velocity",), lambda m, p, ctx: p["c_sky"] * m["body_velocity"],
                     description="F_d = c_sky z_b'")


def groundhook(c_gnd: float = 5000.0) -> SystemLaw:
    """Groundhook: a damper from the wheel to the ground, ``F_d = -c_gnd z_w'`` [N].

    The wheel feels ``-c_gnd z_w'`` (it feels ``+F``). ``c_gnd`` [N s/m].
    """
    return SystemLaw("groundhook", (_param("c_gnd", c_gnd, "N s/m", description="groundhook damping"),),
                     ("wheel_velocity",), lambda m, p, ctx: -p["c_gnd"] * m["wheel_velocity"],
                     description="F_d = -c_gnd z_w'")


def hybrid(c_hyb: float = 5000.0, alpha: float = 0.5) -> SystemLaw:
    """Hybrid skyhook-groundhook: ``F_d = c_hyb (alpha z_b' - (1 - alpha) z_w')`` [N].

    ``alpha`` = 1 is skyhook, 0 groundhook (Ahmadian's hybrid control).
    """
    return SystemLaw("hybrid", (_param("c_hyb", c_hyb, "N s/m", description="hybrid damping"),
                                _param("alpha", alpha, "", 0.0, 1.0, "skyhook share")),
                     ("body_velocity", "wheel_velocity"),
                     lambda m, p, ctx: p["c_hyb"] * (p["alpha"] * m["body_velocity"]
                                                     - (1 - p["alpha"]) * m["wheel_velocity"]),
                     description="F_d = c (alpha z_b' - (1 - alpha) z_w')")


def modified_skyhook(c_sky: float = 5000.0, alpha: float = 0.5) -> SystemLaw:
    """Modified skyhook (thesis eq. 3.42, corrected; Bessinger et al.).

    ``F_d = c_sky (alpha z_b' + (1 - alpha) (z_b' - z_w'))`` [N]: a blend of
    skyhook and passive damping. The printed eq. 3.42 is garbled (see the
    project's thesis notes); this is the blend it describes. ``alpha`` = 0.5
    and ``c_sky`` = 5000 N s/m are the thesis's values.
    """
    return SystemLaw("modified-skyhook", (_param("c_sky", c_sky, "N s/m", description="skyhook damping"),
                                          _param("alpha", alpha, "", 0.0, 1.0, "skyhook share")),
                     ("body_velocity", "wheel_velocity"),
                     lambda m, p, ctx: p["c_sky"] * (p["alpha"] * m["body_velocity"] + (1 - p["alpha"])
                                                     * (m["body_velocity"] - m["wheel_velocity"])),
                     description="F_d = c_sky (alpha z_b' + (1 - alpha)(z_b' - z_w'))")


def lqr_law(gain, *, name: str = "lqr", clip: bool = False) -> SystemLaw:
    """A state-feedback law ``F_d = -K q`` [N] on the deviations from rest.

    ``q = (suspension_deflection, body_velocity, tyre_deflection,
    wheel_velocity)``, each minus its value at the run's starting
    equilibrium. The tyre deflection is not measured in a car: the law
    reads it from the model (an idealised reference, not a realisable
    controller). ``gain``: the 4 gains [N/m, N s/m, N/m, N s/m], for
    example ``mrsuspension.control.linear.lqr(car).K``.

    With ``clip`` the force is clipped to the dissipative set before the
    damper layer (the clipped-optimal semi-active use).
    """
    import numpy as np
    k = np.asarray(gain, dtype=float).ravel()
    if k.size != 4 or not np.all(np.isfinite(k)):
        raise BadInput(f"gain must be 4 finite numbers (N/m, N s/m, N/m, N s/m), got {gain!r}")
    order = ("suspension_deflection", "body_velocity", "tyre_deflection", "wheel_velocity")
    units = ("N/m", "N s/m", "N/m", "N s/m")
    params = tuple(Parameter(f"k_{n}", float(v), u, min=-math.inf, max=math.inf, fixed=True,
                             description=f"LQR gain on {n}") for n, v, u in zip(order, k, units))

    def law(m, p, ctx):
        return -sum(p[f"k_{n}"] * (m[n] - ctx.rest.get(n, 0.0)) for n in order)
    return SystemLaw(name, params, order, law, dissipative_clip=clip, description="F_d = -K q")


def no_force() -> SystemLaw:
    """No system controller: ``F_d = 0`` (for a damper held at a constant command)."""
    return SystemLaw("none", (), (), lambda m, p, ctx: ca.SX(0.0), description="F_d = 0")


# -- damper controllers ---------------------------------------------------------

def _v_max_param(v_max):
    """``v_max`` as a parameter when given; else none, and the damper's
    identified maximum is used (known when the loop is built)."""
    if v_max is None:
        return ()
    return (_param("v_max", v_max, "command unit", 0.0, math.inf, "largest command"),)


def _top(p, ctx):
    return p["v_max"] if "v_max" in p else ctx.command_max


def hsf(v_max: float | None = None) -> DamperLaw:
    """Heaviside step function control (thesis eq. 3.38), on-off.

    ``v = V_max H((F_d - F) F)``: full command while the damper's measured
    force ``F`` has the sign of ``F_d`` and is smaller, else the lowest
    (``H(0) = 0``). ``v_max`` defaults to the damper's identified maximum;
    it is HSF's one continuous setting (the switch is at zero, with no
    threshold), declared as a parameter bounded by the damper's command
    range when the controller meets a damper (:meth:`Controller.on_damper`).
    """
    def law(f_d, m, s, p, ctx):
        f = m["damper_force"]
        if ctx.smoothing is not None:  # H(a b) = (1 + sgn(a) sgn(b)) / 2, each sign smoothed
            on = (1 + _sign(f_d - f, ctx.smoothing) * _sign(f, ctx.smoothing)) / 2
            return ctx.command_min + (_top(p, ctx) - ctx.command_min) * on, ca.SX(0, 1)
        return ca.if_else((f_d - f) * f > 0, _top(p, ctx), ctx.command_min), ca.SX(0, 1)
    return DamperLaw("hsf", _v_max_param(v_max), ("damper_force",), 0, law,
                     description="v = V_max H((F_d - F) F)", command_parameters=("v_max",))


def sfm(v_max: float | None = None, k: float = 1.0, n: int = 6) -> DamperLaw:
    """Signum function method (thesis eq. 3.39-3.40), with ``N`` levels.

    ``v1 = V_max / (2N) sum_{j<N} (sgn([F_d - (1 + K j) F] F) + 1)`` steps
    the command up one level of ``V_max / N`` for each ``j`` with
    ``F_d / F > 1 + K j`` (same signs), and ``v = v1 v2`` with
    ``v2 = 1 - [v1 = V_max] AND [F F' <= 0]`` (eq. 3.39b read as logic: its
    bracketed factors are 0, 1/2 or 1 and the AND is of their being
    nonzero): at full command, the command drops to zero while the force's
    magnitude is not growing. ``F'`` is the rate of the sampled force,
    ``(F_k - F_{k-1}) / T``.

    Parameters
    ----------
    v_max : float, optional
        Largest command (the damper's unit); default its identified maximum,
        declared as a parameter bounded by the damper's command range when
        the controller meets a damper (:meth:`Controller.on_damper`; the
        controllers by name do), so that a tuner can move it.
    k : float
        Step of the force ratio between levels (``K``, dimensionless).
    n : int
        Number of levels ``N``: an integer fixed when the law is built, not
        a parameter (no gradient moves it; tune once for each ``N``).

    See Also
    --------
    sfm_thesis : the thesis's setting, ``V_max = 12 V, K = 1, N = 6``.
    """
    n = int(n)
    if n < 1:
        raise BadInput(f"n must be an integer >= 1, got {n}")
    params = _v_max_param(v_max) + (_param("k", k, "", 0.0, math.inf, "force-ratio step K"),)

    def law(f_d, m, s, p, ctx):
        f = m["damper_force"]
        top = _top(p, ctx)
        w = ctx.smoothing
        if w is not None:
            # sgn(a b) = sgn(a) sgn(b), each smoothed; "v1 = V_max" is all N
            # levels on, the product of their (1 + sgn) / 2
            terms = [_sign(f_d - (1 + p["k"] * j) * f, w) * _sign(f, w) for j in range(n)]
            v1 = top * sum(t + 1 for t in terms) / (2 * n)
            at_top = 1
            for t in terms:
                at_top = at_top * (t + 1) / 2
            falling = (1 - _sign(f, w) * _sign((f - s[0]) / ctx.period, w, SMOOTHING_TIME)) / 2
            return v1 * (1 - at_top * falling), f
        total = sum(ca.sign((f_d - (1 + p["k"] * j) * f) * f) + 1 for j in range(n))  # 0 .. 2N
        v1 = top * total / (2 * n)
        rate = (f - s[0]) / ctx.period
        at_top = total >= 2 * n - 0.5  # v1 = V_max, compared on the integer count
        v = ca.if_else(ca.logic_and(at_top, f * rate <= 0), 0, v1)
        return v, f
    return DamperLaw("sfm", params, ("damper_force",), 1, law, init=lambda m, p, ctx: m["damper_force"],
                     description=f"signum function method, N = {n}", command_parameters=("v_max",),
                     integers={"n": (n, "SFM's number of levels N")})


def sfm_thesis() -> DamperLaw:
    """SFM with the thesis's setting (its Table 4-2): ``V_max = 12 V, K = 1, N = 6``.

    12 V is far outside the 0-2.25 V that Spencer's model was identified
    for: the model's linear command dependence is then an extrapolation, and
    a run flags every sample above 2.25 V in ``command_range_violations``.
    """
    return replace(sfm(12.0, 1.0, 6), name="sfm-thesis")


def inverse() -> DamperLaw:
    """Continuous inverse-model control: the command whose model force is ``F_d``.

    At each sample the damper model's force is evaluated at the present
    state for the lowest and the highest command (a command filter, like
    Spencer's, set to that command), and the command is interpolated
    linearly between them to give ``F_d``, clipped to the range. For
    models linear in the command, as Spencer's is, that is the exact
    inverse of the force for the present velocity and hysteretic state. The
    controller reads the model's internal states (an idealised observer).
    """
    def law(f_d, m, s, p, ctx):
        if ctx.force_at is None:
            raise BadInput("the inverse controller needs a damper model to invert")
        lo, hi = ctx.command_min, ctx.command_max
        f_lo, f_hi = ctx.force_at(lo), ctx.force_at(hi)
        span = f_hi - f_lo
        share = ca.if_else(ca.fabs(span) > 1e-9, (f_d - f_lo) / span, 0)
        return lo + ca.fmin(ca.fmax(share, 0), 1) * (hi - lo), ca.SX(0, 1)
    return DamperLaw("inverse", (), (), 0, law, description="inverse of the damper model's force")


def direct(plant: str = "ideal-semi-active") -> DamperLaw:
    """The command is the desired force, for an ideal device.

    ``plant``: ``'ideal-semi-active'`` (the semi-active bound: the device
    delivers ``F_d`` where it dissipates and no force elsewhere; catalogue
    name of the layer ``ideal``) or ``'ideal-active'`` (``active``).
    """
    if plant not in ("ideal-semi-active", "ideal-active"):
        raise BadInput(f"plant must be 'ideal-semi-active' or 'ideal-active', got {plant!r}")
    name = "ideal" if plant == "ideal-semi-active" else "active"
    return DamperLaw(name, (), (), 0, lambda f_d, m, s, p, ctx: (f_d, ca.SX(0, 1)), plant=plant,
                     description=f"command = F_d on the {plant} device")


def constant(command: float = 0.0) -> DamperLaw:
    """A constant command [the damper's unit], whatever ``F_d``: open loop."""
    value = as_number(command, "command", unit="V or A", finite=True)
    return DamperLaw("constant", (Parameter("command", float(value), "command unit", min=-math.inf, max=math.inf,
                                            fixed=True, description="the held command"),), (), 0,
                     lambda f_d, m, s, p, ctx: (p["command"], ca.SX(0, 1)), description="v = constant")


#: System controllers by name (factories with the thesis's defaults).
SYSTEM_LAWS: dict[str, Callable[[], SystemLaw]] = {
    "skyhook": skyhook,
    "groundhook": groundhook,
    "hybrid": hybrid,
    "modified-skyhook": modified_skyhook,
}

#: Damper controllers by name.
DAMPER_LAWS: dict[str, Callable[[], DamperLaw]] = {
    "hsf": hsf,
    "sfm": sfm,
    "sfm-thesis": sfm_thesis,
    "inverse": inverse,
    "ideal": direct,
    "active": lambda: direct("ideal-active"),
}
