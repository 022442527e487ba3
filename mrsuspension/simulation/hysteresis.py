"""A damper alone on a test rig: prescribed stroke, force loops.

:func:`damper_dae` builds the DAE of a damper driven by a prescribed
relative displacement ``x(t)``; :func:`loop` integrates it with IDAS for a
sinusoidal stroke and returns the last (steady-state) cycle, the data of
force-velocity and force-displacement plots (thesis Fig. 5-4 and 5-5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.integrate import trapezoid

from ..cache import BoundedCache
from ..checks import finite_number, import_pandas, is_number, positive_integer, positive_number
from ..model.dae import DAE
from ..dampers.base import Damper
from .stepper import Kernel, check_tolerances

__all__ = ["damper_dae", "loop", "loops", "Loop", "sine_stroke"]

#: Output samples per kernel call.
CHUNK = 2048


#: Largest peak stroke velocity [m/s] a loop accepts (tests run below a few m/s).
MAX_STROKE_VELOCITY = 100.0


def sine_stroke(amplitude: float, frequency: float):
    """``x(t) = a sin(2 pi f t)`` and its rate, as a function of CasADi ``t``."""
    w = 2 * math.pi * frequency

    def stroke(t):
        return amplitude * ca.sin(w * t), amplitude * w * ca.cos(w * t)

    return stroke


def damper_dae(damper: Damper, stroke) -> DAE:
    """DAE of ``damper`` driven by a prescribed stroke (a test rig).

    The damper's own DAE (:meth:`Damper.dae`) with its stroke inputs closed.

    Parameters
    ----------
    damper : Damper
    stroke : callable
        ``stroke(t) -> (x, v)``: relative displacement [m] and velocity
        [m/s] as CasADi expressions of time.

    Returns
    -------
    DAE
        States: the damper's; algebraic: the damper's and ``force`` [N],
        ``x`` [m], ``v`` [m/s]; parameters: the damper's; input: ``command``.
    """
    d = damper.dae()
    x, v = stroke(d.t)
    return d.close({"x": x, "v": v}).promote(["force", "x", "v"])


def _rig(damper, amplitude, frequency, rtol, atol, max_steps) -> Kernel:
    """The kernel of ``damper`` on a sine stroke, kept with the damper: the
    command is an input, so loops at several commands share it."""
    cache = damper.__dict__.setdefault("_rigs", BoundedCache(4))
    key = (amplitude, frequency, rtol, atol, max_steps)
    if key not in cache:
        dae = damper_dae(damper, sine_stroke(amplitude, frequency))
        # the force is the loop's result: were a damper's algebraic variables
        # implicit (IDAS unknowns), keep them in the error test
        cache[key] = Kernel(dae, solver="idas", rtol=rtol, atol=atol, max_steps=max_steps, suppress_algebraic=False)
    return cache[key]


def check_peak_velocity(amplitude: float, frequency: float) -> None:
    """Refuse a sine stroke whose peak velocity ``2 pi f a`` exceeds
    :data:`MAX_STROKE_VELOCITY` (``amplitude`` [m], ``frequency`` [Hz])."""
    peak = 2 * math.pi * frequency * amplitude
    if peak > MAX_STROKE_VELOCITY:
        # far above any damper test; the hysteresis then crosses in nanoseconds
        # and the solver grinds through millions of steps instead of failing
        raise ValueError(f"the peak stroke velocity 2 pi f a = {peak:.3g} m/s (amplitude {amplitude:g} m at "
                         f"{frequency:g} Hz) is above {MAX_STROKE_VELOCITY:g} m/s; MR damper tests run below a "
                         f"few m/s: lower the amplitude or the frequency")


def run_from_rest(damper: Damper, kernel: Kernel, grid, command: float, stats: dict | None = None):
    """Integrate a rig's kernel (:func:`damper_dae` on a stroke) from the
    damper's rest state at ``grid[0]`` (stroke 0) with a held ``command``.

    Returns
    -------
    X, Z : ndarray
        States and algebraic variables (the damper's, then ``force``, ``x``,
        ``v``) at every grid time, one column each; the first column from a
        consistent start at the rest state.
    """
    dae = kernel.dae
    n = len(grid) - 1
    rest = damper.rest_state(0.0, float(command))
    x = np.array([float(rest[s]) for s in damper.state_names])
    guess = damper.algebraic_guess()
    z = np.r_[[guess[a] for a in damper.algebraic_names], 0.0, 0.0, 0.0]
    p = np.asarray(dae.parameter_vector(), dtype=float)
    X = np.empty((dae.x.numel(), n + 1))
    Z = np.empty((dae.z.numel(), n + 1))
    X[:, 0] = x
    Z[:, 0], _ = kernel.start(float(grid[0]), x, p, [command], z)
    for i in range(0, n, CHUNK):
        j = min(n, i + CHUNK)
        xs, zs, _ = kernel.integrate(grid[i:j + 1], x, p, [command], z, stats)
        X[:, i + 1:j + 1], Z[:, i + 1:j + 1] = xs, zs
        x, z = xs[:, -1], zs[:, -1]
    return X, Z


def _damper(damper) -> Damper:
    from ..model.presets import as_damper
    return as_damper(damper)


@dataclass
class Loop:
    """One steady-state cycle of a damper under a sinusoidal stroke.

    Attributes
    ----------
    command : float
        Command (V or A).
    t : ndarray
        Time [s] over the last cycle.
    x, v, force : ndarray
        Stroke [m], stroke velocity [m/s], force [N].
    states : dict of ndarray
        Internal states over the cycle.
    stats : dict
        Solver statistics.
    unit : str
        Unit of the command.
    """

    command: float
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    force: np.ndarray
    states: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)
    unit: str = ""

    @property
    def force_max(self) -> float:
        return float(np.max(self.force))

    @property
    def force_min(self) -> float:
        return float(np.min(self.force))

    def energy(self) -> float:
        """Energy dissipated over the cycle, ``integral F dx`` [J] (trapezoidal)."""
        return float(trapezoid(self.force * self.v, self.t))

    def to_dict(self) -> dict:
        """The cycle as JSON-ready data (what ``mrsuspension loops --json`` holds per command)."""
        return {"command": float(self.command), "force_max": self.force_max, "force_min": self.force_min,
                "t": self.t.tolist(), "x": self.x.tolist(), "v": self.v.tolist(),
                "force": self.force.tolist()}

    def to_dataframe(self):
        """The cycle as a pandas DataFrame indexed by time [s]: ``x`` [m],
        ``v`` [m/s], ``force`` [N] and the internal states; units in
        ``df.attrs['units']``. Needs pandas."""
        pd = import_pandas("Loop.to_dataframe")
        df = pd.DataFrame({"x": self.x, "v": self.v, "force": self.force, **self.states},
                          index=pd.Index(self.t, name="t"))
        df.attrs["units"] = {"t": "s", "x": "m", "v": "m/s", "force": "N"}
        return df

    def report(self) -> str:
        """One line: the command, the force range [N] and the energy per cycle [J]."""
        return (f"command {self.command:g} {self.unit}".rstrip() + f": force {self.force_min:.1f} .. "
                f"{self.force_max:.1f} N, {self.energy():.3g} J dissipated per cycle")

    def plot(self):
        """Its force-velocity and force-displacement loops (matplotlib Figure)."""
        from ..plotting import plot_loops
        return plot_loops([self])


def loop(damper: Damper | str, amplitude: float = 0.015, frequency: float = 2.5, command: float = 0.0, *,
         cycles: int = 3, points_per_cycle: int = 400, rtol: float = 1e-8, atol: float = 1e-10,
         max_steps: int = 500_000) -> Loop:
    """Drive ``damper`` with ``x = a sin(2 pi f t)`` and return the last cycle.

    Parameters
    ----------
    damper : Damper or str
        A damper, or a damper preset name.
    amplitude : float
        Stroke amplitude ``a`` [m].
    frequency : float
        Stroke frequency ``f`` [Hz].
    command : float
        Constant command (V or A).
    cycles : int
        Cycles to run (at least 2); all but the last settle the internal states.
    points_per_cycle : int
        Output samples per cycle.
    rtol, atol : float
        Solver tolerances (see :func:`mrsuspension.simulation.stepper.check_tolerances`).
    max_steps : int
        Maximum solver steps between two output times.

    Raises
    ------
    ValueError
        Non-positive amplitude, frequency, cycles or points; a peak stroke
        velocity above :data:`MAX_STROKE_VELOCITY`; bad tolerances.
    SimulationError
        The solver failed; the message says when and what to try.

    Examples
    --------
    Spencer's damper at 1 V through a 10 mm, 1 Hz stroke: the force's
    extremes over the settled cycle [N]:

    >>> import mrsuspension as ms
    >>> cycle = ms.loop("spencer1997", amplitude=0.01, frequency=1.0, command=1.0)
    >>> round(cycle.force_min), round(cycle.force_max)
    (-713, 569)
    """
    damper = _damper(damper)
    amplitude = positive_number("amplitude", amplitude, "m")
    frequency = positive_number("frequency", frequency, "Hz")
    if not 1e-6 <= frequency <= 1e6:
        raise ValueError(f"frequency must lie in [1e-6, 1e6] Hz for a damper test, got {frequency:g} Hz")
    check_peak_velocity(amplitude, frequency)
    cycles = positive_integer("cycles", cycles, 2)
    points_per_cycle = positive_integer("points_per_cycle", points_per_cycle, 8)
    rtol, atol, max_steps = check_tolerances(rtol, atol, max_steps)
    command = finite_number("command", command, damper.command.unit or "no unit")
    n = cycles * points_per_cycle
    if n > 10_000_000:
        raise ValueError(f"cycles x points_per_cycle = {n} samples is more than a loop needs: "
                         f"lower points_per_cycle or cycles")
    damper.command.warn_outside([command], f"damper {damper.name!r}")
    kernel = _rig(damper, amplitude, frequency, rtol, atol, max_steps)
    grid = (1.0 / frequency) * np.arange(n + 1) / points_per_cycle
    stats: dict = {}
    X, Z = run_from_rest(damper, kernel, grid, command, stats)
    last = slice(n - points_per_cycle, n + 1)  # the last cycle, closed (first point = last point)
    nw = len(damper.algebraic)
    return Loop(float(command), grid[last], Z[nw + 1, last], Z[nw + 2, last], Z[nw, last],
                states=dict(zip(damper.state_names, X[:, last])), stats=stats, unit=damper.command.unit)


def loops(damper: Damper | str, amplitude: float = 0.015, frequency: float = 2.5, commands=(0.0,), **kwargs):
    """:func:`loop` at several commands; returns a list of :class:`Loop`.

    Every argument is checked for every command before the first loop runs.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> [round(lp.force_max) for lp in ms.loops("spencer1997", 0.01, 1.0, [0.0, 2.25])]   # N
    [143, 1092]
    """
    damper = _damper(damper)
    if isinstance(commands, (str, bytes)) or not hasattr(commands, "__iter__") or np.ndim(commands) == 0:
        commands = [commands]
    commands = list(commands)
    if not commands:
        raise ValueError("give at least one command")
    for c in commands:
        if not is_number(c) or not math.isfinite(c):
            raise ValueError(f"command must be a finite number ({damper.command.unit or 'no unit'}), got {c!r}")
    return [loop(damper, amplitude, frequency, c, **kwargs) for c in commands]
