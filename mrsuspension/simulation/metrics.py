"""Ride, handling and transient metrics of a simulation, and the ISO 2631-1 Wk filter.

The building blocks are small pure functions on numpy arrays (:func:`peak`,
:func:`rms`, :func:`wk_weighting`, :func:`wk_filter`, :func:`wk_rms`,
:func:`settling_time`, :func:`step_overshoot`, :func:`rebound_overshoot`,
:func:`steady_state_error`, :func:`comfort_class`). :class:`MetricsAccumulator`
computes every metric from consecutive chunks of a run in bounded memory (an
hour at 1 kHz need not be kept), and :func:`metrics` feeds it a whole
:class:`~mrsuspension.simulation.simulator.SimulationResult` as one chunk, so both give
the same numbers. :class:`SosFilter` is the numpy filter behind the Wk
weighting (no scipy import: the command-line tool starts faster). Everything
is SI.

Metrics returned by :func:`metrics` (the names are a contract)::

    name                      unit    definition
    body_displacement_peak    m       max |z_b - z_b,eq|
    body_velocity_peak        m/s     max |z_b'|
    body_acceleration_peak    m/s^2   max |z_b''|
    body_acceleration_rms     m/s^2   RMS(z_b'') over the run
    body_acceleration_wk_rms  m/s^2   RMS(Wk-weighted z_b'') (ISO 2631-1)
    suspension_travel_peak    m       max |d - d_eq|, d = z_b - z_w
    suspension_travel_rms     m       RMS(d - d_eq)
    tyre_load_rms_ratio       -       RMS(dynamic tyre load) / static tyre load
    settling_time             s       2 % settling of z_b, from the disturbance start
    overshoot                 -       fraction (not percent), see below
    steady_state_error        m       z_b(end) - target
    tyre_contact_loss         -       fraction of the run's time the wheel is off
                                      the road (or pulled down), see below

``_eq`` is the initial static equilibrium the run starts from
(``result.equilibrium``): a damper with a static force (Spencer's
accumulator shifts the body by about 2.4 mm) moves the equilibrium, and that
offset is not motion. RMS values are time averages over the whole run,
``sqrt(1/T int x^2 dt)`` (ISO 2631-1 eq. 1), by the trapezoidal rule, so they
depend on how much settled tail the run contains: compare runs of one length.

``tyre_contact_loss``: the dynamic tyre load ``tyre_force`` is positive in
compression, so the total load ``(m_b + m_w) g + tyre_force`` falls below
zero when the dynamic load exceeds the static load in unloading: the linear
tyre of the thesis then pulls the wheel down, where a real wheel would leave
the road (wheel hop). A tyre that cannot pull (the unilateral tyre of
:class:`~mrsuspension.model.vehicle.QuarterCar`) carries a total load of its
smooth ramp instead, which is below ``s ln 2`` (``s`` its force scale)
exactly when the linear load would be negative: the wheel is in the air.
So the metric is the time share with the total load below ``lift_off_load``
(0 for the linear tyre, ``s ln 2`` for the unilateral one),
``(1/T) int [total load < lift_off_load] dt`` by the trapezoidal rule (each
sample stands for half of each interval next to it); 0 when the wheel never
lifts off.

Transient metrics (only for roads that settle: ``road.final_height()``
finite; ``nan`` otherwise, e.g. random and ISO 8608 roads):

* target ``z_target = z_b,eq + (h_final - z_r(t_0))``: the whole car rides
  up by the change of road height, both springs back at their static
  lengths (a hysteretic damper that keeps a residual force settles
  elsewhere, and that shows as steady-state error);
* reference amplitude ``A = |h_final - z_r(t_0)|`` for a step, or, for a
  road that returns to its start height (a bump), the peak excursion
  ``max |z_b - z_target|``;
* ``settling_time``: time from the disturbance start ``t_d`` (the road's
  first breakpoint: the step instant, the bump start; ``t_0`` if it has none)
  to the instant ``|z_b - z_target|`` last enters the band ``0.02 A``
  (:func:`settling_time`); ``nan`` if still outside at the end of the run,
  or if the run ends before ``t_d``;
* ``overshoot``: for a step ``max(0, max(z_b - z_target) sgn H) / |H|``
  (:func:`step_overshoot`); for a bump the largest excursion on the other
  side of the target after the peak, over the peak excursion
  (:func:`rebound_overshoot`);
* ``settling_time`` and ``overshoot`` are ``nan`` when ``A`` is no larger
  than the solver's ``atol`` (no disturbance: a flat road from equilibrium);
* ``steady_state_error = z_b(t_end) - z_target`` (thesis Table 5-1).
"""

from __future__ import annotations

import functools
import math
import warnings

import numpy as np

from ..model.dae import Variable

__all__ = ["metrics", "MetricsAccumulator", "METRICS", "METRIC_UNITS", "describe_metrics", "peak", "rms",
           "uniform_step", "WK_PARAMETERS", "wk_weighting", "wk_sos", "wk_filter", "wk_rms", "SosFilter",
           "COMFORT_BANDS", "comfort_class", "comfort_bands",
           "settling_time", "step_overshoot", "rebound_overshoot", "steady_state_error",
           "transient_reference"]

#: The metrics :func:`metrics` returns: name, SI unit ("" = dimensionless), meaning.
METRICS = (
    Variable("body_displacement_peak", "m", "peak |z_b - z_b,eq|, body displacement from the initial "
                                            "static equilibrium"),
    Variable("body_velocity_peak", "m/s", "peak |z_b'|"),
    Variable("body_acceleration_peak", "m/s^2", "peak |z_b''|"),
    Variable("body_acceleration_rms", "m/s^2", "RMS of z_b'' over the run"),
    Variable("body_acceleration_wk_rms", "m/s^2", "RMS of the ISO 2631-1 Wk-weighted z_b'' over the run"),
    Variable("suspension_travel_peak", "m", "peak |d - d_eq|, suspension deflection from equilibrium"),
    Variable("suspension_travel_rms", "m", "RMS of d - d_eq over the run"),
    Variable("tyre_load_rms_ratio", "", "RMS of the dynamic tyre load / static tyre load"),
    Variable("settling_time", "s", "time from the disturbance start until z_b stays within 2 % of the "
                                   "reference amplitude around its final target"),
    Variable("overshoot", "", "step: overshoot / step height; bump: rebound / peak excursion (fraction)"),
    Variable("steady_state_error", "m", "z_b at the end of the run minus its final target"),
    Variable("tyre_contact_loss", "", "fraction of the run's time the wheel is off the road: the dynamic tyre load exceeds "
                                      "the static load in unloading (wheel lift-off)"),
)

#: ``{metric name: SI unit}`` ("" = dimensionless).
METRIC_UNITS = {m.name: m.unit for m in METRICS}

#: Each ride metric's label with its unit, for tables and figure axes.
METRIC_LABELS = {"body_acceleration_rms": "body acc. RMS [m/s²]",
                 "body_acceleration_wk_rms": "Wk-weighted acc. RMS [m/s²]",
                 "suspension_travel_rms": "travel RMS [m]",
                 "tyre_load_rms_ratio": "dyn. tyre load RMS / static [-]",
                 "damping_energy": "damping energy [J]",
                 "energy_dissipated": "device energy [J]",
                 "positive_work": "work returned [J]",
                 "command_range_violations": "commands out of range [samples]"}

