"""The two steppers: the adaptive kernel (:class:`Kernel`, one IDAS/CVODES
integrator per DAE, built once, reused) and the fixed implicit step
(:func:`fixed_step`, a compiled two-stage SDIRK).

The adaptive integrator of :func:`~mrsuspension.simulate`,
:func:`~mrsuspension.simulation.hysteresis.loop`, synthetic tests and the closed loop's
``integration='adaptive'`` is a :class:`Kernel`; the closed loop's default
and the fit step with :func:`fixed_step` (a compiled L-stable SDIRK, whose
steps, unlike an error-controlled solver's, do not move with the
parameters, so the fit's sensitivities are those of one smooth function).
Around :func:`fixed_step` this module also gives the times of its stages
(:func:`stage_times`), where a consumer reads its inputs (the road, the
measured stroke), and the test of a converged step (:func:`converged`);
:mod:`~mrsuspension.simulation.blocks` repeats a consumer's interval over
compiled blocks, keeps them and calls them on numpy arrays. The consumers
write one interval of their own (the fit a measured interval,
:mod:`~mrsuspension.identify.problem`; the closed loop a control period,
:mod:`~mrsuspension.control.feedback`) and hand it to these.

A kernel takes a :class:`~mrsuspension.model.dae.DAE` whose inputs
are held constant over each call (a damper command, sampled and held) and
integrates it from any start time over any interval, with the start time,
the held inputs and the parameters (the road piece included) passed as
numbers: nothing is rebuilt between calls.

How
---
Time is shifted, ``t = t_a + tau``, with the start ``t_a`` a parameter, so
one integrator serves every interval with the same output offsets (a uniform
grid of ``m`` steps ``dt`` is one integrator whatever ``t_a``). Time is not
rescaled: the solver then takes the same steps over ``[t_a, t_a + 1 s]``
whether the segment ends there or later, so a change of command at ``t_1``
leaves every result up to the solver's last step before ``t_1`` unchanged
to the last bit (the samples after that step differ at the tolerance).

Every call is an exact restart. IDAS needs a state derivative consistent
with the state to start from. CasADi passes ``xdot = 0`` (wrong unless the
system is at rest: the first steps fail the error test, and at tight
tolerances repeatedly, until IDAS gives up) or, with ``calc_ic``, has
IDACalcIC solve for it, a Newton solve at every call whose step is scaled
by the output grid. The kernel instead makes the start consistent by
construction: it integrates ``s = x - phi(t - t_a) xdot_a`` with
``phi(t) = delta tanh(t / delta)``: ``s`` starts at ``x_a`` with zero
derivative (so IDAS's start is consistent), ``x`` is recovered exactly from
``s``, and the shift is bounded by ``delta |xdot_a|`` (``delta`` = 20 ms), so
IDAS's error weights, which scale with ``|s|``, stay those of ``x``.
``xdot_a`` and consistent algebraic variables come from the model at ``t_a``
(explicitly when each residual has the form ``z - g``, else by Newton).
Algebraic variables that are explicit (each residual of the form ``z - g``,
as in every model of the catalogue) are eliminated before the solver sees
them: IDAS and CVODES integrate the states alone, and the algebraic
variables are evaluated from the error-controlled states at the outputs.
Only implicit ones are IDAS unknowns. CVODES needs no derivative to restart.

A restart costs about 15 solver steps (a BDF method starts at first order
with small steps); a command that changes at every 1 ms sample therefore
costs about 15 times a constant one (see :func:`~mrsuspension.simulation.simulator.simulate`).
Each restart's error is within the tolerance, but a thousand of them add
up to more than one uninterrupted run's (measured: 17 times on the wheel
velocity of a Bingham car at rtol 1e-9), still at the tolerance's order,
where CasADi's own continuation across changes was at 100 rtol.
:meth:`Kernel.steps` runs many such intervals inside CasADi in one call.

Solver failures become :class:`SimulationError` here, in one place, with the
solver's status, the time it failed at and what to try.
"""

from __future__ import annotations

import io
import math
import numbers
import re
import sys
from typing import Sequence

import casadi as ca
import numpy as np

from ..cache import BoundedCache
from ..checks import BadInput, BadType, MRSuspensionError, as_float, positive_integer, positive_number, shown
from ..model.dae import DAE

__all__ = ["Kernel", "SimulationError", "SOLVERS", "check_tolerances", "RESTART_SCALE", "fixed_step",
           "DEFAULT_SUBSTEPS", "SDIRK_GAMMA", "NEWTON_TOLERANCE", "stage_times", "converged"]

SOLVERS = ("idas", "cvodes")

#: ``delta`` of the restart shift [s]: long against a solver step, short
#: against the model's motion.
RESTART_SCALE = 0.02

#: Largest max_steps SUNDIALS takes (a C long on every platform CasADi ships).
MAX_STEPS = 2 ** 31 - 1

#: Tolerances below these cannot be met in double precision by states in m,
#: m/s and V; IDAS then fails with messages that say nothing about tolerances.
RTOL_MIN = 1e-14
ATOL_MIN = 1e-16

_ADVICE = {
    "TOO_MUCH_WORK": "the solver hit max_steps: raise max_steps, loosen rtol/atol, or increase "
                     "the damper's smoothing (a very small velocity scale makes the model stiff)",
    "TOO_MUCH_ACC": "the requested accuracy is below machine precision: loosen rtol/atol",
    "ERR_FAIL": "repeated error-test failures: the model is very stiff or non-smooth here; increase the "
                "damper's smoothing, loosen rtol/atol, or check the road and command for jumps",
    "CONV_FAIL": "the Newton iteration failed repeatedly: check parameters for non-physical values, "
                 "increase smoothing, or loosen tolerances",
    "LSETUP_FAIL": "the linear solver setup failed: the Jacobian may be singular (a zero mass or "
                   "c0 + c1 = 0?)",
    "LSOLVE_FAIL": "the linear solve failed: the Jacobian may be singular",
    "RES_FAIL": "the residual returned NaN or Inf: check parameters and the command range",
    "RHSFUNC_FAIL": "the right-hand side returned NaN or Inf: check parameters and the command range",
    "IC_FAIL": "consistent initial conditions could not be found: check the initial state",
    "NAN_STATE": "the states became NaN or Inf: check parameters and the command range",
    "START_FAIL": "no consistent algebraic variables at the start: check the initial state and parameters",
}

