"""Road profiles as functions of time: bump, step, random (eq. 4.1), ISO 8608.

A road gives the height ``z_r`` [m] and its rate ``z_r'`` [m/s] under the
tyre as a function of time [s]. It is made of smooth *pieces* between
*breakpoints* (the bump's start and end, the step's instant): the simulator
integrates piece by piece so IDAS never sees a kink or a jump, and applies
the physics of a jump in ``z_r`` at the breakpoint (see
:meth:`mrsuspension.model.vehicle.QuarterCarModel.jump`).

The same road evaluates numerically (``road(t)``, numpy arrays) and
symbolically (``road.symbolic(t)``, CasADi), so controllers and optimisers
can use it too.

A road with many sines (an ISO 8608 profile has hundreds) is expensive to
evaluate at every solver call. :func:`sampled` turns it into a
:class:`Sampled` road: a cubic Hermite interpolant of exact heights and
slopes at knots a fixed step apart, which the solver reads from a lookup
table one *page* (16384 knots) at a time, so the road never exists as one
table for the whole run: memory stays bounded however long the run.

Factories: :func:`bump`, :func:`step`, :func:`random_road` (thesis eq. 4.1),
:func:`iso8608` (ISO 8608 classes A-H), :func:`flat`, :func:`road` (by name),
:func:`sampled` (a smooth road as a windowed cubic of samples, for speed) and
:func:`tabulate` (a spline through samples over a fixed span, for measured
or custom profiles). :func:`segments` gives a run's smooth stretches between
the breakpoints, with their pieces and jumps: the simulation and the closed
loop both restart by it.
"""

from __future__ import annotations

import math
from fractions import Fraction
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .checks import finite_number, positive_integer, positive_number

__all__ = ["Road", "SumOfSines", "Tabulated", "Sampled", "Bump", "Step", "Flat", "bump", "step", "flat",
           "random_road", "iso8608", "iso8608_rms", "road", "tabulate", "sampled", "check_road_step", "tabulation_error", "ISO8608_CLASSES",
           "ROAD_NAMES", "Segment", "segments"]

#: ISO 8608 geometric-mean displacement PSD Gd(n0) per class, n0 = 0.1 cycles/m [m^3].
ISO8608_CLASSES = {c: 16e-6 * 4 ** i for i, c in enumerate("ABCDEFGH")}
ISO8608_N0 = 0.1  # cycles/m

ROAD_NAMES = ("bump", "step", "random", "flat") + tuple(f"iso-{c}" for c in "ABCDEFGH")


class Road:
    """Base class: a road is smooth pieces between breakpoints.

    Subclasses implement :meth:`pieces`, which returns one ``(z_r, z_r')``
    pair of expressions per piece, written with CasADi operations so they
    work on floats and symbols alike.
    """

    name: str = "road"
    #: Times [s] at which the road is not smooth, in increasing order.
    breakpoints: tuple[float, ...] = ()

    def pieces(self, t) -> list[tuple]:
        """``[(z_r, z_r'), ...]``: one smooth expression pair per piece."""
        raise NotImplementedError

    # -- evaluation --------------------------------------------------------
    def symbolic(self, t, piece=None):
        """``(z_r, z_r')`` as CasADi expressions of ``t``.

        Parameters
        ----------
        t : casadi.SX or float
            Time [s].
        piece : casadi.SX, int or None
            Select the piece explicitly (the simulator does, per segment);
            ``None`` selects by time with ``if_else``.
        """
        ps = self.pieces(t)
        zr, zv = ps[-1]
        for k in range(len(ps) - 2, -1, -1):
            cond = (piece < k + 0.5) if piece is not None else (t < self.breakpoints[k])
            zr = ca.if_else(cond, ps[k][0], zr)
            zv = ca.if_else(cond, ps[k][1], zv)
        return zr, zv

    def __call__(self, t):
        """Numeric ``(z_r, z_r')`` at times ``t`` [s] (scalar or array)."""
        t_arr = np.atleast_1d(np.asarray(t, dtype=float))
        f = self._function()
        zr, zv = f(t_arr.reshape(1, -1))
        zr, zv = np.asarray(zr).ravel(), np.asarray(zv).ravel()
        if np.ndim(t) == 0:
            return float(zr[0]), float(zv[0])
        return zr.reshape(np.shape(t)), zv.reshape(np.shape(t))

    def _function(self) -> ca.Function:
        f = getattr(self, "_cached_function", None)
        if f is None:
            ts = ca.SX.sym("t")
            f = ca.Function("road", [ts], list(self.symbolic(ts)))
            object.__setattr__(self, "_cached_function", f)
        return f

    def piece_index(self, t: float) -> int:
        """Index of the piece that holds time ``t`` (right-continuous)."""
        return int(np.searchsorted(np.asarray(self.breakpoints), t, side="right"))

    def piece_before(self, t: float) -> int:
        """Index of the piece in effect just before ``t`` (left-continuous):
        the road a run starting at ``t`` stands on before anything happens."""
        return int(np.searchsorted(np.asarray(self.breakpoints), t, side="left"))

    def height_before(self, t: float) -> float:
        """Road height [m] just before ``t`` (the left limit at a breakpoint)."""
        if not self.breakpoints:
            return float(self(t)[0])
        return float(self.pieces(ca.DM(float(t)))[self.piece_before(t)][0])

    def page(self, t_start: float, t_stop: float = math.inf):
        """The road to integrate from ``t_start`` [s] on (towards ``t_stop``),
        and the time [s] it holds up to: the road itself, for ever, except for
        a sampled road, which the solver reads a page at a time."""
        return self, math.inf

    def jump(self, k: int) -> float:
        """Jump of ``z_r`` [m] at breakpoint ``k`` (right minus left limit)."""
        tb = self.breakpoints[k]
        ps = self.pieces(ca.DM(tb))
        return float(ps[k + 1][0]) - float(ps[k][0])

    def final_height(self) -> float:
        """Height the road settles at after its last breakpoint [m] (for
        settling metrics; ``nan`` for a road that never settles)."""
        return math.nan

    def describe(self) -> str:
        return self.name


