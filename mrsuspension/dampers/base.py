"""What every damper model is: parameters, internal states, a command, a force.

A damper is a component, not a simulation. It declares

* its parameters (:class:`~mrsuspension.model.parameters.ParameterSpec`, SI units),
* its internal states and internal algebraic variables (:class:`Variable`),
* the command it takes (:class:`CommandSpec`: a voltage *or* a current, with
  the range the model is valid in),

and writes its equations once, symbolically, in :meth:`Damper.equations`:
the force and the state rates as CasADi expressions of the relative
displacement ``x`` [m], relative velocity ``v`` [m/s], command ``u`` and its
own states. :meth:`Damper.dae` turns them into the damper's own DAE, with
the command and the stroke (``x``, ``v``) as inputs and the force as an
output; the quarter car, the test rig and identification all compose that
one DAE (by substituting its stroke inputs), never the equations again.

Sign convention: ``x`` is extension (``z_b - z_w`` in a vehicle), ``v`` its
rate, and the force ``F`` is positive when it resists extension (it pulls the
body down and the wheel up), so a pure dashpot is ``F = c v``.

Non-smooth terms
----------------
``sign``, ``abs`` and Heaviside functions make IDAS crawl or fail (it has no
event handling here). Every model replaces them by the smooth forms below,
controlled by ``smoothing``, a velocity scale in m/s:

* ``sign(v) -> tanh(v / eps)``
* ``|v| -> v tanh(v / eps)`` (zero at rest, so hysteretic states do not
  drift while the damper is still)
* ``|z|`` inside a fractional power ``-> sqrt(z**2 + eps_z**2)`` (strictly
  positive, so ``|z|**(n-1)`` has a finite derivative at ``z = 0``)

Results converge to the non-smooth model as ``smoothing -> 0``; the tests
check that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import ClassVar, Mapping

import casadi as ca

from ..model.dae import DAE, Variable
from ..model.parameters import Parameter, ParameterError, Parameters, ParameterSpec, as_number

__all__ = ["CommandSpec", "Damper", "DamperEquations", "smooth_sign", "smooth_abs",
           "positive_abs", "DEFAULT_SMOOTHING"]

#: Default velocity scale of the smooth sign and abs [m/s]. Well below the
#: velocities that matter for ride (0.01-1 m/s), large enough that IDAS does
#: not have to resolve a near-discontinuity at every velocity reversal.
DEFAULT_SMOOTHING = 1e-3


def smooth_sign(v, eps):
    """Smooth ``sign(v)``: ``tanh(v / eps)``."""
    return ca.tanh(v / eps)


def smooth_abs(v, eps):
    """Smooth ``|v|``: ``v tanh(v / eps)``; zero at ``v = 0``, below ``|v|`` elsewhere."""
    return v * ca.tanh(v / eps)


def positive_abs(z, eps):
    """Strictly positive smooth ``|z|``: ``sqrt(z**2 + eps**2)``, for fractional powers."""
    return ca.sqrt(z * z + eps * eps)


@dataclass(frozen=True)
class CommandSpec:
    """The command a damper takes.

    Parameters
    ----------
    kind : {'voltage', 'current', 'force', 'none'}
        What the command is. A model identified with a current driver takes
        amperes; Spencer's model takes the driver's input voltage; the ideal
        devices of :mod:`~mrsuspension.dampers.ideal` take a force [N].
    min, max : float or None
        Range the model's parameters were identified for (``None`` for both:
        no identified range, as for a model without published values; then
        nothing is flagged). Commands outside
        it are extrapolation: allowed, but :meth:`outside` lists them and
        :func:`~mrsuspension.simulate` and :func:`~mrsuspension.simulation.hysteresis.loop`
        warn (``RuntimeWarning``) and record them.
    """

    kind: str = "voltage"
    min: float | None = 0.0
    max: float | None = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("voltage", "current", "force", "none"):
            raise ParameterError(
                f"command kind must be 'voltage', 'current', 'force' or 'none', got {self.kind!r}")
        if (self.min is None) != (self.max is None):
            raise ParameterError("command range: give both min and max, or neither (no identified range)")
        if self.min is not None and (not (math.isfinite(self.min) and math.isfinite(self.max))
                                     or self.min > self.max):
            raise ParameterError(f"command range must be finite with min <= max, got [{self.min}, {self.max}]")

    @property
    def identified(self) -> bool:
        """Whether the model comes with the command range it was identified for."""
        return self.min is not None

    @property
    def unit(self) -> str:
        """``'V'``, ``'A'``, ``'N'`` or ``''``."""
        return {"voltage": "V", "current": "A", "force": "N", "none": ""}[self.kind]

    def outside(self, values) -> list[float]:
        """Return the commands in ``values`` that lie outside ``[min, max]``."""
        if self.kind == "none":
            return sorted({float(c) for c in values if c != 0})
        if not self.identified:
            return []
        return sorted({float(c) for c in values if c < self.min - 1e-12 or c > self.max + 1e-12})

    def describe(self) -> str:
        if self.kind == "none":
            return "no command"
        if not self.identified:
            return f"{self.kind} [{self.unit}], no identified range"
        return f"{self.kind} {self.min:g}-{self.max:g} {self.unit}"

    def warn_outside(self, values, who: str) -> list[float]:
        """Warn (``RuntimeWarning``) about commands outside the range; return them."""
        out = self.outside(values)
        if out:
            import warnings
            shown = ", ".join(f"{c:g}" for c in out[:5]) + (" ..." if len(out) > 5 else "")
            what = ("takes no command: the value is passed to its equations as given"
                    if self.kind == "none" else
                    f"was identified for {self.describe()}: the result is an extrapolation")
            warnings.warn(f"command {shown} {self.unit}".rstrip() + f": {who} {what}",
                          RuntimeWarning, stacklevel=3)
        return out


def _command_unit(unit: str, command: CommandSpec) -> str:
    return unit.replace("{u}", command.unit or "1")


@dataclass
class DamperEquations:
    """What :meth:`Damper.equations` returns.

    Attributes
    ----------
    force : casadi.SX
        Damper force [N], positive resisting extension.
    rates : list of casadi.SX
        Time derivative of each internal state, in :attr:`Damper.states` order.
    residuals : list of casadi.SX
        One residual per internal algebraic variable (zero when satisfied).
    """

    force: ca.SX
    rates: list
    residuals: list


class Damper:
    """Base class of the damper catalogue.

    Subclasses set the class attributes and implement :meth:`equations`.

    Parameters
    ----------
    parameters : Parameters or mapping, optional
        Values (SI) for :attr:`parameter_specs` (units written ``{u}`` there
        stand for the command's unit, V or A); ``{name: float}`` or a
        :class:`Parameters`. Specs with defaults may be left out.
    command : CommandSpec, optional
        Overrides the model's default command (for example a current-driven
        damper identified with the same equations).
    smoothing : float
        Velocity scale of the smooth sign and abs [m/s]; see module notes.
    name : str, optional
        Preset name this damper came from.
    source : str, optional
        Citation of the parameter values.
    """

    #: Catalogue name (``'modified-bouc-wen'``...).
    model: ClassVar[str] = ""
    #: Human title and where the equations are.
    title: ClassVar[str] = ""
    reference: ClassVar[str] = ""
    parameter_specs: ClassVar[tuple[ParameterSpec, ...]] = ()
    states: ClassVar[tuple[Variable, ...]] = ()
    algebraic: ClassVar[tuple[Variable, ...]] = ()
    default_command: ClassVar[CommandSpec] = CommandSpec("none")
    #: True where the model promises ``F v >= 0`` at every instant (a
    #: memoryless dissipative law); hysteretic models only dissipate per cycle.
    instantaneously_dissipative: ClassVar[bool] = False
    #: Parameters a default fit (:func:`mrsuspension.identify.fitting.fit`) holds at their
    #: starting values, each with the reason: those the force cannot tell
    #: apart from others, whatever the data.
    fit_holds: ClassVar[Mapping[str, str]] = {}
    #: Parameters of the command's own dynamics (a filter's bandwidth): a
    #: default fit holds them when no test's command changes within the test,
    #: since the filtered command then starts at the command and stays there.
    command_dynamics: ClassVar[tuple[str, ...]] = ()

    def __init__(self, parameters: Parameters | Mapping[str, float | Parameter] | None = None, *,
                 command: CommandSpec | None = None, smoothing: float = DEFAULT_SMOOTHING,
                 name: str | None = None, source: str = ""):
        smoothing = as_number(smoothing, "smoothing", unit="m/s", finite=True)
        if smoothing <= 0:
            raise ParameterError(f"smoothing must be a positive velocity scale in m/s, got {smoothing!r}")
        if isinstance(parameters, Parameters):
            parameters = dict(parameters.items())
        self.command = command or self.default_command
        self.specs = self.specs_for(self.command)
        self.parameters = Parameters.from_specs(self.specs, parameters,
                                                where=f"damper {name or self.model}")
        self.smoothing = float(smoothing)
        self.name = name or self.model
        self.source = source
        self.validate()

    def validate(self) -> None:
        """Check relations between parameters; raise ParameterError. Default: none."""

    @classmethod
    def specs_for(cls, command: CommandSpec) -> tuple[ParameterSpec, ...]:
        """The parameter specs with their units for a given command (V or A).

        Specs write command-dependent units against ``{u}``; a current-driven
        damper gets amperes, a voltage-driven one volts, a damper without a
        command ``1``.
        """
        return tuple(replace(sp, unit=_command_unit(sp.unit, command)) for sp in cls.parameter_specs)

    def _unit(self, unit: str) -> str:
        return _command_unit(unit, self.command)

    @property
    def state_variables(self) -> tuple[Variable, ...]:
        """Internal states with their units for this damper's command."""
        return tuple(replace(v, unit=self._unit(v.unit)) for v in self.states)

    @property
    def algebraic_variables(self) -> tuple[Variable, ...]:
        """Internal algebraic variables with their units."""
        return tuple(replace(v, unit=self._unit(v.unit)) for v in self.algebraic)

    # -- the model ---------------------------------------------------------
    def equations(self, x, v, u, s: Mapping[str, ca.SX], w: Mapping[str, ca.SX],
                  p: Mapping[str, ca.SX]) -> DamperEquations:
        """Force and internal dynamics, symbolically.

        Parameters
        ----------
        x : casadi.SX
            Relative displacement (extension) [m].
        v : casadi.SX
            Relative velocity [m/s].
        u : casadi.SX
            Command (V or A, see :attr:`command`).
        s : mapping of name to casadi.SX
            Internal states.
        w : mapping of name to casadi.SX
            Internal algebraic variables.
        p : mapping of name to casadi.SX
            Parameters.
        """
        raise NotImplementedError

    def rest_state(self, x, command: float) -> dict:
        """Every internal state at rest, at relative displacement ``x`` [m].

        At rest, hysteretic variables have zero rate for *any* value, so the
        equilibrium equations do not fix them: models return the virgin state
        (zero); internal springs in series with dissipative elements are
        relaxed; command filters sit at the command. ``x`` may be a CasADi
        symbol (the quarter car solves its equilibrium symbolically), so
        write the result with arithmetic only.
        """
        if self.states:
            raise NotImplementedError(f"{type(self).__name__} must say its rest state")
        return {}

    def algebraic_guess(self) -> dict[str, float]:
        """Initial guesses for internal algebraic variables (default 0)."""
        return {a.name: 0.0 for a in self.algebraic}

    def __getstate__(self):
        # the cached symbolic DAE does not pickle (CasADi symbols); a damper
        # sent to another process rebuilds it there on first use
        state = dict(self.__dict__)
        state.pop("_dae", None)
        return state

    def dae(self) -> DAE:
        """The damper's own DAE: the symbolic set-up every consumer composes.

        Returns
        -------
        DAE
            States and algebraic variables: the damper's internal ones.
            Parameters: :attr:`parameters` (values, bounds, fixed flags).
            Inputs: ``command`` (V, A or none, as :attr:`command` says),
            ``x`` [m] (extension) and ``v`` [m/s] (its rate). Output:
            ``force`` [N], positive resisting extension. The time symbol
            ``t`` appears in no equation (dampers are time-invariant).

        The DAE is built once per damper and cached; damper objects are not
        changed after construction (:meth:`with_values` returns a new one).
        """
        cached = self.__dict__.get("_dae")
        if cached is not None:
            return cached
        t = ca.SX.sym("t")
        xs = ca.SX.sym("s", len(self.states))
        ws = ca.SX.sym("w", len(self.algebraic))
        p = ca.SX.sym("p", len(self.parameters))
        u, x, v = ca.SX.sym("command"), ca.SX.sym("x"), ca.SX.sym("v")
        P = dict(zip(self.parameters, ca.vertsplit(p))) if len(self.parameters) else {}
        S = dict(zip(self.state_names, ca.vertsplit(xs))) if self.states else {}
        W = dict(zip(self.algebraic_names, ca.vertsplit(ws))) if self.algebraic else {}
        eq = self.equations(x, v, u, S, W, P)
        if len(eq.rates) != len(self.states) or len(eq.residuals) != len(self.algebraic):
            raise ValueError(f"{type(self).__name__}.equations returned {len(eq.rates)} rates and "
                             f"{len(eq.residuals)} residuals for {len(self.states)} states and "
                             f"{len(self.algebraic)} algebraic variables")
        column = (lambda e: ca.vertcat(*e) if e else ca.SX(0, 1))
        dae = DAE(
            t=t, x=xs, z=ws, p=p, u=ca.vertcat(u, x, v), ode=column(eq.rates), alg=column(eq.residuals),
            states=self.state_variables, algebraic=self.algebraic_variables,
            parameters=tuple(self.parameters.values()),
            inputs=(Variable("command", self.command.unit, f"damper command ({self.command.describe()})"),
                    Variable("x", "m", "stroke: relative displacement, positive in extension"),
                    Variable("v", "m/s", "stroke velocity")),
            outputs=(Variable("force", "N", "damper force, positive resisting extension"),),
            output=ca.SX(eq.force),
        )
        self.__dict__["_dae"] = dae
        return dae

    # -- conveniences --------------------------------------------------------
    @property
    def state_names(self) -> list[str]:
        return [s.name for s in self.states]

    @property
    def algebraic_names(self) -> list[str]:
        return [a.name for a in self.algebraic]

    def offset_form(self) -> "Damper":
        """The same damper with a spring's preload moved into the force
        offset ``f0`` (``k (x - x0) + f0 = k x + (f0 - k x0)``), so that ``x0
        = 0``: the form a fit starts from when it holds ``x0``. Default:
        this damper (a model without such a pair)."""
        return self

    def with_values(self, **values: float) -> "Damper":
        """Copy of this damper with some parameter values replaced."""
        return type(self)(self.parameters.with_values(**values), command=self.command,
                          smoothing=self.smoothing, name=self.name, source=self.source)

    def with_smoothing(self, smoothing: float) -> "Damper":
        """Copy of this damper with another smoothing velocity scale [m/s]."""
        return type(self)(self.parameters, command=self.command, smoothing=smoothing,
                          name=self.name, source=self.source)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, command={self.command.describe()!r})"
