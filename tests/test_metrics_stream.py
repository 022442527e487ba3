"""Tests of the streaming side of mrsuspension.simulation.metrics: the numpy SOS filter
behind the Wk weighting (against scipy.signal.sosfilt and an extended-precision
reference), MetricsAccumulator (any chunking gives the one-shot numbers, which
are the documented definitions), and the tyre_contact_loss metric."""

import math
import subprocess
import sys
import warnings
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import signal

import mrsuspension as ms
from mrsuspension.simulation import metrics as M
from mrsuspension.simulation.simulator import time_grid
from mrsuspension.model.vehicle import GRAVITY

# -- the numpy SOS filter -----------------------------------------------------------

# sosfilt's own direct form is off by about 1e-10 of the output at 10 kHz (the
# 0.4 Hz high-pass has poles 2e-4 from z = 1; see the extended-precision test):
# that, not SosFilter, sets the tolerance there.
SOSFILT_RTOL = {1e-4: 3e-10, 1e-3: 1e-10, 4e-3: 1e-10}


def rel_err(y, ref) -> float:
    return float(np.max(np.abs(y - ref)) / np.max(np.abs(ref)))


def test_signals(n, dt, seed):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    sines = (np.sin(2 * np.pi * 0.7 * t) + 0.5 * np.sin(2 * np.pi * 6.3 * t + 1.0)
             + 0.2 * np.sin(2 * np.pi * 45.0 * t))
    return {"random": rng.standard_normal(n), "sines": sines, "random+offset": 0.3 + rng.standard_normal(n)}


test_signals.__test__ = False   # a helper, not a test


@pytest.mark.parametrize("dt", sorted(SOSFILT_RTOL))
def test_wk_filter_matches_sosfilt_on_long_signals(dt):
    for name, x in test_signals(300_000, dt, seed=1).items():
        ref = signal.sosfilt(M.wk_sos(dt), x)
        assert rel_err(M.wk_filter(x, dt), ref) < SOSFILT_RTOL[dt], name


@pytest.mark.parametrize("dt", sorted(SOSFILT_RTOL))
def test_wk_filter_state_carries_across_chunks(dt):
    x = test_signals(50_000, dt, seed=2)["random"]
    f = M.SosFilter(M.wk_sos(dt))
    whole, end = f(x)
    rng = np.random.default_rng(3)
    # chunk lengths of 1, shorter than a block, not whole blocks, many blocks
    cuts = np.unique(np.r_[1, 2, 3, 70, 71, rng.integers(1, x.size, 40)])
    state, parts = None, []
    for piece in np.split(x, cuts):
        y, state = f(piece, state)
        parts.append(y)
    chunked = np.concatenate(parts)
    assert rel_err(chunked, whole) < 1e-13
    np.testing.assert_allclose(state, end, rtol=1e-12, atol=1e-14 * np.max(np.abs(end)))
    assert rel_err(chunked, signal.sosfilt(M.wk_sos(dt), x)) < SOSFILT_RTOL[dt]


def _direct_form_longdouble(sos, x):
    """sosfilt's direct form II transposed, in extended precision (a Python loop)."""
    rows = [[np.longdouble(c) for c in row] for row in sos]
    z = [[np.longdouble(0), np.longdouble(0)] for _ in rows]
    y = np.empty(x.size, dtype=np.longdouble)
    for i, v in enumerate(x.astype(np.longdouble)):
        for k, (b0, b1, b2, _, a1, a2) in enumerate(rows):
            u = v
            v = b0 * u + z[k][0]
            z[k][0] = b1 * u - a1 * v + z[k][1]
            z[k][1] = b2 * u - a2 * v
        y[i] = v
    return y


@pytest.mark.skipif(np.finfo(np.longdouble).eps > 1e-18, reason="long double is no wider than double here")
def test_sos_filter_is_more_accurate_than_the_direct_form():
    dt = 1e-4
    sos = M.wk_sos(dt)
    x = test_signals(30_000, dt, seed=4)["random+offset"]
    exact = _direct_form_longdouble(sos, x)          # the filter of these float coefficients, to ~1e-18
    scale = float(np.max(np.abs(exact)))
    ours = float(np.max(np.abs(M.SosFilter(sos)(x)[0] - exact))) / scale
    scipys = float(np.max(np.abs(signal.sosfilt(sos, x) - exact))) / scale
    assert ours < 1e-12
    assert ours < scipys / 10


