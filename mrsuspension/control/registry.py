"""The controllers by name: what ``compare``, ``tune`` and ``export`` run
(``'skyhook+sfm'``, ``'lqr+sfm'``, ``'nmpc'``, ``'passive'``...), and
:func:`controller`, which builds any of them, designing on the car where
the law needs it (LQR, MPC, the nonlinear MPC).

The names are listed in :mod:`mrsuspension.control.comparison` and by
``mrsuspension controllers``."""

from __future__ import annotations

from ..checks import BadInput, BadType
from ..dampers import Damper, damper as make_damper
from ..model.vehicle import QuarterCar
from .estimation import ESTIMATED_SUFFIX
from .feedback import DEFAULT_PERIOD, command_range
from .laws import constant, controller as compose_layers, Controller, DAMPER_LAWS, direct, lqr_law, no_force, SYSTEM_LAWS

__all__ = ["controller", "controller_by_name", "controller_names", "controller_list", "with_estimated",
           "DEFAULT_CONTROLLERS", "NMPC_NAMES"]

#: What :func:`compare` runs when no controllers are named.
DEFAULT_CONTROLLERS = ("passive", "mr-constant", "active-lqr", "skyhook+sfm", "modified-skyhook+sfm",
                       "groundhook+hsf", "hybrid+sfm", "lqr+sfm", "skyhook+ideal", "lqr+ideal",
                       "modified-skyhook+inverse", "mpc+sfm")


#: The nonlinear MPC's names and their observers (control.nmpc.nmpc_controller); a name ending in
#: ``-preview`` is the NMPC with the road ahead known (control.nmpc.nmpc(..., preview=True)).
NMPC_NAMES = {"nmpc": "model", "nmpc-predicted": "predicted", "nmpc-ekf": "ekf", "nmpc-preview": "model"}


def controller_by_name(name: str, car: QuarterCar, damper: Damper, command: float = 0.0,
                       period: float = DEFAULT_PERIOD, *, check_only: bool = False, sensors=None,
                       road_class: str = "C", speed: float = 20.0,
                       command_parameters: bool = True) -> tuple[Controller, Damper]:
    """The controller and the damper a comparison name runs.

    Returns
    -------
    (Controller, Damper)
        The damper is the given one, the passive car's, or an ideal device.

    Raises
    ------
    ValueError
        An unknown name, saying which exist.

    With ``check_only`` the name is checked and nothing is built (no LQR
    or MPC design): ``(None, None)``. ``sensors``, ``road_class`` and
    ``speed`` are the Kalman filter's design of a ``...+kalman`` name
    (:func:`~mrsuspension.control.estimation.estimated`). With
    ``command_parameters`` (the default) SFM's and HSF's ``v_max`` is a
    parameter, at the top of the damper's command range and bounded by it
    (:meth:`~mrsuspension.control.laws.Controller.on_damper`): the same law,
    and a tuner can move it; without, the law reads the range's top.
    """
    if not isinstance(name, str):
        raise BadType(f"a controller name must be a str, got {type(name).__name__}")
    if name.endswith(ESTIMATED_SUFFIX):
        base = name[:-len(ESTIMATED_SUFFIX)]
        if base.count("+") != 1 or base.endswith(ESTIMATED_SUFFIX):
            raise BadInput(f"unknown controller {name!r}: {ESTIMATED_SUFFIX} follows a SYSTEM+DAMPER name, for "
                           f"example skyhook+sfm{ESTIMATED_SUFFIX}")
        ctrl, plant = controller_by_name(base, car, damper, command, period, check_only=check_only,
                                         command_parameters=command_parameters)
        if check_only:
            return None, None
        from .estimation import estimated
        return estimated(ctrl, car, sensors, period=period, road_class=road_class, speed=speed), plant
    if check_only:
        if name in ("passive", "mr-constant", "active-lqr", *NMPC_NAMES):
            return None, None
    if name == "passive":
        # the car's own damper: the passive car the semi-active one is compared with
        return compose_layers(no_force(), constant(0.0)), make_damper(
            "passive", {"c": car.c_b}, name="passive", source=f"c_b of vehicle {car.name}")
    if name == "mr-constant":
        return compose_layers(no_force(), constant(command)), damper
    if name == "active-lqr":
        from .linear import lqr  # python-control's import costs a second: only for the rows using it
        return compose_layers(lqr_law(lqr(car).K, name="lqr"), direct("ideal-active")), None
    if name in NMPC_NAMES:
        # its output is the damper's command: no damper controller is paired with it
        from .nmpc import nmpc, nmpc_controller
        return nmpc_controller(nmpc(car, damper, period=period, preview=name.endswith("-preview")),
                               NMPC_NAMES[name]), damper
    system, sep, layer = name.partition("+")
    systems = [*SYSTEM_LAWS, "lqr", "mpc", "mpc-preview", "mpc-control"]
    if not sep or system not in systems or layer not in DAMPER_LAWS or layer == "active":
        raise BadInput(f"unknown controller {name!r}: give passive, mr-constant, active-lqr, "
                         f"{', '.join(NMPC_NAMES)} or SYSTEM+DAMPER with SYSTEM one of {', '.join(systems)} and DAMPER "
                         f"one of {', '.join(k for k in DAMPER_LAWS if k != 'active')} (with {ESTIMATED_SUFFIX} after "
                         f"it: on a Kalman filter's estimates)")
    if check_only:
        return None, None
    if system == "lqr":
        from .linear import lqr
        law = lqr_law(lqr(car).K, clip=True)
    elif system in ("mpc", "mpc-preview"):
        from .mpc import mpc, mpc_law
        law = mpc_law(mpc(car, period=period), preview=system == "mpc-preview")
    elif system == "mpc-control":
        from .mpc import mpc_control, mpc_control_law
        law = mpc_control_law(mpc_control(car, period=period))
    else:
        law = SYSTEM_LAWS[system]()
    ctrl = compose_layers(law, DAMPER_LAWS[layer]())
    return (on_damper(ctrl, damper) if command_parameters else ctrl), damper


