"""Tests of mrsuspension.roads: bump, step, random road (eq. 4.1), ISO 8608."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy import signal

import mrsuspension as ms
from mrsuspension.roads import ISO8608_CLASSES, ROAD_NAMES


def _symbolic_numeric(road, t, piece=None):
    ts = ca.SX.sym("t")
    f = ca.Function("f", [ts], list(road.symbolic(ts, piece)))
    out = np.array([np.asarray(f(tk)).ravel() for tk in t])
    return out[:, 0], out[:, 1]


# -- bump -----------------------------------------------------------------------

def test_bump_is_half_sine():
    road = ms.bump()
    t = np.linspace(0.0, 0.5, 501)
    zr, zv = road(t[:-1])  # t = 0.5 itself belongs to the next (flat) piece
    np.testing.assert_allclose(zr, 0.05 * np.sin(math.pi * t[:-1] / 0.5), rtol=0, atol=1e-15)
    assert road(0.25)[0] == pytest.approx(0.05, rel=1e-15)
    assert np.all(zr >= 0)
    # zero outside [0, 0.5]
    zo, vo = road(np.array([-1.0, -1e-9, 0.5, 0.5 + 1e-9, 0.7, 3.0]))
    np.testing.assert_array_equal(zo, 0.0)
    np.testing.assert_array_equal(vo, 0.0)
    assert road.breakpoints == (0.0, 0.5)
    assert road.final_height() == 0.0


def test_bump_velocity_is_derivative():
    road = ms.bump(height=0.05, duration=0.5, start=0.3)
    t = np.linspace(0.31, 0.79, 400)
    h = 1e-6
    fd = (road(t + h)[0] - road(t - h)[0]) / (2 * h)  # central difference, error ~ h^2 z'''
    np.testing.assert_allclose(road(t)[1], fd, rtol=0, atol=1e-7)
    assert road(0.3)[1] == pytest.approx(0.05 * math.pi / 0.5, rel=1e-14)


def test_bump_matches_thesis_two_sine_construction():
    # Section 4.2: two sines of 0.05 m and 2 pi rad/s, the second delayed by
    # half a period and of opposite sign, sum to one half-sine 0.5 s long.
    t = np.linspace(0, 2, 2001)
    s1 = 0.05 * np.sin(2 * math.pi * t) * (t >= 0)
    s2 = 0.05 * np.sin(2 * math.pi * (t - 0.5)) * (t >= 0.5)
    np.testing.assert_allclose(ms.bump()(t)[0], s1 + s2, rtol=0, atol=1e-12)


# -- step -----------------------------------------------------------------------

def test_step():
    road = ms.step()
    zr, zv = road(np.array([0.0, 0.25, 0.5 - 1e-12, 0.5, 0.6, 10.0]))
    np.testing.assert_array_equal(zr, [0.0, 0.0, 0.0, 0.05, 0.05, 0.05])
    np.testing.assert_array_equal(zv, 0.0)
    assert road.breakpoints == (0.5,)
    assert road.jump(0) == pytest.approx(0.05, rel=1e-15)
    assert road.final_height() == 0.05
    assert road.piece_index(0.5) == 1 and road.piece_index(0.4999) == 0  # right-continuous


# -- symbolic and numeric evaluation ------------------------------------------------

@pytest.mark.parametrize("road", [ms.bump(start=0.2), ms.step(), ms.flat(), ms.random_road(4),
                                  ms.iso8608("D", speed=15.0, seed=2)], ids=lambda r: r.name)
def test_symbolic_and_numeric_agree(road):
    t = np.r_[np.linspace(0.0, 1.5, 301), 0.2, 0.7, 0.5]
    zr, zv = road(t)
    zs, vs = _symbolic_numeric(road, t)
    scale = max(np.max(np.abs(zr)), 1e-3)
    np.testing.assert_allclose(zs, zr, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(vs, zv, rtol=0, atol=1e-11 * max(np.max(np.abs(zv)), 1e-3))
    # selecting the piece explicitly (what the simulator does) gives the same values
    for k in range(len(road.breakpoints) + 1):
        lo = road.breakpoints[k - 1] if k > 0 else -np.inf
        hi = road.breakpoints[k] if k < len(road.breakpoints) else np.inf
        inside = (t >= lo) & (t < hi)
        zk, vk = _symbolic_numeric(road, t[inside], k)
        np.testing.assert_allclose(zk, zr[inside], rtol=0, atol=1e-12 * scale)


def test_sum_of_sines_numeric_formula():
    road = ms.random_road(seed=7)
    a, w, ph = (np.array(x) for x in (road.amplitudes, road.frequencies, road.phases))
    t = np.linspace(0, 3, 97)
    expected = np.array([np.sum(a * np.sin(w * tk + ph)) for tk in t])
    np.testing.assert_allclose(road(t)[0], expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(road(t)[1], [np.sum(a * w * np.cos(w * tk + ph)) for tk in t], atol=1e-13)
    z0, v0 = road(1.234)
    assert isinstance(z0, float) and isinstance(v0, float)


# -- random road, eq. 4.1 -----------------------------------------------------------------

def test_random_road_rms_and_spectrum():
    road = ms.random_road(seed=0)  # 20 harmonics of 0.5 Hz, RMS 10 mm
    period = 2.0  # s, 1 / 0.5 Hz: the profile is periodic with it
    n = 4096
    t = np.arange(n) * period / n
    z = road(t)[0]
    # over a whole period the sampled mean square is exact (harmonics are orthogonal)
    assert math.sqrt(np.mean(z ** 2)) == pytest.approx(0.01, rel=1e-12)
    assert road.rms() == pytest.approx(0.01, rel=1e-12)
    assert abs(np.mean(z)) < 1e-15
    # amplitudes fall as 1/n, harmonic n at n * 0.5 Hz; nothing else in the spectrum
    spec = 2 * np.abs(np.fft.rfft(z)) / n
    harmonics = spec[1:21]
    np.testing.assert_allclose(harmonics * np.arange(1, 21), harmonics[0], rtol=1e-10)
    assert np.max(spec[21:]) < 1e-14
    assert road(period + 0.3)[0] == pytest.approx(road(0.3)[0], abs=1e-14)


def test_random_road_options():
    road = ms.random_road(seed=1, harmonics=5, fundamental=2 * math.pi * 1.0, rms=0.02)
    assert road.rms() == pytest.approx(0.02, rel=1e-12)
    np.testing.assert_allclose(road.frequencies, 2 * math.pi * np.arange(1, 6), rtol=1e-15)


def test_random_road_seed():
    t = np.linspace(0, 2, 101)
    a1, a2, b = ms.random_road(5)(t)[0], ms.random_road(5)(t)[0], ms.random_road(6)(t)[0]
    np.testing.assert_array_equal(a1, a2)
    assert np.max(np.abs(a1 - b)) > 1e-3


# -- ISO 8608 ---------------------------------------------------------------------------------

def test_iso8608_class_levels():
    expected = {c: g * 1e-6 for c, g in zip("ABCDEFGH", (16, 64, 256, 1024, 4096, 16384, 65536, 262144))}
    assert set(ISO8608_CLASSES) == set(expected)
    for c, g in expected.items():
        assert ISO8608_CLASSES[c] == pytest.approx(g, rel=1e-12)


@pytest.mark.parametrize("cls", list("ABCDEFGH"))
def test_iso8608_line_spectrum(cls):
    # The band [n_min, n_max] is cut into bands of width dn (the last one
    # shorter); each cosine carries the variance of its band, a_i^2 / 2 =
    # integral of Gd(n0) (n / n0)^-2 over [e_i, e_i+1], at its left edge n_i = e_i.
    speed, dn = 25.0, 0.005
    road = ms.iso8608(cls, speed=speed, seed=3)
    a = np.array(road.amplitudes)
    n = np.array(road.frequencies) / (2 * math.pi * speed)  # cycles/m
    assert n[0] == pytest.approx(0.011, rel=1e-12)
    np.testing.assert_allclose(np.diff(n), dn, rtol=1e-9)
    gd0 = 16e-6 * 4 ** "ABCDEFGH".index(cls)
    right = np.minimum(n + dn, 2.83)
    band_variance = gd0 * 0.1 ** 2 * (1 / n - 1 / right)
    np.testing.assert_allclose(a ** 2 / 2, band_variance, rtol=1e-12)
    # on the steep spectrum the band's variance is well below the left-edge value Gd(n_i) dn
    assert np.all(band_variance[:-1] < gd0 * (n[:-1] / 0.1) ** -2 * dn)


@pytest.mark.parametrize("cls", list("ABCDEFGH"))
def test_iso8608_rms_is_the_closed_form(cls):
    """Variance of the profile = integral of Gd over [0.011, 2.83] cycles/m =
    Gd(n0) n0^2 (1 / n_min - 1 / n_max), checked on the amplitudes and on the
    profile itself, sampled over one full repeat (1000 m)."""
    gd0 = ISO8608_CLASSES[cls]
    closed = math.sqrt(gd0 * 0.01 * (1 / 0.011 - 1 / 2.83))
    assert ms.roads.iso8608_rms(cls) == pytest.approx(closed, rel=1e-14)
    road = ms.iso8608(cls, speed=20.0, seed=5)
    assert road.rms() == pytest.approx(closed, rel=1e-12)
    s = np.arange(0.0, 1000.0, 0.05)
    z = road(s / 20.0)[0]
    assert float(np.sqrt(np.mean(z * z))) == pytest.approx(closed, rel=1e-9)
    if cls == "C":
        assert closed == pytest.approx(15.2e-3, abs=0.05e-3)  # not the 17.1 mm of Gd(n_i) dn


@pytest.mark.parametrize("cls", ["A", "D", "H"])
def test_iso8608_welch_psd(cls):
    """PSD estimated from the sampled profile in space, not from the amplitudes."""
    speed = 20.0
    road = ms.iso8608(cls, speed=speed, seed=1)
    ds, length = 0.05, 1000.0  # m; 1000 m is one full period of the default grid
    s = np.arange(0, length, ds)
    z = road(s / speed)[0]
    f, pxx = signal.welch(z, fs=1 / ds, nperseg=int(100 / ds), detrend=False)
    gd0 = ISO8608_CLASSES[cls]
    # octave bands fully inside the generated band [0.011, 2.83] cycles/m
    for lo in 0.0315 * 2.0 ** np.arange(6):
        band = (f >= lo) & (f < 2 * lo)
        ratio = np.sum(pxx[band]) / np.sum(gd0 * (f[band] / 0.1) ** -2)
        assert 0.85 < ratio < 1.15, (lo, ratio)  # measured 0.96-1.07
    # log-log slope -2 and level Gd(n0) at n0 = 0.1 cycles/m
    m = (f > 0.05) & (f < 2.5)
    slope, intercept = np.polyfit(np.log(f[m] / 0.1), np.log(pxx[m]), 1)
    assert slope == pytest.approx(-2.0, abs=0.1)
    # within the class limits (half and double the geometric mean)
    assert 0.5 * gd0 < math.exp(intercept) < 2 * gd0
    assert math.exp(intercept) == pytest.approx(gd0, rel=0.1)


def test_iso8608_time_scaling_with_speed():
    # the same spatial profile at another speed: z(t; v) = z(v t)
    s = np.linspace(0, 50, 211)
    z20 = ms.iso8608("C", speed=20.0, seed=9)(s / 20.0)[0]
    z10 = ms.iso8608("C", speed=10.0, seed=9)(s / 10.0)[0]
    np.testing.assert_allclose(z10, z20, rtol=0, atol=1e-13)


def test_iso8608_seed():
    t = np.linspace(0, 5, 101)
    a1, a2 = ms.iso8608("C", seed=2)(t)[0], ms.iso8608("C", seed=2)(t)[0]
    b = ms.iso8608("C", seed=3)(t)[0]
    np.testing.assert_array_equal(a1, a2)
    assert np.max(np.abs(a1 - b)) > 1e-3
    assert ms.iso8608("c").name == "iso-C"  # class letter is case-insensitive


def test_iso8608_repeat_length():
    """Waves at n_min + k dn: the profile repeats after 1 / gcd(n_min, dn), which
    is 1000 m for the defaults (0.011 and 0.005 cycles/m), not after 1 / dn."""
    speed = 20.0
    road = ms.iso8608("C", speed=speed, seed=0)
    t = np.linspace(0, 3, 61)
    z = road(t)[0]
    np.testing.assert_allclose(road(t + 1000.0 / speed)[0], z, rtol=0, atol=1e-12)
    assert np.max(np.abs(road(t + 200.0 / speed)[0] - z)) > 1e-3


def test_iso8608_docstring_states_the_true_repeat_length():
    # The docstring says "repeats every 1 / dn metres (200 m by default ...)";
    # the test above shows it repeats after 1000 m with the default band.
    doc = ms.iso8608.__doc__
    assert "200 m" not in doc, "iso8608 docstring promises a 200 m repeat; the default profile repeats after 1000 m"


# -- by name and bad input -----------------------------------------------------------------

def test_road_by_name():
    assert isinstance(ms.road("bump"), ms.roads.Bump)
    assert isinstance(ms.road("step"), ms.roads.Step)
    assert isinstance(ms.road("flat"), ms.roads.Flat)
    assert ms.road("random", seed=3).amplitudes == ms.random_road(3).amplitudes
    assert ms.road("iso-B", speed=12.0).frequencies == ms.iso8608("B", speed=12.0).frequencies
    for name in ROAD_NAMES:
        ms.road(name)
    with pytest.raises(ValueError, match="unknown road 'gravel'"):
        ms.road("gravel")


@pytest.mark.parametrize("make, field", [
    (lambda: ms.iso8608("Z"), "class"),
    (lambda: ms.iso8608("C", speed=-5.0), "speed"),
    (lambda: ms.iso8608("C", speed=0.0), "speed"),
    (lambda: ms.iso8608("C", dn=0.0), "dn"),
    (lambda: ms.iso8608("C", n_min=3.0), "n_min"),
    (lambda: ms.bump(duration=0.0), "duration"),
    (lambda: ms.bump(duration=-0.5), "duration"),
    (lambda: ms.bump(height=math.nan), "height"),
    (lambda: ms.bump(start=math.inf), "start"),
    (lambda: ms.step(height=math.nan), "height"),
    (lambda: ms.step(time=math.inf), "time"),
    (lambda: ms.random_road(harmonics=0), "harmonics"),
    (lambda: ms.random_road(rms=-0.01), "rms"),
    (lambda: ms.random_road(fundamental=0.0), "fundamental"),
])
def test_bad_input_names_the_field(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_tabulated_spline_is_the_same_cubic_numerically_and_symbolically():
    from mrsuspension.roads import tabulate

    road = ms.iso8608("C", 20.0, seed=4)
    tab = tabulate(road, 0.0, 2.0)
    t = np.random.default_rng(1).uniform(0.0, 2.0, 300)
    numeric = tab(t)
    symbolic = tab._function()(t.reshape(1, -1))
    for a, b in zip(numeric, symbolic):
        np.testing.assert_allclose(a, np.asarray(b).ravel(), rtol=0, atol=1e-12)
    # and it follows the exact road to the error it reports
    exact = road(t)
    assert np.max(np.abs(numeric[0] - exact[0])) <= 2 * tab.error["height"]
    assert tab.error["height"] < 1e-6 * tab.error["height_rms"] * 1e3


def test_a_many_wave_road_prints_in_one_line():
    """repr of an ISO road names it, its waves and band, in one short line
    (the dataclass repr printed all 1692 numbers)."""
    import mrsuspension as ms
    text = repr(ms.iso8608("C", 20.0, seed=1))
    assert len(text) < 160 and "\n" not in text
    assert "iso-C" in text and "564 waves" in text and "56.5 Hz" in text


def test_segments_cover_the_run_between_the_breakpoints():
    """segments: pieces and jumps of a bump from a start before, at and after
    its breakpoints, covering [t0, t1] without gaps."""
    from mrsuspension.roads import segments
    b = ms.bump(height=0.05, duration=0.5, start=0.2)
    got = list(segments(b, 0.0, 1.0))
    assert [(s.start, s.end, s.piece) for s in got] == [(0.0, 0.2, 0), (0.2, 0.7, 1), (0.7, 1.0, 2)]
    assert got[0].jumps == () and len(got[1].jumps) == len(got[2].jumps) == 1
    assert got[1].jumps[0] == pytest.approx(0.0, abs=1e-15) and got[2].jumps[0] == pytest.approx(0.0, abs=1e-15)
    # a run starting on a breakpoint enters the next piece at once; one after
    # a breakpoint starts on the piece in effect; one ending on it stops before it
    assert [(s.start, s.end, s.piece, len(s.jumps)) for s in segments(b, 0.2, 0.5)] == [(0.2, 0.5, 1, 1)]
    assert [(s.start, s.piece, s.jumps) for s in segments(b, 0.3, 1.0)][0] == (0.3, 1, ())
    assert [(s.start, s.end, s.piece) for s in segments(b, 0.0, 0.2)] == [(0.0, 0.2, 0)]
    st = list(segments(ms.step(height=0.05, time=0.5), 0.0, 1.0))
    assert [s.jumps for s in st] == [(), (0.05,)] and st[1].piece == 1
    assert [(s.start, s.end, s.piece, s.jumps) for s in segments(ms.iso8608("C", 20.0), 0.5, 2.0)] == \
        [(0.5, 2.0, 0, ())]


def test_segments_take_breakpoints_where_the_run_says():
    """segments(at=...): a breakpoint moved onto a sample; two moved onto the
    same time start one segment with both jumps in order; one moved onto the
    end is past the run; an error raised by ``at`` reaches the caller."""
    from mrsuspension.roads import Road, segments

    class Steps(Road):
        name = "steps"
        breakpoints = (0.3004, 0.3006, 0.9996)

        def pieces(self, t):
            zero = 0 * t
            return [(zero, zero), (zero + 0.01, zero), (zero + 0.03, zero), (zero + 0.06, zero)]

    def on_ms(b):
        return round(b * 1000) / 1000
    got = list(segments(Steps(), 0.0, 1.0, on_ms))
    # the third, moved onto t1 = 1.0, is past the run: the last piece stays 2
    assert [(s.start, s.end, s.piece) for s in got] == [(0.0, 0.3, 0), (0.3, 0.301, 1), (0.301, 1.0, 2)]
    assert [s.jumps for s in got] == [(), pytest.approx((0.01,)), pytest.approx((0.02,))]
    got = list(segments(Steps(), 0.0, 1.0, lambda b: round(b * 100) / 100))
    assert [(s.start, s.end, s.piece) for s in got] == [(0.0, 0.3, 0), (0.3, 1.0, 2)]
    assert got[1].jumps == pytest.approx((0.01, 0.02))

    def refuse(b):
        raise ValueError(f"breakpoint {b}")
    with pytest.raises(ValueError, match="breakpoint 0.3004"):
        list(segments(Steps(), 0.0, 1.0, refuse))