@dataclass(frozen=True)
class Segment:
    """One smooth stretch of a road in a run (:func:`segments`).

    Attributes
    ----------
    start, end : float
        Where it begins and ends [s]; a run integrates it without a restart
        for the road.
    piece : int
        The road's piece over ``(start, end)`` (:meth:`Road.pieces`).
    jumps : tuple of float
        The jump of ``z_r`` [m] (:meth:`Road.jump`) at each of the road's
        breakpoints at ``start``, in order: one for a segment that starts
        at a breakpoint (``0.0`` where the road is continuous there), none
        for the run's first segment when no breakpoint is at its start.
    """

    start: float
    end: float
    piece: int
    jumps: tuple[float, ...] = ()


def segments(road: Road, t0: float, t1: float, at: Callable[[float], float] | None = None) -> Iterator[Segment]:
    """The road's smooth stretches over a run from ``t0`` to ``t1`` [s].

    A run restarts at each of the road's breakpoints in ``[t0, t1)``, moves
    to the next piece there and applies the physics of the jump in ``z_r``
    (:meth:`~mrsuspension.model.vehicle.QuarterCarModel.jump`); this says
    where, so the simulation and the closed loop do it alike.

    Parameters
    ----------
    road : Road
    t0, t1 : float
        The run's start and end [s], ``t0 < t1``.
    at : callable, optional
        ``at(b) -> float``: the time [s] the run takes breakpoint ``b`` at
        (the simulation moves one within rounding of an output time onto it;
        the closed loop refuses one between its samples, by raising);
        default ``b`` itself. Breakpoints taken at the same time start one
        segment, with their jumps in order; one taken at ``t1`` or later is
        past the run.

    Yields
    ------
    Segment
        In time order, covering ``[t0, t1]`` without gaps: the first starts
        at ``t0`` on the piece in effect just before it
        (:meth:`Road.piece_before`) advanced past any breakpoint at ``t0``,
        the last ends at ``t1``.

    Examples
    --------
    >>> from mrsuspension.roads import bump, segments
    >>> [(s.start, s.end, s.piece) for s in segments(bump(duration=0.5, start=0.2), 0.0, 1.0)]
    [(0.0, 0.2, 0), (0.2, 0.7, 1), (0.7, 1.0, 2)]
    """
    start, piece, jumps = float(t0), road.piece_before(t0), ()
    for k, b in enumerate(road.breakpoints):
        # one before t0, however close, is behind the run: piece_before counts it
        if not (t0 <= b < t1):
            continue
        tb = float(b) if at is None else float(at(b))
        if tb >= t1:
            break
        if tb > start:
            yield Segment(start, tb, piece, jumps)
            start, jumps = tb, ()
        piece = k + 1
        jumps = (*jumps, road.jump(k))
    yield Segment(start, float(t1), piece, jumps)


@dataclass(frozen=True, eq=False)
class Flat(Road):
    """Flat road, ``z_r = 0`` (for equilibrium and free-response tests)."""

    name: str = "flat"

    def pieces(self, t):
        return [(0 * t, 0 * t)]

    def final_height(self):
        return 0.0


@dataclass(frozen=True, eq=False)
class Bump(Road):
    """Half-sine bump ``z_r = h sin(pi (t - t0) / T)`` for ``t0 <= t <= t0 + T``.

    The thesis (section 4.2) builds it in Simulink from two sine waves of
    amplitude 0.05 m and 2 pi rad/s, the second delayed by half a period and
    opposite in sign, which sum to one half-sine 0.05 m high lasting 0.5 s.

    Parameters
    ----------
    height : float
        Bump height ``h`` [m].
    duration : float
        Bump length in time ``T`` [s].
    start : float
        Start time ``t0`` [s].
    """

    height: float = 0.05
    duration: float = 0.5
    start: float = 0.0
    name: str = "bump"
    breakpoints: tuple = field(init=False)

    def __post_init__(self):
        _check_positive("bump duration", self.duration, "s")
        _check_finite("bump height", self.height, "m")
        _check_finite("bump start", self.start, "s")
        object.__setattr__(self, "breakpoints", (self.start, self.start + self.duration))

    def pieces(self, t):
        w = math.pi / self.duration
        zero = 0 * t
        return [(zero, zero),
                (self.height * ca.sin(w * (t - self.start)), self.height * w * ca.cos(w * (t - self.start))),
                (zero, zero)]

    def final_height(self):
        return 0.0

    def describe(self):
        return f"bump {self.height:g} m, {self.duration:g} s from t = {self.start:g} s"


@dataclass(frozen=True, eq=False)
class Step(Road):
    """Step of ``height`` [m] at ``time`` [s] (thesis section 4.2: 0.05 m at 0.5 s)."""

    height: float = 0.05
    time: float = 0.5
    name: str = "step"
    breakpoints: tuple = field(init=False)

    def __post_init__(self):
        _check_finite("step height", self.height, "m")
        _check_finite("step time", self.time, "s")
        object.__setattr__(self, "breakpoints", (self.time,))

    def pieces(self, t):
        zero = 0 * t
        return [(zero, zero), (zero + self.height, zero)]

    def final_height(self):
        return float(self.height)

    def describe(self):
        return f"step {self.height:g} m at t = {self.time:g} s"


