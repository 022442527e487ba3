"""Exact linearisation of the symbolic quarter car, and LQR design on it.

* :func:`linearize`: the quarter-car DAE of any damper, linearised about
  its static equilibrium at a constant command, as a ``control.StateSpace``
  (python-control), from exact CasADi Jacobians (no finite differences).
* :func:`lqr`: the linear-quadratic regulator of the ideal active
  suspension (``damper('ideal-active')``), designed in relative coordinates
  so that a constant road height needs no constant force. It is the ideal
  active reference a semi-active controller is compared with.

Everything is SI: displacements [m], velocities [m/s], accelerations
[m/s^2], forces [N]. Signs follow the library's conventions (see
:mod:`mrsuspension.model.vehicle`): displacements upward from the static
equilibrium, suspension deflection ``z_b - z_w`` positive in extension, the
damper force positive when it resists extension (the body feels ``-F``).
"""

from __future__ import annotations

import math
import types
from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import control
import numpy as np

from ..checks import BadInput, BadType, finite_number
from ..dampers import damper as make_damper
from ..model.vehicle import QuarterCar, QuarterCarModel

__all__ = ["linearize", "lqr", "LQRDesign", "DEFAULT_OUTPUTS", "DEFAULT_WEIGHTS", "DEFAULT_FORCE_WEIGHT",
           "TYPICAL_VALUES", "RELATIVE_STATES"]

#: Outputs :func:`linearize` gives when asked for none: the three of the
#: ride/handling trade-off.
DEFAULT_OUTPUTS = ("body_acceleration", "suspension_deflection", "tyre_deflection")

#: The output :func:`linearize` adds to the DAE's names: ``z_w - z_r`` [m]
#: (positive when the tyre is extended beyond its static deflection).
TYRE_DEFLECTION = "tyre_deflection"

#: States of the relative-coordinates model of :func:`lqr`, in order:
#: ``q = (z_b - z_w, z_b', z_w - z_r, z_w')``.
RELATIVE_STATES = ("suspension_deflection", "body_velocity", "tyre_deflection", "wheel_velocity")

#: Typical (rms) value of each LQR cost output and of the force, from which
#: the default weights are made by Bryson's rule, ``w = 1 / typical**2``.
#:
#: * ``body_acceleration``: 1 m/s^2, the rms acceleration ISO 2631-1:1997
#:   (Annex C) places between "fairly uncomfortable" (0.5-1 m/s^2) and
#:   "uncomfortable" (0.8-1.6 m/s^2).
#: * ``suspension_deflection``: 0.03 m, a third of a passenger car's ~90 mm
#:   working space to the bump stop (a 3-sigma stroke stays inside).
#: * ``tyre_deflection``: 0.006 m, a third of the thesis car's static tyre
#:   deflection ``(m_b + m_w) g / k_w = 17.7 mm``: a 3-sigma dynamic tyre
#:   load stays below the static load, so the tyre keeps contact.
#: * ``force``: 500 N, a third of the largest force of Spencer's MR damper
#:   (about 1.6 kN at 2.25 V), the device the active reference is compared with.
TYPICAL_VALUES = {"body_acceleration": 1.0, "suspension_deflection": 0.03, "tyre_deflection": 0.006,
                  "force": 500.0}

#: Default output weights of :func:`lqr` (the diagonal of ``W``):
#: ``1 / TYPICAL_VALUES[name]**2``, in s^4/m^2 (acceleration) and 1/m^2.
DEFAULT_WEIGHTS = types.MappingProxyType({name: 1.0 / TYPICAL_VALUES[name] ** 2 for name in DEFAULT_OUTPUTS})

#: Default force weight ``r`` of :func:`lqr` [1/N^2]: ``1 / (500 N)**2``.
DEFAULT_FORCE_WEIGHT = 1.0 / TYPICAL_VALUES["force"] ** 2


# -- linearisation ---------------------------------------------------------------

