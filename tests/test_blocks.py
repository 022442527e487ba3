"""The fixed step's shared machinery: its stage times, its convergence test
and the compiled blocks the fit and the closed loop both build through
:mod:`mrsuspension.simulation.blocks`."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.simulation.blocks import CompiledBlocks, compiled_blocks, dense_outputs
from mrsuspension.simulation.stepper import NEWTON_TOLERANCE, SDIRK_GAMMA, converged, stage_times


@pytest.mark.parametrize("substeps", [1, 2, 3, 5, 7, 12])
def test_the_fits_stage_fractions_are_the_bits_it_computed_itself(substeps):
    """In units of a step and divided by the substeps, the stage times are
    the fit's own ``(j + gamma) / ns, (j + 1) / ns`` to the last bit (the
    order of operations is kept: a changed one moves the fitted values)."""
    _, stages = stage_times(0.0, 1.0, substeps)
    own = np.array([(j + off) / substeps for j in range(substeps) for off in (SDIRK_GAMMA, 1.0)])
    assert stages.shape == (substeps, 2)
    np.testing.assert_array_equal(stages.ravel() / substeps, own)


@pytest.mark.parametrize("t0, h, n", [(0.0, 1e-3, 4), (1.2345, 1e-3 / 7, 50), (0.0, 1e-3 / 3, 30)])
def test_the_closed_loops_stage_times_are_the_bits_it_computed_itself(t0, h, n):
    """Bounds and stages as the closed loop computed them before it asked
    for them: ``t0 + h i`` and ``(t0 + h j) + gamma h`` (on the last two
    settings ``t0 + (j + gamma) h`` differs in the last bit somewhere)."""
    bounds, stages = stage_times(t0, h, n)
    tt = t0 + h * np.arange(n + 1)
    np.testing.assert_array_equal(bounds, tt)
    np.testing.assert_array_equal(stages[:, 0], tt[:-1] + SDIRK_GAMMA * h)
    np.testing.assert_array_equal(stages[:, 1], tt[1:])
    assert stage_times(t0, h, 1)[1][0, 0] == t0 + SDIRK_GAMMA * h  # a sum of sines' grid start


def test_a_step_converged_only_within_the_tolerance_with_finite_states():
    """At the tolerance a step stands, above it, at NaN, or with a state
    that is not finite it does not (one verdict per column)."""
    residual = np.array([0.0, NEWTON_TOLERANCE, 2 * NEWTON_TOLERANCE, np.nan, 1e-12])
    states = np.ones((2, 5))
    states[1, 4] = np.inf
    assert converged(residual).tolist() == [True, True, False, False, True]
    assert converged(residual, states).tolist() == [True, True, False, False, False]
    assert bool(converged(1e-13)) and not bool(converged(float("nan")))


def _interval():
    x, u = ca.MX.sym("x", 2), ca.MX.sym("u")
    return ca.Function("toy_interval", [x, u], [0.5 * x + u, ca.vertcat(ca.sum1(x), x[0] * u)])


def test_blocks_of_one_key_are_built_once_and_equal_their_mapaccum():
    """One key gives the same blocks, built once; each size equals CasADi's
    mapaccum of the interval, and a size not compiled ahead is one too."""
    made = []

    def one():
        made.append(1)
        return _interval()
    cache = {}
    a = compiled_blocks(("toy", 1), one, (8, 1), ("toy_block_8", "toy_block_1"), cache=cache)
    b = compiled_blocks(("toy", 1), one, (8, 1), ("toy_block_8", "toy_block_1"), cache=cache)
    assert a is b and len(made) == 1 and isinstance(a, CompiledBlocks)
    assert compiled_blocks(("toy", 2), one, (8, 1), ("toy_block_8", "toy_block_1"), cache=cache) is not a
    u = np.linspace(-1.0, 1.0, 8).reshape(1, -1)
    for m, F in ((8, a[8]), (3, a[3])):
        got = [np.asarray(r) for r in F([1.0, -2.0], u[:, :m])]
        want = [np.asarray(r) for r in _interval().mapaccum("ref", m)([1.0, -2.0], u[:, :m])]
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, rtol=1e-15, atol=0)  # compiled C may contract a*b + c
    for g, w in zip(a[1]([1.0, -2.0], 0.5), _interval()([1.0, -2.0], 0.5)):  # a block of 1: the interval
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-15, atol=0)


def test_a_key_of_none_is_built_anew_and_not_kept():
    cache = {}
    a = compiled_blocks(None, _interval, (4,), ("toy_block_4",), whole=False, compiled=False, cache=cache)
    b = compiled_blocks(None, _interval, (4,), ("toy_block_4",), whole=False, compiled=False, cache=cache)
    assert a is not b and not cache and not a.native


def test_dense_outputs_fill_the_structural_zeros():
    x = ca.MX.sym("x", 2)
    F = ca.Function("sparse_out", [x], [ca.vertcat(x[0], ca.MX(1, 1))])
    assert not F.sparsity_out(0).is_dense()
    D = dense_outputs(F)
    assert D.sparsity_out(0).is_dense()
    np.testing.assert_array_equal(np.asarray(D([3.0, 4.0])), [[3.0], [0.0]])
    x2 = ca.MX.sym("x", 2)
    G = ca.Function("dense_out", [x2], [2 * x2])
    assert dense_outputs(G) is G


def test_the_fit_and_the_closed_loop_keep_their_blocks_in_the_one_cache():
    """The fit's 256-interval blocks and the closed loop's library of block
    sizes are entries of the simulation layer's one cache."""
    from mrsuspension.control import feedback
    from mrsuspension.control.laws import controller
    from mrsuspension.identify import problem
    from mrsuspension.identify.data import sine_tests
    from mrsuspension.model.vehicle import QuarterCarModel
    from mrsuspension.simulation import blocks
    damper = ms.load_damper("spencer1997")
    sim = problem.StrokeSimulation(damper, sine_tests()[0], 2.5e-4)
    F = sim.blocks.block(None)
    assert any(isinstance(v, CompiledBlocks) and v.sizes == (256,) and v[256] is F for v in blocks.CACHE.values())
    assert any(v is sim.blocks for v in blocks.CACHE.values())
    loop = feedback.FixedLoop(QuarterCarModel(ms.load_vehicle("thesis"), damper), ms.iso8608("C", 20.0, seed=1),
                              controller("modified-skyhook", "sfm"), 1e-3, 1)
    G = loop._block(feedback.BLOCK_SIZES[0])
    assert any(isinstance(v, CompiledBlocks) and v[feedback.BLOCK_SIZES[0]] is G for v in blocks.CACHE.values())