_STAT_KEYS = ("nsteps", "nfevals", "nlinsetups", "netfails", "nniters", "nncfails")


class SimulationError(MRSuspensionError, RuntimeError):
    """The integrator failed; carries its status, when, and what to try.

    Attributes
    ----------
    status : str
        The solver's own return flag (for example ``'IDA_TOO_MUCH_WORK'``).
    t_failed : float
        Time at which the solver stopped [s] (the start of the interval it
        failed in when the solver does not say).
    advice : str
        What to try.
    """

    def __init__(self, status: str, t_failed: float, advice: str, detail: str = ""):
        self.status, self.t_failed, self.advice, self.detail = status, t_failed, advice, detail
        msg = f"integration failed at t = {t_failed:.6g} s with status {status}: {advice}"
        if detail:
            msg += f"\nsolver said: {detail}"
        super().__init__(msg)


def check_tolerances(rtol, atol, max_steps) -> tuple[float, float, int]:
    """Check solver settings; return them as ``float, float, int``.

    Parameters
    ----------
    rtol : float
        Relative tolerance, in ``[1e-14, 1)``.
    atol : float
        Absolute tolerance (units of the states: m, m/s, V...), in ``[1e-16, 1)``.
    max_steps : int
        Maximum solver steps between two output times, a positive integer.

    Raises
    ------
    ValueError
        Naming the setting and the accepted range.
    """
    out = []
    for name, tol, low in (("rtol", rtol, RTOL_MIN), ("atol", atol, ATOL_MIN)):
        x = as_float(tol)
        if x is None or not (math.isfinite(x) and low <= x < 1):
            raise ValueError(f"{name} must be a number in [{low:g}, 1), got {shown(tol)}"
                             + (": tolerances below double precision cannot be met" if x is not None and 0 < x < low
                                else ""))
        out.append(x)
    if isinstance(max_steps, (bool, np.bool_)) or not isinstance(max_steps, numbers.Integral) or \
            not 1 <= max_steps <= MAX_STEPS:
        raise ValueError(f"max_steps must be an integer in [1, {MAX_STEPS}], got {shown(max_steps)}")
    return out[0], out[1], int(max_steps)


class _SolverOutput:
    """Catch what SUNDIALS prints during a call (CasADi sends it to Python's
    ``sys.stderr``), to put the time of a failure into the exception instead
    of on the user's terminal."""

    def __enter__(self):
        self._saved = sys.stderr
        self._buffer = io.StringIO()
        sys.stderr = self._buffer
        return self

    def __exit__(self, *exc):
        sys.stderr = self._saved
        return False

    def text(self) -> str:
        return self._buffer.getvalue()


def _interrupted(exc: BaseException, solver_text: str = "") -> bool:
    """Whether a CasADi error is Ctrl-C: CasADi checks for it inside the
    solver's callbacks and fails the call, saying so in the error or in what
    the callback printed; a conversion interrupted in numpy chains it."""
    if "KeyboardInterrupt" in str(exc) + solver_text:
        return True
    seen = exc
    while seen is not None:
        if isinstance(seen, KeyboardInterrupt):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


def _failure(exc: Exception, solver_text: str, t_a: float) -> SimulationError:
    """The SimulationError of a solver exception, with the solver's own report in the run's time."""
    text = str(exc)
    m = re.search(r'returned "?((?:IDA|CV)_[A-Z_]+)', text)
    status = m.group(1) if m else "UNKNOWN"
    key = status.split("_", 1)[1] if "_" in status else status
    advice = _ADVICE.get(key, "see the solver message below; try loosening tolerances or "
                              "increasing the damper's smoothing")
    t_failed = t_a
    # the solver's own report: its last distinct lines, not CasADi's repeated warnings
    lines = [" ".join(line.split()) for line in solver_text.splitlines() if line.strip()]
    said = next((line for line in reversed(lines) if re.search(r"\bt = [-+0-9.eE]+", line)), "")
    tm = re.search(r"\bt = ([-+0-9.eE]+)", said)
    if tm:
        t_failed = t_a + float(tm.group(1))
        # the solver counts from the start of the call: say the run's time
        said = said.replace(tm.group(0), f"t = {t_failed:.6g} s", 1).replace(", ,", ",")
    elif lines:
        said = lines[-1]
    if len(said) > 300:
        said = said[:297] + "..."
    detail = said or (text.strip().splitlines()[-1] if text.strip() else "")
    return SimulationError(status, t_failed, advice, detail)


#: options the kernel sets from its own arguments or needs as they are (the output grid is its own)
_KERNEL_OWNS = {"abstol": "atol", "reltol": "rtol", "max_num_steps": "max_steps", "grid": None,
                "output_t0": None, "t0": None, "tf": None}


