"""The quarter car and its composition with a damper into one DAE.

Equations (thesis eq. 3.1 and 3.2, with ``F`` the damper component's force)::

    M_b z_b'' = -K_b (z_b - z_w) - F_MR
    M_w z_w'' =  K_b (z_b - z_w) + F_MR - K_w (z_w - z_r) - C_w (z_w' - z_r')
    F_MR      =  F + C_b (z_b' - z_w')     (eq. 3.2c, parallel passive damping)

Sign conventions, once for the whole library:

* displacements ``z_b``, ``z_w``, ``z_r`` are upward, measured from the
  static equilibrium of the springs under gravity (gravity does not appear);
* suspension deflection is ``z_b - z_w`` (positive in extension);
* the damper force ``F_MR`` is positive when it resists extension: the body
  feels ``-F_MR``, the wheel ``+F_MR``;
* the tyre force ``tyre_force = K_w (z_r - z_w) + C_w (z_r' - z_w')`` is the
  dynamic tyre load, positive when the tyre is compressed beyond its static
  load ``(M_b + M_w) g``.

When the damper is the ``passive`` model it *is* the suspension damping
(eq. 3.1), so no second ``C_b`` is put in parallel unless asked for.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .dae import DAE, Variable
from .dampers.base import Damper
from .parameters import ParameterError, Parameters, ParameterSpec

__all__ = ["QuarterCar", "QuarterCarModel", "quarter_car", "GRAVITY"]

GRAVITY = 9.80665  # m/s^2, standard gravity (static tyre load)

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
    Variable("road_displacement", "m", "road profile z_r"),
    Variable("road_velocity", "m/s", "road profile rate z_r'"),
)
#: Every named signal of a quarter-car result.
SIGNALS = ALGEBRAIC_SIGNALS + OUTPUT_SIGNALS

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
    """

    parameters: Parameters
    name: str = "quarter-car"
    source: str = ""

    @classmethod
    def from_values(cls, name: str = "quarter-car", source: str = "", **values: float) -> "QuarterCar":
        """Build from SI values, checked against the physical bounds."""
        return cls(Parameters.from_specs(VEHICLE_SPECS, values, where=f"vehicle {name}"), name, source)

    def __getattr__(self, item):
        # car.m_b etc.: read access to the numeric values.
        params = object.__getattribute__(self, "parameters")
        if item in params:
            return params[item].value
        raise AttributeError(item)

    def static_tyre_load(self) -> float:
        """Static tyre load ``(m_b + m_w) g`` [N]."""
        return (self.m_b + self.m_w) * GRAVITY

    def natural_frequencies(self) -> tuple[float, float]:
        """Undamped body and wheel-hop frequencies of the linear car [Hz]."""
        m = np.diag([self.m_b, self.m_w])
        k = np.array([[self.k_b, -self.k_b], [-self.k_b, self.k_b + self.k_w]])
        w2 = np.sort(np.linalg.eigvals(np.linalg.solve(m, k)).real)
        return tuple(float(math.sqrt(x) / (2 * math.pi)) for x in w2)


def quarter_car(name_or_values=None, **values) -> QuarterCar:
    """Short factory: a preset by name, or SI values as keywords.

    ``quarter_car()`` is the thesis vehicle (Table 3-1);
    ``quarter_car('thesis')`` the same; ``quarter_car(m_b=..., ...)`` custom.
    """
    if values:
        return QuarterCar.from_values(**values)
    from .presets import load_vehicle
    return load_vehicle(name_or_values or "thesis")


