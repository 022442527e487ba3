"""Tests of the closed loop's speed work, each against the slower way it
replaces: a sum of sines sampled by one inverse FFT, the stage's unrolled
Newton steps with a pattern LU, several functions compiled into one library
(built only when the library is), and the loop's blocks called through
buffers."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.simulation import native as nat
from mrsuspension.simulation.blocks import buffered_call
from mrsuspension.simulation.stepper import NEWTON_TOLERANCE, fixed_step
from mrsuspension.roads import SumOfSines

from test_fixed_step import BW_A, BW_B, BW_ZMAX, _arctan_decay, _bouc_wen


def _direct(road, t):
    """The sum evaluated wave by wave at every time (the road's own __call__)."""
    z, v = np.empty(t.size), np.empty(t.size)
    for i in range(0, t.size, 1000):
        z[i:i + 1000], v[i:i + 1000] = road(t[i:i + 1000])
    return z, v


@pytest.mark.parametrize("t0, step", [(0.0, 1e-3), (0.3, 5e-4), (2.0 + 0.29e-3, 1e-3)])
def test_an_iso_road_sampled_by_one_inverse_fft_equals_the_sum_of_its_waves(t0, step):
    """ISO C at 20 m/s: its 564 frequencies are a uniform grid whose step
    over a sample is 1/10000 of a cycle at 1 ms (1/20000 at 0.5 ms), so
    sample_uniform takes the FFT; its values equal the direct sum to 1e-12
    of the profile's range (rounding: measured 2e-15 m on z, 6e-13 m/s on
    z'), as closely as the block-phasor sample does."""
    road = ms.iso8608("C", 20.0, seed=3)
    assert road._fft_plan(step) is not None
    n = 12001
    z, v = road.sample_uniform(t0, step, n)
    ze, ve = _direct(road, t0 + step * np.arange(n))
    zs, vs = road.sample(t0, step, n)
    for got, exact, other in ((z, ze, zs), (v, ve, vs)):
        scale = np.ptp(exact)
        assert np.max(np.abs(got - exact)) < 1e-12 * scale
        assert np.max(np.abs(got - exact)) < 10 * max(np.max(np.abs(other - exact)), 1e-16 * scale)


def test_more_waves_than_fft_bins_fold_into_their_bins():
    """Frequencies w_i = 2 pi (0.5 + 0.25 i) Hz sampled every 0.1 s: a step of
    1/40 cycle per wave index, so the DFT has 40 bins and the 100 waves
    share them (wave i and i + 40 alias exactly on this grid); still the
    direct sum, to rounding."""
    rng = np.random.default_rng(4)
    w = 2 * np.pi * (0.5 + 0.25 * np.arange(100))
    road = SumOfSines(rng.uniform(0, 1e-3, 100), w, rng.uniform(0, 2 * np.pi, 100))
    q, N, _ = road._fft_plan(0.1)
    assert N == 40 and q == 1
    z, v = road.sample_uniform(1.7, 0.1, 500)
    ze, ve = _direct(road, 1.7 + 0.1 * np.arange(500))
    assert np.max(np.abs(z - ze)) < 1e-13 and np.max(np.abs(v - ve)) < 1e-11


def test_frequencies_off_a_grid_fall_back_to_the_block_sampler():
    """Random frequencies, or a grid whose step over a sample needs more than
    FFT_MAX bins (ISO at 13.9 m/s: 139/2000000 cycle): no plan, and
    sample_uniform returns exactly what sample does."""
    random = ms.random_road(seed=2)
    iso = ms.iso8608("C", 13.9, seed=1)
    rng = np.random.default_rng(0)
    scattered = SumOfSines([1e-3, 2e-3, 3e-3], rng.uniform(1, 50, 3), [0.0, 1.0, 2.0])
    for road in (iso, scattered) + ((random,) if isinstance(random, SumOfSines) else ()):
        if road is iso:
            assert road._fft_plan(1e-3) is None
        if road._fft_plan(1e-3) is None:
            for a, b in zip(road.sample_uniform(0.25, 1e-3, 3000), road.sample(0.25, 1e-3, 3000)):
                np.testing.assert_array_equal(a, b)


def test_unrolled_lu_newton_stages_land_on_fast_newtons_root():
    """The stiff Bouc-Wen step of test_fixed_step (90 to 9000 stiffness per
    step) from every start: with 1, 2 and 4 unrolled LU Newton steps (fast
    Newton after them where they are not enough) the same end state as
    fast_newton alone to 1e-12 of the bound, the residual below
    NEWTON_TOLERANCE."""
    p = [BW_A, BW_B]
    ref = fixed_step(_bouc_wen(), 1e-3, 1)
    for k in (1, 2, 4):
        step = fixed_step(_bouc_wen(), 1e-3, 1, newton_steps=k)
        for v in (1.0, -1.0, 3.0, -10.0, 100.0):
            for s0 in (-1.0, -0.5, 0.0, 0.5, 1.0):
                z, r = step(s0 * BW_ZMAX, p, 0.0, np.array([[v, v]]))
                z0, _ = ref(s0 * BW_ZMAX, p, 0.0, np.array([[v, v]]))
                assert float(r) < NEWTON_TOLERANCE, (k, v, s0, float(r))
                assert abs(float(z) - float(z0)) < 1e-12 * BW_ZMAX, (k, v, s0)


def test_unrolled_newton_still_flags_a_stage_it_cannot_solve():
    """x' = -k atan(x) at k = 1e6 from x = 10, where Newton diverges: the
    unrolled steps do not converge, fast_newton after them does not either,
    and the residual says so (the closed loop then hands the period to the
    adaptive kernel); at k = 1 it converges."""
    step = fixed_step(_arctan_decay(), 1e-3, 1, newton_steps=2)
    _, good = step(10.0, 1.0, 0.0, ca.DM(0, 2))
    _, bad = step(10.0, 1e6, 0.0, ca.DM(0, 2))
    assert float(good) < NEWTON_TOLERANCE
    assert not float(bad) <= NEWTON_TOLERANCE


def test_newton_steps_must_be_a_whole_number_from_one():
    with pytest.raises(ValueError, match="newton_steps"):
        fixed_step(_bouc_wen(), 1e-3, 1, newton_steps=0)


@pytest.fixture
def counted(monkeypatch, tmp_path):
    """A private empty cache and a count of compiles."""
    monkeypatch.setenv("MRSUSPENSION_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(nat, "_loaded", {})
    monkeypatch.setattr(nat, "_failed_once", False)
    monkeypatch.setattr(nat, "_failed", set())
    if not nat.native_available():
        pytest.skip("no C compiler (or MRSUSPENSION_NATIVE=0)")
    calls = []
    real = nat._build
    monkeypatch.setattr(nat, "_build", lambda *a: (calls.append(1), real(*a)))
    return lambda: len(calls)


def _pair():
    x = ca.SX.sym("x", 2)
    f = ca.Function("f_one", [x], [ca.sin(x) * 3])
    return [f, ca.Function("f_twice", [x], [f(f(x))])]


def test_several_functions_compile_into_one_library_and_load_without_building(counted):
    """native_many: both functions from one compile, with the numbers of the
    originals; given as a callable with names and an identity, a second
    process's load (the memo cleared) finds the library without calling the
    callable or compiling."""
    built = []

    def build():
        built.append(1)
        return _pair()
    got = nat.native_many(build, names=["f_one", "f_twice"], identity="pair v1")
    assert counted() == 1 and len(built) == 1
    assert all(g.class_name() == "External" for g in got)
    for g, f in zip(got, _pair()):
        np.testing.assert_allclose(np.ravel(g([0.3, -1.2]).full()), np.ravel(f([0.3, -1.2]).full()), rtol=1e-14)
    nat._loaded.clear()
    again = nat.native_many(build, names=["f_one", "f_twice"], identity="pair v1")
    assert counted() == 1 and len(built) == 1 and all(g.class_name() == "External" for g in again)
    with pytest.raises(ValueError, match="names"):
        nat.native_many(build)


def test_the_closed_loop_through_buffers_equals_its_plain_calls():
    """A short run's compiled blocks, called through Function.buffer() into
    numpy arrays, give the bits the plain call gives (one block of 128
    periods of the run's own inputs, the parameters given as one column)."""
    from mrsuspension.control import feedback as cl
    from mrsuspension.control.laws import controller
    from mrsuspension.model.vehicle import QuarterCarModel
    car, damper = ms.load_vehicle("thesis"), ms.load_damper("spencer1997")
    road = ms.iso8608("C", 20.0, seed=1)
    c = controller("modified-skyhook", "sfm")
    loop = cl.FixedLoop(QuarterCarModel(car, damper), road, c, 1e-3, 1, 0.0, 2.25, 0)
    model = QuarterCarModel(car, damper)
    p = np.asarray(model.dae.parameter_vector(None), float)
    x0 = np.r_[model.equilibrium(0.0, 0.0, None)["x"], np.zeros(3)]
    loop.set_rest(loop.rest_values(0.0, x0, p, 0.0, 0))
    theta = np.array([q.value for q in c.parameters])
    s = loop.init_state(0.0, x0, p, 0.0, theta, 0)
    F = loop._block(128)
    args = (np.r_[x0, s, 0.0], 1e-3 * np.arange(128), p, theta, np.zeros((len(c.needs), 128)),
            loop.nodes(0.0, 128, 0), loop.rest_input, np.zeros((0, 128)))
    plain = [np.asarray(r) for r in F(args[0], args[1].reshape(1, -1), *args[2:])]
    for a, b in zip(buffered_call(F, args), plain):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="input 5"):
        buffered_call(F, args[:5] + (np.zeros((6, 127)),) + args[6:])