@pytest.mark.parametrize("sos", [
    signal.butter(4, 0.1, output="sos"),
    signal.butter(3, [0.02, 0.3], btype="bandpass", output="sos"),
    signal.butter(5, 0.05, btype="highpass", output="sos"),       # a first-order section (b2 = a2 = 0)
    signal.cheby1(6, 1.0, 0.2, output="sos"),
    signal.ellip(4, 0.5, 40.0, 0.25, output="sos"),
], ids=["butter4", "bandpass", "highpass5", "cheby1", "ellip"])
@pytest.mark.parametrize("block", [1, 5, 64, 500])
def test_sos_filter_matches_sosfilt_for_other_filters(sos, block):
    x = np.random.default_rng(5).standard_normal(3000)
    y, state = M.SosFilter(sos, block=block)(x)
    assert rel_err(y, signal.sosfilt(sos, x)) < 1e-12
    assert state.shape == (2 * sos.shape[0],)


def test_sos_filter_edge_cases_and_errors():
    f = M.SosFilter(M.wk_sos(1e-3))
    assert f.order == 8 and np.all(f.zero_state() == 0)
    y, state = f(np.zeros(0), np.arange(8.0))
    assert y.size == 0 and np.all(state == np.arange(8.0))          # no samples: the state stays
    assert np.all(f(np.zeros(200))[0] == 0)                          # at rest, no input: no output
    with pytest.raises(ValueError, match="state"):
        f(np.ones(3), np.zeros(6))
    with pytest.raises(ValueError, match="1-D"):
        f(np.ones((2, 3)))
    good = M.wk_sos(1e-3)
    with pytest.raises(ValueError, match="shape"):
        M.SosFilter(good[:, :5])
    bad = good.copy()
    bad[0, 5] = 1.5
    with pytest.raises(ValueError, match="not stable"):
        M.SosFilter(bad)
    bad = good.copy()
    bad[1, 3] = 2.0
    with pytest.raises(ValueError, match="a0 = 1"):
        M.SosFilter(bad)
    with pytest.raises(ValueError, match="block"):
        M.SosFilter(good, block=0)


def test_metrics_module_needs_no_scipy():
    # the command-line tool imports the metrics: scipy.signal alone costs ~0.9 s of start-up
    code = """if True:
        import sys
        import numpy as np
        import mrsuspension.simulation.metrics as M
        import mrsuspension as ms
        t = np.arange(3001) * 1e-3
        acc = M.MetricsAccumulator(0.0, 0.0, ms.bump(), 0.0, 0.0, 3000.0)
        acc.add(t, 0.01 * np.sin(7 * t), np.cos(t), np.sin(40 * t), 0.01 * np.sin(9 * t), 100 * np.sin(t))
        acc.result()
        M.wk_rms(np.sin(40 * t), t)
        print(sorted(m for m in sys.modules if m.startswith(("scipy.signal", "scipy.integrate"))))
    """
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# -- streaming metrics ----------------------------------------------------------------

@dataclass(frozen=True)
class StubRoad:
    """What the metrics read from a road."""
    final: float
    breakpoints: tuple = ()

    def final_height(self) -> float:
        return self.final


STATIC = (290.0 + 31.0) * GRAVITY
# metrics computed without arithmetic that depends on where the chunks are cut
EXACT = {"body_displacement_peak", "body_velocity_peak", "body_acceleration_peak", "suspension_travel_peak",
         "settling_time", "overshoot", "steady_state_error"}


def assert_same_metrics(got, want, rtol=1e-12):
    assert list(got) == list(want) == list(M.METRIC_UNITS)
    for k in want:
        a, b = got[k], want[k]
        assert isinstance(a, float), k
        if math.isnan(b):
            assert math.isnan(a), k
        elif k in EXACT:
            assert a == b, k
        else:
            assert a == pytest.approx(b, rel=rtol, abs=0), k


def decaying(t, start, amp, zeta, f):
    """amp e^{-zeta w tau} sin(w_d tau) after start, 0 before (a body after a bump)."""
    w = 2 * math.pi * f
    tau = np.clip(t - start, 0.0, None)
    return amp * np.exp(-zeta * w * tau) * np.sin(w * math.sqrt(1 - zeta ** 2) * tau)