def on_damper(ctrl: Controller, damper) -> Controller:
    """``ctrl`` with the parameters its damper layer declares from the
    damper's command range (SFM's and HSF's ``v_max``, at the range's top:
    the same law), for a damper that takes a command in an identified range."""
    spec = getattr(damper, "command", None)
    if spec is None or not getattr(spec, "identified", False):
        return ctrl
    return ctrl.on_damper(*command_range(spec))


def controller_names() -> list[tuple[str, str]]:
    """Every controller name :func:`compare` runs, with what it is."""
    from .laws import DAMPER_LAWS as dl, SYSTEM_LAWS as sl
    out = [("passive", "the passive suspension of eq. 3.1 (the reference row)"),
           ("mr-constant", "the MR damper held at --command (default 0)"),
           ("active-lqr", "ideal active actuator with the LQR law (reads the tyre deflection)"),
           ("nmpc", "nonlinear MPC on the damper model, the command planned directly (reads the model's states)"),
           ("nmpc-predicted", "the same, the damper's internal states from its own prediction (no estimator)"),
           ("nmpc-ekf", "the same from an extended Kalman filter on what a car measures"),
           ("nmpc-preview", "nmpc with an ideal preview of the road's height and velocity over its horizon")]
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
    # any SYSTEM+DAMPER takes the suffix; the default MR rows are listed
    for name in DEFAULT_CONTROLLERS:
        if "+" in name:
            out.append((name + ESTIMATED_SUFFIX, f"{name} on a Kalman filter's estimates from production sensors"))
    return out


#: Controllers that drive the real MR damper (not a reference device).
MR_LAYERS = ("sfm", "sfm-thesis", "hsf", "inverse")


def is_mr(name: str) -> bool:
    if name.endswith(ESTIMATED_SUFFIX):  # the same controller on estimated states
        name = name[:-len(ESTIMATED_SUFFIX)]
    return name == "mr-constant" or name in NMPC_NAMES or name.partition("+")[2] in MR_LAYERS


def with_estimated(names) -> list[str]:
    """``names`` with each MR controller of a system and a damper law
    (``skyhook+sfm``...) followed by the same on estimated states
    (``skyhook+sfm+kalman``), for a table of the cost of estimation; the
    default set for ``None``."""
    names = controller_list(names)
    out = []
    for n in names:
        out.append(n)
        if n.count("+") == 1 and n.partition("+")[2] in MR_LAYERS and n + ESTIMATED_SUFFIX not in names:
            out.append(n + ESTIMATED_SUFFIX)
    return out


