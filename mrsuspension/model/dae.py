"""The DAE container every consumer (simulator, fit, controllers) reads.

A model is a semi-explicit index-1 DAE in CasADi SX::

    dx/dt = ode(t, x, z, p, u)
        0 = alg(t, x, z, p, u)

with named states ``x``, algebraic variables ``z``, parameters ``p`` and
inputs ``u``, each carrying an SI unit, and named *outputs*: explicit
expressions ``y = output(t, x, z, p, u)`` evaluated after integration (signals
that need no solver unknown of their own). Each parameter is a
:class:`~mrsuspension.model.parameters.Parameter`: its nominal value, bounds
(``min``, ``max``) and ``fixed`` flag travel with the model, so a fit reads
them from here.

Consumers never re-derive equations: they take the symbols and expressions
from here, and compose models by substitution (:meth:`DAE.close` replaces
inputs by expressions, for example a road profile of time, or a damper's
stroke by the quarter car's suspension deflection).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, replace

import casadi as ca

from .parameters import Parameter, ParameterError

__all__ = ["Variable", "DAE"]


@dataclass(frozen=True)
class Variable:
    """A named scalar of a model.

    Parameters
    ----------
    name : str
        Identifier, unique within its model.
    unit : str
        SI unit (``""`` for dimensionless).
    description : str
        One line saying what it is.
    """

    name: str
    unit: str
    description: str = ""


def _names(vs) -> list[str]:
    return [v.name for v in vs]


def _column(exprs) -> ca.SX:
    return ca.vertcat(*exprs) if len(exprs) else ca.SX(0, 1)


@dataclass
class DAE:
    """Semi-explicit DAE with named, unit-carrying symbols.

    Attributes
    ----------
    t : casadi.SX
        Time [s].
    x, z, p, u : casadi.SX
        Column vectors of states, algebraic variables, parameters, inputs.
    ode, alg : casadi.SX
        Right-hand side and algebraic residual, same lengths as ``x``, ``z``.
    states, algebraic, inputs : tuple of Variable
        Names and units, in vector order.
    parameters : tuple of Parameter
        Name, unit, nominal value (SI), bounds and fixed flag of each
        parameter, in vector order.
    outputs : tuple of Variable
        Names and units of the explicit outputs.
    output : casadi.SX
        Their expressions in ``t, x, z, p, u``.
    """

    t: ca.SX
    x: ca.SX
    z: ca.SX
    p: ca.SX
    u: ca.SX
    ode: ca.SX
    alg: ca.SX
    states: tuple[Variable, ...]
    algebraic: tuple[Variable, ...]
    parameters: tuple[Parameter, ...]
    inputs: tuple[Variable, ...]
    outputs: tuple[Variable, ...] = ()
    output: ca.SX = field(default_factory=lambda: ca.SX(0, 1))
    #: ``g`` with ``z = g`` where known by construction (see :meth:`explicit_algebraic`).
    explicit: ca.SX | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        for label, sym, vs in (("states", self.x, self.states), ("algebraic", self.z, self.algebraic),
                               ("parameters", self.p, self.parameters), ("inputs", self.u, self.inputs)):
            if sym.numel() != len(vs):
                raise ValueError(f"DAE {label}: {sym.numel()} symbols but {len(vs)} names")
        if self.output.numel() != len(self.outputs):
            raise ValueError(f"DAE outputs: {self.output.numel()} expressions but {len(self.outputs)} names")
        names = (_names(self.states) + _names(self.algebraic) + _names(self.parameters) + _names(self.inputs)
                 + _names(self.outputs))
        dup = sorted(n for n, k in Counter(names).items() if k > 1)
        if dup:
            raise ValueError(f"DAE names must be unique; repeated: {', '.join(dup)}")
        if self.ode.numel() != self.x.numel() or self.alg.numel() != self.z.numel():
            raise ValueError("DAE ode/alg sizes do not match x/z")

    # -- names and indices -------------------------------------------------
    @property
    def state_names(self) -> list[str]:
        return _names(self.states)

    @property
    def algebraic_names(self) -> list[str]:
        return _names(self.algebraic)

    @property
    def parameter_names(self) -> list[str]:
        return _names(self.parameters)

    @property
    def input_names(self) -> list[str]:
        return _names(self.inputs)

    @property
    def output_names(self) -> list[str]:
        return _names(self.outputs)

    @property
    def parameter_values(self) -> dict[str, float]:
        """Nominal value of each parameter (SI), in vector order."""
        return {q.name: q.value for q in self.parameters}

    def units(self) -> dict[str, str]:
        """Return ``{name: unit}`` for every symbol and output."""
        return {v.name: v.unit for v in (*self.states, *self.algebraic, *self.parameters, *self.inputs,
                                         *self.outputs)}

    def parameter_vector(self, overrides: dict[str, float] | None = None) -> list[float]:
        """Numeric parameter vector in DAE order, nominal values with overrides.

        Raises
        ------
        KeyError
            An override names no parameter of this model.
        """
        values = self.parameter_values
        for k, v in (overrides or {}).items():
            if k not in values:
                raise KeyError(f"no parameter {k!r} in this model; known: {', '.join(values)}")
            values[k] = float(v)
        return list(values.values())

    def free_parameters(self) -> list[Parameter]:
        """The parameters a fit may move (``fixed`` false), in vector order."""
        return [q for q in self.parameters if not q.fixed]

    def with_parameters(self, parameters) -> "DAE":
        """Copy whose parameters carry other values, bounds or fixed flags.

        Parameters
        ----------
        parameters : iterable of Parameter
            Replacements, matched by name; the others are kept.
        """
        new = {q.name: q for q in parameters}
        unknown = set(new) - set(self.parameter_names)
        if unknown:
            raise ParameterError(f"no parameter(s) {', '.join(sorted(unknown))} in this model; "
                                 f"known: {', '.join(self.parameter_names)}")
        return replace(self, parameters=tuple(new.get(q.name, q) for q in self.parameters))

    # -- composition --------------------------------------------------------
    def close(self, inputs: dict, parameters=(), keep_as_outputs: bool = True) -> "DAE":
        """Replace some inputs by expressions: the composed, smaller DAE.

        Parameters
        ----------
        inputs : dict of str to casadi.SX
            Input name -> expression of this DAE's ``t``, ``x``, ``z``, ``p``,
            the remaining inputs and the symbols of ``parameters``.
        parameters : sequence of (casadi.SX, Parameter)
            New parameter symbols the expressions use (appended to ``p``).
        keep_as_outputs : bool
            Report each replaced input as an output of the same name, so a
            simulation still returns it (a road profile, a stroke).

        Returns
        -------
        DAE
            Same states and algebraic variables; inputs without the replaced
            ones; parameters extended.
        """
        unknown = set(inputs) - set(self.input_names)
        if unknown:
            raise ValueError(f"close: no input(s) {', '.join(sorted(unknown))}; inputs are: "
                             f"{', '.join(self.input_names)}")
        keep = [k for k, name in enumerate(self.input_names) if name not in inputs]
        closed = [k for k, name in enumerate(self.input_names) if name in inputs]
        old = _column([self.u[k] for k in closed])
        new = _column([ca.SX(inputs[self.input_names[k]]) for k in closed])

        def sub(e):
            return ca.substitute(e, old, new) if closed else e

        outputs, output = self.outputs, self.output
        if keep_as_outputs:
            outputs = outputs + tuple(self.inputs[k] for k in closed)
            output = ca.vertcat(output, new)
        syms = [s for s, _ in parameters]
        g = self.explicit_algebraic()
        if g is not None:
            g = sub(g)
            if ca.depends_on(g, self.z):  # an input replaced by an algebraic variable (feedback)
                g = None
        return DAE(t=self.t, x=self.x, z=self.z, p=ca.vertcat(self.p, *syms), u=_column([self.u[k] for k in keep]),
                   ode=sub(self.ode), alg=sub(self.alg), states=self.states, algebraic=self.algebraic,
                   parameters=self.parameters + tuple(q for _, q in parameters),
                   inputs=tuple(self.inputs[k] for k in keep), outputs=outputs, output=sub(output),
                   explicit=g)

    def promote(self, names) -> "DAE":
        """Make some outputs algebraic variables (``0 = z - y``), so an
        implicit solver returns them as its own unknowns."""
        names = list(names)
        missing = set(names) - set(self.output_names)
        if missing:
            raise ValueError(f"promote: no output(s) {', '.join(sorted(missing))}")
        idx = [self.output_names.index(n) for n in names]
        rest = [k for k in range(len(self.outputs)) if k not in idx]
        zs = ca.SX.sym("signal", len(idx))
        values = ca.vertcat(*[self.output[k] for k in idx])
        g = self.explicit_algebraic()
        return DAE(t=self.t, x=self.x, z=ca.vertcat(self.z, zs), p=self.p, u=self.u, ode=self.ode,
                   alg=ca.vertcat(self.alg, zs - values),
                   states=self.states, algebraic=self.algebraic + tuple(self.outputs[k] for k in idx),
                   parameters=self.parameters, inputs=self.inputs,
                   outputs=tuple(self.outputs[k] for k in rest), output=_column([self.output[k] for k in rest]),
                   explicit=None if g is None else ca.vertcat(g, ca.substitute(values, self.z, g)))

    def explicit_algebraic(self) -> ca.SX | None:
        """``g(t, x, p, u)`` with ``z = g`` if every residual has the form
        ``z_i - g_i`` with ``g`` free of ``z``; ``None`` otherwise.

        Then a consistent ``z`` needs no Newton solve, and an ODE solver can
        integrate the states alone. Known by construction for DAEs made by
        :meth:`promote` and :meth:`close` from an explicit one (a Jacobian
        through lookup tables is not recognisably constant).
        """
        if self.explicit is not None:
            return self.explicit
        nz = self.z.numel()
        if nz == 0:
            return ca.SX(0, 1)
        jac = ca.jacobian(self.alg, self.z)
        if not (jac.is_constant() and ca.DM(jac).is_eye()):
            return None
        # a constant Jacobian makes alg affine in z: alg = z - g exactly
        return -ca.substitute(self.alg, self.z, ca.SX.zeros(nz))

    def eliminate_algebraic(self, expr) -> ca.SX:
        """``expr`` with the algebraic variables replaced by their explicit
        values ``z = g(t, x, p, u)`` (:meth:`explicit_algebraic`): what a
        fixed step, the fit and the NMPC integrate instead of the DAE.

        Raises
        ------
        ValueError
            The algebraic variables are implicit (no ``g`` is known).
        """
        if self.z.numel() == 0:
            return expr
        g = self.explicit_algebraic()
        if g is None:
            raise ValueError("the DAE's algebraic variables are implicit: they cannot be eliminated")
        return ca.substitute(expr, self.z, g)

    # -- CasADi views ------------------------------------------------------
    def casadi_dict(self) -> dict:
        """The ``dae`` dictionary :func:`casadi.integrator` takes."""
        d = {"t": self.t, "x": self.x, "p": self.p, "ode": self.ode}
        if self.z.numel():
            d["z"], d["alg"] = self.z, self.alg
        if self.u.numel():
            d["u"] = self.u
        return d

    def function(self) -> ca.Function:
        """``f(t, x, z, p, u) -> (ode, alg)`` as a CasADi Function."""
        return ca.Function("dae", [self.t, self.x, self.z, self.p, self.u], [self.ode, self.alg],
                           ["t", "x", "z", "p", "u"], ["ode", "alg"])

    def output_function(self) -> ca.Function:
        """``y(t, x, z, p, u)``: the explicit outputs as a CasADi Function."""
        return ca.Function("outputs", [self.t, self.x, self.z, self.p, self.u], [self.output],
                           ["t", "x", "z", "p", "u"], ["y"])