#: Settling band as a fraction of the reference amplitude.
SETTLING_BAND = 0.02

#: Allowed spread of the sample steps of a "uniform" grid, relative to their
#: mean (rounding of ``t0 + k dt`` is far below it).
UNIFORM_RTOL = 1e-6


def describe_metrics() -> str:
    """Plain-text table of the metrics: name, unit, definition (for a CLI to print)."""
    w = max(len(m.name) for m in METRICS)
    rows = [f"{'metric':<{w}}  {'unit':<6}  definition", f"{'-' * w}  {'-' * 6}  {'-' * 10}"]
    rows += [f"{m.name:<{w}}  {m.unit or '-':<6}  {m.description}" for m in METRICS]
    return "\n".join(rows)


# -- elementary statistics ------------------------------------------------------

def _as_signal(x, name: str = "x") -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D array of samples, got shape {x.shape}")
    return x


def peak(x) -> float:
    """Peak absolute value ``max_k |x_k|`` (unit of ``x``).

    Parameters
    ----------
    x : array_like
        Samples.
    """
    return float(np.max(np.abs(_as_signal(x))))


def rms(x, t=None) -> float:
    """Root mean square (unit of ``x``).

    With times, the time average ``sqrt( (1/T) int x(t)^2 dt )`` over
    ``T = t[-1] - t[0]`` by the trapezoidal rule (ISO 2631-1 eq. 1; any
    grid); without, the sample average ``sqrt(mean(x_k^2))``.

    Parameters
    ----------
    x : array_like
        Samples.
    t : array_like, optional
        Sample times [s], strictly increasing, same length as ``x``.
    """
    x = _as_signal(x)
    if t is None:
        return float(np.sqrt(np.mean(x * x)))
    t = _as_signal(t, "t")
    if t.shape != x.shape:
        raise ValueError(f"t and x must have one length, got {t.size} and {x.size}")
    if x.size < 2 or np.any(np.diff(t) <= 0):
        raise ValueError("t must hold at least two strictly increasing times [s]")
    return float(np.sqrt(np.trapezoid(x * x, t) / (t[-1] - t[0])))


def _nonuniform_message(step_min: float, step_max: float) -> str:
    return (f"t is not uniformly sampled (steps from {step_min:.6g} to {step_max:.6g} s); "
            f"the Wk filter needs a uniform grid: simulate with dt=..., not a custom t")


def uniform_step(t, rtol: float = UNIFORM_RTOL) -> float:
    """Sample step [s] of a uniform time grid.

    Parameters
    ----------
    t : array_like
        Times [s].
    rtol : float
        Allowed spread of the steps, relative to their mean (rounding of
        ``t0 + k dt`` is far below the default).

    Raises
    ------
    ValueError
        If ``t`` has fewer than two samples, is not increasing, or is not
        uniformly sampled.
    """
    t = _as_signal(t, "t")
    if t.size < 2:
        raise ValueError("t must hold at least two times [s]")
    d = np.diff(t)
    dt = float(np.mean(d))
    if not dt > 0 or np.any(d <= 0):
        raise ValueError("t must be strictly increasing")
    spread = float(np.max(np.abs(d - dt)))
    if spread > rtol * dt:
        raise ValueError(_nonuniform_message(d.min(), d.max()))
    return dt


# -- ISO 2631-1 Wk weighting ------------------------------------------------------

#: ISO 2631-1:1997 Annex A (same values in ISO 8041) parameters of the Wk
#: weighting, vertical whole-body vibration: band-limiting high-pass f1 and
#: low-pass f2 (Butterworth, Q1 = Q2 = 1/sqrt 2), acceleration-velocity
#: transition f3, f4, Q4, upward step f5, Q5, f6, Q6 [Hz]; overall gain K = 1.
#: (Values as in the project's thesis notes; the same in the ISO 8041 table
#: reproduced in the Larson Davis HVM200 reference manual, Table 3.1.)
WK_PARAMETERS = {"f1": 0.4, "f2": 100.0, "f3": 12.5, "f4": 12.5, "Q4": 0.63,
                 "f5": 2.37, "Q5": 0.91, "f6": 3.35, "Q6": 0.91}


def _wk_sections():
    """Analog second-order sections ``(b, a, w_prewarp)`` of Wk, coefficients of s^2, s, 1.

    The standard's four factors, each a ratio of quadratics in s::

        H_h = s^2 / (s^2 + w1 s / Q1 + w1^2)                     high-pass
        H_l = w2^2 / (s^2 + w2 s / Q2 + w2^2)                    low-pass
        H_t = (1 + s / w3) / (1 + s / (Q4 w4) + s^2 / w4^2)       a-v transition
        H_s = (w5/w6)^2 (1 + s/(Q5 w5) + s^2/w5^2) / (1 + s/(Q6 w6) + s^2/w6^2)   upward step

    ``w_prewarp`` is the frequency at which the discrete section is made
    exact: each section's own corner (geometric mean of w5, w6 for H_s).
    """
    p = WK_PARAMETERS
    w1, w2, w3, w4, w5, w6 = (2 * math.pi * p[k] for k in ("f1", "f2", "f3", "f4", "f5", "f6"))
    q12 = 1 / math.sqrt(2)
    return (
        (np.array([1.0, 0.0, 0.0]), np.array([1.0, w1 / q12, w1 * w1]), w1),
        (np.array([0.0, 0.0, w2 * w2]), np.array([1.0, w2 / q12, w2 * w2]), w2),
        # multiply H_t through by w4^2: (w4^2/w3 s + w4^2) / (s^2 + w4/Q4 s + w4^2)
        (np.array([0.0, w4 * w4 / w3, w4 * w4]), np.array([1.0, w4 / p["Q4"], w4 * w4]), w4),
        # multiply H_s through by w6^2: the (w5/w6)^2 gain makes the numerator monic
        (np.array([1.0, w5 / p["Q5"], w5 * w5]), np.array([1.0, w6 / p["Q6"], w6 * w6]), math.sqrt(w5 * w6)),
    )


def wk_weighting(f) -> np.ndarray:
    """Complex gain of the ISO 2631-1 Wk weighting ``H_h H_l H_t H_s`` at ``f`` [Hz].

    Continuous (analog) transfer function of ISO 2631-1:1997 Annex A with
    :data:`WK_PARAMETERS` (see :func:`_wk_sections` for the four factors);
    dimensionless (weighted acceleration per unit acceleration). Its
    magnitude is 0.482 at 1 Hz, 0.967 at 4 Hz, 1.054 at 6.3 Hz, 1.036 at
    8 Hz and 0.132 at 80 Hz.

    Parameters
    ----------
    f : array_like
        Frequencies [Hz], finite and >= 0.

    Returns
    -------
    ndarray of complex
        Same shape as ``f``.
    """
    f = np.asarray(f, dtype=float)
    if not np.all(np.isfinite(f)) or np.any(f < 0):
        raise ValueError("f must hold finite frequencies >= 0 [Hz]")
    s = 2j * math.pi * f
    h = np.ones(f.shape, dtype=complex)
    for b, a, _ in _wk_sections():
        h = h * np.polyval(b, s) / np.polyval(a, s)
    return h