def controller_list(controllers) -> list[str]:
    """``controllers`` as a list of distinct names (the default set for
    None); a string, a non-sequence, a non-name or a repeated name is
    refused, naming it."""
    if controllers is None:
        return list(DEFAULT_CONTROLLERS)
    if isinstance(controllers, (str, bytes)):
        raise BadType(f"controllers must be a list of names, got the string {controllers!r}: give "
                      f"[{controllers!r}] for one controller"[:300])
    try:
        names = list(controllers)
    except TypeError:
        raise BadType(f"controllers must be a list of names such as ['passive', 'skyhook+sfm'], "
                      f"got {type(controllers).__name__}") from None
    if not names or not all(isinstance(n, str) for n in names):
        raise BadInput(f"controllers must be a non-empty list of names, got {controllers!r}"[:300])
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise BadInput(f"controllers: {', '.join(map(repr, repeated))} given more than once; each controller "
                       f"runs once per road and seed")
    return names


def controller(system, damper=None, *, car: QuarterCar | None = None, mr: Damper | str | None = None,
               period: float = DEFAULT_PERIOD, **values) -> Controller:
    """Any controller, by its name or from its two layers.

    Parameters
    ----------
    system : SystemLaw or str
        A system law, or its name (``'skyhook'``), or a whole name as
        ``compare`` writes it (``'skyhook+sfm'``, ``'lqr+sfm'``,
        ``'nmpc'``, ``'skyhook+sfm+kalman'``; ``mrsuspension controllers``
        lists them).
    damper : DamperLaw or str, optional
        The damper controller (``'sfm'``, ``'hsf'``, ``'inverse'``...) when
        ``system`` names only the system law.
    car : QuarterCar, optional
        The car the law is designed on, for the names whose law needs it:
        ``lqr`` and ``active-lqr`` (the LQR gain), the MPCs, ``nmpc``,
        ``+kalman`` (the filter). A vehicle preset's name is read.
    mr : Damper or str, optional
        The MR damper the nonlinear MPC plans with (``nmpc``...): a damper
        or its preset's name.
    period : float
        Control period [s] of the designs that are discrete (the MPCs, the
        filter); default 1 ms.
    **values : float
        Parameter values of either layer (``c_sky=4000``...).

    Returns
    -------
    Controller

    Raises
    ------
    BadInput
        An unknown name (saying which exist), ``passive`` (a damper, not a
        controller), or a name needing ``car`` (or ``mr``) without it.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> ms.controller("skyhook+sfm").name
    'skyhook+sfm'
    >>> ms.controller("lqr", "sfm", car=ms.load_vehicle("passenger-car")).name
    'lqr+sfm'
    """
    from ..model.presets import as_damper, as_vehicle
    if isinstance(system, str) and isinstance(damper, str):
        system, damper = f"{system}+{damper}", None
    if not isinstance(system, str) or damper is not None:
        return compose_layers(system, damper, **values)
    base, _, layer = system.partition("+")
    if layer in DAMPER_LAWS and base in SYSTEM_LAWS:
        return compose_layers(system, None, **values)  # needs nothing of the car
    if system == "passive":
        raise BadInput("controller 'passive' is the car's own damper, not a law: simulate the car with "
                       "ms.damper('passive', {'c': car.c_b}) and no controller")
    controller_by_name(system, None, None, check_only=True)  # an unknown name, refused as compare refuses it
    if car is None:
        raise BadInput(f"controller {system!r} is designed on the car: give car= (a QuarterCar or a vehicle "
                       f"preset's name)")
    car = as_vehicle(car, "car")
    if system in NMPC_NAMES and mr is None:
        raise BadInput(f"controller {system!r} plans with the MR damper's model: give mr= (a damper or its "
                       f"preset's name)")
    plant = as_damper(mr, "mr") if mr is not None else None
    ctrl, _ = controller_by_name(system, car, plant, period=period)
    return ctrl.with_values(**values) if values else ctrl