def _output_names(dae, outputs) -> tuple[str, ...]:
    valid = list(dict.fromkeys([*dae.algebraic_names, *dae.output_names, *dae.state_names, TYRE_DEFLECTION]))
    if outputs is None:
        return DEFAULT_OUTPUTS
    if isinstance(outputs, str):
        outputs = (outputs,)
    try:
        names = tuple(outputs)
    except TypeError:
        raise BadInput(f"outputs must be a sequence of signal names, got {type(outputs).__name__}") from None
    if not names:
        raise BadInput(f"outputs must name at least one signal; valid: {', '.join(valid)}")
    bad = [n for n in names if not isinstance(n, str) or n not in valid]
    if bad:
        raise BadInput(f"outputs: unknown name(s) {', '.join(map(repr, bad))}; valid: {', '.join(valid)}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise BadInput(f"outputs: repeated name(s) {', '.join(dup)}")
    return names


def _signal_expressions(dae, names) -> tuple[ca.SX, ca.SX]:
    """The requested outputs and the ODE right-hand side in ``(t, x, p, u)`` (``z`` eliminated)."""
    g = dae.explicit_algebraic()
    if g is None:
        raise BadInput("model: its algebraic variables are not explicit functions of the states, "
                         "so linearize cannot eliminate them")
    out = dae.eliminate_algebraic(dae.output)
    exprs = {**{n: g[k] for k, n in enumerate(dae.algebraic_names)},
             **{n: out[k] for k, n in enumerate(dae.output_names)},
             **{n: dae.x[k] for k, n in enumerate(dae.state_names)},
             TYRE_DEFLECTION: dae.x[dae.state_names.index("z_w")] - dae.u[dae.input_names.index("road_displacement")]}
    return ca.vertcat(*[exprs[n] for n in names]), dae.eliminate_algebraic(dae.ode)


def linearize(model: QuarterCarModel, command: float = 0.0, *, outputs=None,
              parameters: dict | None = None) -> control.StateSpace:
    """Linearise a quarter car about its static equilibrium.

    The DAE ``x' = f(t, x, z, p, u)``, ``0 = z - g(t, x, p, u)`` (every
    catalogue model has explicit algebraic variables) is reduced to the ODE
    ``x' = f(t, x, g(t, x, p, u), p, u)``, and its Jacobians are taken
    exactly with CasADi (``casadi.jacobian``) at the static equilibrium
    ``x0`` of :meth:`~mrsuspension.model.vehicle.QuarterCarModel.equilibrium` for
    the constant ``command``, road at rest at height 0 (``u0 = (command, 0,
    0)``)::

        dx' = A dx + B du,    dy = C dx + D du

    with ``dx = x - x0``, ``du = u - u0``, ``dy = y - y(x0, u0)``.

    Parameters
    ----------
    model : QuarterCarModel
        Quarter car and damper (any catalogue damper).
    command : float
        Constant damper command of the operating point, in the damper's unit
        (V, A, N for the ideal devices; ignored by a damper without one).
        A command outside the damper's identified range is linearised, with a
        ``RuntimeWarning``, as :func:`~mrsuspension.simulate` does.
    outputs : sequence of str, optional
        Output names, in order: any algebraic variable of the DAE
        (``damper_force`` [N], ``body_acceleration`` [m/s^2],
        ``suspension_deflection`` [m], ``tyre_force`` [N], and the damper's
        own), any explicit output (``mr_force`` [N], ``wheel_acceleration``
        [m/s^2], ``suspension_velocity`` [m/s]), any state, and
        ``tyre_deflection`` = ``z_w - road_displacement`` [m]. Default
        :data:`DEFAULT_OUTPUTS`: ``body_acceleration``,
        ``suspension_deflection``, ``tyre_deflection``. A single name may be
        given as a string.
    parameters : dict, optional
        Parameter overrides ``{name: value in SI}`` of the car or the damper.

    Returns
    -------
    control.StateSpace
        Continuous-time, states named as the DAE's (``z_b, v_b, z_w, v_w``
        and the damper's), inputs ``command``, ``road_displacement`` [m],
        ``road_velocity`` [m/s], outputs named as requested.

    Raises
    ------
    TypeError
        ``model`` is not a :class:`~mrsuspension.model.vehicle.QuarterCarModel`.
    ValueError
        A non-finite ``command``, an unknown, repeated or empty ``outputs``
        (the message lists the valid names), bad ``parameters``
        (:class:`~mrsuspension.model.parameters.ParameterError`, a ValueError).
    RuntimeError
        The static equilibrium does not converge.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> from mrsuspension.control.linear import linearize
    >>> sys = linearize(ms.QuarterCarModel(ms.load_vehicle("thesis"), ms.load_damper("passive")))
    >>> sys.nstates, sys.input_labels
    (4, ['command', 'road_displacement', 'road_velocity'])
    """
    if not isinstance(model, QuarterCarModel):
        raise BadType(f"model must be a QuarterCarModel (for example QuarterCarModel(load_vehicle('thesis'), "
                        f"load_damper('passive'))), got {type(model).__name__}")
    dae = model.dae
    command = finite_number("command", command, model.damper.command.unit or "the damper's command unit")
    names = _output_names(dae, outputs)
    parameters = model.resolve_parameters(parameters)  # checked once
    model.damper.command.warn_outside([command], f"damper {model.damper.name!r}")

    y, f = _signal_expressions(dae, names)
    jac = ca.Function("linearization", [dae.t, dae.x, dae.p, dae.u],
                      [ca.jacobian(f, dae.x), ca.jacobian(f, dae.u), ca.jacobian(y, dae.x), ca.jacobian(y, dae.u)])
    rest = model.equilibrium(command, parameters=parameters, road_height=0.0)
    p = parameters.vector
    A, B, C, D = (np.array(m, dtype=float) for m in jac(0.0, rest["x"], p, [command, 0.0, 0.0]))
    return control.ss(A, B, C, D, states=dae.state_names, inputs=dae.input_names, outputs=list(names),
                      name=f"linearized_{model.damper.model}")


# -- LQR of the ideal active suspension --------------------------------------------

def _weights(weights) -> dict[str, float]:
    if weights is None:
        return dict(DEFAULT_WEIGHTS)
    if not isinstance(weights, Mapping):
        raise BadInput(f"weights must be a dict {{output name: weight}}, got {type(weights).__name__}")
    unknown = [k for k in weights if k not in DEFAULT_WEIGHTS]
    if unknown:
        raise BadInput(f"weights: unknown output(s) {', '.join(map(repr, unknown))}; "
                         f"valid: {', '.join(DEFAULT_WEIGHTS)}")
    units = {"body_acceleration": "s^4/m^2", "suspension_deflection": "1/m^2", "tyre_deflection": "1/m^2"}
    out = dict(DEFAULT_WEIGHTS)
    for k, v in weights.items():
        w = finite_number(f"weights[{k!r}]", v, units[k])
        if w < 0:
            raise BadInput(f"weights[{k!r}] must be >= 0 (in {units[k]}), got {v!r}")
        out[k] = w
    return out


#: ``q = T x - e z_r`` with ``x = (z_b, v_b, z_w, v_w)``: T, and e the road's column.
RELATIVE_TRANSFORM = np.array([[1.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
ROAD_COLUMN = np.array([0.0, 0.0, 1.0, 0.0])


def _relative_model(model: QuarterCarModel, parameters) -> control.StateSpace:
    """The relative-coordinates model of the ideal active car (see :func:`lqr`)."""
    absolute = linearize(model, 0.0, outputs=DEFAULT_OUTPUTS, parameters=parameters)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (absolute.A, absolute.B, absolute.C, absolute.D))
    b_f, b_r, b_v = B[:, 0], B[:, 1], B[:, 2]
    d_f, d_r, d_v = D[:, 0], D[:, 1], D[:, 2]
    Ti = np.linalg.inv(RELATIVE_TRANSFORM)
    lift = Ti @ ROAD_COLUMN  # (1, 0, 1, 0): car lifted with the road
    # translation invariance: a lifted car on a lifted road is at rest, with the same outputs
    for name, resid, scale in (("dynamics", A @ lift + b_r, np.abs(A).max() + np.abs(b_r).max()),
                               ("outputs", C @ lift + d_r, np.abs(C).max() + np.abs(d_r).max())):
        if np.abs(resid).max() > 1e-12 * scale:
            raise RuntimeError(f"the ideal active car's linear {name} are not invariant under a road lift "
                               f"(residual {np.abs(resid).max():.3g}); cannot use relative coordinates")
    Aq = RELATIVE_TRANSFORM @ A @ Ti
    Bq = np.column_stack([RELATIVE_TRANSFORM @ b_f, RELATIVE_TRANSFORM @ b_v - ROAD_COLUMN])
    Cq = C @ Ti
    Dq = np.column_stack([d_f, d_v])
    return control.ss(Aq, Bq, Cq, Dq, states=list(RELATIVE_STATES), inputs=["force", "road_velocity"],
                      outputs=list(DEFAULT_OUTPUTS), name="ideal_active_relative")


@dataclass(frozen=True, eq=False)
class LQRDesign:
    """An LQR state feedback of the ideal active suspension (from :func:`lqr`).

    The force is ``F = -K q`` [N] (positive resists extension) with the
    relative state ``q = (z_b - z_w, z_b', z_w - z_r, z_w')``
    [m, m/s, m, m/s].

    Attributes
    ----------
    K : ndarray, shape (1, 4)
        State-feedback gain in ``q`` coordinates [N/m, N s/m, N/m, N s/m].
    state_names : tuple of str
        ``('suspension_deflection', 'body_velocity', 'tyre_deflection',
        'wheel_velocity')``, the order of ``q``.
    plant : control.StateSpace
        Open-loop relative-coordinates model: states ``q``, inputs ``force``
        [N] and ``road_velocity`` [m/s], outputs ``body_acceleration``
        [m/s^2], ``suspension_deflection`` [m], ``tyre_deflection`` [m].
    poles : ndarray
        Closed-loop poles, eigenvalues of ``A - B_F K`` [1/s].
    weights : dict of str to float
        Output weights used (diagonal of ``W``) [s^4/m^2, 1/m^2, 1/m^2].
    force_weight : float
        Force weight ``r`` used [1/N^2].
    """

    K: np.ndarray
    state_names: tuple[str, ...]
    plant: control.StateSpace
    poles: np.ndarray
    weights: dict[str, float]
    force_weight: float

    def force(self, q):
        """Actuator force ``F = -K q`` [N].

        Parameters
        ----------
        q : array_like, shape (4,) or (4, n)
            Relative state(s) in the order of :attr:`state_names` [m, m/s,
            m, m/s]; columns are samples, as in python-control.

        Returns
        -------
        float or ndarray of shape (n,)
        """
        q = np.asarray(q, dtype=float)
        if q.ndim not in (1, 2) or q.shape[0] != 4:
            raise BadInput(f"q must have shape (4,) or (4, n) (states {', '.join(self.state_names)}), "
                             f"got shape {q.shape}")
        f = -(self.K @ q)
        return float(f[0]) if q.ndim == 1 else f[0]

    def closed_loop(self) -> control.StateSpace:
        """Closed loop from the road velocity to the outputs and the force.

        ``q' = (A - B_F K) q + B_v z_r'``; outputs
        ``y = (C - D_F K) q + D_v z_r'`` (``body_acceleration``,
        ``suspension_deflection``, ``tyre_deflection``) and ``force = -K q``.

        Returns
        -------
        control.StateSpace
            States :attr:`state_names`, input ``road_velocity`` [m/s],
            outputs ``body_acceleration`` [m/s^2], ``suspension_deflection``
            [m], ``tyre_deflection`` [m], ``force`` [N].
        """
        P = self.plant
        A, B, C, D = (np.asarray(m, dtype=float) for m in (P.A, P.B, P.C, P.D))
        b_f, b_v, d_f, d_v = B[:, :1], B[:, 1:], D[:, :1], D[:, 1:]
        return control.ss(A - b_f @ self.K, b_v, np.vstack([C - d_f @ self.K, -self.K]),
                          np.vstack([d_v, [[0.0]]]), states=list(self.state_names), inputs=["road_velocity"],
                          outputs=[*P.output_labels, "force"], name="ideal_active_lqr")


def lqr(car: QuarterCar, weights: Mapping[str, float] | None = None,
        force_weight: float = DEFAULT_FORCE_WEIGHT, *, parameters: dict | None = None) -> LQRDesign:
    """LQR state feedback for the ideal active suspension of a quarter car.

    The car is given ``damper('ideal-active')`` (force = command [N]; the
    car's ``c_b`` stays in parallel) and linearised exactly
    (:func:`linearize`) in absolute states ``x = (z_b, v_b, z_w, v_w)`` with
    inputs ``(F, z_r, z_r')``: ``x' = A x + b_F F + b_r z_r + b_v z_r'``,
    ``y = C x + d_F F + d_v z_r'`` (``d_r = 0`` for these outputs).

    **Relative coordinates.** A constant road height must not need a
    constant force, so the design uses ``q = T x - e z_r``::

        q = (z_b - z_w, v_b, z_w - z_r, v_w),
        T = [[1, 0, -1, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
        e = (0, 0, 1, 0).

    With ``x = T^-1 (q + e z_r)`` and ``l = T^-1 e = (1, 0, 1, 0)`` (the car
    lifted with the road)::

        q' = T A T^-1 q + T b_F F + (T b_v - e) z_r' + T (A l + b_r) z_r
        y  = C T^-1 q   + d_F F   + d_v z_r'         + (C l + d_r) z_r

    A lifted car on a lifted road is at rest with unchanged outputs, so
    ``A l + b_r = 0`` and ``C l + d_r = 0`` (checked to round-off): the road
    height drops out, and the road *velocity* is the only disturbance (it
    enters ``(z_w - z_r)'``, and the wheel through ``c_w``).

    **Cost.** ``J = integral of y' W y + r F^2 dt`` with ``y =
    (body_acceleration, suspension_deflection, tyre_deflection)``, ``W =
    diag(weights)``, ``r = force_weight``. The body acceleration depends on
    ``F`` directly (``d_F = (-1/m_b, 0, 0)``), so ``y = C_q q + d_F F``
    gives the cross-weighted problem ``Q = C_q' W C_q``, ``R = d_F' W d_F +
    r``, ``N = C_q' W d_F``, solved by ``control.lqr(A_q, b_Fq, Q, R, N)``.

    Parameters
    ----------
    car : QuarterCar
        Vehicle (for example ``load_vehicle('thesis')``).
    weights : dict of str to float, optional
        Output weights, the diagonal of ``W``, by name:
        ``body_acceleration`` [s^4/m^2], ``suspension_deflection`` [1/m^2],
        ``tyre_deflection`` [1/m^2]; each >= 0. Names not given keep their
        default, :data:`DEFAULT_WEIGHTS`: Bryson's rule ``1 / typical**2``
        with typical rms values 1 m/s^2, 0.03 m and 0.006 m (sources in
        :data:`TYPICAL_VALUES`: an ISO 2631-1 comfort level, a third of the
        working space, a third of the thesis car's static tyre deflection).
    force_weight : float
        ``r`` [1/N^2], >= 0. Default :data:`DEFAULT_FORCE_WEIGHT` = ``1 /
        (500 N)**2``, a third of Spencer's MR damper's largest force. A
        larger ``r`` gives a gentler, smaller gain.
    parameters : dict, optional
        Overrides ``{name: value in SI}`` of the car's parameters.

    Returns
    -------
    LQRDesign

    Raises
    ------
    TypeError
        ``car`` is not a :class:`~mrsuspension.model.vehicle.QuarterCar`.
    ValueError
        Unknown weight names (the message lists the valid ones), negative
        or non-finite weights, a zero effective force weight ``R`` (both
        ``force_weight`` and the body-acceleration weight zero), bad
        ``parameters``.

    Notes
    -----
    With the defaults on the thesis car, for a white road velocity (ISO 8608
    roads), the rms body acceleration is about 0.69 times the passive car's,
    the suspension travel 0.88 times and the dynamic tyre deflection 1.05
    times, with an rms force 0.59 times that of the passive ``c_b``.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> design = ms.lqr("passenger-car")
    >>> design.K.shape, design.state_names[0]
    ((1, 4), 'suspension_deflection')
    """
    from ..model.presets import as_vehicle  # a preset's name is read
    car = as_vehicle(car, "car")
    if not isinstance(car, QuarterCar):
        raise BadType(f"car must be a QuarterCar (for example load_vehicle('thesis')), got {type(car).__name__}")
    w = _weights(weights)
    r = finite_number("force_weight", force_weight, "1/N^2")
    if r < 0:
        raise BadInput(f"force_weight must be >= 0 (in 1/N^2), got {force_weight!r}")
    model = QuarterCarModel(car, make_damper("ideal-active"))
    plant = _relative_model(model, parameters)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (plant.A, plant.B, plant.C, plant.D))
    b_f, d_f = B[:, :1], D[:, :1]
    W = np.diag([w[n] for n in DEFAULT_OUTPUTS])
    Q = C.T @ W @ C
    R = d_f.T @ W @ d_f + r
    N = C.T @ W @ d_f
    if not R[0, 0] > 0 or not math.isfinite(R[0, 0]):
        raise BadInput("force_weight: the force must cost something; give force_weight > 0 or a positive "
                         "body_acceleration weight")
    K, _, poles = control.lqr(A, b_f, Q, R, N)
    K = np.array(K, dtype=float).reshape(1, 4)
    poles = np.array(poles)
    K.setflags(write=False)
    poles.setflags(write=False)
    return LQRDesign(K=K, state_names=RELATIVE_STATES, plant=plant, poles=poles,
                     weights=w, force_weight=r)