def wk_sos(dt: float) -> np.ndarray:
    """Discrete Wk filter for sample step ``dt`` [s], as scipy second-order sections.

    Each analog section of :func:`wk_weighting` is mapped by the bilinear
    transform ``s = k (1 - z^-1) / (1 + z^-1)`` with ``k = w_p / tan(w_p dt / 2)``,
    prewarped at the section's own corner ``w_p`` so that frequency maps
    exactly there. At ``dt = 1 ms`` the gain is within 0.03 % of the analog
    one up to 16 Hz, 0.5 % at 50 Hz, 1.4 % at 80 Hz.

    Parameters
    ----------
    dt : float
        Sample step [s]; must be below 5 ms (Nyquist above the 100 Hz
        band-limiting low-pass).

    Returns
    -------
    ndarray, shape (4, 6)
        ``[b0, b1, b2, 1, a1, a2]`` rows (scipy's layout, for
        :class:`SosFilter` or :func:`scipy.signal.sosfilt`).
    """
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating)) or not math.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt must be a positive sample step [s], got {dt!r}")
    f2 = WK_PARAMETERS["f2"]
    if not 0.5 / dt > f2:
        raise ValueError(f"the Wk filter needs a sampling rate above {2 * f2:g} Hz (its band-limiting "
                         f"low-pass is at {f2:g} Hz), i.e. dt < {0.5 / f2 * 1e3:g} ms; got dt = {dt:g} s: "
                         f"sample the run at a smaller dt")
    rows = []
    for b, a, wp in _wk_sections():
        k = wp / math.tan(wp * dt / 2)
        kk = k * k

        def z(c):  # c2 s^2 + c1 s + c0 -> coefficients of 1, z^-1, z^-2
            c2, c1, c0 = c
            return np.array([c2 * kk + c1 * k + c0, 2 * (c0 - c2 * kk), c2 * kk - c1 * k + c0])

        bz, az = z(b), z(a)
        rows.append(np.r_[bz / az[0], az / az[0]])
    return np.array(rows)


def _delta_section(row) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """One second-order section ``(b0 z^2 + b1 z + b2) / (z^2 + a1 z + a2)`` in delta form.

    Returns ``(E, F, G, d)`` with ``x[k+1] = x[k] + E x[k] + F u[k]``,
    ``y[k] = G x[k] + d u[k]``: a realization in ``delta = z - 1``.

    Why: at small steps the poles lie within ``w dt`` of ``z = 1``, and the
    coefficients that carry the dynamics, ``a(1) = 1 + a1 + a2`` and
    ``2 + a1``, are tiny differences of numbers near 1. ``math.fsum`` forms
    them correctly rounded from the sosfilt coefficients (so the filter stays
    the one scipy runs, digit for digit), and the states are then scaled (by powers of 2, exactly) so
    that ``E`` is balanced: ``I + E`` has no transient growth, unlike the
    companion matrix of the direct forms.
    """
    b0, b1, b2, a0, a1, a2 = (float(c) for c in row)
    if a0 != 1.0:
        raise ValueError(f"sos rows must be [b0, b1, b2, 1, a1, a2] (a0 = 1), got a0 = {a0!r}")
    if not (abs(a2) < 1.0 and abs(a1) < 1.0 + a2):  # the stability triangle: both poles inside |z| = 1
        raise ValueError(f"sos section with a1 = {a1!r}, a2 = {a2!r} is not stable")
    p1, p0 = math.fsum([2.0, a1]), math.fsum([1.0, a1, a2])        # den(1 + delta) = delta^2 + p1 delta + p0
    n1, n0 = math.fsum([b0, b0, b1]), math.fsum([b0, b1, b2])      # num(1 + delta) = b0 delta^2 + n1 delta + n0
    q1, q0 = n1 - b0 * p1, n0 - b0 * p0                            # num - b0 den: the strictly proper part
    # controllable canonical form in delta, second state scaled by s ~ 1/sqrt(p0)
    s = math.ldexp(1.0, round(-0.5 * math.log2(p0)))
    E = np.array([[-p1, -p0 * s], [1.0 / s, 0.0]])
    F = np.array([1.0, 0.0])
    G = np.array([q1, q0 * s])
    if np.any(G != 0):  # input and output gains of one size, so that the cascade's couplings are too
        c = math.ldexp(1.0, round(0.5 * math.log2(1.0 / float(np.max(np.abs(G))))))
        F, G = F / c, G * c
    return E, F, G, b0


def _delta_cascade(sos) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """State space ``(E, B, C, D)`` of the cascade, ``A = I + E`` (delta form).

    Section ``i`` is driven by the output of section ``i - 1``, so ``E`` is
    block lower triangular: block ``(i, j)`` is ``F_i G_j`` times the
    feed-through gains ``d`` of the sections between them.
    """
    secs = [_delta_section(r) for r in sos]
    n = 2 * len(secs)
    E, B, C = np.zeros((n, n)), np.zeros(n), np.zeros(n)
    d = [s[3] for s in secs]
    for i, (Ei, Fi, Gi, _) in enumerate(secs):
        rows = slice(2 * i, 2 * i + 2)
        E[rows, rows] = Ei
        B[rows] = Fi * math.prod(d[:i])
        C[rows] = Gi * math.prod(d[i + 1:])
        for j in range(i):
            E[rows, 2 * j:2 * j + 2] = np.outer(Fi, secs[j][2]) * math.prod(d[j + 1:i])
    return E, B, C, math.prod(d)