@dataclass(frozen=True, eq=False)
class SumOfSines(Road):
    """``z_r(t) = sum_i a_i sin(w_i t + phi_i)``.

    Parameters
    ----------
    amplitudes : array [m]
    frequencies : array [rad/s]
    phases : array [rad]
    """

    amplitudes: tuple
    frequencies: tuple
    phases: tuple
    name: str = "sum-of-sines"
    info: str = ""

    def __post_init__(self):
        a, w, ph = (np.asarray(v, dtype=float).ravel() for v in
                    (self.amplitudes, self.frequencies, self.phases))
        if not (a.size == w.size == ph.size) or a.size == 0:
            raise ValueError("sum of sines: amplitudes, frequencies and phases must be "
                             "non-empty arrays of one length")
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(w)) and np.all(np.isfinite(ph))):
            raise ValueError("sum of sines: amplitudes, frequencies and phases must be finite")
        for name, v in (("amplitudes", a), ("frequencies", w), ("phases", ph)):
            object.__setattr__(self, name, tuple(v.tolist()))

    def __repr__(self) -> str:
        # the dataclass repr printed every wave: 1700 numbers for an ISO road
        w = np.asarray(self.frequencies) / (2 * np.pi)
        what = self.info or f"{len(self.amplitudes)} waves"
        return (f"SumOfSines({self.name!r}: {what}; {w.min():.3g}-{w.max():.3g} Hz, largest amplitude "
                f"{1e3 * max(abs(x) for x in self.amplitudes):.3g} mm)")

    def pieces(self, t):
        a = ca.DM(self.amplitudes)
        w = ca.DM(self.frequencies)
        ph = ca.DM(self.phases)
        arg = w * t + ph
        return [(ca.dot(a, ca.sin(arg)), ca.dot(a * w, ca.cos(arg)))]

    def __call__(self, t):
        # Vectorised numpy evaluation: the road is a plain sum, no need for CasADi.
        a, w, ph = (np.asarray(v) for v in (self.amplitudes, self.frequencies, self.phases))
        tt = np.asarray(t, dtype=float)
        arg = np.multiply.outer(tt, w) + ph
        zr, zv = np.sin(arg) @ a, np.cos(arg) @ (a * w)
        if np.ndim(t) == 0:
            return float(zr), float(zv)
        return zr, zv

    def sample(self, t0: float, step: float, n: int):
        """``(z_r, z_r')`` at the ``n`` uniform times ``t0 + k step`` [s].

        Uses ``exp(i w (t0 + (b + j) step)) = exp(i w (t0 + b step)) exp(i w j step)``
        over blocks of ``j``, so the whole grid is one complex matrix product
        instead of ``n x waves`` sines: exact to rounding, and tens of times
        faster than evaluating each sine.
        """
        a, w, ph = (np.asarray(v, dtype=float) for v in (self.amplitudes, self.frequencies, self.phases))
        block = 128  # E below is block x 2 waves: 1.2 MB for an ISO road
        starts = t0 + step * np.arange(0, n, block)
        cached = getattr(self, "_block_phasors", None)
        if cached is not None and cached[0] == step:
            E = cached[1]
        else:  # the same for every call at this step: a sampled road's pages share it
            arg = np.multiply.outer(step * np.arange(block), w)                # block x waves
            E = np.hstack([np.cos(arg), np.sin(arg)])                          # [Re, Im] of exp(i w j step)
            object.__setattr__(self, "_block_phasors", (step, E))
        phase = np.multiply.outer(w, starts) + ph[:, None]                     # waves x blocks
        C, S = np.cos(phase), np.sin(phase)
        aw = (a * w)[:, None]
        # Im(E (a e^{i phase})) and Re(E (a w e^{i phase})) as one real product:
        # half the work of the complex one
        M = np.block([[a[:, None] * S, aw * C], [a[:, None] * C, -aw * S]])   # 2 waves x 2 blocks
        out = E @ M                                                            # block x 2 blocks
        nb = starts.size
        z = out[:, :nb].T.ravel()[:n]
        v = out[:, nb:].T.ravel()[:n]
        return z, v

    def sample_uniform(self, t0: float, step: float, n: int):
        """``(z_r, z_r')`` at the ``n`` uniform times ``t0 + k step`` [s], as
        :meth:`sample` gives them (to rounding), by one inverse FFT where the
        frequencies are a uniform grid (an ISO 8608 road's are) and
        :meth:`sample` otherwise.

        With ``w_i = w_0 + i dw`` and ``dw step / (2 pi) = q / N`` (``q``,
        ``N`` whole: ``N`` = 10 000 for an ISO road at 20 m/s sampled every
        1 ms), ``sum_i c_i exp(i w_i (t0 + k step))`` is ``exp(i w_0 k step)``
        times the inverse DFT of the ``c_i = a_i exp(i (w_i t0 + phi_i))``
        at bin ``q k mod N``: ``O(N log N + n)`` instead of ``n x waves``
        products. The phases at ``t0`` are evaluated exactly from each
        ``w_i``; within the call, a wave's phase departs from ``w_i t`` by its
        frequency's distance from the grid (rounding: 1e-13 rad/s for an ISO
        road) times ``k step``, so long runs are sampled in pieces.
        """
        plan = self._fft_plan(step)
        if plan is None or n < 1:
            return self.sample(t0, step, n)
        q, N, w0 = plan
        a, w, ph = (np.asarray(v, dtype=float) for v in (self.amplitudes, self.frequencies, self.phases))
        c = a * np.exp(1j * (w * t0 + ph))
        bins = np.arange(w.size) % N
        # waves that share a bin (more waves than N) add: exp(2 pi i N k / N) = 1
        spec = np.zeros((2, N), dtype=complex)
        np.add.at(spec[0], bins, c)
        np.add.at(spec[1], bins, c * w)
        table = np.fft.ifft(spec, axis=1, norm="forward")     # sum_i spec_i exp(+2 pi i i j / N)
        k = np.arange(n)
        carrier = np.exp(1j * (w0 * step) * k)
        j = (q * k) % N
        z = (carrier * table[0, j]).imag
        v = (carrier * table[1, j]).real
        return z, v

    #: Largest inverse DFT :meth:`sample_uniform` uses; beyond, :meth:`sample`.
    FFT_MAX = 2 ** 17

    def _fft_plan(self, step: float):
        """``(q, N, w_0)`` of :meth:`sample_uniform` at ``step``, or ``None``
        when the frequencies are not a uniform grid, or its step over a
        sample is not ``q / N`` cycles to rounding with ``N <= FFT_MAX``."""
        cached = getattr(self, "_fft_plans", None)
        if cached is None:
            cached = {}
            object.__setattr__(self, "_fft_plans", cached)
        if step in cached:
            return cached[step]
        plan = None
        w = np.asarray(self.frequencies, dtype=float)
        dw = (w[-1] - w[0]) / (w.size - 1) if w.size > 1 else 0.0
        grid = w[0] + dw * np.arange(w.size)
        if np.max(np.abs(w - grid)) <= 1e-13 * max(1.0, float(np.max(np.abs(w)))):
            cycles = dw * step / (2 * math.pi)
            ratio = Fraction(cycles).limit_denominator(self.FFT_MAX)
            # the rational must be the step to rounding: its error, times the
            # samples and the waves, is then a rounding of each phase
            if abs(float(ratio) - cycles) <= 1e-14 * abs(cycles):
                plan = (ratio.numerator, ratio.denominator, float(w[0]))
        cached[step] = plan
        return plan

    def max_frequency(self) -> float:
        """Highest frequency in the profile [Hz]."""
        return float(np.max(np.abs(self.frequencies))) / (2 * math.pi)

    def rms(self) -> float:
        """Root-mean-square height over a long time [m]."""
        return float(np.sqrt(0.5 * np.sum(np.square(self.amplitudes))))

    def rate_rms(self) -> float:
        """Root-mean-square rate ``z_r'`` over a long time [m/s]."""
        aw = np.asarray(self.amplitudes) * np.asarray(self.frequencies)
        return float(np.sqrt(0.5 * np.sum(aw * aw)))

    def describe(self):
        return self.info or self.name


