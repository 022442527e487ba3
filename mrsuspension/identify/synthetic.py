"""Synthetic damper tests, simulated from any damper or preset with seeded
Gaussian force noise, for tests, examples and checking a fit: :func:`synthetic`
on a sine stroke at a constant command, :func:`random_test` on a band-limited
random stroke with a band-limited random command (the random-excitation
tests shaker labs identify dampers from, which constrain a command filter).

Examples
--------
>>> d = synthetic("spencer1997", command=1.0, noise=5.0)   # doctest: +SKIP
>>> d.decimated(5).to_csv("spencer-1V.csv")                 # doctest: +SKIP
>>> r = random_test("spencer1997", noise=5.0, seed=1)       # doctest: +SKIP
>>> first, rest = r.split(0.75)                             # doctest: +SKIP
"""

from __future__ import annotations

import math

import numpy as np

from ..checks import BadInput, finite_number, positive_integer, positive_number
from .data import Dataset, as_damper

__all__ = ["synthetic", "random_test", "RANDOM_MIN_LINES"]

#: Fewest frequencies a band of :func:`random_test` must hold.
RANDOM_MIN_LINES = 3
#: Intervals per kernel call of :func:`random_test`.
_RANDOM_CHUNK = 2000



def _simulated_test_arguments(noise, seed, name, rtol, atol) -> tuple:
    """The checks :func:`synthetic` and :func:`random_test` share: noise [N]
    a standard deviation >= 0, a seed >= 0, a non-empty name or None, and the
    solver tolerances; returns ``(noise, seed, rtol, atol, max_steps)``."""
    from ..simulation.stepper import check_tolerances
    noise = finite_number("noise", noise, "N")
    if noise < 0:
        raise BadInput(f"noise must be a standard deviation >= 0 in N, got {noise!r}")
    seed = positive_integer("seed", seed, minimum=0)
    if name is not None and (not isinstance(name, str) or not name):
        raise BadInput(f"name must be a non-empty string, got {name!r}")
    rtol, atol, max_steps = check_tolerances(rtol, atol, 500_000)
    return noise, seed, rtol, atol, max_steps