class SosFilter:
    """Causal IIR filter of cascaded second-order sections, in numpy, with a carried state.

    The same filter as :func:`scipy.signal.sosfilt` (same coefficients, same
    output to its rounding; in fact closer to the exact result: sosfilt's
    direct form loses about 1e-10 of the output at 0.1 ms steps for the Wk
    filter, this one 1e-13 or less), without importing scipy, and vectorised
    in blocks (see Notes). The state is carried from call to call, so a long
    signal can be filtered chunk by chunk with the same result as at once.

    Parameters
    ----------
    sos : array_like, shape (n_sections, 6)
        ``[b0, b1, b2, 1, a1, a2]`` rows (scipy's layout, e.g. :func:`wk_sos`),
        each section stable.
    block : int
        Samples per block ``L`` (default 64): each block costs an ``L x L``
        matrix product, the recursion one step per block.

    Attributes
    ----------
    order : int
        Number of states (2 per section).

    Notes
    -----
    With the cascade as one state space ``x[k+1] = A x[k] + B u[k]``,
    ``y[k] = C x[k] + D u[k]``, a block of ``L`` samples starting in state
    ``x_b`` gives ``y_b = O x_b + H u_b`` (``O`` the rows ``C A^i``, ``H``
    the lower-triangular Toeplitz matrix of the impulse response): one
    matrix product for all blocks. Only the block-start states
    ``x_{b+1} = A^L x_b + R u_b`` form a recursion, solved by a parallel
    prefix scan (:func:`_prefix_scan`: ``log2`` of the number of blocks
    levels, each vectorised).

    That needs accurate powers of ``A``. The direct forms (sosfilt's) have
    companion matrices whose powers grow by a factor of hundreds before
    they decay when the poles are close to ``z = 1`` (the 0.4 Hz high-pass
    at 10 kHz): their products lose eight digits. Here each section is realised in
    ``delta = z - 1`` (:func:`_delta_section`), balanced, and the powers
    are kept as ``A^k = I + E_k`` with ``E_{k+1} = E + E_k + E E_k``, so
    the small part, which holds the dynamics, is never rounded against 1.

    The state is in these internal coordinates (not scipy's ``zi``): pass
    back what a call returned; :meth:`zero_state` is a filter at rest.
    """

    def __init__(self, sos, block: int = 64):
        sos = np.asarray(sos, dtype=float)
        if sos.ndim != 2 or sos.shape[1] != 6 or sos.shape[0] == 0:
            raise ValueError(f"sos must have shape (n_sections, 6), got {sos.shape}")
        if not np.all(np.isfinite(sos)):
            raise ValueError("sos holds NaN or Inf")
        if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1:
            raise ValueError(f"block must be a positive number of samples, got {block!r}")
        E, B, C, D = _delta_cascade(sos)
        n, L = E.shape[0], int(block)
        Ek = np.zeros((L + 1, n, n))              # A^k = I + Ek[k]
        for k in range(L):
            Ek[k + 1] = E + Ek[k] + E @ Ek[k]
        AkB = B + Ek[:L] @ B                      # row k: A^k B
        h = np.r_[D, AkB[:L - 1] @ C]             # impulse response h_0 .. h_{L-1}
        lag = np.subtract.outer(np.arange(L), np.arange(L))
        self.order, self.block = n, L
        self._Ek = Ek
        self._O = C + C @ Ek[:L]                  # row i: C A^i
        self._H = np.where(lag >= 0, h[np.maximum(lag, 0)], 0.0)
        self._R = AkB[::-1].T                     # column j: A^(L-1-j) B
        for a in (self._Ek, self._O, self._H, self._R):
            a.setflags(write=False)

    def zero_state(self) -> np.ndarray:
        """State of the filter at rest (zero input before the first sample), shape ``(order,)``."""
        return np.zeros(self.order)

    def __call__(self, x, state=None) -> tuple[np.ndarray, np.ndarray]:
        """Filter ``x`` from ``state``.

        Parameters
        ----------
        x : array_like
            1-D input samples (unit of the input).
        state : array_like, optional
            State before ``x[0]``, as returned by a previous call; default
            :meth:`zero_state`.

        Returns
        -------
        y : ndarray
            Output, same length as ``x``.
        state : ndarray
            State after ``x[-1]``: pass it with the next chunk.
        """
        u = np.asarray(x, dtype=float)
        if u.ndim != 1:
            raise ValueError(f"x must be a 1-D array of samples, got shape {u.shape}")
        x0 = self.zero_state() if state is None else np.array(state, dtype=float)
        if x0.shape != (self.order,):
            raise ValueError(f"state must have shape ({self.order},), got {x0.shape}")
        L, N = self.block, u.size
        nb = N // L
        U = u[:nb * L].reshape(nb, L)
        S = np.empty((nb + 1, self.order))        # S[b]: state at the start of block b
        S[0] = x0
        S[1:] = U @ self._R.T
        _prefix_scan(S, self._Ek[L])
        y = np.empty(N)
        if nb:
            Y = y[:nb * L].reshape(nb, L)
            np.matmul(U, self._H.T, out=Y)
            Y += S[:nb] @ self._O.T
        r, xb, tail = N - nb * L, S[nb], u[nb * L:]
        y[nb * L:] = self._O[:r] @ xb + self._H[:r, :r] @ tail
        return y, xb + self._Ek[r] @ xb + self._R[:, L - r:] @ tail


def _prefix_scan(S: np.ndarray, Q: np.ndarray) -> None:
    """In place: ``S[b] <- sum_{j <= b} M^(b-j) S[j]`` with ``M = I + Q`` (rows are states).

    Odd-even recursion (work proportional to the rows, depth ``log2`` of
    them): fold each odd row onto its even neighbour, scan the odd rows with
    ``M^2``, then finish the even rows from the odd ones. ``M^2 = I + Q'`` is
    formed as ``Q' = 2 Q + Q Q``, so the powers stay accurate (see
    :class:`SosFilter`).
    """
    if S.shape[0] < 2:
        return
    even, odd = S[0::2], S[1::2]
    pair = even[:odd.shape[0]]
    odd += pair + pair @ Q.T
    _prefix_scan(odd, 2 * Q + Q @ Q)
    rest, before = even[1:], odd[:even.shape[0] - 1]
    rest += before + before @ Q.T


@functools.lru_cache(maxsize=8)
def _wk_sos_filter(dt: float) -> SosFilter:
    # one filter per sample step: building one costs about a millisecond
    return SosFilter(wk_sos(dt))


def wk_filter(a, dt: float) -> np.ndarray:
    """Wk-weighted acceleration (ISO 2631-1), unit of ``a`` (m/s^2).

    Filters the uniformly sampled ``a`` with :func:`wk_sos` (causal, from a
    zero filter state: the signal is taken to be 0 before its first sample,
    which is right for a run that starts at rest in static equilibrium).
    The 0.4 Hz high-pass takes a second or two to forget the start. For a
    signal in chunks, carry the state of a :class:`SosFilter` instead.

    Parameters
    ----------
    a : array_like
        Acceleration samples [m/s^2], one every ``dt``.
    dt : float
        Sample step [s] (< 5 ms).
    """
    a = _as_signal(a, "a")
    wk_sos(dt)  # validates dt as given (float() below would turn True into 1.0)
    return _wk_sos_filter(float(dt))(a)[0]


def wk_rms(a, t) -> float:
    """Frequency-weighted RMS acceleration ``a_w`` of ISO 2631-1 [m/s^2].

    ``a_w = sqrt( (1/T) int a_Wk(t)^2 dt )`` with ``a_Wk = wk_filter(a, dt)``
    (:func:`rms` with times).

    Parameters
    ----------
    a : array_like
        Acceleration [m/s^2].
    t : array_like
        Sample times [s]; must be uniform (raises ValueError if not).
    """
    dt = uniform_step(t)
    return rms(wk_filter(a, dt), t)


#: ISO 2631-1:1997 Annex C comfort bands of a_w [m/s^2]: (low, high, words).
#: The standard's bands overlap.
COMFORT_BANDS = (
    (0.0, 0.315, "not uncomfortable"),
    (0.315, 0.63, "a little uncomfortable"),
    (0.5, 1.0, "fairly uncomfortable"),
    (0.8, 1.6, "uncomfortable"),
    (1.25, 2.5, "very uncomfortable"),
    (2.0, math.inf, "extremely uncomfortable"),
)

