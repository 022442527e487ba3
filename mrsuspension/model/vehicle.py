"""The quarter car and its composition with a damper into one DAE.

Equations (thesis eq. 3.1 and 3.2, with ``F`` the damper component's force)::

    M_b z_b'' = -K_b (z_b - z_w) - F_MR
    M_w z_w'' =  K_b (z_b - z_w) + F_MR - K_w (z_w - z_r) - C_w (z_w' - z_r')
    F_MR      =  F + C_b (z_b' - z_w')     (eq. 3.2c, parallel passive damping)
    F_MR      =  F                         (the damper replaces C_b)

Sign conventions, once for the whole library:

* displacements ``z_b``, ``z_w``, ``z_r`` are upward, measured from the
  static equilibrium of the springs under gravity (gravity does not appear);
* suspension deflection is ``z_b - z_w`` (positive in extension);
* the damper force ``F_MR`` is positive when it resists extension: the body
  feels ``-F_MR``, the wheel ``+F_MR``;
* the tyre force ``tyre_force = K_w (z_r - z_w) + C_w (z_r' - z_w')`` is the
  dynamic tyre load, positive when the tyre is compressed beyond its static
  load ``(M_b + M_w) g``.

The road is an *input* of the model (``road_displacement`` and
``road_velocity``), so a linearisation has a disturbance input and a
controller can take a road preview; :meth:`QuarterCarModel.on_road` closes
the inputs with a road profile of time for simulation.

The thesis's tyre is linear: it pulls the wheel down once the dynamic load
exceeds the static one in unloading (the wheel should leave the road). The
``unilateral`` tyre option cannot pull (see :class:`QuarterCar`).

Whether a controllable damper *adds to* the car's passive damping ``C_b``
or *replaces* it is the car's :attr:`QuarterCar.parallel_damping`: the
thesis's car keeps ``C_b`` beside its MR damper (eq. 3.2c), a production
semi-active car has one damper per corner, which replaces it. When the
damper is the ``passive`` model it *is* the suspension damping (eq. 3.1), so
no second ``C_b`` is put in parallel unless asked for.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .dae import DAE, Variable
from ..dampers.base import Damper
from ..checks import BadType, is_number
from .parameters import Parameter, ParameterError, Parameters, ParameterSpec, as_number

__all__ = ["QuarterCar", "QuarterCarModel", "RunParameters", "GRAVITY", "static_tyre_load", "TYRES", "SIGNALS", "ALGEBRAIC_SIGNALS",
           "OUTPUT_SIGNALS", "ROAD_SIGNALS"]

GRAVITY = 9.80665  # m/s^2, standard gravity (static tyre load)

#: Tyre models: the thesis's linear spring and damper, or one that cannot pull.
TYRES = ("linear", "unilateral")
#: Largest solver step with the unilateral tyre [s] (see :class:`QuarterCar`).
LANDING_STEP = 1e-3

VEHICLE_SPECS = (
    ParameterSpec("m_b", "kg", "sprung (body) mass", min=1e-9),
    ParameterSpec("m_w", "kg", "unsprung (wheel) mass", min=1e-9),
    ParameterSpec("k_b", "N/m", "suspension spring stiffness"),
    ParameterSpec("k_w", "N/m", "tyre stiffness", min=1e-9),
    ParameterSpec("c_b", "N s/m", "passive suspension damping"),
    ParameterSpec("c_w", "N s/m", "tyre damping"),
)

VEHICLE_STATES = (
    Variable("z_b", "m", "body displacement"),
    Variable("v_b", "m/s", "body velocity"),
    Variable("z_w", "m", "wheel displacement"),
    Variable("v_w", "m/s", "wheel velocity"),
)

#: Signals the composed DAE carries as algebraic variables, so IDAS returns them.
ALGEBRAIC_SIGNALS = (
    Variable("damper_force", "N", "total suspension damping force F_MR (damper + parallel C_b)"),
    Variable("body_acceleration", "m/s^2", "body acceleration z_b''"),
    Variable("suspension_deflection", "m", "suspension deflection z_b - z_w"),
    Variable("tyre_force", "N", "dynamic tyre load, positive in compression"),
)
#: Further signals, explicit outputs of the DAE evaluated after integration
#: (each extra solver unknown costs IDAS time at every Newton iteration).
OUTPUT_SIGNALS = (
    Variable("mr_force", "N", "force of the damper component alone"),
    Variable("wheel_acceleration", "m/s^2", "wheel acceleration z_w''"),
    Variable("suspension_velocity", "m/s", "suspension velocity z_b' - z_w'"),
)
#: The road inputs; a model closed with a road reports them as outputs.
ROAD_SIGNALS = (
    Variable("road_displacement", "m", "road profile z_r"),
    Variable("road_velocity", "m/s", "road profile rate z_r'"),
)
#: Every named signal of a quarter-car result.
SIGNALS = ALGEBRAIC_SIGNALS + OUTPUT_SIGNALS + ROAD_SIGNALS


def static_tyre_load(values) -> float:
    """Static tyre load ``(m_b + m_w) g`` [N] of the masses in ``values``
    (a mapping with ``m_b`` and ``m_w`` [kg]: a car's parameters with any
    overrides a run used; numbers or CasADi expressions)."""
    return (values["m_b"] + values["m_w"]) * GRAVITY


@dataclass(frozen=True)
class QuarterCar:
    """Quarter-car vehicle parameters.

    Parameters
    ----------
    parameters : Parameters
        ``m_b`` [kg], ``m_w`` [kg], ``k_b`` [N/m], ``k_w`` [N/m],
        ``c_b`` [N s/m], ``c_w`` [N s/m].
    name : str
        Preset name.
    source : str
        Citation of the values.
    tyre : {'linear', 'unilateral'}
        ``'linear'`` (default, thesis eq. 3.1/3.2): the tyre force
        ``K_w (z_r - z_w) + C_w (z_r' - z_w')`` acts in both directions, so
        past lift-off it pulls the wheel down. ``'unilateral'``: the total
        tyre load ``(M_b + M_w) g + K_w (z_r - z_w) + C_w (z_r' - z_w')``
        cannot be negative; it is passed through the smooth ramp
        ``s log(1 + exp(L / s))`` with the force scale ``s =
        tyre_smoothing``, which differs from ``max(L, 0)`` by at most
        ``s ln 2`` at lift-off and by less than ``s exp(-L / s)`` elsewhere
        (nothing at the static load).
    tyre_smoothing : float
        Force scale ``s`` of the unilateral tyre [N] (default 10 N, 0.25 %
        of the thesis car's static load).
    parallel_damping : bool
        ``True`` (default, thesis eq. 3.2c): a controllable damper (an MR
        damper, an ideal device) acts in parallel with the car's ``c_b``,
        so it can only add damping to the passive car. ``False``: it
        replaces ``c_b``, as in a production semi-active car; ``c_b`` is
        then the damping of the passive car it is compared with. The
        ``passive`` damper model is ``c_b`` itself either way.

    Notes
    -----
    With the unilateral tyre the solver's step is bounded at
    :data:`LANDING_STEP` (1 ms): a landing switches the tyre on within tens
    of microseconds, and an adaptive error estimate can step over it
    (measured: 0.06 m/s wrong wheel velocity at any tolerance, 3e-5 m/s with
    the bound, for 5 % more steps).
    """

    parameters: Parameters
    name: str = "quarter-car"
    source: str = ""
    tyre: str = "linear"
    tyre_smoothing: float = 10.0
    parallel_damping: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.parallel_damping, (bool, np.bool_)):
            raise ParameterError(f"vehicle {self.name}: parallel_damping must be true (the damper adds to c_b) "
                                 f"or false (it replaces c_b), got {self.parallel_damping!r}")
        if self.tyre not in TYRES:
            raise ParameterError(f"vehicle {self.name}: tyre must be one of {', '.join(TYRES)}, got {self.tyre!r}")
        s = self.tyre_smoothing
        if not is_number(s) or not math.isfinite(s) or s <= 0:
            raise ParameterError(f"vehicle {self.name}: tyre_smoothing must be a positive force in N, got {s!r}")

    @classmethod
    def from_values(cls, name: str = "quarter-car", source: str = "", tyre: str = "linear",
                    parallel_damping: bool = True, **values: float) -> "QuarterCar":
        """Build from SI values, checked against the physical bounds."""
        return cls(Parameters.from_specs(VEHICLE_SPECS, values, where=f"vehicle {name}"), name, source, tyre,
                   parallel_damping=parallel_damping)

    def __getattr__(self, item):
        # car.m_b etc.: read access to the numeric values.
        params = object.__getattribute__(self, "parameters")
        if item in params:
            return params[item].value
        raise AttributeError(item)

    @property
    def max_step(self) -> float | None:
        """Largest solver step this car needs [s], or ``None``."""
        return LANDING_STEP if self.tyre == "unilateral" else None

    def static_tyre_load(self) -> float:
        """Static tyre load ``(m_b + m_w) g`` [N]."""
        return static_tyre_load({"m_b": self.m_b, "m_w": self.m_w})

    def natural_frequencies(self) -> tuple[float, float]:
        """Undamped body and wheel-hop frequencies of the linear car [Hz]."""
        m = np.diag([self.m_b, self.m_w])
        k = np.array([[self.k_b, -self.k_b], [-self.k_b, self.k_b + self.k_w]])
        w2 = np.sort(np.linalg.eigvals(np.linalg.solve(m, k)).real)
        return tuple(float(math.sqrt(x) / (2 * math.pi)) for x in w2)


def _ramp(load, scale):
    """Smooth ``max(load, 0)``: ``s log(1 + exp(L / s))``, written so that
    neither branch overflows."""
    return ca.fmax(load, 0) + scale * ca.log1p(ca.exp(-ca.fabs(load) / scale))


def check_car_and_damper(car, damper) -> None:
    """Refuse anything but a :class:`QuarterCar` and a
    :class:`~mrsuspension.dampers.base.Damper` (BadType, a TypeError),
    naming the loaders that make them: every consumer of a car and a damper
    checks them this one way."""
    if not isinstance(car, QuarterCar):
        raise BadType(f"car must be a QuarterCar (for example mrsuspension.load_vehicle('passenger-car')), "
                      f"got {type(car).__name__}")
    if not isinstance(damper, Damper):
        raise BadType(f"damper must be a Damper (for example mrsuspension.load_damper('spencer1997')), "
                      f"got {type(damper).__name__}")


class RunParameters(Mapping):
    """The parameter values of one run of a :class:`QuarterCarModel`, as
    ``{name: value}`` [SI] in the DAE's order: the car's and the damper's,
    with the run's overrides, checked once.

    Made by :meth:`QuarterCarModel.resolve_parameters`; the equilibrium, the
    jump at a road step, the kernels' parameter vector and the metrics of a
    run read this one value instead of each reading the overrides again.

    Attributes
    ----------
    overrides : dict
        ``{name: float}``: the overrides as given, in SI.
    """

    def __init__(self, model: "QuarterCarModel", overrides: dict[str, float]):
        self.model = model
        self.overrides = dict(overrides)
        self._values = {**model.dae.parameter_values, **self.overrides}

    @property
    def vector(self) -> np.ndarray:
        """The values in DAE order (a fresh float array: a caller may keep it)."""
        return np.array(list(self._values.values()), dtype=float)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        body = ", ".join(f"{k}={v:g}" for k, v in self.overrides.items())
        return f"RunParameters({body})"


class QuarterCarModel:
    """A quarter car with a damper: one symbolic DAE.

    Parameters
    ----------
    car : QuarterCar
        Vehicle parameters.
    damper : Damper
        Any catalogue damper.
    road : Road, optional
        The road this model is usually run on (what :func:`simulate` uses
        when given no other). The model's DAE does not depend on it: the
        road is an input.
    parallel_damping : bool, optional
        Put the car's ``c_b`` in parallel with the damper (eq. 3.2c). Default:
        the car's :attr:`QuarterCar.parallel_damping`, except for the
        ``passive`` damper, which is the ``c_b`` itself.

    Attributes
    ----------
    dae : DAE
        States ``z_b, v_b, z_w, v_w`` and the damper's own; algebraic
        variables the damper's own and :data:`ALGEBRAIC_SIGNALS`; outputs
        :data:`OUTPUT_SIGNALS`; parameters the car's and the damper's;
        inputs ``command`` (the damper's unit), ``road_displacement`` [m]
        and ``road_velocity`` [m/s].
    """

    def __init__(self, car: QuarterCar, damper: Damper, road=None, *, parallel_damping: bool | None = None):
        check_car_and_damper(car, damper)
        self.car, self.damper, self.road = car, damper, road
        self.parallel_damping = ((damper.model != "passive" and car.parallel_damping) if parallel_damping is None
                                 else bool(parallel_damping))
        clash = set(car.parameters) & set(damper.parameters)
        if clash:
            raise ValueError(f"vehicle and damper parameter names clash: {', '.join(sorted(clash))}")
        self.dae = self._build()
        self._closed: list = []

    # -- construction ----------------------------------------------------------
    def _build(self) -> DAE:
        car, dmp = self.car, self.damper
        d = dmp.dae()
        command, stroke_x, stroke_v = ca.vertsplit(d.u)
        xv = ca.SX.sym("xv", 4)
        pv = ca.SX.sym("pv", len(car.parameters))
        zr, zr_dot = ca.SX.sym("road_displacement"), ca.SX.sym("road_velocity")
        P = dict(zip(car.parameters, ca.vertsplit(pv)))
        zb, vb, zw, vw = ca.vertsplit(xv)
        deflection, rate = zb - zw, vb - vw

        def on_car(e):  # the damper's stroke is the suspension's deflection
            return ca.substitute(e, ca.vertcat(stroke_x, stroke_v), ca.vertcat(deflection, rate))

        f = on_car(d.output[0])
        f_mr = f + (P["c_b"] * rate if self.parallel_damping else 0)
        tyre = P["k_w"] * (zr - zw) + P["c_w"] * (zr_dot - vw)
        if car.tyre == "unilateral":
            static = static_tyre_load(P)
            tyre = _ramp(static + tyre, car.tyre_smoothing) - static
        body_acc = (-P["k_b"] * deflection - f_mr) / P["m_b"]
        wheel_acc = (P["k_b"] * deflection + f_mr + tyre) / P["m_w"]
        signals = {"damper_force": f_mr, "body_acceleration": body_acc, "suspension_deflection": deflection,
                   "tyre_force": tyre, "mr_force": f, "wheel_acceleration": wheel_acc, "suspension_velocity": rate}
        named = ALGEBRAIC_SIGNALS + OUTPUT_SIGNALS
        dae = DAE(
            t=d.t, x=ca.vertcat(xv, d.x), z=d.z, p=ca.vertcat(pv, d.p), u=ca.vertcat(command, zr, zr_dot),
            ode=ca.vertcat(vb, body_acc, vw, wheel_acc, on_car(d.ode)), alg=on_car(d.alg),
            states=VEHICLE_STATES + d.states, algebraic=d.algebraic,
            parameters=tuple(car.parameters.values()) + d.parameters,
            inputs=(d.inputs[0],) + ROAD_SIGNALS,
            outputs=named, output=ca.vertcat(*[signals[v.name] for v in named]),
        )
        return dae.promote([v.name for v in ALGEBRAIC_SIGNALS])

    def on_road(self, road) -> DAE:
        """The DAE closed with a road profile: input ``command`` only.

        The road's pieces are selected by the parameter ``road_piece`` (the
        simulator integrates each piece between breakpoints separately);
        ``road_displacement`` and ``road_velocity`` become outputs. Kept for
        the last two roads (a long run on a sampled road goes page by page).
        """
        for known, closed in self._closed:
            if known is road:
                return closed
        piece = ca.SX.sym("road_piece")
        zr, zr_dot = road.symbolic(self.dae.t, piece)
        extra = [(piece, Parameter("road_piece", 0.0, "", min=0.0, fixed=True,
                                   description="index of the road piece (between breakpoints) being integrated"))]
        closed = self.dae.close({"road_displacement": zr, "road_velocity": zr_dot}, extra)
        self._closed = [(road, closed)] + self._closed[:1]
        return closed

    def resolve_parameters(self, overrides: Mapping | RunParameters | None = None) -> RunParameters:
        """The parameter values of a run with ``overrides``, checked once.

        Parameters
        ----------
        overrides : dict, optional
            ``{name: value}`` of car and damper parameters [SI]; a
            :class:`RunParameters` of this model is returned as it is.

        Returns
        -------
        RunParameters
            Every parameter value, overrides included, and the vector in
            DAE order: what the equilibrium, :meth:`jump`, the kernels and
            the metrics of the run read.

        Raises
        ------
        ParameterError
            An unknown name, a non-number or a non-physical value (outside
            the parameter's bounds, or against the damper's own relations).
        """
        if isinstance(overrides, RunParameters):
            if overrides.model is self:
                return overrides
            overrides = overrides.overrides  # another model's: checked on this one
        if not overrides:
            return RunParameters(self, {})
        if not isinstance(overrides, Mapping):
            raise ParameterError(f"parameters must be a dict {{name: value in SI}}, got {type(overrides).__name__}")
        car_keys = {k: v for k, v in overrides.items() if k in self.car.parameters}
        dmp_keys = {k: v for k, v in overrides.items() if k in self.damper.parameters}
        unknown = set(overrides) - set(car_keys) - set(dmp_keys)
        if unknown:
            raise ParameterError(f"parameters: unknown name(s) {', '.join(sorted(map(str, unknown)))}; this model "
                                 f"has: {', '.join([*self.car.parameters, *self.damper.parameters])}")
        for group, values in ((self.car.parameters, car_keys), (self.damper.parameters, dmp_keys)):
            for k, v in values.items():
                values[k] = as_number(v, f"parameters: {k!r}", unit=group[k].unit or "1")
        self.car.parameters.with_values(**car_keys)
        if dmp_keys:
            self.damper.with_values(**dmp_keys)  # bounds, and the damper's own relations (validate)
        checked = {**car_keys, **dmp_keys}
        return RunParameters(self, {k: checked[k] for k in overrides})

    def check_parameters(self, overrides: Mapping | None) -> RunParameters:
        """Check parameter overrides by name and physical bounds: what
        :meth:`resolve_parameters` does, whose result it returns.

        Raises
        ------
        ParameterError
            An unknown name, a non-number or a non-physical value.
        """
        return self.resolve_parameters(overrides)

    # -- equilibrium -----------------------------------------------------------
    def _rest_solver(self):
        """Newton solve of the static balance, built once per model."""
        cached = self.__dict__.get("_rest")
        if cached is not None:
            return cached
        dae, dmp = self.dae, self.damper
        q = ca.SX.sym("q", 2)  # z_b, z_w
        command, height = ca.SX.sym("command"), ca.SX.sym("height")
        rest = dmp.rest_state(q[0] - q[1], command)
        missing = set(dmp.state_names) - set(rest)
        if missing:
            raise ValueError(f"{type(dmp).__name__}.rest_state lacks {', '.join(sorted(missing))}")
        x = ca.vertcat(q[0], 0, q[1], 0, *[ca.SX(rest[n]) for n in dmp.state_names])
        nw = len(dmp.algebraic)
        w = ca.SX.sym("w", nw)
        signals = dae.z.numel() - nw
        # the signal unknowns at rest are explicit: z - (z - alg) with z the signals
        z_sig = ca.substitute(dae.z[nw:] - dae.alg[nw:], dae.z[:nw], w) if signals else ca.SX(0, 1)
        u = ca.vertcat(command, height, 0)
        args = [dae.t, dae.x, dae.z, dae.p, dae.u]
        vals = [0, x, ca.vertcat(w, ca.SX.zeros(signals)), dae.p, u]
        resid = ca.substitute(ca.vertcat(dae.ode[1], dae.ode[3], dae.alg[:nw]), ca.vertcat(*args), ca.vertcat(*vals))
        z_all = ca.substitute(ca.vertcat(w, z_sig), ca.vertcat(*args), ca.vertcat(*vals))
        y = ca.substitute(dae.output, ca.vertcat(*args), ca.vertcat(dae.t, x, z_all, dae.p, u))
        unknowns = ca.vertcat(q, w)
        g = ca.Function("g", [unknowns, ca.vertcat(dae.p, command, height)], [resid])
        solver = ca.rootfinder("equilibrium", "newton", g, {"abstol": 1e-12, "max_iter": 100,
                                                            "error_on_fail": False})
        at_rest = ca.Function("at_rest", [unknowns, dae.p, command, height], [x, z_all, y])
        self.__dict__["_rest"] = (solver, at_rest)
        return solver, at_rest

    def equilibrium(self, command: float = 0.0, t0: float = 0.0,
                    parameters: Mapping | RunParameters | None = None, *,
                    road_height: float | None = None) -> dict:
        """Static equilibrium: states and algebraic variables.

        The car is at rest (velocities zero) on a road at height
        ``road_height`` [m] with ``z_r' = 0``, and the damper in its rest
        state (:meth:`Damper.rest_state`) at the given constant command.
        Without ``road_height`` the height is that of :attr:`road` just
        before ``t0`` [s] (a step at ``t0`` has not happened yet), or 0.
        Positions solve ``z_b'' = z_w'' = 0``; a damper with a static force
        (Spencer's accumulator ``k1 (x - x0)``, a Bingham offset ``f0``)
        shifts them.

        Parameters
        ----------
        command : float
            The constant command (the damper's unit).
        t0 : float
            Start time [s] (the road's height just before it).
        parameters : dict or RunParameters, optional
            Overrides of car and damper parameters [SI], or the values a run
            resolved once (:meth:`resolve_parameters`).
        road_height : float, optional
            Road height [m].

        Returns
        -------
        dict
            ``{'x': ndarray, 'z': ndarray}`` in DAE order, and ``'states'``,
            ``'signals'`` as ``{name: float}`` (every algebraic variable,
            output and the road).

        Raises
        ------
        ParameterError
            Bad overrides (see :meth:`resolve_parameters`).
        RuntimeError
            If the Newton solve does not converge.
        """
        if road_height is None:
            road_height = 0.0 if self.road is None else self.road.height_before(t0)
        road_height = float(road_height)
        solver, at_rest = self._rest_solver()
        p = self.resolve_parameters(parameters).vector
        guess = np.r_[road_height, road_height, [self.damper.algebraic_guess()[n] for n in self.damper.algebraic_names]]
        sol = solver(guess, np.r_[p, command, road_height])
        if not solver.stats().get("success", False):
            raise RuntimeError(
                f"static equilibrium did not converge ({solver.stats().get('return_status')}); "
                f"check that the damper's static force is finite and the springs are positive")
        x, z, y = (np.asarray(a, dtype=float).ravel() for a in at_rest(sol, p, command, road_height))
        signals = {**dict(zip(self.dae.algebraic_names, z.tolist())), **dict(zip(self.dae.output_names, y.tolist())),
                   "road_displacement": float(road_height), "road_velocity": 0.0}
        return {"x": x, "z": z, "states": dict(zip(self.dae.state_names, x.tolist())), "signals": signals}

    def jump(self, x: np.ndarray, delta_road: float, parameters: Mapping | RunParameters | None = None) -> np.ndarray:
        """State after a step ``delta_road`` [m] in the road height.

        An ideal step makes ``z_r'`` a Dirac impulse: the tyre damping
        ``C_w`` then gives the wheel an impulse ``C_w * delta_road``, so its
        velocity jumps by ``C_w delta_road / M_w``. Positions do not jump.
        ``parameters``: the run's overrides or its :class:`RunParameters`.
        """
        values = self.resolve_parameters(parameters)
        x = np.array(x, dtype=float)
        x[3] += values["c_w"] * delta_road / values["m_w"]
        return x