def check_solver_options(solver: str, options) -> dict:
    """``options`` for CasADi's ``integrator`` (IDAS or CVODES: its
    documentation names them, for example ``max_order``,
    ``max_step_size``, ``newton_scheme``, ``linear_solver``), checked
    before any work: a dict of names to numbers, strings or booleans, none
    that the kernel sets from its own arguments, each accepted by CasADi on
    a one-state problem (an unknown name or a wrong value is refused here,
    not at the first step of a long run)."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise BadType(f"solver_options must be a dict {{name: value}} of {solver.upper()} options, got {options!r}")
    for k, v in options.items():
        if not isinstance(k, str) or not isinstance(v, (bool, int, float, str)):
            raise BadType(f"solver_options: {k!r} = {v!r}: each option must be a name (str) with a number, a "
                          f"string or a boolean")
        if k in _KERNEL_OWNS:
            own = _KERNEL_OWNS[k]
            raise BadInput(f"solver_options: {k!r} is set by the kernel" + (f": give {own}= instead" if own else
                                                                           " from the output times"))
    x = ca.MX.sym("x")
    try:
        ca.integrator("probe", solver, {"x": x, "ode": -x}, 0.0, [1.0], dict(options))
    except RuntimeError as exc:
        # CasADi's first line says what, after its source location ('.../options.cpp:255: Unknown option: x')
        said = [re.sub(r"^.*?\.cpp:\d+:\s*", "", ln).strip() for ln in str(exc).splitlines() if ln.strip()]
        said = [ln for ln in said if ln and not ln.startswith(("Error calling", "Assertion"))]
        raise BadInput(f"solver_options {options!r}: CasADi's {solver} refuses them ("
                       f"{said[0] if said else 'an invalid option'})") from None
    return dict(options)


class Kernel:
    """Integrate a DAE with held inputs over any interval, exactly restarted.

    Parameters
    ----------
    dae : DAE
        The model. Its inputs are held constant over each call.
    solver : {'idas', 'cvodes'}
        Where every residual has the form ``z - g(t, x, p, u)`` either solver
        integrates the states alone and ``z`` is evaluated from them. Only
        IDAS takes implicit algebraic variables, as unknowns of its own.
    rtol, atol : float
        Solver tolerances (see :func:`check_tolerances`).
    max_steps : int
        Maximum solver steps between two output times.
    suppress_algebraic : bool
        IDAS with implicit algebraic variables: leave them out of the error
        test (default), or control their error too (more steps). Without it
        they are only as accurate as the Newton iteration. Explicit ones are
        not solver unknowns, so this does not apply to them.
    max_step : float, optional
        Largest solver step [s] (default: none). For a model with a sharp
        event the error estimate can step over, such as a tyre touching down.

    Notes
    -----
    Integrators are built lazily, one per grid of output offsets, and the
    last eight are kept: a uniform grid of ``m`` steps ``dt`` is one
    integrator for any start time. Building one takes about 2 ms.
    """

    def __init__(self, dae: DAE, *, solver: str = "idas", rtol: float = 1e-6, atol: float = 1e-9,
                 max_steps: int = 200_000, suppress_algebraic: bool = True, max_step: float | None = None,
                 options: dict | None = None):
        if not isinstance(solver, str) or solver not in SOLVERS:
            raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
        self.options = check_solver_options(solver, options)
        self.rtol, self.atol, self.max_steps = check_tolerances(rtol, atol, max_steps)
        self.dae, self.solver, self.suppress_algebraic = dae, solver, bool(suppress_algebraic)
        self.nx, self.nz, self.np, self.nu = dae.x.numel(), dae.z.numel(), dae.p.numel(), dae.u.numel()
        self.ny = dae.output.numel()
        g = dae.explicit_algebraic()
        if solver == "cvodes" and g is None:
            raise ValueError("solver 'cvodes' needs algebraic variables that are explicit functions of the "
                             "states: this model's are implicit; use 'idas'")
        self._g = g
        # explicit algebraic variables are eliminated: the solver integrates the
        # states alone (fewer unknowns, one evaluation of g per residual) and
        # they are evaluated from the states; IDAS carries only implicit ones
        self._solver_z = solver == "idas" and g is None and self.nz > 0
        self._t_scale = 0.0
        self.max_step = None if max_step is None else positive_number("max_step", max_step, "s")
        self._integrators = BoundedCache(8)  # a non-uniform grid would build one per chunk
        self._build_functions()

    # -- symbolic pieces ------------------------------------------------------
    def _build_functions(self) -> None:
        d = self.dae
        if self._g is not None:
            z_start = self._g
        else:
            # Newton on the residuals from a guess: implicit internal algebraics
            zg = ca.SX.sym("zg", self.nz)
            res = ca.Function("res", [d.z, ca.vertcat(d.t, d.x, d.p, d.u)], [d.alg])
            newton = ca.rootfinder("z_start", "newton", res, {"abstol": 1e-12, "error_on_fail": True})
            z_start = newton(zg, ca.vertcat(d.t, d.x, d.p, d.u))
        guess = ca.SX.sym("zg", self.nz) if self._g is not None else zg
        xdot = ca.substitute(d.ode, d.z, z_start)
        # dz/dt along the solution: 0 = d alg / dt = A_t + A_x xdot + A_z zdot
        a_z = ca.jacobian(d.alg, d.z)
        a_tx = ca.mtimes(ca.jacobian(d.alg, d.x), d.ode) + ca.jacobian(d.alg, d.t)
        zdot = -ca.solve(a_z, a_tx) if self.nz else ca.SX(0, 1)
        zdot = ca.substitute(zdot, d.z, z_start)
        self._start = ca.Function("start", [d.t, d.x, guess, d.p, d.u], [z_start, xdot, zdot])
        # explicit algebraics are evaluated from the states; implicit ones are
        # taken as given (from the solver)
        z = self._g if self._g is not None else d.z
        self._signals = ca.Function("signals", [d.t, d.x, d.z, d.p, d.u], [z, ca.substitute(d.output, d.z, z)])

    def _shifted(self) -> dict:
        """The DAE dictionary in time from the call's start (and, for IDAS, the
        restart-shifted unknowns)."""
        d = self.dae
        ta, tau, delta = ca.SX.sym("t_a"), ca.SX.sym("tau"), ca.SX.sym("delta")
        s = ca.SX.sym("s", self.nx)
        t = ta + tau
        if self.solver == "cvodes":
            rhs = ca.substitute(d.eliminate_algebraic(d.ode), ca.vertcat(d.t, d.x), ca.vertcat(t, s))
            return {"t": tau, "x": s, "p": ca.vertcat(d.p, ta, d.u), "ode": rhs}
        v0, w0 = ca.SX.sym("v0", self.nx), ca.SX.sym("w0", self.nz)
        if not self._solver_z:
            th = ca.tanh(tau / delta)
            rhs = ca.substitute(d.eliminate_algebraic(d.ode), ca.vertcat(d.t, d.x), ca.vertcat(t, s + delta * th * v0))
            return {"t": tau, "x": s, "p": ca.vertcat(d.p, ta, d.u, v0, w0, delta), "ode": rhs - (1 - th * th) * v0}
        th = ca.tanh(tau / delta)
        # the solver's unknowns are the shifted s and w (see the module notes)
        w = ca.SX.sym("w", self.nz)
        x, z = s + delta * th * v0, w + delta * th * w0
        sub = (ca.vertcat(d.t, d.x, d.z), ca.vertcat(t, x, z))
        out = {"t": tau, "x": s, "p": ca.vertcat(d.p, ta, d.u, v0, w0, delta),
               "ode": ca.substitute(d.ode, *sub) - (1 - th * th) * v0}
        if self.nz:
            out["z"], out["alg"] = w, ca.substitute(d.alg, *sub)
        return out

    def _integrator(self, offsets: np.ndarray) -> tuple[ca.Function, np.ndarray]:
        """The integrator for output times ``t_a + offsets``, and the offsets it uses.

        Offsets a uniform step apart share one integrator per (count, step);
        they are matched to 1e-9 of the step, far below any output step's
        meaning and far above the rounding of ``t_k - t_a``.
        """
        m = offsets.size
        step = float(offsets[-1]) / m
        # t_k - t_a carries the rounding of t_k: far from t = 0 that is more than 1e-9 of a step
        slack = max(1e-9 * step, 8 * np.finfo(float).eps * float(np.max(np.abs(offsets))) + 8 * np.finfo(float).eps
                    * abs(self._t_scale))
        uniform = m == 1 or float(np.max(np.abs(offsets - step * np.arange(1, m + 1)))) <= slack
        key = (m, float(f"{step:.12g}")) if uniform else tuple(float(f"{o:.12g}") for o in offsets)
        if key in self._integrators:
            return self._integrators.get_or_make(key, None)
        grid = key[1] * np.arange(1, m + 1) if uniform else np.asarray(key, dtype=float)
        opts = {"abstol": self.atol, "reltol": self.rtol, "max_num_steps": self.max_steps}
        if self.max_step is not None:
            opts["max_step_size"] = self.max_step
        if self.solver == "idas":
            # the start is consistent by construction (see the module notes)
            opts["calc_ic"] = False
            if self._solver_z:
                opts["suppress_algebraic"] = self.suppress_algebraic
        opts.update(self.options)
        if "_dict" not in self.__dict__:
            self._dict = self._shifted()
        hit = (ca.integrator("kernel", self.solver, self._dict, 0.0, grid.tolist(), opts), grid)
        self._integrators[key] = hit
        return hit

    # -- numeric use ----------------------------------------------------------
    def start(self, t: float, x, p, u, z_guess=None) -> tuple[np.ndarray, np.ndarray]:
        """Consistent algebraic variables and the state derivative at ``(t, x)``."""
        zg = np.zeros(self.nz) if z_guess is None else z_guess
        try:
            z, xdot, zdot = self._start(t, x, zg, p, u)
        except (RuntimeError, SystemError) as exc:
            if _interrupted(exc):
                raise KeyboardInterrupt from None
            raise SimulationError("START_FAIL", t, _ADVICE["START_FAIL"], str(exc).strip().splitlines()[-1]) from None
        self._zdot = np.asarray(zdot).ravel()
        return np.asarray(z).ravel(), np.asarray(xdot).ravel()

    def signals(self, t, x, z, p, u) -> tuple[np.ndarray, np.ndarray]:
        """Algebraic variables (evaluated from the states where explicit) and
        outputs at samples: ``t`` a row, ``x`` and ``z`` one column per
        sample; ``p`` and ``u`` one column for all samples or one per sample."""
        t = np.asarray(t, dtype=float).reshape(1, -1)
        n = t.shape[1]
        x = np.asarray(x, dtype=float).reshape(self.nx, n)
        z = np.asarray(z, dtype=float).reshape(self.nz, n)
        p = np.asarray(p, dtype=float)
        u = np.asarray(u, dtype=float)
        p = p.reshape(self.np, -1) if p.ndim == 2 else p.reshape(self.np, 1)
        u = u.reshape(self.nu, -1) if u.ndim == 2 else u.reshape(self.nu, 1)
        try:
            zz, y = self._signals(ca.DM(t), ca.DM(x), ca.DM(z), ca.DM(p), ca.DM(u))
        except (RuntimeError, SystemError) as exc:
            if _interrupted(exc):
                raise KeyboardInterrupt from None
            raise
        # CasADi drops a dimension of empty results: give them their shape back
        return np.asarray(zz).reshape(self.nz, n), np.asarray(y).reshape(self.ny, n)

    def integrate(self, t, x0, p, u, z0=None, stats: dict | None = None, signals: bool = True):
        """Integrate from ``t[0]`` to ``t[-1]`` with the inputs held at ``u``.

        Parameters
        ----------
        t : array
            ``t[0]`` is the start [s]; the states are returned at ``t[1:]``
            (strictly increasing).
        x0 : array
            States at ``t[0]``.
        p : array
            Parameter vector (DAE order).
        u : array
            Held inputs.
        z0 : array, optional
            Guess of the algebraic variables at ``t[0]`` (used only where they
            are implicit).
        stats : dict, optional
            Solver statistics are added into it (``nsteps``, ``nfevals``, ...,
            ``calls``).
        signals : bool
            Evaluate the algebraic variables and outputs (default). Without,
            ``z`` holds the solver's own algebraic unknowns and ``y`` is
            empty: a caller that evaluates :meth:`signals` for many calls at
            once saves a call each time.

        Returns
        -------
        x, z, y : ndarray
            States, algebraic variables and outputs, one column per time in
            ``t[1:]``.

        Raises
        ------
        SimulationError
            The solver failed, or the states became NaN.
        """
        t = np.asarray(t, dtype=float)
        ta = float(t[0])
        self._t_scale = ta
        u = np.atleast_1d(np.asarray(u, dtype=float))
        p = np.asarray(p, dtype=float)
        x0 = np.asarray(x0, dtype=float)
        za, xdot = self.start(ta, x0, p, u, z0)
        m = t.size - 1
        if self.nx == 0:  # memoryless: nothing to integrate, the law is evaluated
            if self._g is None:
                raise ValueError("a model without states needs explicit algebraic variables")
            z, y = self.signals(t[1:], np.zeros((0, m)), np.zeros((self.nz, m)), p, u)
            return np.zeros((0, m)), z, y
        F, offsets = self._integrator(t[1:] - ta)
        if self.solver == "idas":
            zdot = self._zdot
            args = {"x0": x0, "p": np.r_[p, ta, u, xdot, zdot, RESTART_SCALE]}
            if self._solver_z:
                args["z0"] = za
        else:
            args = {"x0": x0, "p": np.r_[p, ta, u]}
        capture = _SolverOutput()
        try:
            with capture:
                r = F(**args)
        except (RuntimeError, SystemError) as exc:
            if _interrupted(exc, capture.text()):
                raise KeyboardInterrupt from None
            raise _failure(exc, capture.text(), ta) from None
        x = np.asarray(r["xf"])
        if self.solver == "idas":
            shift = RESTART_SCALE * np.tanh(offsets / RESTART_SCALE)
            x = x + np.outer(xdot, shift)
        if not np.all(np.isfinite(x)):
            bad = int(np.argmax(~np.all(np.isfinite(x), axis=0)))
            raise SimulationError("NAN_STATE", float(t[1 + bad]), _ADVICE["NAN_STATE"])
        zin = np.zeros((self.nz, m))
        if self._solver_z:
            zin = np.asarray(r["zf"]) + np.outer(zdot, shift)
        if stats is not None:
            st = F.stats()
            for k in _STAT_KEYS:
                stats[k] = stats.get(k, 0) + int(st.get(k, 0))
            stats["calls"] = stats.get("calls", 0) + 1
        if not signals:
            return x, zin, np.zeros((self.ny, 0))
        # At output times IDAS interpolates its algebraic unknowns, which it does
        # not error-control: near a sharp transition (a tyre lifting off) that
        # is off by far more than rtol. Explicit ones are exact functions of the
        # error-controlled states, so they are evaluated from them.
        z, y = self.signals(t[1:], x, zin, p, u)
        return x, z, y

    def steps(self, t, x0, p, u, z0=None) -> tuple[np.ndarray, np.ndarray]:
        """Many consecutive intervals of one length, each exactly restarted
        with its own held input, in one call.

        Parameters
        ----------
        t : array
            ``t[0] .. t[n]``, evenly spaced [s]: interval ``k`` runs from
            ``t[k]`` to ``t[k + 1]`` with the inputs ``u[:, k]``.
        x0, p : array
            States at ``t[0]``; parameters (DAE order).
        u : array, shape (nu, n)
            Held inputs of each interval.
        z0 : array, optional
            Guess of the algebraic variables at ``t[0]``.

        Returns
        -------
        x, z : ndarray
            States and the solver's algebraic unknowns at ``t[1:]``
            (evaluate :meth:`signals` for the algebraic signals and outputs).

        Notes
        -----
        The loop runs inside CasADi (:meth:`step_function` repeated with
        ``mapaccum``), about five times faster than calling :meth:`integrate`
        per interval; CasADi does not report the solver statistics of the
        intervals. If the solver fails, the intervals are integrated again one
        by one, so the error says when.
        """
        t = np.asarray(t, dtype=float)
        n = t.size - 1
        period = float(t[-1] - t[0]) / n
        self._t_scale = float(t[0])
        u = np.asarray(u, dtype=float).reshape(self.nu, n)
        z0 = np.zeros(self.nz) if z0 is None else np.asarray(z0, dtype=float)
        cache = self.__dict__.setdefault("_batches", {})
        key = (float(f"{period:.12g}"), n)
        many = cache.get(key)
        if many is None:
            many = self.step_function(key[0]).mapaccum("steps", n, [0, 1], [0, 1])
            cache[key] = many
        p = np.asarray(p, dtype=float).reshape(-1, 1)
        capture = _SolverOutput()
        try:
            with capture:
                X, Z = many(x0, z0, p, t[:-1].reshape(1, -1), u)
        except (RuntimeError, SystemError) as exc:
            if _interrupted(exc, capture.text()):
                raise KeyboardInterrupt from None
            # again one by one: the failing interval raises, with its time
            x, z = np.asarray(x0, dtype=float), z0
            for k in range(n):
                xs, zs, _ = self.integrate(t[k:k + 2], x, p.ravel(), u[:, k], z, signals=False)
                x, z = xs[:, -1], zs[:, -1]
            raise _failure(exc, capture.text(), float(t[0])) from None  # failed as a block only
        X = np.asarray(X).reshape(self.nx, n)
        if not np.all(np.isfinite(X)):
            bad = int(np.argmax(~np.all(np.isfinite(X), axis=0)))
            raise SimulationError("NAN_STATE", float(t[1 + bad]), _ADVICE["NAN_STATE"])
        return X, np.asarray(Z).reshape(self.nz, n)

    def call(self, function: ca.Function, args, t_start: float):
        """Evaluate a CasADi function built on this kernel's integrators (a
        :meth:`step_function` composed into a closed loop, say), with solver
        failures mapped to :class:`SimulationError` and Ctrl-C to
        ``KeyboardInterrupt``. ``t_start`` [s]: when the call's interval
        starts (the solver reports times from there)."""
        self._t_scale = float(t_start)
        capture = _SolverOutput()
        try:
            with capture:
                return function(*args)
        except (RuntimeError, SystemError) as exc:
            if _interrupted(exc, capture.text()):
                raise KeyboardInterrupt from None
            raise _failure(exc, capture.text(), float(t_start)) from None

    def step_function(self, period: float) -> ca.Function:
        """One exactly restarted interval of ``period`` [s] as a CasADi Function.

        ``step(x, z_guess, p, t_a, u) -> (x_end, z_end)``: the states and
        algebraic variables after holding ``u`` over ``[t_a, t_a + period]``.
        Symbolic calls compose it with controllers, and ``step.mapaccum(n)``
        repeats it: a sampled-data closed loop as one graph.
        """
        period = float(period)
        cache = self.__dict__.setdefault("_steps", {})
        if period in cache:
            return cache[period]
        F, _ = self._integrator(np.array([period]))
        x = ca.MX.sym("x", self.nx)
        zg = ca.MX.sym("z_guess", self.nz)
        p = ca.MX.sym("p", self.np)
        ta = ca.MX.sym("t_a")
        u = ca.MX.sym("u", self.nu)
        za, xdot, zdot = self._start(ta, x, zg, p, u)
        if self._solver_z:
            r = F(x0=x, z0=za, p=ca.vertcat(p, ta, u, xdot, zdot, RESTART_SCALE))
            shift = RESTART_SCALE * math.tanh(period / RESTART_SCALE)
            x_end = r["xf"] + xdot * shift
            z_end = r["zf"] + zdot * shift
        elif self.solver == "idas":
            r = F(x0=x, p=ca.vertcat(p, ta, u, xdot, zdot, RESTART_SCALE))
            x_end = r["xf"] + xdot * (RESTART_SCALE * math.tanh(period / RESTART_SCALE))
            z_end, _ = self._signals(ta + period, x_end, ca.MX.zeros(self.nz), p, u)
        else:
            r = F(x0=x, p=ca.vertcat(p, ta, u))
            x_end = r["xf"]
            z_end, _ = self._signals(ta + period, x_end, ca.MX.zeros(self.nz), p, u)
        step = ca.Function("step", [x, zg, p, ta, u], [x_end, z_end],
                           ["x", "z_guess", "p", "t_a", "u"], ["x_end", "z_end"])
        cache[period] = step
        return step



#: Substeps per control period of :func:`fixed_step` by default.
DEFAULT_SUBSTEPS = 1

#: gamma of the two-stage SDIRK method: 1 - 1/sqrt(2) makes it L-stable and
#: second order.
SDIRK_GAMMA = 1.0 - 1.0 / math.sqrt(2.0)

#: Largest scaled Newton residual, ``|G_i| / (1 + |Y_i|)``, a fixed step
#: accepts at its last stage.
NEWTON_TOLERANCE = 1e-8

#: fast_newton's own stopping rule (absolute, in the states' units). A solve
#: that does not converge returns its last iterate (``error_on_fail`` off,
#: as compiled code does anyway): the step's ``residual`` output says so.
NEWTON_OPTIONS = {"max_iter": 50, "abstol": 1e-12, "abstolStep": 1e-15, "error_on_fail": False}


def stage_times(start: float, h: float, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The times of ``steps`` fixed steps of ``h`` from ``start``, where a
    :func:`fixed_step` reads its inputs.

    Parameters
    ----------
    start : float
        Time of the first step's start [s] (or 0, in units of a step).
    h : float
        Step [s] (or 1: the stages in units of a step).
    steps : int
        How many steps.

    Returns
    -------
    bounds : numpy.ndarray
        ``start + i h`` for ``i = 0 .. steps`` [s]: where each step starts
        and ends.
    stages : numpy.ndarray
        ``steps x 2``: step ``j``'s stage times, ``(start + j h) + gamma h``
        and ``start + (j + 1) h`` [s], row by row in the order of the
        columns of :func:`fixed_step`'s ``U`` (``stages.ravel()``).

    Notes
    -----
    One definition for every consumer, computed always in this order of
    operations, so a stage time is the same to the last bit wherever it is
    used: the fit asks for the stages of one interval in units of a step
    (``start = 0``, ``h = 1``) and divides them by the substeps, the closed
    loop for the stages of a block of periods in seconds.
    """
    bounds = start + h * np.arange(steps + 1)
    return bounds, np.column_stack([bounds[:-1] + SDIRK_GAMMA * h, bounds[1:]])