# Class boundaries of comfort_class: where two bands overlap, the geometric
# middle of the overlap (the bands are one octave wide, so this is also the
# geometric middle between the band centres).
_COMFORT_EDGES = (0.315, math.sqrt(0.5 * 0.63), math.sqrt(0.8 * 1.0), math.sqrt(1.25 * 1.6),
                  math.sqrt(2.0 * 2.5))


def _check_aw(wk_rms_value) -> float:
    v = float(wk_rms_value)
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"wk_rms must be a finite weighted RMS acceleration >= 0 [m/s^2], got {wk_rms_value!r}")
    return v


def comfort_class(wk_rms_value: float) -> str:
    """ISO 2631-1 Annex C comfort words for a weighted RMS acceleration [m/s^2].

    The standard's bands (:data:`COMFORT_BANDS`) overlap; this returns one
    class, splitting each overlap at its geometric middle, values on a
    boundary going to the upper class::

        a_w < 0.315                   not uncomfortable
        0.315 <= a_w < 0.561 (0.5-0.63 overlap)    a little uncomfortable
        0.561 <= a_w < 0.894 (0.8-1 overlap)       fairly uncomfortable
        0.894 <= a_w < 1.414 (1.25-1.6 overlap)    uncomfortable
        1.414 <= a_w < 2.236 (2-2.5 overlap)       very uncomfortable
        2.236 <= a_w                               extremely uncomfortable

    :func:`comfort_bands` gives every band a value falls in.

    Parameters
    ----------
    wk_rms_value : float
        Wk-weighted RMS acceleration [m/s^2], e.g. ``body_acceleration_wk_rms``.
    """
    v = _check_aw(wk_rms_value)
    k = int(np.searchsorted(_COMFORT_EDGES, v, side="right"))
    return COMFORT_BANDS[k][2]


def comfort_bands(wk_rms_value: float) -> tuple[str, ...]:
    """Every ISO 2631-1 Annex C band (:data:`COMFORT_BANDS`) that holds ``wk_rms_value`` [m/s^2].

    One or, in an overlap, two sets of words, lower band first. Bands are
    taken as closed intervals, except that 'not uncomfortable' is below
    0.315 (strictly).
    """
    v = _check_aw(wk_rms_value)
    return tuple(words for lo, hi, words in COMFORT_BANDS
                 if (v < hi if lo == 0.0 else lo <= v <= hi))


# -- transient metrics ------------------------------------------------------------

def settling_time(t, y, target: float, amplitude: float, start: float | None = None,
                  band: float = SETTLING_BAND) -> float:
    """Settling time into a band around a target [s].

    With ``e = y - target`` and the band ``B = band * amplitude``: among the
    samples with ``t_k >= start``, let ``k`` be the last with ``|e_k| > B``.
    The settling time is ``t_s - start``, where ``t_s`` is where ``|e|``,
    interpolated linearly between samples ``k`` and ``k + 1``, crosses
    ``B`` (so it is resolved below the sample step). It is 0 if no sample
    after ``start`` is outside the band and ``nan`` if the last sample is
    (the signal has not settled within the record). Only the record is
    seen: a signal that would leave the band again after it is not detected.

    Parameters
    ----------
    t : array_like
        Times [s], increasing.
    y : array_like
        Signal (any unit).
    target : float
        Final value (unit of ``y``).
    amplitude : float
        Reference amplitude (unit of ``y``), > 0: the step height, or the
        peak excursion for a pulse.
    start : float, optional
        Disturbance start [s]; default ``t[0]``.
    band : float
        Band half-width as a fraction of ``amplitude`` (default 0.02).
    """
    t, y = _as_signal(t, "t"), _as_signal(y, "y")
    if t.shape != y.shape:
        raise ValueError(f"t and y must have one length, got {t.size} and {y.size}")
    if not (math.isfinite(amplitude) and amplitude > 0):
        raise ValueError(f"amplitude must be a finite reference amplitude > 0, got {amplitude!r}")
    if not (math.isfinite(band) and 0 < band < 1):
        raise ValueError(f"band must be a fraction in (0, 1), got {band!r}")
    start = float(t[0]) if start is None else float(start)
    lim = band * amplitude
    e = np.abs(y - target)
    after = np.nonzero(t >= start)[0]
    if after.size == 0:
        raise ValueError(f"start = {start:g} s is after the last sample (t[-1] = {t[-1]:g} s)")
    outside = after[e[after] > lim]
    if outside.size == 0:
        return 0.0
    k = int(outside[-1])
    if k == t.size - 1:
        return math.nan
    # |e| falls from > lim at k to <= lim at k + 1: interpolate the crossing
    frac = (e[k] - lim) / (e[k] - e[k + 1])
    return float(t[k] + frac * (t[k + 1] - t[k]) - start)


def step_overshoot(y, target: float, height: float) -> float:
    """Overshoot of a step response as a fraction of the step (dimensionless).

    ``max(0, max_k (y_k - target) sgn(height)) / |height|``: how far ``y``
    goes past the target in the direction of the step. Samples before the
    step lie on the other side of the target and do not count.

    Parameters
    ----------
    y : array_like
        Response (unit of ``height``).
    target : float
        Final value.
    height : float
        Step height (signed), nonzero.
    """
    y = _as_signal(y, "y")
    if not (math.isfinite(height) and height != 0):
        raise ValueError(f"height must be a finite nonzero step height, got {height!r}")
    return float(max(0.0, np.max((y - target) * math.copysign(1.0, height))) / abs(height))


def rebound_overshoot(y, target: float) -> float:
    """Rebound after the peak of a pulse response, as a fraction of the peak (dimensionless).

    With ``e = y - target`` and ``k`` the sample of largest ``|e|`` (the
    peak excursion ``e_k``): ``max(0, max_{j > k} (-e_j sgn e_k)) / |e_k|``,
    the largest swing to the other side of the target after the peak.
    ``nan`` if ``y`` never leaves the target.

    Parameters
    ----------
    y : array_like
        Response.
    target : float
        Value the response returns to.
    """
    e = _as_signal(y, "y") - target
    k = int(np.argmax(np.abs(e)))
    pk = e[k]
    if pk == 0:
        return math.nan
    after = e[k + 1:]
    rebound = float(np.max(-after * math.copysign(1.0, pk))) if after.size else 0.0
    return float(max(0.0, rebound) / abs(pk))


def steady_state_error(y, target: float) -> float:
    """Final value minus target, ``y[-1] - target`` (unit of ``y``)."""
    return float(_as_signal(y, "y")[-1] - target)