class QuarterCarModel:
    """A quarter car with a damper over a road: one symbolic DAE.

    Parameters
    ----------
    car : QuarterCar
        Vehicle parameters.
    damper : Damper
        Any catalogue damper.
    road : Road
        Road profile (see :mod:`mrsuspension.roads`), a function of time.
    parallel_damping : bool, optional
        Put the car's ``c_b`` in parallel with the damper (eq. 3.2c). Default:
        yes, except for the ``passive`` damper, which is the ``c_b`` itself.

    Attributes
    ----------
    dae : DAE
        States ``z_b, v_b, z_w, v_w`` and the damper's own; algebraic
        variables the damper's own and :data:`ALGEBRAIC_SIGNALS`; outputs
        :data:`OUTPUT_SIGNALS`; parameters the car's and the damper's (and
        ``road_piece``); input ``command``.
    """

    def __init__(self, car: QuarterCar, damper: Damper, road, *, parallel_damping: bool | None = None):
        if not isinstance(car, QuarterCar):
            raise TypeError(f"car must be a QuarterCar, got {type(car).__name__}")
        if not isinstance(damper, Damper):
            raise TypeError(f"damper must be a Damper, got {type(damper).__name__}")
        self.car, self.damper, self.road = car, damper, road
        self.parallel_damping = (damper.model != "passive") if parallel_damping is None else bool(parallel_damping)
        clash = set(car.parameters) & set(damper.parameters)
        if clash:
            raise ValueError(f"vehicle and damper parameter names clash: {', '.join(sorted(clash))}")
        self._build()

    # -- construction ----------------------------------------------------------
    def _build(self) -> None:
        car, dmp = self.car, self.damper
        t = ca.SX.sym("t")
        xv = ca.SX.sym("xv", 4)
        xd = ca.SX.sym("xd", len(dmp.states))
        wd = ca.SX.sym("wd", len(dmp.algebraic))
        sig = ca.SX.sym("sig", len(ALGEBRAIC_SIGNALS))
        pv = ca.SX.sym("pv", len(car.parameters))
        pd = ca.SX.sym("pd", len(dmp.parameters))
        u = ca.SX.sym("command")
        piece = ca.SX.sym("road_piece")
        P = dict(zip(car.parameters, ca.vertsplit(pv))) if len(car.parameters) else {}
        Pd = dict(zip(dmp.parameters, ca.vertsplit(pd))) if len(dmp.parameters) else {}
        # The road piece is selected by a parameter, not by t: each segment
        # between breakpoints is integrated with one smooth expression.
        zr, zr_dot = self.road.symbolic(t, piece)

        rates, residuals, forces = self._mechanics(xv, xd, wd, u, P, Pd, zr, zr_dot)
        ode = ca.vertcat(xv[1], forces["body_acceleration"], xv[3], forces["wheel_acceleration"], *rates)
        alg = ca.vertcat(*residuals, *[s - forces[v.name] for s, v in zip(ca.vertsplit(sig), ALGEBRAIC_SIGNALS)])

        self.dae = DAE(
            t=t, x=ca.vertcat(xv, xd), z=ca.vertcat(wd, sig), p=ca.vertcat(pv, pd, piece), u=u,
            ode=ode, alg=alg,
            states=VEHICLE_STATES + dmp.state_variables,
            algebraic=dmp.algebraic_variables + ALGEBRAIC_SIGNALS,
            parameters=tuple(Variable(q.name, q.unit, q.description)
                             for q in (*car.parameters.values(), *dmp.parameters.values()))
            + (Variable("road_piece", "", "index of the road piece (between breakpoints) being integrated"),),
            inputs=(Variable("command", dmp.command.unit, f"damper command ({dmp.command.describe()})"),),
            parameter_values={**car.parameters.valuesdict(), **dmp.parameters.valuesdict(), "road_piece": 0.0},
            outputs=OUTPUT_SIGNALS,
            output=ca.vertcat(*[forces[v.name] for v in OUTPUT_SIGNALS]),
        )
        # every signal as an explicit expression: consistent initial values, and
        # the signals of a CVODES run
        self._signal_function = ca.Function(
            "signals", [t, ca.vertcat(xv, xd), wd, self.dae.p, u],
            [ca.vertcat(*[forces[v.name] for v in SIGNALS])])
        self._sym = dict(t=t, xv=xv, xd=xd, wd=wd, pv=pv, pd=pd, u=u, P=P, Pd=Pd)

    def _mechanics(self, xv, xd, wd, u, P, Pd, zr, zr_dot):
        dmp = self.damper
        zb, vb, zw, vw = ca.vertsplit(xv)
        d, dv = zb - zw, vb - vw
        s = dict(zip(dmp.state_names, ca.vertsplit(xd))) if dmp.states else {}
        w = dict(zip(dmp.algebraic_names, ca.vertsplit(wd))) if dmp.algebraic else {}
        eq = dmp.equations(d, dv, u, s, w, Pd)
        if len(eq.rates) != len(dmp.states) or len(eq.residuals) != len(dmp.algebraic):
            raise ValueError(f"{type(dmp).__name__}.equations returned {len(eq.rates)} rates and "
                             f"{len(eq.residuals)} residuals for {len(dmp.states)} states and "
                             f"{len(dmp.algebraic)} algebraic variables")
        f_mr = eq.force + (P["c_b"] * dv if self.parallel_damping else 0)
        tyre = P["k_w"] * (zr - zw) + P["c_w"] * (zr_dot - vw)
        forces = {
            "damper_force": f_mr,
            "mr_force": eq.force,
            "body_acceleration": (-P["k_b"] * d - f_mr) / P["m_b"],
            "wheel_acceleration": (P["k_b"] * d + f_mr + tyre) / P["m_w"],
            "suspension_deflection": d,
            "suspension_velocity": dv,
            "tyre_force": tyre,
            "road_displacement": zr,
            "road_velocity": zr_dot,
        }
        return list(eq.rates), list(eq.residuals), forces

    def check_parameters(self, overrides: dict | None) -> None:
        """Check parameter overrides by name and physical bounds.

        Raises
        ------
        ParameterError
            An unknown name, a non-number or a non-physical value.
        """
        if not overrides:
            return
        car_keys = {k: v for k, v in overrides.items() if k in self.car.parameters}
        dmp_keys = {k: v for k, v in overrides.items() if k in self.damper.parameters}
        unknown = set(overrides) - set(car_keys) - set(dmp_keys)
        if unknown:
            raise ParameterError(f"parameters: unknown name(s) {', '.join(sorted(unknown))}; this model has: "
                                 f"{', '.join([*self.car.parameters, *self.damper.parameters])}")
        for group, values in ((self.car.parameters, car_keys), (self.damper.parameters, dmp_keys)):
            for k, v in values.items():
                if isinstance(v, bool) or not isinstance(v, numbers.Real):
                    raise ParameterError(f"parameters: {k!r} must be a number in {group[k].unit}, got {v!r}")
        self.car.parameters.with_values(**car_keys)
        if dmp_keys:
            self.damper.with_values(**dmp_keys)  # bounds, and the damper's own relations (validate)

    # -- equilibrium -----------------------------------------------------------
    def equilibrium(self, command: float = 0.0, t0: float = 0.0, parameters: dict | None = None) -> dict:
        """Static equilibrium at ``t0``: states and algebraic variables.

        The car is at rest (velocities zero) on the road height just before
        ``t0`` (a step at ``t0`` has not happened yet), with ``z_r' = 0``,
        and the damper in its rest state (:meth:`Damper.rest_state`) at the
        given constant command. Positions solve ``z_b'' = z_w'' = 0``; a
        damper with a static force (Spencer's accumulator ``k1 (x - x0)``, a
        Bingham offset ``f0``) shifts them.

        Returns
        -------
        dict
            ``{'x': ndarray, 'z': ndarray}`` in DAE order, and ``'states'``,
            ``'signals'`` as ``{name: float}``.

        Raises
        ------
        RuntimeError
            If the Newton solve does not converge.
        """
        dmp, S = self.damper, self._sym
        q = ca.SX.sym("q", 2)  # z_b, z_w
        d = q[0] - q[1]
        rest = dmp.rest_state(d, float(command))
        missing = set(dmp.state_names) - set(rest)
        if missing:
            raise ValueError(f"{type(dmp).__name__}.rest_state lacks {', '.join(sorted(missing))}")
        xd = ca.vertcat(*[rest[n] for n in dmp.state_names]) if dmp.states else ca.SX(0, 1)
        xv = ca.vertcat(q[0], 0, q[1], 0)
        k0 = self.road.piece_before(t0)
        zr0, _ = self.road.symbolic(ca.DM(t0), k0)
        _, residuals, forces = self._mechanics(xv, xd, S["wd"], command, S["P"], S["Pd"], zr0, 0.0)
        at_rest = ca.Function("at_rest", [q, S["wd"], self.dae.p], [ca.vertcat(*[forces[v.name] for v in SIGNALS])])
        unknowns = ca.vertcat(q, S["wd"])
        resid = ca.vertcat(forces["body_acceleration"], forces["wheel_acceleration"], *residuals)
        g = ca.Function("g", [unknowns, self.dae.p], [resid])
        solver = ca.rootfinder("equilibrium", "newton", g, {"abstol": 1e-12, "max_iter": 100,
                                                            "error_on_fail": False})
        p = self.dae.parameter_vector({**(parameters or {}), "road_piece": k0})
        guess = np.r_[float(zr0), float(zr0), [dmp.algebraic_guess()[n] for n in dmp.algebraic_names]]
        sol = np.asarray(solver(guess, p)).ravel()
        if not solver.stats().get("success", False):
            raise RuntimeError(
                f"static equilibrium did not converge ({solver.stats().get('return_status')}); "
                f"check that the damper's static force is finite and the springs are positive")
        xfun = ca.Function("x", [q], [ca.vertcat(xv, xd)])
        x = np.asarray(xfun(sol[:2])).ravel()
        wd = sol[2:]
        signals = np.asarray(at_rest(sol[:2], wd, p)).ravel()
        z = np.r_[wd, signals[:len(ALGEBRAIC_SIGNALS)]]
        return {"x": x, "z": z,
                "states": dict(zip(self.dae.state_names, x.tolist())),
                "signals": {**dict(zip(dmp.algebraic_names, wd.tolist())),
                            **dict(zip([v.name for v in SIGNALS], signals.tolist()))}}

    def evaluate(self, which: str, t, x, z, p, u) -> np.ndarray:
        """``'outputs'`` (of the DAE) or ``'signals'`` (all, explicit) at many
        samples: ``t``, ``x``, ``z``, ``u`` have one column per sample (numpy
        or CasADi DM), ``p`` is one parameter vector for all of them.

        One call with column-stacked arguments: CasADi evaluates it sample by
        sample without building a map, and the parameters are not repeated.
        """
        cache = self.__dict__.setdefault("_functions", {})
        if which not in cache:
            cache[which] = self.dae.output_function() if which == "outputs" else self._signal_function
        dm = [a if isinstance(a, ca.DM) else ca.DM(np.atleast_2d(np.asarray(a, dtype=float))) for a in (t, x, z, u)]
        pcol = ca.DM(np.asarray(p, dtype=float).reshape(-1, 1))
        return np.asarray(cache[which](dm[0], dm[1], dm[2], pcol, dm[3]))

    def signals(self, t: float, x, command: float, parameters: dict | None = None, wd=None) -> np.ndarray:
        """Every signal of :data:`SIGNALS` at one instant, from the states."""
        wd = np.zeros(len(self.damper.algebraic)) if wd is None else wd
        p = self.dae.parameter_vector({**(parameters or {}), "road_piece": self.road.piece_index(t)})
        return np.asarray(self._signal_function(t, x, wd, p, command)).ravel()

    def jump(self, x: np.ndarray, delta_road: float, parameters: dict | None = None) -> np.ndarray:
        """State after a step ``delta_road`` [m] in the road height.

        An ideal step makes ``z_r'`` a Dirac impulse: the tyre damping
        ``C_w`` then gives the wheel an impulse ``C_w * delta_road``, so its
        velocity jumps by ``C_w delta_road / M_w``. Positions do not jump.
        """
        values = {**self.car.parameters.valuesdict(), **(parameters or {})}
        x = np.array(x, dtype=float)
        x[3] += values["c_w"] * delta_road / values["m_w"]
        return x