def converged(residual, states=None):
    """Whether fixed steps' Newton iterations converged: the step's
    ``residual`` output (:func:`fixed_step`) within :data:`NEWTON_TOLERANCE`
    (a NaN residual is not) and, where ``states`` are given, every state
    after the step finite.

    Parameters
    ----------
    residual : float or array_like
        The steps' scaled Newton residuals, one per step.
    states : array_like, optional
        The states after each step, one column per step (rows: states).

    Returns
    -------
    bool or numpy.ndarray of bool
        One per step: ``True`` where the step stands, ``False`` where its
        Newton iteration did not converge (a closed loop hands that period
        to the adaptive kernel; a fit warns).
    """
    ok = np.asarray(residual) <= NEWTON_TOLERANCE
    if states is not None:
        finite = np.isfinite(states)
        # the column by column reduction only where a state is not finite:
        # it costs three times the whole array's (a fit's block of 256 steps)
        if not finite.all():
            ok = ok & finite.all(axis=0)
    return ok


def _lu_solve(A: ca.SX, b: ca.SX) -> ca.SX:
    """``A^-1 b`` by Gaussian elimination on ``A``'s sparsity pattern, without
    pivoting (``A``'s diagonal must be structurally nonzero): the operations
    on structural zeros and the generic solver's bookkeeping are not
    generated at all."""
    n = A.size1()
    sp = A.sparsity()
    M = [[A[i, j] if sp.has_nz(i, j) else None for j in range(n)] for i in range(n)]
    for k in range(n):
        if M[k][k] is None:
            raise ValueError("_lu_solve: a structurally zero diagonal")
        for i in range(k + 1, n):
            if M[i][k] is None:
                continue
            f = M[i][k] / M[k][k]
            M[i][k] = f
            for j in range(k + 1, n):
                if M[k][j] is not None:
                    M[i][j] = -f * M[k][j] if M[i][j] is None else M[i][j] - f * M[k][j]
    y = [b[i] for i in range(n)]
    for i in range(n):
        for k in range(i):
            if M[i][k] is not None:
                y[i] = y[i] - M[i][k] * y[k]
    x = [None] * n
    for i in reversed(range(n)):
        acc = y[i]
        for j in range(i + 1, n):
            if M[i][j] is not None:
                acc = acc - M[i][j] * x[j]
        x[i] = acc / M[i][i]
    return ca.vertcat(*x)