def transient_reference(road, z_b_eq: float, z_r0: float, t0: float) -> dict:
    """Target, reference and disturbance start for the transient metrics of a road.

    Parameters
    ----------
    road : Road
        Has ``final_height()`` [m] (``nan`` if it never settles) and
        ``breakpoints`` [s].
    z_b_eq : float
        Body position at the initial static equilibrium [m].
    z_r0 : float
        Road height at the start of the run [m].
    t0 : float
        Start of the run [s].

    Returns
    -------
    dict or None
        ``None`` for a road that never settles; else ``target`` [m]
        (``z_b_eq + h_final - z_r0``), ``height`` [m] (``h_final - z_r0``:
        nonzero for a step, 0 for a road that returns to its start height)
        and ``start`` [s] (first breakpoint at or after ``t0``, else ``t0``).
    """
    h = float(road.final_height())
    if not math.isfinite(h):
        return None
    later = [float(b) for b in getattr(road, "breakpoints", ()) if b >= t0]
    return {"target": z_b_eq + h - z_r0, "height": h - z_r0, "start": later[0] if later else float(t0)}


# -- streaming ------------------------------------------------------------------

class _Sum:
    """Compensated (Neumaier) running sum: a run split into a million chunks
    adds a million partial integrals, and plain float addition would let
    their rounding pile up."""

    __slots__ = ("_s", "_c")

    def __init__(self):
        self._s = self._c = 0.0

    def add(self, x: float) -> None:
        s = self._s + x
        self._c += (self._s - s) + x if abs(self._s) >= abs(x) else (x - s) + self._s
        self._s = s

    @property
    def value(self) -> float:
        return self._s + self._c


class _TimeIntegral:
    """Trapezoidal ``int y dt`` of samples arriving in chunks; the interval
    between two chunks is counted once, from the previous chunk's last sample."""

    def __init__(self):
        self._last = None          # (t, y) of the last sample seen
        self._sum = _Sum()

    def add(self, t: np.ndarray, y: np.ndarray) -> None:
        if self._last is not None:
            t_last, y_last = self._last
            self._sum.add(0.5 * (y_last + float(y[0])) * (float(t[0]) - t_last))
        if t.size > 1:
            self._sum.add(float(np.trapezoid(y, t)))
        self._last = (float(t[-1]), float(y[-1]))

    @property
    def value(self) -> float:
        return self._sum.value


class _WkStream:
    """Wk-weighted acceleration squared, integrated over time, chunk by chunk.

    The filter is designed for the first sample step (so it is known after two
    samples, whatever the chunking); whether the whole grid is uniform enough
    for it is decided at the end, from all steps.
    """

    def __init__(self):
        self.integral = _TimeIntegral()
        self.problem = None        # why the filter cannot run (a step of 5 ms or more)
        self._filter = self._state = None
        self._pending = None       # (t, a) of a first chunk of one sample: the step is not known yet

    def add(self, t: np.ndarray, a: np.ndarray) -> None:
        if self.problem is not None:
            return
        if self._filter is None:
            if self._pending is not None:
                t, a = np.r_[self._pending[0], t], np.r_[self._pending[1], a]
            if t.size < 2:
                self._pending = (t, a)
                return
            self._pending = None
            try:
                self._filter = _wk_sos_filter(float(t[1] - t[0]))
            except ValueError as exc:
                self.problem = str(exc)
                return
            self._state = self._filter.zero_state()
        aw, self._state = self._filter(a, self._state)
        self.integral.add(t, aw * aw)


class _SettlingCandidates:
    """The samples that can still be the last one outside a settling band
    fixed only at the end (``band x`` the final amplitude).

    With ``e = |y - target|`` on the samples at or after ``start``, the last
    sample outside the band ``B`` is the last one with ``e > B`` and ``e``
    above every later sample: a *suffix maximum*. So only suffix maxima are
    kept (a newer sample at least as large removes an older one), each with
    the sample after it (for the interpolation of the crossing), and only
    while above ``band x`` the amplitude known so far, a lower bound of the
    final one (a sample below it can never be outside the final band).

    Why it stays small: the record is strictly decreasing in ``e`` and lies
    within ``(band A_so_far, A_so_far]``; once the signal has settled, new
    samples are below the band and are not added, so it does not grow with
    the length of the run. It holds the falling stretches of the transient
    above 2 % of its peak: for a decaying oscillation the part of each swing
    that is larger than all later ones (a few hundred samples at 1 kHz), at
    most the samples of the unsettled part of the transient.
    """

    def __init__(self, start: float, band: float):
        self.start, self.band = start, band
        self.seen = False          # a sample at or after start has arrived
        self._rows = np.empty((64, 4))   # t_k, e_k, t_k+1, e_k+1 (nan: not arrived yet)
        self._n = 0

    def _count_above(self, level: float) -> int:
        # the record is strictly decreasing in e: those above level are a prefix
        return int(np.searchsorted(-self._rows[:self._n, 1], -level, side="left"))

    def add(self, t: np.ndarray, e: np.ndarray, amplitude_so_far: float) -> None:
        n = self._n
        if n and math.isnan(self._rows[n - 1, 2]):
            self._rows[n - 1, 2:] = t[0], e[0]
        first = int(np.searchsorted(t, self.start, side="left"))
        t, e = t[first:], e[first:]
        if t.size:
            self.seen = True
            later = np.maximum.accumulate(e[::-1])[::-1]       # later[j] = max(e[j:])
            self._n = min(self._n, self._count_above(float(later[0])))
            floor = self.band * amplitude_so_far
            k = np.flatnonzero((e > np.append(later[1:], -np.inf)) & (e > floor))
            nxt = np.minimum(k + 1, t.size - 1)
            rows = np.column_stack([t[k], e[k], t[nxt], e[nxt]])
            rows[k == t.size - 1, 2:] = np.nan
            self._append(rows)
        # No later pruning is needed: the amplitude grows only with a sample
        # larger than every stored one, which has just removed them all (a
        # sample before start can raise it too, but then nothing is stored yet).

    def _append(self, rows: np.ndarray) -> None:
        need = self._n + rows.shape[0]
        if need > self._rows.shape[0]:
            grown = np.empty((max(need, 2 * self._rows.shape[0]), 4))
            grown[:self._n] = self._rows[:self._n]
            self._rows = grown
        self._rows[self._n:need] = rows
        self._n = need

    def __len__(self) -> int:
        return self._n

    def settling_time(self, amplitude: float) -> float:
        """As :func:`settling_time` on the whole record, for the final amplitude."""
        if not self.seen:
            return math.nan       # the run ended before the disturbance started
        lim = self.band * amplitude
        k = self._count_above(lim)
        if k == 0:
            return 0.0
        tk, ek, tn, en = self._rows[k - 1]
        if math.isnan(tn):
            return math.nan
        frac = (ek - lim) / (ek - en)
        return float(tk + frac * (tn - tk) - self.start)