def synthetic(damper, *, amplitude: float = 0.01, frequency: float = 1.0, command: float = 0.0,
              cycles: int = 3, step: float = 1e-3, noise: float = 0.0, seed: int = 0,
              name: str | None = None, rtol: float = 1e-8, atol: float = 1e-10) -> Dataset:
    """A test simulated from a damper model: sine stroke, force plus seeded noise.

    The damper is driven from rest at ``t = 0`` by ``x = a sin(2 pi f t)``
    (the DAE of :func:`mrsuspension.simulation.hysteresis.damper_dae`, integrated with IDAS
    as :func:`mrsuspension.simulation.hysteresis.loop` does) for ``cycles`` cycles, sampled
    every ``step``; all cycles are kept, the first one with its transient
    from the virgin state, as in a measured test.

    Parameters
    ----------
    damper : Damper or str
        A damper, or a damper preset name.
    amplitude : float
        Stroke amplitude ``a`` [m].
    frequency : float
        Stroke frequency ``f`` [Hz].
    command : float
        Constant command, in the damper's unit (V or A; a damper that takes
        no command gets ``command_unit`` ``''``).
    cycles : int
        Cycles simulated and kept.
    step : float
        Sampling step [s]; the last sample is the last of the grid
        ``0, step, 2 step, ...`` within ``cycles / f``.
    noise : float
        Standard deviation of the Gaussian noise added to the force [N].
    seed : int
        Seed of the noise (:func:`numpy.random.default_rng`): the same seed
        gives the same data.
    name : str, optional
        Default: ``synthetic-{damper}-{command}{unit}``.
    rtol, atol : float
        Solver tolerances.

    Returns
    -------
    Dataset
        ``x`` and ``v`` are the exact stroke; ``provenance`` holds the
        damper's name, model and parameter values and every argument.

    Raises
    ------
    ValueError
        A bad argument (as :func:`mrsuspension.simulation.hysteresis.loop`), or a damper
        whose command is a force (an ideal device, not a damper on a rig).
    SimulationError
        The solver failed.

    Examples
    --------
    Three cycles of a 10 mm, 1 Hz stroke through Spencer's damper at 0 V,
    sampled every millisecond:

    >>> import mrsuspension as ms
    >>> test = ms.synthetic("spencer1997", amplitude=0.01, frequency=1.0, command=0.0)
    >>> test.n, round(float(test.t[-1]), 6)
    (3001, 3.0)
    """
    from ..simulation.stepper import Kernel
    from ..simulation.hysteresis import check_peak_velocity, damper_dae, run_from_rest, sine_stroke

    d = _rig_damper(damper)
    amplitude = positive_number("amplitude", amplitude, "m")
    frequency = positive_number("frequency", frequency, "Hz")
    check_peak_velocity(amplitude, frequency)
    unit = d.command.unit
    command = finite_number("command", command, unit or "no unit")
    cycles = positive_integer("cycles", cycles, 1)
    step = positive_number("step", step, "s")
    noise, seed, rtol, atol, max_steps = _simulated_test_arguments(noise, seed, name, rtol, atol)
    span = cycles / frequency
    n = int(math.floor(span / step * (1 + 1e-12)))
    if n < 8 * cycles:
        raise BadInput(f"step {step:g} s gives {n} samples over {cycles} cycle(s) at {frequency:g} Hz; "
                         f"give at least 8 per cycle (step <= {1 / (8 * frequency):.3g} s)")
    if n > 10_000_000:
        raise BadInput(f"{n} samples is more than a test needs: a larger step or fewer cycles")
    d.command.warn_outside([command], f"damper {d.name!r}")

    dae = damper_dae(d, sine_stroke(amplitude, frequency))
    kernel = Kernel(dae, solver="idas", rtol=rtol, atol=atol, max_steps=max_steps, suppress_algebraic=False)
    grid = step * np.arange(n + 1)
    _, Z = run_from_rest(d, kernel, grid, command)
    names = dae.algebraic_names
    force = Z[names.index("force")].copy()
    if noise > 0:
        force += np.random.default_rng(int(seed)).normal(0.0, noise, n + 1)
    label = name or f"synthetic-{d.name}-{command:g}{unit}"
    source = (f"synthetic: damper {d.name!r} ({d.model}), x = {amplitude:g} sin(2 pi {frequency:g} t) m, "
              f"command {command:g}{' ' + unit if unit else ''}, noise {noise:g} N, seed {int(seed)}")
    prov = {"format": "synthetic", "damper": d.name, "model": d.model, "parameters": d.parameters.valuesdict(),
            "command_kind": d.command.kind, "amplitude": amplitude, "frequency": frequency, "command": command,
            "cycles": cycles, "step": step, "noise": noise, "seed": int(seed)}
    return Dataset(label, grid, Z[names.index("x")], Z[names.index("v")], force, command, unit, source, prov)


def _band_bins(what: str, band, duration: float, step: float) -> np.ndarray:
    """The frequencies ``k / duration`` [Hz] inside ``band = (lo, hi)``, checked."""
    if isinstance(band, (str, bytes)) or not hasattr(band, "__len__") or len(band) != 2:
        raise BadInput(f"{what} must be a pair (lo, hi) of frequencies in Hz with 0 < lo < hi, got {band!r}")
    lo = positive_number(f"{what}[0]", band[0], "Hz")
    hi = positive_number(f"{what}[1]", band[1], "Hz")
    if not lo < hi:
        raise BadInput(f"{what} must be a pair (lo, hi) of frequencies in Hz with lo < hi, got ({lo:g}, {hi:g})")
    if hi > 1.0 / (8 * step):
        raise BadInput(f"{what}: {hi:g} Hz has fewer than 8 samples per period at step {step:g} s; keep "
                         f"hi <= {1.0 / (8 * step):.4g} Hz or give a smaller step")
    k = np.arange(math.ceil(lo * duration * (1 - 1e-12)), math.floor(hi * duration * (1 + 1e-12)) + 1)
    k = k[k >= 1]
    if len(k) < RANDOM_MIN_LINES:
        raise BadInput(f"{what} ({lo:g}, {hi:g}) Hz holds {len(k)} frequencies k / duration over "
                         f"{duration:g} s; a random signal needs at least {RANDOM_MIN_LINES}: widen the band "
                         f"or lengthen the test")
    return k / duration


def _phases(count: int, rng: np.random.Generator) -> np.ndarray:
    """Phases [rad] of a random-phase multisine, uniform on ``[0, 2 pi)``."""
    return rng.uniform(0.0, 2 * math.pi, count)