def _unrolled_stage(Y, c, ts, p, u, gh, G, residual: ca.Function, fallback: ca.Function, steps: int) -> ca.Function:
    """A stage solve with ``fast_newton``'s stopping rule (the first iterate
    whose residual is within its ``abstol``), ``(guess, c, t_s, p, u,
    gamma_h) -> (Y, |G(Y)| / (1 + |Y|))`` (the scaled residual, from the
    residual the rule evaluated): Newton steps solved with :func:`_lu_solve`,
    one always and up to ``steps``, each after the first only where the
    residual is not yet within the tolerance (a branch in the generated
    code), then ``fallback`` (``fast_newton``) from the last iterate (from
    the guess, if that is not finite) where they were not enough."""
    g = ca.SX.sym("g", G.sparsity())
    J = ca.jacobian(G, Y)
    newton = ca.Function("newton_step", [Y, g, c, ts, p, u, gh], [Y - _lu_solve(J, g)])
    error = ca.Function("stage_scaled", [Y, g], [ca.norm_inf(g / (1 + ca.fabs(Y)))])
    tol = NEWTON_OPTIONS["abstol"]

    def syms():
        return [ca.MX.sym(nm, v.sparsity()) for nm, v in zip(("Y", "Y0", "c", "t_s", "p", "u", "gamma_h", "G"),
                                                             (Y, Y, c, ts, p, u, gh, G))]
    # built from the last step back: each level a function of the iterate,
    # the guess, the stage's data and the iterate's residual, and a branch
    # between returning the iterate and the next level (each branch a
    # function of its inputs, so taking one computes nothing of the other)
    a = syms()
    start = ca.if_else(ca.norm_inf(a[0] - a[0]) == 0, a[0], a[1])  # a NaN or inf iterate: from the guess
    Yr = fallback(start, *a[2:7])
    tail = ca.Function("stage_rescue", a, [Yr, error(Yr, residual(Yr, *a[2:7]))])
    for k in range(steps, 0, -1):
        a = syms()
        keep = ca.Function(f"stage_done_{k}", a, [a[0], error(a[0], a[7])])
        if k == steps:
            more = tail
        else:
            b = syms()
            Yn = newton(b[0], b[7], *b[2:7])
            more = ca.Function(f"stage_step_{k}", b, level(Yn, b[1], *b[2:7]))
        branch = ca.Function.if_else(f"stage_branch_{k}", keep, more)
        a = syms()[:7]
        gk = residual(a[0], *a[2:])
        level = ca.Function(f"stage_level_{k}", a, branch(ca.norm_inf(gk) <= tol, *a, gk))
    a = syms()[:1] + syms()[2:7]
    first = newton(a[0], residual(a[0], *a[1:]), *a[1:])
    return ca.Function("stage_lu", a, level(first, a[0], *a[1:]))