class Tabulated(Road):
    """A road given by samples, interpolated by a cubic spline.

    The spline is scipy's not-a-knot cubic through the samples; ``z_r'`` is
    its exact derivative, so the pair is consistent. Used for measured
    profiles and, by :func:`tabulate`, to make a many-wave random road cheap
    to evaluate: one table lookup and a cubic instead of hundreds of sines
    per solver call.

    Parameters
    ----------
    t : array
        Sample times [s], increasing, uniformly or not.
    height : array
        Road height at ``t`` [m].
    name : str
        Label.
    """

    def __init__(self, t, height, name: str = "tabulated", info: str = ""):
        from scipy.interpolate import CubicSpline

        t = np.asarray(t, dtype=float).ravel()
        h = np.asarray(height, dtype=float).ravel()
        if t.size < 4 or t.size != h.size:
            raise ValueError("tabulated road: t and height must be arrays of one length, at least 4 samples")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(h))) or np.any(np.diff(t) <= 0):
            raise ValueError("tabulated road: t must be finite and strictly increasing, height finite")
        self.t, self.height, self.name, self.info = t, h, name, info
        self.error = {}  # filled by tabulate(): max interpolation error against the source road
        # Fitting with scipy is linear in the number of samples (CasADi's own
        # B-spline fit grows faster). The per-interval coefficients go into a
        # table that CasADi looks up exactly at the interval's start, so the
        # solver evaluates the same cubic scipy fitted.
        self._cubic = CubicSpline(t, h, bc_type="not-a-knot")
        c = self._cubic.c                                          # 4 x (n-1), highest power first
        starts = t[:-1]
        ts = ca.SX.sym("t")
        uniform = np.allclose(np.diff(t), t[1] - t[0], rtol=1e-9, atol=0)
        table = ca.interpolant("road_table", "linear", [starts.tolist()], c.T.ravel().tolist(),
                               {"lookup_mode": ["exact" if uniform else "binary"]})
        if uniform:
            h0 = (t[-1] - t[0]) / (t.size - 1)
            k = ca.fmin(ca.fmax(ca.floor((ts - t[0]) / h0), 0), t.size - 2)
            left = t[0] + k * h0
        else:
            left = ca.interpolant("road_left", "linear", [starts.tolist()], starts.tolist())(ts)
        coef = table(left)
        d = ts - left
        zr = ((coef[0] * d + coef[1]) * d + coef[2]) * d + coef[3]
        zv = (3 * coef[0] * d + 2 * coef[1]) * d + coef[2]
        self._pair = ca.Function("road_pair", [ts], [zr, zv])

    def __call__(self, t):
        """Numeric ``(z_r, z_r')``: the same cubic, evaluated by scipy."""
        tt = np.asarray(t, dtype=float)
        zr, zv = self._cubic(tt), self._cubic(tt, 1)
        if np.ndim(t) == 0:
            return float(zr), float(zv)
        return zr, zv

    @property
    def span(self) -> tuple[float, float]:
        """Time interval the samples cover [s]."""
        return float(self.t[0]), float(self.t[-1])

    def pieces(self, t):
        zr, zv = self._pair(t)
        return [(zr, zv)]

    def final_height(self):
        return math.nan

    def describe(self):
        return self.info or self.name


