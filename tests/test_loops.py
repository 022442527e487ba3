import math

import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.simulation.hysteresis import damper_dae, loop, loops


def test_passive_loop_is_the_dashpot_law():
    d = ms.load_damper("passive")
    a, f = 0.015, 2.5
    lp = loop(d, a, f, 0.0, points_per_cycle=200)
    w = 2 * math.pi * f
    np.testing.assert_allclose(lp.x, a * np.sin(w * lp.t), atol=1e-15)
    np.testing.assert_allclose(lp.v, a * w * np.cos(w * lp.t), atol=1e-13)
    np.testing.assert_allclose(lp.force, 1500.0 * lp.v, rtol=1e-12)
    # energy per cycle of a dashpot: pi c a^2 w (trapezoid on 200 points: exact for a sinusoid squared)
    assert lp.energy() == pytest.approx(math.pi * 1500.0 * a * a * w, rel=1e-9)


def test_loop_is_the_last_closed_cycle():
    d = ms.load_damper("spencer1997")
    lp = loop(d, 0.015, 2.5, 1.0, cycles=3, points_per_cycle=100)
    assert lp.t.size == 101
    assert lp.t[0] == pytest.approx(2 / 2.5) and lp.t[-1] == pytest.approx(3 / 2.5)
    assert lp.x[0] == pytest.approx(lp.x[-1], abs=1e-12)
    # settled: the last cycle repeats the one before it
    longer = loop(d, 0.015, 2.5, 1.0, cycles=4, points_per_cycle=100)
    assert np.max(np.abs(longer.force - lp.force)) < 1e-3 * (lp.force_max - lp.force_min)
    assert set(lp.states) == {"z", "y", "u_filtered"}
    assert lp.unit == "V"


def test_loops_and_dict():
    d = ms.load_damper("spencer1997")
    out = loops(d, 0.01, 1.0, [0.0, 2.0], cycles=2, points_per_cycle=50)
    assert [lp.command for lp in out] == [0.0, 2.0]
    dd = out[1].to_dict()
    assert len(dd["t"]) == 51 and dd["force"] == out[1].force.tolist() and dd["command"] == 2.0


def test_damper_dae_names():
    dae = damper_dae(ms.load_damper("spencer1997"), lambda t: (0 * t, 0 * t))
    assert dae.state_names == ["z", "y", "u_filtered"]
    assert dae.algebraic_names == ["force", "x", "v"]
    assert dae.units()["u_filtered"] == "V"


@pytest.mark.parametrize("kwargs, message", [
    ({"amplitude": 0.0}, "amplitude must be a positive number"),
    ({"frequency": -1.0}, "frequency must be a positive number"),
    ({"cycles": 1}, "cycles must be an integer >= 2"),
    ({"points_per_cycle": 4}, "points_per_cycle must be an integer >= 8"),
    ({"command": math.nan}, "command must be a finite number"),
])
def test_bad_input(kwargs, message):
    args = dict(amplitude=0.01, frequency=1.0, command=0.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        loop(ms.load_damper("spencer1997"), **args)
    with pytest.raises(ValueError, match="at least one command"):
        loops(ms.load_damper("spencer1997"), commands=[])


def test_a_stroke_far_faster_than_any_damper_test_is_refused_before_work():
    """521 m at 530 Hz (1.7e6 m/s peak) once ran for minutes in IDAS: it is
    refused at once, naming the velocity; 100 m/s is still run."""
    import time

    from mrsuspension.simulation.hysteresis import MAX_STROKE_VELOCITY, loop
    t = time.perf_counter()
    with pytest.raises(ValueError, match="peak stroke velocity"):
        loop("spencer1997", amplitude=521.0, frequency=530.0)
    assert time.perf_counter() - t < 1.0
    ok = loop("spencer1997", amplitude=0.01, frequency=0.99 * MAX_STROKE_VELOCITY / (2 * math.pi * 0.01), cycles=2)
    assert np.isfinite(ok.force_max)


def test_a_loop_reports_tabulates_and_plots_itself():
    import matplotlib
    matplotlib.use("Agg")
    lp = ms.loop("spencer1997", amplitude=0.01, frequency=1.0, command=1.0, cycles=2)
    df = lp.to_dataframe()
    assert list(df.columns[:3]) == ["x", "v", "force"] and df.attrs["units"]["force"] == "N"
    np.testing.assert_array_equal(df["force"].to_numpy(), lp.force)
    assert f"{lp.force_max:.1f} N" in lp.report() and "J dissipated per cycle" in lp.report()
    assert len(lp.plot().axes) == 2