def fixed_step(dae: DAE, period: float | None, substeps: int = DEFAULT_SUBSTEPS,
               sensitivities: Sequence[int] | None = None, newton_steps: int | None = None) -> ca.Function:
    """One interval of a fixed-step, L-stable, implicit Runge-Kutta method.

    ``step(x, p, t_a, U) -> (x_end, residual)``: the states after ``period``
    [s] from ``x`` at ``t_a`` [s], in ``substeps`` equal steps ``h`` of the
    two-stage, second-order SDIRK method of Alexander (SIAM J. Numer. Anal.
    14, 1977; ``gamma = 1 - 1/sqrt(2)``, stiffly accurate). ``U`` is
    ``nu x 2 substeps``: the inputs at the stage times ``t_a + (j + gamma) h``
    and ``t_a + (j + 1) h`` (:func:`stage_times`; a held command in every
    column, the road's values). ``residual`` is the largest scaled Newton residual left at a
    stage, ``|G_i| / (1 + |Y_i|)``: above :data:`NEWTON_TOLERANCE` the step
    did not converge (:func:`converged`).

    Why this method: a sampled-data loop integrates a thousand short
    intervals per simulated second, and an adaptive solver restarted at each
    pays its start-up every time. The hysteretic state of a Bouc-Wen damper
    crosses its whole range in tens of microseconds at a velocity reversal
    (2 z_max / (A |v|): 43 us at 1 m/s for Spencer's damper), far shorter
    than any affordable fixed step. Implicit stages solved by Newton's method
    to convergence cross it and settle on the bound; one step can overshoot
    it by up to 30 % (at ``h A |v| / z_max`` near 6, measured), which decays
    at the next steps. A linearly implicit (Rosenbrock) step does not settle:
    at the reversal its Jacobian sees no stiffness, the step overshoots the
    bound by orders of magnitude and the run diverges on rough roads
    (measured on ISO 8608 classes D to H at 0.5 ms). L-stability damps the fast directions
    at any step. The Newton iteration is CasADi's ``fast_newton``, which
    generates C, so the whole step compiles (:mod:`~mrsuspension.simulation.native`).

    Its error is not controlled: it is second order in ``h`` and is measured
    against the adaptive :class:`Kernel` in the tests and the benchmark.

    Parameters
    ----------
    dae : DAE
        Its algebraic variables must be explicit (:meth:`DAE.explicit_algebraic`);
        they are substituted.
    period : float or None
        Interval [s]. ``None``: the interval is an input of the step,
        ``step(x, p, t_a, U, period)`` (an identification over measured times
        that are not uniform).
    substeps : int
        Steps per interval (``h = period / substeps``).
    newton_steps : int, optional
        ``None`` (default): each stage is solved by CasADi's ``fast_newton``
        (a generic sparse QR per iteration). A number: up to that many
        Newton steps, each solved with an LU that follows the stage
        Jacobian's sparsity pattern (no pivoting: the Jacobian is
        ``I - gamma h f_Y``), stopping where ``fast_newton`` would (the
        residual within its ``abstol``), and ``fast_newton`` from there
        only where they were not enough (so a hard stage is solved as
        before, and one it cannot solve is still reported by
        ``residual``). The same root to the iteration's tolerance.
    sensitivities : sequence of int, optional
        Indices of parameters whose forward sensitivities the step carries:
        ``step(x, S, p, t_a, U[, period]) -> (x_end, S_end, residual)`` with
        ``S = dx/dp[sensitivities]`` (``nx x len``), the exact derivative of
        the discrete step. At each converged stage ``G(Y) = Y - c - gamma h
        f(Y) = 0``, so ``dY = (I - gamma h f_Y)^-1 (dc + gamma h f_p)``: one
        small linear solve per stage, in the same graph, instead of
        differentiating through the Newton iteration (about four times
        cheaper, measured on the fit's blocks).

    Raises
    ------
    ValueError
        The DAE has implicit algebraic variables (use :class:`Kernel`).
    """
    if period is not None:
        period = positive_number("period", period, "s")
    substeps = positive_integer("substeps", substeps)
    g = dae.explicit_algebraic()
    if g is None:
        raise ValueError("the model has implicit algebraic variables, which a fixed step does not solve: "
                         "integrate it with the adaptive kernel (integration='adaptive')")
    ode = dae.eliminate_algebraic(dae.ode)
    nx, nu, npar = dae.x.numel(), dae.u.numel(), dae.p.numel()
    # States nothing depends on (quadratures such as an energy integral) are
    # left out of the Newton iteration: their stage values follow from the
    # others' explicitly, with the same method.
    used = ca.jacobian(ode, dae.x).sparsity()
    quad = [i for i in range(nx) if used.colind()[i + 1] == used.colind()[i]]
    free = [i for i in range(nx) if i not in quad]
    nf = len(free)
    # a stage: Y = c + gamma h f(t_s, Y), over the free states
    Y, c, ts, p, u = ca.SX.sym("Y", nf), ca.SX.sym("c", nf), ca.SX.sym("t_s"), ca.SX.sym("p", npar), ca.SX.sym("u", nu)
    gh = ca.SX.sym("gamma_h")
    xs = ca.SX.zeros(nx)
    for k, i in enumerate(free):
        xs[i] = Y[k]
    rate = ca.substitute(ode, ca.vertcat(dae.t, dae.x, dae.p, dae.u), ca.vertcat(ts, xs, p, u))
    G = Y - c - gh * rate[free]
    residual = ca.Function("stage_residual", [Y, c, ts, p, u, gh], [G])
    scaled = ca.Function("stage_error", [Y, c, ts, p, u, gh], [ca.norm_inf(G / (1 + ca.fabs(Y)))])
    quad_rate = ca.Function("quadrature_rate", [Y, ts, p, u], [rate[quad] if quad else ca.SX(0, 1)])
    stage = ca.rootfinder("stage", "fast_newton", residual, dict(NEWTON_OPTIONS))
    if newton_steps is not None:
        stage = _unrolled_stage(Y, c, ts, p, u, gh, G, residual, stage,
                                positive_integer("newton_steps", newton_steps))
    sens = None if sensitivities is None else [int(i) for i in sensitivities]
    if sens is not None:
        ns = len(sens)
        if any(not 0 <= i < npar for i in sens):
            raise ValueError(f"sensitivities: parameter indices must lie in 0..{npar - 1}, got {sens}")
        dc = ca.SX.sym("dc", nf, ns)
        jac_y = ca.jacobian(rate[free], Y)
        jac_p = ca.jacobian(rate, p)[:, sens]
        # dY = (I - gh f_Y)^-1 (dc + gh f_p), at the converged stage
        dY = ca.solve(ca.SX.eye(nf) - gh * jac_y, dc + gh * jac_p[free, :])
        stage_sens = ca.Function("stage_sensitivity", [Y, dc, ts, p, u, gh], [dY])
        dq = ca.SX.sym("dY", nf, ns)
        # a quadrature's rate derivative along the stage's sensitivity
        quad_sens = ca.Function("quadrature_sensitivity", [Y, dq, ts, p, u],
                                [ca.jacobian(rate[quad], Y) @ dq + ca.jacobian(rate, p)[quad, :][:, sens]
                                 if quad else ca.SX(0, ns)])
    x = ca.MX.sym("x", nx)
    P = ca.MX.sym("p", npar)
    ta = ca.MX.sym("t_a")
    U = ca.MX.sym("U", nu, 2 * substeps)
    T = ca.MX.sym("period") if period is None else period
    h = T / substeps
    g1 = SDIRK_GAMMA * h
    xf, xq, worst = x[free], x[quad], ca.MX(0)
    if sens is not None:
        Sx = ca.MX.sym("S", nx, ns)
        sf, sq = Sx[free, :], Sx[quad, :]
    w = (1.0 - SDIRK_GAMMA) / SDIRK_GAMMA
    for j in range(substeps):
        t1, t2 = ta + (j + SDIRK_GAMMA) * h, ta + (j + 1) * h
        u1, u2 = U[:, 2 * j], U[:, 2 * j + 1]
        if newton_steps is None:
            Y1 = stage(xf, xf, t1, P, u1, g1)
        else:  # (the scaled residual from the stopping rule's own evaluation)
            Y1, e1 = stage(xf, xf, t1, P, u1, g1)
        c2 = xf + w * (Y1 - xf)  # x + (1 - gamma) h f(Y1)
        # start stage 2 from the first stage's rate carried over the whole step
        if newton_steps is None:
            Y2 = stage(c2 + (Y1 - xf), c2, t2, P, u2, g1)
            e1, e2 = scaled(Y1, xf, t1, P, u1, g1), scaled(Y2, c2, t2, P, u2, g1)
        else:
            Y2, e2 = stage(c2 + (Y1 - xf), c2, t2, P, u2, g1)
        worst = ca.fmax(worst, ca.fmax(e1, e2))
        if sens is not None:
            dY1 = stage_sens(Y1, sf, t1, P, u1, g1)
            dY2 = stage_sens(Y2, sf + w * (dY1 - sf), t2, P, u2, g1)
            if quad:
                sq = sq + h * ((1.0 - SDIRK_GAMMA) * quad_sens(Y1, dY1, t1, P, u1)
                               + SDIRK_GAMMA * quad_sens(Y2, dY2, t2, P, u2))
            sf = dY2
        if quad:
            xq = xq + h * ((1.0 - SDIRK_GAMMA) * quad_rate(Y1, t1, P, u1) + SDIRK_GAMMA * quad_rate(Y2, t2, P, u2))
        xf = Y2
    xk = ca.MX.zeros(nx)
    xk[free] = xf
    if quad:
        xk[quad] = xq
    if sens is not None:
        Sk = ca.MX.zeros(nx, ns)
        Sk[free, :] = sf
        if quad:
            Sk[quad, :] = sq
        ins, names = [x, Sx, P, ta, U], ["x", "S", "p", "t_a", "U"]
        if period is None:
            ins, names = ins + [T], names + ["period"]
        return ca.Function("fixed_step_sensitivity", ins, [xk, Sk, worst], names, ["x_end", "S_end", "residual"])
    if period is None:
        return ca.Function("fixed_step", [x, P, ta, U, T], [xk, worst], ["x", "p", "t_a", "U", "period"],
                           ["x_end", "residual"])
    return ca.Function("fixed_step", [x, P, ta, U], [xk, worst], ["x", "p", "t_a", "U"], ["x_end", "residual"])