def make_run(kind, dt, duration, seed, *, zeta=0.3, f=1.3, amp=0.04, second=0.0, zeta2=None, z_eq=2.4e-3,
             lost=1.0):
    """Real-looking signals of one run and the accumulator's arguments."""
    t = time_grid(duration, dt)
    rng = np.random.default_rng(seed)
    start = 0.25 * duration
    if kind == "bump":
        road = StubRoad(0.0, (start, start + 0.1))
        e = decaying(t, start, amp, zeta, f) + decaying(t, 0.5 * duration, second, zeta2 or zeta, f)
    elif kind == "step":
        road = StubRoad(amp, (start,))
        w, tau = 2 * math.pi * f, np.clip(t - start, 0.0, None)
        resp = 1 - np.exp(-zeta * w * tau) / math.sqrt(1 - zeta ** 2) * np.sin(
            w * math.sqrt(1 - zeta ** 2) * tau + math.acos(zeta))
        e = amp * resp
    else:
        road = StubRoad(math.nan)
        e = np.cumsum(rng.standard_normal(t.size)) * 1e-4
    z_b = z_eq + e
    v_b = np.gradient(z_b, t)
    acc = np.gradient(v_b, t) + 0.05 * rng.standard_normal(t.size)
    defl = 0.01 + 0.6 * e + 1e-4 * rng.standard_normal(t.size)
    tyre = STATIC * (lost * np.sin(2 * np.pi * 3.1 * t) * np.exp(-t / duration) + 0.1 * rng.standard_normal(t.size))
    args = dict(z_b_eq=z_eq, d_eq=0.01, road=road, z_r0=0.0, t0=float(t[0]), static_load=STATIC, atol=1e-9)
    return args, (t, z_b, v_b, acc, defl, tyre)


def stream(args, samples, cuts, label=""):
    acc = M.MetricsAccumulator(**args, label=label)
    for piece in zip(*(np.split(x, cuts) for x in samples)):
        acc.add(*piece)
    return acc


def one_shot(args, samples):
    return stream(args, samples, []).result()


def definitions(args, samples):
    """The module docstring's definitions, composed from the pure functions."""
    t, z_b, v_b, acc, defl, tyre = samples
    travel = defl - args["d_eq"]
    out = {"body_displacement_peak": M.peak(z_b - args["z_b_eq"]), "body_velocity_peak": M.peak(v_b),
           "body_acceleration_peak": M.peak(acc), "body_acceleration_rms": M.rms(acc, t),
           "body_acceleration_wk_rms": M.wk_rms(acc, t), "suspension_travel_peak": M.peak(travel),
           "suspension_travel_rms": M.rms(travel, t), "tyre_load_rms_ratio": M.rms(tyre, t) / args["static_load"],
           "settling_time": math.nan, "overshoot": math.nan, "steady_state_error": math.nan,
           "tyre_contact_loss": np.trapezoid((tyre < -args["static_load"]).astype(float), t) / (t[-1] - t[0])}
    ref = M.transient_reference(args["road"], args["z_b_eq"], args["z_r0"], args["t0"])
    if ref is not None:
        target, height = ref["target"], ref["height"]
        out["steady_state_error"] = M.steady_state_error(z_b, target)
        if height:
            amplitude, out["overshoot"] = abs(height), M.step_overshoot(z_b, target, height)
        else:
            amplitude, out["overshoot"] = M.peak(z_b - target), M.rebound_overshoot(z_b, target)
        if amplitude > args["atol"]:
            out["settling_time"] = M.settling_time(t, z_b, target, amplitude, ref["start"])
        else:
            out["overshoot"] = math.nan
    return out


runs = st.fixed_dictionaries({
    "kind": st.sampled_from(["bump", "step", "noise"]),
    "dt": st.sampled_from([1e-3, 5e-4, 2e-3]),
    "duration": st.sampled_from([1.0, 2.0, 4.0]),
    "seed": st.integers(0, 2 ** 16),
    "zeta": st.floats(0.05, 0.95),
    "f": st.floats(0.5, 3.0),
    "amp": st.sampled_from([0.05, -0.03, 1e-3]),
    "second": st.sampled_from([0.0, 0.02, 0.08, -0.1]),   # a later, larger peak moves the band
    "zeta2": st.floats(0.05, 0.95),
    "lost": st.sampled_from([0.5, 1.5]),
})


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(run=runs, cuts=st.lists(st.floats(0.0, 1.0), max_size=30), tiny=st.lists(st.integers(1, 3), max_size=5))
def test_any_chunking_gives_the_one_shot_metrics(run, cuts, tiny):
    args, samples = make_run(**run)
    n = samples[0].size
    idx = [int(c * (n - 1)) + 1 for c in cuts]
    idx += [min(n - 1, k) for k in np.cumsum(tiny)]        # chunks of one to three samples at the start
    got = stream(args, samples, sorted(set(i for i in idx if 0 < i < n))).result()
    assert_same_metrics(got, one_shot(args, samples))