def _fade(t, length: float, lib):
    """Smoothstep of order 5 from 0 at ``t = 0`` to 1 at ``t = length``, and its rate.

    The fifth-order polynomial ``6 s^5 - 15 s^4 + 10 s^3`` has zero first and
    second derivatives at both ends, so the stroke, its velocity and its
    acceleration stay continuous where the fade ends (IDAS does not step
    across a kink there). ``lib``: :mod:`numpy` or :mod:`casadi`.
    """
    s = t / length
    w = s ** 3 * (10 - 15 * s + 6 * s * s)
    dw = 30 * s * s * (1 - s) ** 2 / length
    if lib is np:
        inside = t < length
        return np.where(inside, w, 1.0), np.where(inside, dw, 0.0)
    return lib.if_else(t < length, w, 1.0), lib.if_else(t < length, dw, 0.0)


def _random_stroke(amplitude: float, frequencies: np.ndarray, phases: np.ndarray, fade: float, lib):
    """``x(t) = w(t) a sum sin(2 pi f_k t + phi_k)`` and its exact rate, ``w`` the fade-in."""
    def stroke(t):
        if lib is np:
            arg = 2 * math.pi * np.outer(t, frequencies) + phases
            s = amplitude * np.sin(arg).sum(axis=1)
            ds = amplitude * (2 * math.pi * frequencies * np.cos(arg)).sum(axis=1)
        else:
            s = ds = 0
            for f, ph in zip(frequencies, phases):
                s = s + amplitude * lib.sin(2 * math.pi * f * t + ph)
                ds = ds + amplitude * 2 * math.pi * f * lib.cos(2 * math.pi * f * t + ph)
        w, dw = _fade(t, fade, lib)
        return w * s, dw * s + w * ds
    return stroke