class MetricsAccumulator:
    """Metrics of a run from consecutive chunks of its samples, in bounded memory.

    Give it what is known before the run, :meth:`add` the samples chunk by
    chunk as they are computed, and read :meth:`result` (the dict of
    :func:`metrics`, the same numbers to rounding whatever the chunking).
    Memory does not grow with the number of samples: running peaks, running
    trapezoidal integrals, the Wk filter's state, and for the settling time a
    short record of candidate samples (see :class:`_SettlingCandidates`).

    Parameters
    ----------
    z_b_eq : float
        Body position at the initial static equilibrium [m].
    d_eq : float
        Suspension deflection at that equilibrium [m].
    road : Road
        The road: ``final_height()`` [m] (``nan`` if it never settles) and
        ``breakpoints`` [s] (see :func:`transient_reference`).
    z_r0 : float
        Road height at the start of the run [m].
    t0 : float
        Start of the run [s]: the time of the first sample.
    static_load : float
        Static tyre load ``(m_b + m_w) g`` [N], > 0.
    lift_off_load : float
        Total tyre load [N] below which the wheel is off the road: 0 for the
        linear tyre, ``s ln 2`` for the unilateral one (see the module notes).
    atol : float
        Solver absolute tolerance [m]: a body excursion no larger is no
        disturbance (``settling_time`` and ``overshoot`` are then ``nan``).
    label : str
        Names the run in warnings (for example ``"passive"``).

    Notes
    -----
    The Wk filter is designed for the first sample step (known after two
    samples, whatever the chunking, and the filter must run from the start);
    whether the grid is uniform enough for it is judged at the end against
    the mean step, as :func:`uniform_step` does. ``metrics`` of a run that
    ends before its disturbance starts have a ``nan`` settling time.

    Examples
    --------
    A run computed piece by piece (``pieces`` yields arrays of consecutive
    samples); only the metrics are kept:

    >>> acc = MetricsAccumulator(z_b_eq, d_eq, road, z_r0, t0, static_load,  # doctest: +SKIP
    ...                          atol=1e-9, label="passive")
    >>> for t, z_b, v_b, acc_b, defl, tyre in pieces:                        # doctest: +SKIP
    ...     acc.add(t, z_b, v_b, acc_b, defl, tyre)
    >>> acc.result()["body_acceleration_wk_rms"]                             # doctest: +SKIP
    """

    @classmethod
    def of_run(cls, model, road, equilibrium: dict, t0: float, parameters: dict | None = None, *,
               atol: float = 0.0, z_r0: float | None = None, label: str | None = None) -> "MetricsAccumulator":
        """The accumulator of a run of ``model`` (a QuarterCarModel) on
        ``road`` from ``equilibrium`` (``{"states", "signals"}``) at ``t0``
        [s]: the static tyre load of the masses simulated (``parameters``,
        the run's overrides or its
        :class:`~mrsuspension.model.vehicle.RunParameters`, over the car's), the road height before ``t0``
        (or ``z_r0`` [m]), and the car's lift-off load; ``label`` names the
        run in warnings (default: its damper). What the simulation, the
        closed loop and :func:`metrics` set up alike."""
        from ..model.vehicle import static_tyre_load
        values = {**model.car.parameters.valuesdict(), **(parameters or {})}
        return cls(float(equilibrium["states"]["z_b"]), float(equilibrium["signals"]["suspension_deflection"]), road,
                   float(road.height_before(float(t0))) if z_r0 is None else float(z_r0), float(t0),
                   static_tyre_load(values), atol=atol,
                   label=f"damper {model.damper.name!r}" if label is None else label,
                   lift_off_load=lift_off_load(model.car))

    def __init__(self, z_b_eq: float, d_eq: float, road, z_r0: float, t0: float, static_load: float, *,
                 atol: float = 0.0, label: str = "", lift_off_load: float = 0.0):
        for name, v in (("z_b_eq", z_b_eq), ("d_eq", d_eq), ("z_r0", z_r0), ("t0", t0)):
            if not math.isfinite(float(v)):
                raise ValueError(f"{name} must be finite, got {v!r}")
        if not (math.isfinite(float(static_load)) and static_load > 0):
            raise ValueError(f"static_load must be a static tyre load > 0 [N], got {static_load!r}")
        if not (math.isfinite(float(atol)) and atol >= 0):
            raise ValueError(f"atol must be a tolerance >= 0 [m], got {atol!r}")
        if not (math.isfinite(float(lift_off_load)) and 0 <= lift_off_load < static_load):
            raise ValueError(f"lift_off_load must be a load in [0, static_load) [N], got {lift_off_load!r}")
        self._lift_off = float(lift_off_load) - float(static_load)  # on tyre_force
        self.label = str(label)
        self._z_b_eq, self._d_eq, self._t0 = float(z_b_eq), float(d_eq), float(t0)
        self._static_load, self._atol = float(static_load), float(atol)
        self._ref = transient_reference(road, self._z_b_eq, float(z_r0), self._t0)
        self._n = 0
        self._t_first = self._t_last = self._z_b_last = math.nan
        self._step_min, self._step_max = math.inf, -math.inf
        self._peaks = dict.fromkeys(("body_displacement_peak", "body_velocity_peak", "body_acceleration_peak",
                                     "suspension_travel_peak"), -math.inf)
        self._integrals = {k: _TimeIntegral() for k in ("acc", "travel", "tyre", "lost")}
        self._wk = _WkStream()
        self._warned = False
        # transient: step overshoot, or the bump's signed peak excursion and the rebound after it
        self._over = -math.inf
        self._pk, self._rebound = 0.0, -math.inf
        self._settle = None if self._ref is None else _SettlingCandidates(self._ref["start"], SETTLING_BAND)

    @property
    def n_samples(self) -> int:
        """Number of samples added so far."""
        return self._n

    def add(self, t, z_b, v_b, body_acceleration, suspension_deflection, tyre_force) -> None:
        """Add the next chunk of samples.

        Parameters
        ----------
        t : array_like
            Sample times [s], strictly increasing, after those of the
            previous chunk (the first chunk starts at ``t0``); any length >= 1.
        z_b : array_like
            Body position [m].
        v_b : array_like
            Body velocity [m/s].
        body_acceleration : array_like
            Body acceleration [m/s^2].
        suspension_deflection : array_like
            Suspension deflection ``z_b - z_w`` [m].
        tyre_force : array_like
            Dynamic tyre load [N], positive in compression.

        Raises
        ------
        ValueError
            Arrays of different lengths, or times that do not follow on; the
            accumulator is then unchanged.
        """
        t = _as_signal(t, "t")
        names = ("z_b", "v_b", "body_acceleration", "suspension_deflection", "tyre_force")
        z_b, v_b, acc, defl, tyre = (_as_signal(v, k) for k, v in
                                     zip(names, (z_b, v_b, body_acceleration, suspension_deflection, tyre_force)))
        for k, v in zip(names, (z_b, v_b, acc, defl, tyre)):
            if v.shape != t.shape:
                raise ValueError(f"{k} must have one sample per time: {v.size} samples, {t.size} times")
        steps = np.diff(t)
        if self._n:
            steps = np.append(float(t[0]) - self._t_last, steps)   # the step between the chunks
        elif abs(t[0] - self._t0) > 1e-9 * max(1.0, abs(self._t0)):
            raise ValueError(f"the first chunk must start at t0 = {self._t0:g} s, got t[0] = {t[0]:g} s")
        if np.any(~(steps > 0)):
            raise ValueError("t must be strictly increasing, within and across chunks"
                             + ("" if self._n == 0 else f" (the previous chunk ended at {self._t_last:g} s)"))

        if steps.size:
            self._step_min = min(self._step_min, float(steps.min()))
            self._step_max = max(self._step_max, float(steps.max()))
        travel = defl - self._d_eq
        for key, x in (("body_displacement_peak", z_b - self._z_b_eq), ("body_velocity_peak", v_b),
                       ("body_acceleration_peak", acc), ("suspension_travel_peak", travel)):
            self._peaks[key] = max(self._peaks[key], float(np.max(np.abs(x))))
        lost = (tyre < self._lift_off).astype(float)
        for key, x in (("acc", acc * acc), ("travel", travel * travel), ("tyre", tyre * tyre), ("lost", lost)):
            self._integrals[key].add(t, x)
        self._wk.add(t, acc)
        if self._ref is not None:
            self._add_transient(t, z_b)
        if self._n == 0:
            self._t_first = float(t[0])
        self._n += t.size
        self._t_last, self._z_b_last = float(t[-1]), float(z_b[-1])

    def _add_transient(self, t: np.ndarray, z_b: np.ndarray) -> None:
        e = z_b - self._ref["target"]
        ae = np.abs(e)
        height = self._ref["height"]
        if height != 0:
            self._over = max(self._over, float(np.max(e * math.copysign(1.0, height))))
            amplitude = abs(height)
        else:
            # rebound_overshoot: the first sample of largest |e| is the peak, the rebound is after it
            k = int(np.argmax(ae))
            if ae[k] > abs(self._pk):
                self._pk = float(e[k])
                after = e[k + 1:]
                self._rebound = float(np.max(-after * math.copysign(1.0, self._pk))) if after.size else -math.inf
            else:
                self._rebound = max(self._rebound, float(np.max(-e * math.copysign(1.0, self._pk))))
            amplitude = abs(self._pk)
        self._settle.add(t, ae, amplitude)

    def result(self, stacklevel: int = 1) -> dict[str, float]:
        """The metrics of the samples so far, ``{name: value}`` in SI, in the order of :data:`METRICS`.

        See :func:`metrics`. May be called at any time (it changes nothing);
        the warning for a Wk-weighted RMS that cannot be computed comes once
        per accumulator.

        Parameters
        ----------
        stacklevel : int
            Whose line that warning points at: 1 the caller of ``result``, 2
            its caller, and so on (a library calling this on a user's behalf
            points at the user's code).

        Raises
        ------
        ValueError
            Fewer than two samples (no time to average over).
        """
        return self._result(stacklevel=3 + stacklevel)

    def _result(self, stacklevel: int) -> dict[str, float]:
        # stacklevel: of the Wk warning, counted from _wk_rms (4: the caller of result() or metrics())
        if self._n < 2:
            raise ValueError(f"metrics need at least two samples (a time span), got {self._n}"
                             + (f" for {self.label}" if self.label else ""))
        span = self._t_last - self._t_first
        integral = {k: v.value for k, v in self._integrals.items()}
        out = {
            "body_displacement_peak": self._peaks["body_displacement_peak"],
            "body_velocity_peak": self._peaks["body_velocity_peak"],
            "body_acceleration_peak": self._peaks["body_acceleration_peak"],
            "body_acceleration_rms": math.sqrt(integral["acc"] / span),
            "body_acceleration_wk_rms": self._wk_rms(span, stacklevel),
            "suspension_travel_peak": self._peaks["suspension_travel_peak"],
            "suspension_travel_rms": math.sqrt(integral["travel"] / span),
            "tyre_load_rms_ratio": math.sqrt(integral["tyre"] / span) / self._static_load,
            **self._transient(),
            "tyre_contact_loss": integral["lost"] / span,
        }
        return {m.name: float(out[m.name]) for m in METRICS}

    def _wk_rms(self, span: float, stacklevel: int) -> float:
        mean_step = span / (self._n - 1)
        if max(self._step_max - mean_step, mean_step - self._step_min) > UNIFORM_RTOL * mean_step:
            problem = _nonuniform_message(self._step_min, self._step_max)
        else:
            problem = self._wk.problem
        if problem is None:
            return math.sqrt(self._wk.integral.value / span)
        if not self._warned:
            self._warned = True
            who = f" for {self.label}" if self.label else ""
            warnings.warn(f"body_acceleration_wk_rms is nan{who}: {problem}", RuntimeWarning,
                          stacklevel=stacklevel)
        return math.nan

    def _transient(self) -> dict[str, float]:
        out = dict.fromkeys(("settling_time", "overshoot", "steady_state_error"), math.nan)
        if self._ref is None:
            return out
        height = self._ref["height"]
        out["steady_state_error"] = self._z_b_last - self._ref["target"]
        if height != 0:
            amplitude = abs(height)
            out["overshoot"] = max(0.0, self._over) / abs(height)
        else:
            amplitude = abs(self._pk)
            out["overshoot"] = math.nan if self._pk == 0 else max(0.0, self._rebound) / amplitude
        # An excursion within the solver's absolute tolerance is rounding, not a
        # disturbance (a flat road from equilibrium): no transient to measure.
        if amplitude > self._atol:
            out["settling_time"] = self._settle.settling_time(amplitude)
        else:
            out["overshoot"] = math.nan
        return out