@settings(max_examples=40, deadline=None)
@given(run=runs)
def test_one_shot_metrics_are_the_documented_definitions(run):
    args, samples = make_run(**run)
    got, want = one_shot(args, samples), definitions(args, samples)
    # wk_rms designs its filter for the mean step, the accumulator for the first one (rounding apart)
    assert got["body_acceleration_wk_rms"] == pytest.approx(want["body_acceleration_wk_rms"], rel=1e-10)
    got["body_acceleration_wk_rms"] = want["body_acceleration_wk_rms"]
    assert_same_metrics(got, want)


def test_one_sample_chunks_give_the_one_shot_metrics():
    # every candidate for the settling time waits for its next sample in the next chunk
    for kind in ("bump", "step"):
        args, samples = make_run(kind, 2e-3, 2.0, seed=8, zeta=0.4, f=2.5)
        n = samples[0].size
        want = one_shot(args, samples)
        assert 0 < want["settling_time"] < 1.5
        assert_same_metrics(stream(args, samples, np.arange(1, n)).result(), want)


def test_rebound_belongs_to_the_peak_found_last():
    # a swing of 3 cm with a 2.5 cm rebound, then an exact tie, then the peak of 5 cm with a 1 cm rebound
    e = np.array([0.0, 0.03, -0.025, 0.0, 0.05, -0.01, 0.0, 0.05, -0.004, 0.0])
    t = np.arange(e.size) * 1e-3
    zeros = np.zeros_like(t)
    args = dict(z_b_eq=0.0, d_eq=0.0, road=StubRoad(0.0, (0.0,)), z_r0=0.0, t0=0.0, static_load=STATIC)
    assert M.rebound_overshoot(e, 0.0) == pytest.approx(0.01 / 0.05)   # the first of two equal peaks
    samples = (t, e, zeros, zeros, zeros, zeros)
    want = one_shot(args, samples)
    assert want["overshoot"] == M.rebound_overshoot(e, 0.0)
    for cuts in ([3], [4], [5], [6], [3, 7], [2, 4, 6, 8], list(range(1, e.size))):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)   # ten samples: no Wk filter to speak of
            assert_same_metrics(stream(args, samples, cuts).result(), want)


def test_a_late_larger_peak_resets_the_settling_band():
    # first swing 1 cm, then 5 cm: the band is 2 % of 5 cm, so the first swing settles the record early
    args, samples = make_run("bump", 1e-3, 4.0, seed=9, amp=0.01, second=0.05, zeta=0.35, f=2.0)
    t, z_b = samples[0], samples[1]
    m = one_shot(args, samples)
    A = M.peak(z_b - args["z_b_eq"])
    assert A > 0.025 and M.peak(z_b[t < 2.0] - args["z_b_eq"]) < 0.01
    assert m["settling_time"] == M.settling_time(t, z_b, args["z_b_eq"], A, start=1.0)
    assert 1.0 < m["settling_time"] < 3.0                 # the later, larger swing is what settles
    assert_same_metrics(stream(args, samples, np.arange(100, t.size, 100)).result(), m)