class Sampled(Road):
    """A smooth road as a cubic Hermite interpolant of its exact samples.

    Knots lie at ``t_k = k h`` (``h`` the step, anchored at ``t = 0``). On
    each interval the height is the cubic that matches the source road's
    exact height and slope at both knots, and ``z_r'`` is that cubic's
    derivative: the pair is consistent and continuously differentiable. The
    height error is at most ``h^4 / 384`` times the largest fourth
    derivative, about ``(w h)^4 / 384`` of a component's amplitude (1.6e-6
    at 40 knots per period).

    The solver reads the road a *page* at a time (:meth:`page`): a table of
    the cubics' coefficients over ``page_knots`` intervals, looked up in
    constant time. Only the page in use exists, so memory does not grow with
    the run; the interpolant is the same function of time on every page.

    Parameters
    ----------
    source : SumOfSines
        A road with exact vectorised sampling (``sample(t0, step, n)``).
    step : float
        Knot step ``h`` [s].
    page_knots : int
        Knot intervals per page (16384: 0.5 MB of coefficients, 7.4 s of an
        ISO road at 20 m/s; a page costs about as much to build as to use).
    """

    def __init__(self, source, step: float, page_knots: int = 16384):
        _check_positive("road step", step, "s")
        if not hasattr(source, "sample") or source.breakpoints:
            raise ValueError("sampled: the source must be a smooth road with exact sampling (a sum of sines)")
        # a page must reach past the knot it starts from, with one to spare
        self.source, self.step, self.page_knots = source, float(step), positive_integer("page_knots", page_knots, 16)
        self.name = source.name
        self.error = {}  # filled by sampled(): largest interpolation error against the source road
        self._pages: dict = {}

    def __repr__(self) -> str:
        return f"Sampled({self.source.describe()!r}, step={self.step:g})"

    def describe(self) -> str:
        return f"{self.source.describe()} (cubic through exact samples every {self.step * 1e3:.3g} ms)"

    def max_frequency(self) -> float:
        """Highest frequency of the source road [Hz]."""
        return self.source.max_frequency()

    def final_height(self):
        return math.nan

    def pieces(self, t):
        raise TypeError("a sampled road is evaluated a page at a time: use road.page(t0)[0].symbolic(t)")

    def page(self, t_start: float, t_stop: float = math.inf):
        """The page from the knot before ``t_start`` [s], and the time [s] it
        covers up to.

        A page holds ``page_knots`` intervals, or fewer (a multiple of 1024)
        when ``t_stop`` [s] comes sooner. The last page is kept, so runs over
        the same span share one page (and the kernel built for it), and a
        long run holds one page at a time.
        """
        h = self.step
        k0 = int(math.floor(t_start / h)) - 1
        n = self.page_knots
        if math.isfinite(t_stop):
            need = int(math.ceil((t_stop - k0 * h) / h)) + 3
            n = min(n, 1024 * max(1, -(-need // 1024)))
        hit = self._pages.get((k0, n))
        if hit is None:
            self._pages.clear()  # before building the next: one page at a time
            hit = _SampledPage(self, k0, n)
            self._pages[(k0, n)] = hit
        return hit, hit.end

    def at_knot_midpoints(self, t0: float, t1: float, count: int = 2000):
        """Times [s] of up to ``count`` evenly spread knot midpoints in
        ``[t0, t1]``, where the interpolant is least accurate, as
        ``(first, stride, count)`` for :meth:`SumOfSines.sample`."""
        h = self.step
        k0, k1 = math.floor(t0 / h), math.floor(t1 / h)
        every = max(1, (k1 - k0) // count)
        n = max(1, (k1 - k0) // every)
        return (k0 + 0.5) * h, every * h, n

    def __call__(self, t):
        """Numeric ``(z_r, z_r')``: the interpolant the solver sees."""
        tt = np.asarray(t, dtype=float)
        h = self.step
        k = np.floor(tt / h)
        z0, v0 = self.source(k * h)
        z1, v1 = self.source((k + 1) * h)
        c = hermite_coefficients(z0, v0 * h, z1, v1 * h)
        zr, zv = cubic(c, tt / h - k, h)
        if np.ndim(t) == 0:
            return float(zr), float(zv)
        return zr, zv


def hermite_coefficients(z0, d0, z1, d1):
    """Coefficients ``c0 + c1 s + c2 s^2 + c3 s^3`` on ``s in [0, 1]`` of the cubic
    with heights ``z0``, ``z1`` and slopes (times the step) ``d0``, ``d1`` at the ends."""
    return z0, d0, 3 * (z1 - z0) - 2 * d0 - d1, 2 * (z0 - z1) + d0 + d1


def cubic(c, s, h):
    """Height and rate of the cubic ``c`` at ``s`` on an interval of length ``h``;
    works on numbers, numpy arrays and CasADi expressions alike."""
    c0, c1, c2, c3 = c
    return ((c3 * s + c2) * s + c1) * s + c0, ((3 * c3 * s + 2 * c2) * s + c1) / h


class _SampledPage(Road):
    """Knots ``k0 .. k0 + n`` of a :class:`Sampled` road as a lookup table."""

    def __init__(self, road: Sampled, k0: int, n: int):
        h = road.step
        self.name, self.sampled, self.k0 = road.name, road, k0
        self.start, self.end = k0 * h, (k0 + n - 1) * h
        # in pieces: the sum's temporaries grow with the knots sampled at once
        parts = [road.source.sample((k0 + a) * h, h, min(4096, n + 1 - a)) for a in range(0, n + 1, 4096)]
        z, v = np.concatenate([q[0] for q in parts]), np.concatenate([q[1] for q in parts])
        d = v * h
        coef = np.column_stack(hermite_coefficients(z[:-1], d[:-1], z[1:], d[1:]))  # n x 4
        # a linear interpolant read at whole indices returns the stored rows exactly;
        # lists, because CasADi converts them about four times faster than numpy
        # arrays (the list's 2 MB are freed at once)
        self._table = ca.interpolant("road_page", "linear", [np.arange(n, dtype=float).tolist()],
                                     coef.ravel().tolist(), {"lookup_mode": ["exact"]})
        self._n = n

    def pieces(self, t):
        h = self.sampled.step
        x = t / h - self.k0
        j = ca.fmin(ca.fmax(ca.floor(x), 0), self._n - 1)
        c = self._table(j)
        return [cubic((c[0], c[1], c[2], c[3]), x - j, h)]

    def __call__(self, t):
        return self.sampled(t)

    def final_height(self):
        return math.nan

    def max_frequency(self) -> float:
        return self.sampled.max_frequency()

    def describe(self) -> str:
        return self.sampled.describe()


#: A sum of more sines than this is sampled for the solver by default (a
#: table is cheaper to read than the sum); fewer are evaluated exactly.
SAMPLE_ABOVE_WAVES = 32
#: Knots per period of the highest frequency for the default step of :func:`sampled`.
KNOTS_PER_PERIOD = 40
#: Coarsest step :func:`sampled` accepts, as a fraction of the shortest period
#: (there the interpolant is off by about 0.6 % of that component).
COARSEST_STEP = 1 / 8


def tabulation_error(exact: Road, approx: Road, t0: float, t1: float, count: int = 2000) -> dict:
    """Largest differences of ``approx`` from ``exact`` over ``[t0, t1]`` [s].

    For a :class:`Sampled` road of a sum of sines, measured at up to
    ``count`` evenly spread knot midpoints (where the interpolant is least
    accurate), with the sines summed by :meth:`SumOfSines.sample`; else at
    ``count`` uniform times. Returns ``height`` [m], ``rate`` [m/s] and, for
    scale, the exact road's ``height_rms`` and ``rate_rms`` where it knows them.
    """
    if isinstance(approx, Sampled) and hasattr(exact, "sample"):
        first, stride, n = approx.at_knot_midpoints(t0, t1, count)
        h = approx.step
        ez, ev = exact.sample(first, stride, n)
        z0, v0 = exact.sample(first - h / 2, stride, n)
        z1, v1 = exact.sample(first + h / 2, stride, n)
        az, av = cubic(hermite_coefficients(z0, v0 * h, z1, v1 * h), 0.5, h)
    else:
        tm = np.linspace(t0, t1, count)
        (ez, ev), (az, av) = exact(tm), approx(tm)
    out = {"height": float(np.max(np.abs(az - ez))), "rate": float(np.max(np.abs(av - ev)))}
    if hasattr(exact, "rms"):
        out.update(height_rms=exact.rms(), rate_rms=exact.rate_rms())
    return out


def check_road_step(road: Road, step: float) -> float:
    """``step`` [s] as a float, if it samples ``road`` finely enough.

    Raises
    ------
    ValueError
        Not a positive number of seconds, or coarser than 1/8 of the period
        of the road's highest frequency: the sampled road would be a
        different road.
    """
    _check_positive("road_step", step, "s")
    fmax = road.max_frequency()
    if step * fmax > COARSEST_STEP:
        raise ValueError(f"road_step = {step:g} s is too coarse for the road's highest frequency {fmax:.4g} Hz: "
                         f"the sampled road would be a different road. Use road_step <= "
                         f"{COARSEST_STEP / fmax:.3g} s, or 'auto' ({1 / (KNOTS_PER_PERIOD * fmax):.3g} s)")
    return float(step)


def sampled(road: Road, step: float | None = None, t_check: tuple[float, float] | None = None) -> Sampled:
    """A sum of sines as a :class:`Sampled` road: cheap to evaluate, any span.

    Parameters
    ----------
    road : SumOfSines
        The road to sample.
    step : float, optional
        Knot step [s]. Default: 1/40 of the period of the road's highest
        frequency. A step coarser than 1/8 of that period is refused: the
        sampled road would be a different road.
    t_check : (float, float), optional
        Interval [s] over which to measure the interpolation error against
        the exact road (at up to 2000 knot midpoints); stored in ``error``
        as ``height`` [m], ``rate`` [m/s] and the road's ``height_rms`` and
        ``rate_rms`` for scale.

    Raises
    ------
    ValueError
        A step that is not a positive number of seconds, or one too coarse.
    """
    if step is None:
        step = 1.0 / (KNOTS_PER_PERIOD * max(road.max_frequency(), 1e-3))
    check_road_step(road, step)
    out = Sampled(road, step)
    if t_check is not None:
        out.error = tabulation_error(road, out, *t_check)
    return out


def tabulate(road: Road, t0: float, t1: float, step: float | None = None) -> Tabulated:
    """Sample a smooth road on ``[t0, t1]`` and return it as a :class:`Tabulated` spline.

    Parameters
    ----------
    road : Road
        A road without breakpoints (a sum of sines).
    t0, t1 : float
        Interval to cover [s] (a little margin is added).
    step : float, optional
        Sample step [s]. Default: 1/40 of the period of the road's highest
        frequency, which keeps the spline's height error near 1e-5 of that
        component's amplitude (cubic interpolation error ~ (w h)^4 / 384).

    The largest height and rate errors at the midpoints of the samples,
    against the source road, are stored in the result's ``error`` dict.
    """
    if road.breakpoints:
        raise ValueError("tabulate: the road has breakpoints; tabulate only smooth roads")
    if step is None:
        fmax = road.max_frequency() if hasattr(road, "max_frequency") else 50.0
        step = 1.0 / (40.0 * max(fmax, 1e-3))
    _check_positive("tabulation step", step, "s")
    if not t1 > t0:
        raise ValueError(f"tabulate: need t1 > t0, got [{t0}, {t1}]")
    n = int(math.ceil((t1 - t0) / step)) + 5
    start = t0 - 2 * step
    tt = start + step * np.arange(n)
    zr = road.sample(start, step, n)[0] if hasattr(road, "sample") else road(tt)[0]
    tab = Tabulated(tt, zr, name=road.name, info=f"{road.describe()} (spline, step {step * 1e3:.3g} ms)")
    # error check at midpoints of the samples (every k-th, up to ~2000 of them)
    every = max(1, (n - 1) // 2000)
    count = (n - 1) // every
    if hasattr(road, "sample"):
        exact_z, exact_v = road.sample(start + step / 2, step * every, count)
    else:
        exact_z, exact_v = road(start + step / 2 + step * every * np.arange(count))
    spl_z, spl_v = tab(start + step / 2 + step * every * np.arange(count))
    tab.error = {"height": float(np.max(np.abs(spl_z - exact_z))),
                 "rate": float(np.max(np.abs(spl_v - exact_v))),
                 "height_rms": float(np.sqrt(np.mean(exact_z ** 2))),
                 "rate_rms": float(np.sqrt(np.mean(exact_v ** 2)))}
    return tab


def bump(height: float = 0.05, duration: float = 0.5, start: float = 0.0) -> Bump:
    """Half-sine bump (thesis section 4.2): ``height`` [m] over ``duration``
    [s] from ``start`` [s]. See :class:`Bump`.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> road = ms.bump(height=0.05, duration=0.5)
    >>> road.breakpoints
    (0.0, 0.5)
    >>> z, v = road(0.25)   # the crest: displacement [m] and its rate [m/s]
    >>> round(float(z), 6), round(float(v), 6)
    (0.05, 0.0)
    """
    return Bump(height, duration, start)


def step(height: float = 0.05, time: float = 0.5) -> Step:
    """Road step (thesis section 4.2): ``height`` [m] at ``time`` [s]. See :class:`Step`.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> ms.step(height=0.05, time=0.5).breakpoints
    (0.5,)
    """
    return Step(height, time)


def flat() -> Flat:
    """Flat road: zero displacement and rate at every time.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> ms.flat()(1.0)
    (0.0, 0.0)
    """
    return Flat()


def random_road(seed: int = 0, *, harmonics: int = 20, fundamental: float = 2 * math.pi * 0.5,
                rms: float = 0.01) -> SumOfSines:
    """Random road of thesis eq. 4.1, ``x_r(t) = sum_n A_n sin(n w0 t - theta_n)``.

    The thesis gives no amplitudes or frequencies; these defaults are ours:
    harmonics ``n = 1..N`` of ``w0`` (0.5 Hz to 10 Hz for N = 20, the band of
    body motion and of human sensitivity), amplitudes falling as ``1/n``
    (a road's displacement spectrum falls with frequency), scaled so the
    profile has the given RMS height, and phases ``theta_n`` uniform on
    ``[0, 2 pi)`` from ``seed``.

    Parameters
    ----------
    seed : int
        Seed of the phases (the road is deterministic given the seed).
    harmonics : int
        Number of harmonics ``N``.
    fundamental : float
        ``w0`` [rad/s].
    rms : float
        RMS road height [m].

    Examples
    --------
    >>> import mrsuspension as ms
    >>> ms.random_road(seed=3).info
    'random (eq. 4.1), 20 harmonics of 0.5 Hz, RMS 10 mm, seed 3'
    """
    if not isinstance(harmonics, int) or harmonics < 1:
        raise ValueError(f"random road: harmonics must be a positive integer, got {harmonics!r}")
    _check_positive("random road fundamental", fundamental, "rad/s")
    _check_positive("random road rms", rms, "m")
    rng = _rng(seed)
    n = np.arange(1, harmonics + 1)
    a = 1.0 / n
    a *= rms / math.sqrt(0.5 * np.sum(a ** 2))
    theta = rng.uniform(0, 2 * math.pi, harmonics)
    return SumOfSines(a, n * fundamental, -theta, name="random",
                      info=f"random (eq. 4.1), {harmonics} harmonics of {fundamental / (2 * math.pi):g} Hz, "
                           f"RMS {rms * 1e3:g} mm, seed {seed}")


def iso8608(road_class: str = "C", speed: float = 20.0, seed: int = 0, *,
            n_min: float = 0.011, n_max: float = 2.83, dn: float = 0.005) -> SumOfSines:
    """Random road of an ISO 8608 class, as a sum of cosines in space.

    Displacement PSD ``Gd(n) = Gd(n0) (n / n0)**-2``, ``n0 = 0.1`` cycles/m,
    with ``Gd(n0)`` the class's geometric mean (A: 16e-6 m^3, each next class
    four times more). The band ``[n_min, n_max]`` is cut into bands of width
    ``dn`` (the last one shorter); each band carries one line at its left
    edge ``n_i`` with the variance the spectrum has in that band, ``a_i^2 / 2
    = integral of Gd over the band``, so the profile's variance is exactly
    that of the spectrum over ``[n_min, n_max]`` (:func:`iso8608_rms`):
    ``z(s) = sum a_i cos(2 pi n_i s + phi_i)``, phases uniform from ``seed``,
    ``s = speed * t``. (Taking ``Gd(n_i) dn`` instead overstates the variance
    on this steep spectrum: 17.1 mm RMS instead of 15.2 mm for class C.) The
    profile repeats after ``1 / gcd(n_min, dn)`` metres (1000 m by default:
    50 s at 20 m/s).

    Parameters
    ----------
    road_class : str
        ``'A'`` to ``'H'``.
    speed : float
        Vehicle speed [m/s].
    seed : int
        Phase seed, a non-negative integer.
    n_min, n_max, dn : float
        Spatial frequency band and spacing [cycles/m].

    Examples
    --------
    Class C at 20 m/s: its profile over one repeat (1000 m, 50 s) has the
    class's RMS height over the band, 15.2 mm:

    >>> import numpy as np
    >>> import mrsuspension as ms
    >>> from mrsuspension.roads import iso8608_rms
    >>> road = ms.iso8608("C", 20.0, seed=1)
    >>> z, v = road(np.linspace(0.0, 50.0, 200001))
    >>> round(1e3 * float(np.std(z)), 1), round(1e3 * iso8608_rms("C"), 1)
    (15.2, 15.2)
    """
    cls = str(road_class).upper()
    if cls not in ISO8608_CLASSES:
        raise ValueError(f"ISO 8608 road class must be one of A-H, got {road_class!r}")
    _check_positive("speed", speed, "m/s")
    _check_positive("ISO 8608 dn", dn, "cycles/m")
    _check_positive("ISO 8608 n_min", n_min, "cycles/m")
    _check_positive("ISO 8608 n_max", n_max, "cycles/m")
    rng = _rng(seed)
    if not n_min < n_max:
        raise ValueError(f"ISO 8608 band must satisfy 0 < n_min < n_max, got [{n_min}, {n_max}] cycles/m")
    count = int(math.ceil((n_max - n_min) / dn * (1 - 1e-12)))
    if count > MAX_LINES:
        raise ValueError(f"ISO 8608 band [{n_min:g}, {n_max:g}] cycles/m at dn = {dn:g} would be {count:.3g} lines "
                         f"(at most {MAX_LINES}): use a larger dn or a narrower band")
    edges = np.minimum(n_min + dn * np.arange(count + 1), n_max)
    n = edges[:-1]
    amp = np.sqrt(2 * _gd_integral(cls, edges[:-1], edges[1:]))
    phi = rng.uniform(0, 2 * math.pi, n.size)
    # cos(x) = sin(x + pi/2): one sum-of-sines machinery for every random road.
    return SumOfSines(amp, 2 * math.pi * n * speed, phi + math.pi / 2, name=f"iso-{cls}",
                      info=f"ISO 8608 class {cls} at {speed:g} m/s, {n.size} waves, seed {seed}")


#: Most lines an ISO 8608 profile may have (the default band has 564).
MAX_LINES = 100_000


def _gd_integral(cls: str, a, b):
    """Integral of the class's ``Gd(n) = Gd(n0) (n / n0)^-2`` from ``a`` to ``b`` [m^2]."""
    return ISO8608_CLASSES[cls] * ISO8608_N0 ** 2 * (1.0 / np.asarray(a) - 1.0 / np.asarray(b))


def iso8608_rms(road_class: str = "C", n_min: float = 0.011, n_max: float = 2.83) -> float:
    """RMS height [m] of an ISO 8608 class over a band [cycles/m], in closed form:
    ``sqrt(Gd(n0) n0^2 (1 / n_min - 1 / n_max))``.
    """
    cls = str(road_class).upper()
    if cls not in ISO8608_CLASSES:
        raise ValueError(f"ISO 8608 road class must be one of A-H, got {road_class!r}")
    return float(math.sqrt(_gd_integral(cls, n_min, n_max)))


def road(name: str, *, speed: float = 20.0, seed: int = 0) -> Road:
    """A road by name: ``bump``, ``step``, ``random``, ``flat`` or ``iso-A`` .. ``iso-H``.

    ``speed`` [m/s] applies to ISO roads, ``seed`` to random ones.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> ms.road("iso-C", speed=20.0, seed=1).info
    'ISO 8608 class C at 20 m/s, 564 waves, seed 1'
    """
    key = str(name).strip()
    if key == "bump":
        return bump()
    if key == "step":
        return step()
    if key == "flat":
        return flat()
    if key == "random":
        return random_road(seed)
    if key.lower().startswith("iso-") and len(key) == 5:
        return iso8608(key[-1], speed=speed, seed=seed)
    raise ValueError(f"unknown road {name!r}; expected one of: {', '.join(ROAD_NAMES)}")


def _rng(seed):
    """The generator of a seed, refusing what numpy would take badly or not at all."""
    return np.random.default_rng(positive_integer("seed", seed, 0))


def _check_finite(what, value, unit):
    finite_number(what, value, unit)


def _check_positive(what, value, unit):
    positive_number(what, value, unit)