# -- composition ---------------------------------------------------------------

def lift_off_load(car) -> float:
    """Total tyre load [N] below which ``car``'s wheel is off the road: 0 for
    the linear tyre, ``s ln 2`` for the unilateral one (``s`` its force scale)."""
    return car.tyre_smoothing * math.log(2.0) if getattr(car, "tyre", "linear") == "unilateral" else 0.0


def metrics(result, *, label: str = "") -> dict[str, float]:
    """All metrics of a simulation, ``{name: value}`` in SI (see :data:`METRIC_UNITS`).

    The whole run goes through :class:`MetricsAccumulator` as one chunk.

    Parameters
    ----------
    result : SimulationResult
        From :func:`mrsuspension.simulate`, with its time series.
    label : str
        Names the run in warnings (for example the damper).

    Returns
    -------
    dict of float
        The names of :data:`METRICS`, in that order; the definitions are in
        the module docstring. Transient metrics are ``nan`` for a road that
        never settles; ``settling_time`` and ``overshoot`` are ``nan`` when
        the body's excursion is no larger than the solver's ``atol`` (no
        disturbance, e.g. a flat road from equilibrium). ``body_acceleration_wk_rms`` is ``nan`` (with a
        warning) when the grid is not uniform or coarser than 5 ms.
    """
    t = _as_signal(result.t, "t")
    eq = result.equilibrium
    road = getattr(result, "road", None)
    if road is None:
        road = result.model.road
    atol = float(result.stats.get("atol", 0.0)) if isinstance(result.stats, dict) else 0.0
    # the masses simulated (the run's parameter overrides included), not the preset's
    acc = MetricsAccumulator.of_run(result.model, road, eq, float(t[0]), getattr(result, "parameters", None),
                                    atol=atol, z_r0=float(result["road_displacement"][0]), label=label)
    acc.add(t, result["z_b"], result["v_b"], result["body_acceleration"], result["suspension_deflection"],
            result["tyre_force"])
    return acc._result(stacklevel=4)