def test_settling_record_stays_small_on_a_long_run():
    # a bump response, then 200 s settled, creeping back below the band (every sample of a
    # monotone creep is larger than all later ones): the candidates must not grow with the run
    dt, T = 1e-3, 200.0
    t = time_grid(T, dt)
    rng = np.random.default_rng(10)
    z_b = decaying(t, 1.0, 0.05, 0.3, 1.2) + 5e-4 * np.exp(-t / 100.0)
    zeros = np.zeros_like(t)
    args = dict(z_b_eq=0.0, d_eq=0.0, road=StubRoad(0.0, (1.0, 1.5)), z_r0=0.0, t0=0.0, static_load=STATIC)
    acc = M.MetricsAccumulator(**args)
    sizes = {}
    for k in range(0, t.size, 1000):
        s = slice(k, k + 1000)
        acc.add(t[s], z_b[s], zeros[s], rng.standard_normal(t[s].size), zeros[s], zeros[s])
        sizes[round(t[s][-1])] = len(acc._settle)        # private: the record's length
    assert max(sizes.values()) < 2000                     # a few swings' worth, not 200 000 samples
    assert sizes[50] == sizes[200]
    A = M.peak(z_b)
    assert acc.result()["settling_time"] == M.settling_time(t, z_b, 0.0, A, start=1.0)
    assert acc.n_samples == t.size
    # in one chunk too: the creep below the band is never stored, not even for a moment
    whole = M.MetricsAccumulator(**args)
    whole.add(t, z_b, zeros, zeros, zeros, zeros)
    assert whole._settle._rows.shape[0] < 4096
    assert whole.result()["settling_time"] == acc.result()["settling_time"]


def settling_record(acc):
    return acc._settle._rows[:len(acc._settle)]           # private: t_k, e_k, t_k+1, e_k+1


def test_settling_record_drops_what_a_larger_peak_puts_inside_the_band():
    args, samples = make_run("bump", 1e-3, 4.0, seed=14, amp=0.01, second=0.05, zeta=0.35, f=2.0)
    acc = M.MetricsAccumulator(**args)
    for piece in zip(*(np.split(x, np.arange(250, samples[0].size, 250)) for x in samples)):
        acc.add(*piece)
        rec = settling_record(acc)
        peak_so_far = M.peak(samples[1][:acc.n_samples] - args["z_b_eq"])
        assert np.all(rec[:, 1] > M.SETTLING_BAND * peak_so_far)      # none can be outside the final band
        assert np.all(np.diff(rec[:, 1]) < 0)                         # suffix maxima: strictly decreasing


def test_run_ending_before_the_disturbance_has_no_settling_time():
    t = time_grid(0.5, 1e-3)
    zeros = np.zeros_like(t)
    acc = M.MetricsAccumulator(0.0, 0.0, StubRoad(0.05, (2.0,)), 0.0, 0.0, STATIC)
    acc.add(t, zeros, zeros, zeros, zeros, zeros)
    m = acc.result()
    assert math.isnan(m["settling_time"])                 # not yet disturbed (settling_time() would raise)
    assert m["overshoot"] == 0.0 and m["steady_state_error"] == -0.05


def test_compensated_sum_of_many_partial_integrals():
    # a million chunks add a million partial integrals: their rounding must not pile up
    acc = M._Sum()
    acc.add(1.0)
    for _ in range(100_000):
        acc.add(1e-17)
    assert acc.value == pytest.approx(1.0 + 1e-12, rel=1e-15)
    assert 1.0 + sum([1e-17] * 10) == 1.0                # what plain float addition gives


# -- the Wk warning ---------------------------------------------------------------------

def caught_runtime_warnings(fn):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        value = fn()
    return value, [w for w in caught if issubclass(w.category, RuntimeWarning)]


def test_wk_warning_on_a_non_uniform_grid_comes_once_and_names_the_run():
    t = np.r_[np.arange(0.0, 1.0, 1e-3), np.arange(1.0, 2.0 + 1e-9, 2e-3)]
    x = np.sin(3 * t)
    acc = M.MetricsAccumulator(0.0, 0.0, StubRoad(math.nan), 0.0, 0.0, STATIC, label="passive")
    for k in range(0, t.size, 300):
        acc.add(t[k:k + 300], x[k:k + 300], x[k:k + 300], x[k:k + 300], x[k:k + 300], x[k:k + 300])
    (m1, w1), (m2, w2) = caught_runtime_warnings(acc.result), caught_runtime_warnings(acc.result)
    assert len(w1) == 1 and not w2
    msg = str(w1[0].message)
    assert "body_acceleration_wk_rms" in msg and "uniformly" in msg and "passive" in msg
    assert w1[0].filename == __file__                     # points at the caller
    assert math.isnan(m1["body_acceleration_wk_rms"]) and math.isnan(m2["body_acceleration_wk_rms"])
    assert math.isfinite(m1["body_acceleration_rms"])