def random_test(damper, *, duration: float = 8.0, step: float = 1 / 3000, stroke_rms: float = 0.004,
                stroke_band=(0.5, 5.0), command_range=None, command_band=(0.2, 20.0), noise: float = 0.0,
                seed: int = 0, name: str | None = None, rtol: float = 1e-8, atol: float = 1e-10) -> Dataset:
    """A random-excitation test simulated from a damper model: band-limited
    random stroke and command, force plus seeded noise.

    The kind of test shaker labs run to identify an MR damper's dynamics,
    the command filter included: with a command that changes within the
    test, the lag of the force behind the command identifies a filter such
    as Spencer's ``eta``, which no constant-command test constrains.

    Stroke
        A random-phase multisine: equal-amplitude sines at every frequency
        ``k / duration`` inside ``stroke_band``, with phases uniform on
        ``[0, 2 pi)``, scaled so its RMS is ``stroke_rms``, times a fade-in
        from 0 to 1 over the first ``min(0.5 s, duration / 4)`` (a
        fifth-order smoothstep, so the damper starts at rest: ``x``, ``v``
        and the acceleration are 0 at ``t = 0`` and continuous everywhere).
        ``x`` and ``v`` are exact, ``v`` the analytic derivative of ``x``.
    Command
        A random-phase multisine over ``command_band`` sampled at the sample
        times and mapped affinely onto ``command_range``, so it spans the
        range and reaches both ends. It is held from each sample to the next
        (zero-order hold, as a rig's DAC and :func:`mrsuspension.simulate`
        do, and as :mod:`mrsuspension.identify.fitting` models a test): ``command[k]``
        acts on ``(t[k], t[k+1]]``; the last sample's value acts on nothing.
    Force
        Integrated with IDAS from the damper's rest state at ``t = 0``
        (:func:`mrsuspension.simulation.hysteresis.damper_dae` on the stroke above), each
        sample interval an exact restart with its own held command
        (:meth:`mrsuspension.simulation.stepper.Kernel.steps`), sampled every
        ``step``, plus seeded Gaussian noise. For a model whose force depends
        on the command directly (no filter), sample ``k`` is the force under
        ``command[k - 1]``, the command that produced it.

    Parameters
    ----------
    damper : Damper or str
        A damper, or a damper preset name.
    duration : float
        Length of the test [s]; the samples are ``0, step, ..., n step`` with
        ``n = round(duration / step)``.
    step : float
        Sampling step [s] (default 1/3000 s: 3 kHz).
    stroke_rms : float
        RMS of the stroke after its fade-in [m] (the multisine's RMS over
        ``duration``).
    stroke_band : (float, float)
        Band of the stroke [Hz], ``0 < lo < hi <= 1 / (8 step)``; at least
        :data:`RANDOM_MIN_LINES` frequencies ``k / duration`` in it.
    command_range : (float, float), optional
        ``(lo, hi)`` with ``lo <= hi`` in the damper's unit (V or A); default
        the range the damper was identified for. ``lo == hi`` gives a
        constant command. Not allowed for a damper that takes no command
        (its command is 0).
    command_band : (float, float)
        Band of the command [Hz], as ``stroke_band``.
    noise : float
        Standard deviation of the Gaussian noise added to the force [N].
    seed : int
        Seed of the phases and the noise (:class:`numpy.random.SeedSequence`,
        one stream each for stroke, command and noise): the same seed gives
        the same data; another seed, another stroke, command and noise.
    name : str, optional
        Default: ``random-{damper}-seed{seed}``.
    rtol, atol : float
        Solver tolerances.

    Returns
    -------
    Dataset
        ``x``, ``v`` the exact stroke; ``provenance`` holds the damper's
        name, model and parameter values, every argument, the stroke's and
        the command's frequencies [Hz] and phases [rad], the stroke's
        amplitude per sine [m] and the fade-in length [s].

    Raises
    ------
    ValueError
        A bad argument (named, with the form expected), a peak stroke
        velocity above :data:`mrsuspension.simulation.hysteresis.MAX_STROKE_VELOCITY`, or a
        damper whose command is a force (an ideal device).
    SimulationError
        The solver failed.

    Notes
    -----
    Each sample interval is a solver restart (about 15 steps), so a test
    costs about 15 times a constant-command one of the same length.
    Measured on the project's 2-core machine under a load of 3: the default
    test (8 s at 3 kHz, 24 000 intervals) takes 5.6 s for ``spencer1997``
    and 5.4 s for ``sine-tests-modified-bouc-wen-shear-thinning``.

    Examples
    --------
    A 2 s test of Spencer's damper, its command within the damper's range:

    >>> import mrsuspension as ms
    >>> test = ms.random_test("spencer1997", duration=2.0, seed=0)
    >>> test.n, float(test.command.min()) >= 0.0, float(test.command.max()) <= 2.25
    (6001, True, True)
    """
    import casadi as ca

    from ..simulation.stepper import Kernel
    from ..simulation.hysteresis import MAX_STROKE_VELOCITY, damper_dae

    d = _rig_damper(damper)
    duration = positive_number("duration", duration, "s")
    step = positive_number("step", step, "s")
    n = int(round(duration / step))
    if n < 16:
        raise BadInput(f"duration {duration:g} s at step {step:g} s gives {n} intervals; give at least 16")
    if n > 10_000_000:
        raise BadInput(f"{n} samples is more than a test needs: a larger step or a shorter duration")
    stroke_rms = positive_number("stroke_rms", stroke_rms, "m")
    f_stroke = _band_bins("stroke_band", stroke_band, duration, step)
    f_command = _band_bins("command_band", command_band, duration, step)
    unit = d.command.unit
    if d.command.kind == "none":
        if command_range is not None:
            raise BadInput(f"damper {d.name!r} takes no command: leave command_range out (its command is 0)")
        lo = hi = 0.0
    elif command_range is None:
        if not d.command.identified:
            raise BadInput(f"damper {d.name!r} has no identified command range: give command_range=(lo, hi) "
                             f"in {unit}")
        lo, hi = float(d.command.min), float(d.command.max)
    else:
        if isinstance(command_range, (str, bytes)) or not hasattr(command_range, "__len__") \
                or len(command_range) != 2:
            raise BadInput(f"command_range must be a pair (lo, hi) of commands in {unit} with lo <= hi, "
                             f"got {command_range!r}")
        lo = finite_number("command_range[0]", command_range[0], unit)
        hi = finite_number("command_range[1]", command_range[1], unit)
        if lo > hi:
            raise BadInput(f"command_range must be a pair (lo, hi) of commands in {unit} with lo <= hi, "
                             f"got ({lo:g}, {hi:g})")
    noise, seed, rtol, atol, max_steps = _simulated_test_arguments(noise, seed, name, rtol, atol)
    if d.command.kind != "none":
        d.command.warn_outside([lo, hi], f"damper {d.name!r}")

    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(3)]
    phi_stroke = _phases(len(f_stroke), streams[0])
    phi_command = _phases(len(f_command), streams[1])
    # equal amplitudes a at frequencies k / duration: RMS a sqrt(K / 2) over the duration
    a = stroke_rms * math.sqrt(2.0 / len(f_stroke))
    fade = min(0.5, duration / 4)
    grid = step * np.arange(n + 1)
    x_np, v_np = _random_stroke(a, f_stroke, phi_stroke, fade, np)(grid)
    peak = float(np.max(np.abs(v_np)))
    if peak > MAX_STROKE_VELOCITY:
        raise BadInput(f"the peak stroke velocity is {peak:.3g} m/s (stroke_rms {stroke_rms:g} m over "
                         f"{stroke_band[0]:g}-{stroke_band[1]:g} Hz), above {MAX_STROKE_VELOCITY:g} m/s; MR damper "
                         f"tests run below a few m/s: lower stroke_rms or the band")
    g = np.sin(2 * math.pi * np.outer(grid, f_command) + phi_command).sum(axis=1)
    command = lo + (hi - lo) * (g - g.min()) / (g.max() - g.min())

    dae = damper_dae(d, _random_stroke(a, f_stroke, phi_stroke, fade, ca))
    kernel = Kernel(dae, solver="idas", rtol=rtol, atol=atol, max_steps=max_steps, suppress_algebraic=False)
    p = np.asarray(dae.parameter_vector(), dtype=float)
    rest = d.rest_state(0.0, float(command[0]))
    x = np.array([float(rest[s]) for s in d.state_names])
    guess = d.algebraic_guess()
    z = np.r_[[guess[w] for w in d.algebraic_names], 0.0, 0.0, 0.0]
    Z = np.empty((dae.z.numel(), n + 1))
    Z[:, 0], _ = kernel.start(0.0, x, p, [command[0]], z)
    z = Z[:, 0]
    # each interval restarts with its own held command; chunks of one size
    # share one compiled repetition of the step (and a failure names its time)
    for i in range(0, n, _RANDOM_CHUNK):
        j = min(n, i + _RANDOM_CHUNK)
        u = command[i:j].reshape(1, -1)
        if kernel.nx == 0:  # a memoryless law: nothing to integrate, it is evaluated
            xs, zs = np.zeros((0, j - i)), np.zeros((kernel.nz, j - i))
        else:
            xs, zs = kernel.steps(grid[i:j + 1], x, p, u, z)
        Z[:, i + 1:j + 1], _ = kernel.signals(grid[i + 1:j + 1], xs, zs, p, u)
        x, z = xs[:, -1], Z[:, j]
    names = dae.algebraic_names
    force = Z[names.index("force")].copy()
    if noise > 0:
        force += streams[2].normal(0.0, noise, n + 1)
    label = name or f"random-{d.name}-seed{int(seed)}"
    shown = f"{lo:g}-{hi:g}{' ' + unit if unit else ''}" if unit else "none"
    source = (f"synthetic random test: damper {d.name!r} ({d.model}), stroke RMS {stroke_rms:g} m over "
              f"{f_stroke[0]:g}-{f_stroke[-1]:g} Hz, command {shown} over {f_command[0]:g}-{f_command[-1]:g} Hz "
              f"held per sample, {duration:g} s at {1 / step:.6g} Hz, noise {noise:g} N, seed {int(seed)}")
    prov = {"format": "synthetic-random", "damper": d.name, "model": d.model,
            "parameters": d.parameters.valuesdict(), "command_kind": d.command.kind, "duration": duration,
            "step": step, "stroke_rms": stroke_rms, "stroke_band": (float(stroke_band[0]), float(stroke_band[1])),
            "command_range": (lo, hi), "command_band": (float(command_band[0]), float(command_band[1])),
            "noise": noise, "seed": int(seed), "rtol": rtol, "atol": atol, "fade": fade,
            "stroke_amplitude": a, "stroke_frequencies": f_stroke.tolist(), "stroke_phases": phi_stroke.tolist(),
            "command_frequencies": f_command.tolist(), "command_phases": phi_command.tolist(),
            "command_hold": "zero-order: command[k] over (t[k], t[k+1]]"}
    return Dataset(label, grid, Z[names.index("x")], Z[names.index("v")], force, command, unit, source, prov)


def _rig_damper(damper):
    """``damper`` (or the preset it names) as a damper a test rig drives:
    one whose command is a voltage, a current or nothing, not a force."""
    d = as_damper(damper)
    if d.command.kind == "force":
        raise BadInput(f"damper {d.name!r} takes a force command (an ideal device): synthetic damper tests "
                       f"need a damper driven by a voltage, a current or nothing")
    return d