def test_wk_warning_for_a_coarse_grid():
    t = time_grid(2.0, 5e-3)
    x = np.sin(3 * t)
    acc = M.MetricsAccumulator(0.0, 0.0, StubRoad(math.nan), 0.0, 0.0, STATIC, label="run 7")
    acc.add(t[:1], *(x[:1] for _ in range(5)))            # the step is not known from one sample
    acc.add(t[1:], *(x[1:] for _ in range(5)))
    m, w = caught_runtime_warnings(acc.result)
    assert len(w) == 1 and "dt < 5 ms" in str(w[0].message) and "run 7" in str(w[0].message)
    assert math.isnan(m["body_acceleration_wk_rms"]) and m["body_acceleration_rms"] > 0


def test_metrics_warning_names_the_label_and_the_caller():
    t = np.r_[np.arange(0.0, 1.0, 1e-3), np.arange(1.0, 2.0 + 1e-9, 2e-3)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # the simulator's own metrics warn too
        res = ms.simulate(ms.quarter_car(), ms.load_damper("passive"), ms.bump(), t=t)
    m, w = caught_runtime_warnings(lambda: M.metrics(res, label="passive on a bump"))
    assert len(w) == 1 and "passive on a bump" in str(w[0].message) and w[0].filename == __file__
    assert math.isnan(m["body_acceleration_wk_rms"])


# -- input checks ---------------------------------------------------------------------

def test_accumulator_rejects_bad_chunks_and_stays_unchanged():
    args, samples = make_run("bump", 1e-3, 1.0, seed=12)
    t = samples[0]
    acc = M.MetricsAccumulator(**args)
    with pytest.raises(ValueError, match="start at t0"):
        acc.add(*(x[5:10] for x in samples))
    acc.add(*(x[:100] for x in samples))
    before = acc.result()
    with pytest.raises(ValueError, match="one sample per time"):
        acc.add(t[100:110], *(x[100:109] for x in samples[1:]))
    with pytest.raises(ValueError, match="increasing"):
        acc.add(*(x[99:120] for x in samples))             # repeats the last sample
    with pytest.raises(ValueError, match="increasing"):
        acc.add(t[[100, 102, 101]], *(x[[100, 102, 101]] for x in samples[1:]))
    with pytest.raises(ValueError, match="non-empty"):
        acc.add(*(x[100:100] for x in samples))
    assert acc.n_samples == 100
    assert_same_metrics(acc.result(), before)
    acc.add(*(x[100:] for x in samples))
    assert_same_metrics(acc.result(), one_shot(args, samples))


def test_accumulator_needs_two_samples_and_sane_arguments():
    acc = M.MetricsAccumulator(0.0, 0.0, StubRoad(0.0), 0.0, 0.0, STATIC)
    with pytest.raises(ValueError, match="two samples"):
        acc.result()
    acc.add(*(np.zeros(1) for _ in range(6)))
    with pytest.raises(ValueError, match="two samples"):
        acc.result()
    with pytest.raises(ValueError, match="static_load"):
        M.MetricsAccumulator(0.0, 0.0, StubRoad(0.0), 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="atol"):
        M.MetricsAccumulator(0.0, 0.0, StubRoad(0.0), 0.0, 0.0, STATIC, atol=-1.0)
    with pytest.raises(ValueError, match="t0"):
        M.MetricsAccumulator(0.0, 0.0, StubRoad(0.0), 0.0, math.nan, STATIC)


# -- tyre contact loss ------------------------------------------------------------------

def contact_loss(t, tyre, cuts=()):
    t = np.asarray(t, dtype=float)
    tyre = np.asarray(tyre, dtype=float)
    zeros = np.zeros_like(t)
    acc = M.MetricsAccumulator(0.0, 0.0, StubRoad(math.nan), 0.0, float(t[0]), STATIC)
    for piece in zip(*(np.split(x, list(cuts)) for x in (t, zeros, zeros, zeros, zeros, tyre))):
        acc.add(*piece)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # coarse grids: no Wk
        return acc.result()["tyre_contact_loss"]


def test_contact_loss_is_a_time_share():
    W = STATIC
    # lift-off at the samples t = 2 and 3: each stands for half of each interval next to it
    assert contact_loss([0, 1, 2, 3, 4], [0, 0, -2 * W, -2 * W, 0]) == 0.5
    assert contact_loss([0, 1, 2, 3, 4], [0, 0, -2 * W, -2 * W, 0], cuts=[2]) == 0.5
    assert contact_loss([0, 1, 2, 3, 4], [0, 0, -2 * W, 0, 0], cuts=[1, 3]) == 0.25
    # samples crowded in the lift-off do not weigh more than their time (a sample count would give 5/8)
    assert contact_loss([0, 1, 2, 2.25, 2.5, 2.75, 3, 4], [0, 0, -2 * W, -2 * W, -3 * W, -2 * W, -2 * W, 0]) == 0.5
    assert contact_loss([0, 1, 2], [-W, -W, -W]) == 0.0          # exactly the static load: still in contact
    assert contact_loss([0, 1, 2], [0.9 * -W, 5 * W, 0]) == 0.0


def test_contact_loss_of_a_sine():
    # a dynamic load of twice the static one: below -W while sin < -1/2, a third of each period
    t = time_grid(5.0, 1e-3)
    tyre = 2 * STATIC * np.sin(2 * np.pi * 2.0 * t)
    assert contact_loss(t, tyre) == pytest.approx(1 / 3, abs=2e-3)
    assert contact_loss(t, tyre, cuts=[1, 777, 2500]) == pytest.approx(contact_loss(t, tyre), rel=1e-12)


def test_no_contact_loss_on_the_thesis_bump():
    res = ms.simulate(ms.quarter_car(), ms.load_damper("passive"), ms.bump(), duration=3.0)
    static = (res.parameters["m_b"] + res.parameters["m_w"]) * GRAVITY
    assert res["tyre_force"].min() > -static                # the reason: the tyre stays loaded
    assert M.metrics(res)["tyre_contact_loss"] == 0.0
    assert res.metrics["tyre_contact_loss"] == 0.0


def test_contact_loss_of_a_short_sharp_bump():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # the simulator warns about the lift-off
        res = ms.simulate(ms.quarter_car(), ms.load_damper("passive"), ms.bump(0.1, 0.1), duration=2.0)
    static = (res.parameters["m_b"] + res.parameters["m_w"]) * GRAVITY
    lost = np.trapezoid((res["tyre_force"] < -static).astype(float), res.t) / (res.t[-1] - res.t[0])
    m = M.metrics(res)
    assert 0.005 < m["tyre_contact_loss"] == pytest.approx(lost, rel=1e-12)


# -- real runs --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def passive_bump():
    return ms.simulate(ms.quarter_car(), ms.load_damper("passive"), ms.bump(), duration=4.0)


def test_real_run_in_chunks_gives_metrics_of_the_whole(passive_bump):
    res = passive_bump
    whole = M.metrics(res)
    args = dict(z_b_eq=res.equilibrium["states"]["z_b"], d_eq=res.equilibrium["signals"]["suspension_deflection"],
                road=ms.bump(), z_r0=float(res["road_displacement"][0]), t0=float(res.t[0]),
                static_load=(res.parameters["m_b"] + res.parameters["m_w"]) * GRAVITY, atol=res.stats["atol"])
    samples = [res.t] + [res[k] for k in ("z_b", "v_b", "body_acceleration", "suspension_deflection", "tyre_force")]
    rng = np.random.default_rng(13)
    for _ in range(3):
        cuts = np.unique(rng.integers(1, res.t.size, rng.integers(1, 200)))
        assert_same_metrics(stream(args, samples, cuts).result(), whole)
    assert_same_metrics(res.metrics, whole)                # what the simulator accumulated as it ran
    assert 0 < whole["settling_time"] < 4.0 and 0 < whole["overshoot"] < 1


class FakeResult:
    """Just what metrics() reads from a SimulationResult."""

    def __init__(self, res, road=None, model_road=None):
        self.t, self._res = res.t, res
        self.equilibrium, self.stats, self.parameters = res.equilibrium, res.stats, res.parameters
        self.model = type("Model", (), {"road": model_road, "car": res.model.car, "damper": res.model.damper})()
        if road is not None:
            self.road = road

    def __getitem__(self, name):
        return self._res[name]


def test_metrics_read_the_results_road_before_the_models(passive_bump):
    res = passive_bump
    want = M.metrics(res)
    assert_same_metrics(M.metrics(FakeResult(res, road=ms.bump(), model_road=ms.random_road())), want)
    assert_same_metrics(M.metrics(FakeResult(res, model_road=ms.bump())), want)     # no result.road
    other = M.metrics(FakeResult(res, road=ms.random_road(), model_road=ms.bump()))
    assert math.isnan(other["settling_time"])             # the result's road it was: one that never settles
