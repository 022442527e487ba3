"""Tests of mrsuspension.identify.validation: group-held-out model comparison."""

from __future__ import annotations

import math

import pytest

import mrsuspension as ms
from mrsuspension.identify.synthetic import synthetic
from mrsuspension.identify.validation import Candidate, held_out

SHAPE = ["A", "n", "eta", "x0", "f0", "gamma", "beta", "k0", "c1a", "c1b", "k1"]


@pytest.fixture(scope="module")
def groups():
    """Spencer's damper at two strokes and frequencies, 0 and 2 V each."""
    d = ms.load_damper("spencer1997")
    return {"small": [synthetic(d, amplitude=0.004, frequency=3.0, command=c, cycles=2, noise=5.0, seed=k,
                                name=f"small-{c:g}V")
                      for k, c in enumerate((0.0, 2.0))],
            "large": [synthetic(d, amplitude=0.012, frequency=1.0, command=c, cycles=2, noise=5.0,
                                seed=5 + k, name=f"large-{c:g}V")
                      for k, c in enumerate((0.0, 2.0))]}


@pytest.fixture(scope="module")
def validation(groups):
    true = ms.load_damper("spencer1997").parameters.valuesdict()
    start = {k: v * (1.25 if k in ("c0a", "alpha_a", "alpha_b") else 1.0) for k, v in true.items()}
    return held_out({"modified-bouc-wen": Candidate("modified-bouc-wen", start=start, fix=SHAPE),
                     "bingham": Candidate("bingham", start="thesis-bingham")},
                    groups, max_iter=60)


def test_the_model_that_made_the_data_predicts_the_held_out_group_best(validation, groups):
    """Fitted to either group, the modified Bouc-Wen model predicts the other
    at the noise floor (5 N of noise on about a kN: well under 2 %), and
    Bingham's, which has no pre-yield hysteresis, does worse on held-out tests."""
    s = validation.scores()
    assert s["modified-bouc-wen"]["held_out"] < 2.0 and s["modified-bouc-wen"]["converged"]
    assert s["bingham"]["held_out"] > 3 * s["modified-bouc-wen"]["held_out"]
    assert validation.best() == "modified-bouc-wen"
    assert len(validation.fits) == 4
    for f in validation.fits:
        other = "large" if f["train"] == "small" else "small"
        assert set(f["held_out"]) == {d.name for d in groups[other]}
        assert all(math.isfinite(v) for v in f["nrmse"].values())


def test_the_table_marks_fitted_tests_and_ranks_by_held_out_error(validation):
    text = validation.table()
    lines = text.splitlines()
    assert "held-out median" in lines[0]
    assert sum("(" in ln for ln in lines[1:5]) == 4  # each fit row brackets its own tests
    ranking = [ln.split()[0] for ln in lines[lines.index("") + 2:]]
    assert ranking == ["modified-bouc-wen", "bingham"]
    d = validation.to_dict()
    assert set(d) == {"groups", "fits", "scores"}
    assert validation.report() == text
    df = validation.to_dataframe()
    held = df[df.held_out].groupby("model")["nrmse"].median()
    for label, s in validation.scores().items():
        assert held[label] == pytest.approx(s["held_out"])


def test_the_figure_has_a_panel_per_group_and_a_bar_per_fit_and_test(validation):
    import numpy as np
    fig = validation.plot()
    axes = fig.get_axes()
    assert len(axes) == len(validation.groups)
    tests = [t for names in validation.groups.values() for t in names]
    for ax, train in zip(axes, validation.groups):
        bars = ax.patches
        rows = [f for f in validation.fits if f["train"] == train]
        assert len(bars) == len(rows) * len(tests)
        heights = sorted(b.get_height() for b in bars)
        assert np.allclose(heights, sorted(f["nrmse"][t] for f in rows for t in tests))
        # the held-out bars solid, the fitted ones hatched
        held = sum(t in f["held_out"] for f in rows for t in tests)
        assert sum(not b.get_hatch() for b in bars) == held


def test_each_fit_and_its_held_out_prediction_come_back_to_write_a_preset(validation, groups, tmp_path):
    r, held = validation.result("modified-bouc-wen", "small")
    assert r.success and [d.name for d in r.datasets] == [d.name for d in groups["small"]]
    assert held.nrmse == {k: v for k, v in validation.fits[0]["nrmse"].items() if k.startswith("large")}
    path = r.to_preset(tmp_path / "p.toml", held_out=held)
    assert "held_out_median_percent" in path.read_text()
    with pytest.raises(KeyError):
        validation.result("modified-bouc-wen", "medium")


def test_a_later_stage_starts_from_the_first_stages_result(groups):
    """Stage one holds alpha_b too; stage two frees it from stage one's
    values: the two-stage fit ends where the one-stage fit does."""
    true = ms.load_damper("spencer1997").parameters.valuesdict()
    start = {k: v * (1.25 if k in ("c0a", "alpha_a", "alpha_b") else 1.0) for k, v in true.items()}
    one = held_out({"m": Candidate("modified-bouc-wen", start=start, fix=SHAPE)}, groups, max_iter=60)
    two = held_out({"m": Candidate("modified-bouc-wen", start=start, fix=SHAPE + ["alpha_b"], then=(SHAPE,))},
                   groups, max_iter=60)
    for a, b in zip(one.fits, two.fits):
        assert b["iterations"] > 0 and b["success"]
        for k in ("c0a", "alpha_a", "alpha_b"):
            assert b["values"][k] == pytest.approx(a["values"][k], rel=1e-3)


def test_what_a_candidate_frees_stays_free_in_its_later_stages(groups):
    """free= applies to every stage that does not fix the name: c0b freed
    past a first stage that holds it stays free in the second, where
    before only the first stage saw free= and the model's default hold
    came back (here: the shape held, c0b fixed by stage one, freed by
    stage two's fix list leaving it out)."""
    true = ms.load_damper("spencer1997").parameters.valuesdict()
    shape = [k for k in SHAPE if k != "eta"]  # eta: held by the model on constant commands
    v = held_out({"m": Candidate("modified-bouc-wen", start=true, fix=shape + ["c0b"], free=["eta"],
                                 then=(shape,))}, groups, max_iter=3)
    r, _ = v.result("m", "small")
    assert "eta" in r.free and "c0b" in r.free and "eta" not in r.held


def test_fits_on_local_processes_equal_the_serial_ones(groups, validation):
    true = ms.load_damper("spencer1997").parameters.valuesdict()
    start = {k: v * (1.25 if k in ("c0a", "alpha_a", "alpha_b") else 1.0) for k, v in true.items()}
    spread = held_out({"modified-bouc-wen": Candidate("modified-bouc-wen", start=start, fix=SHAPE)},
                      groups, max_iter=60, workers=2)
    serial = [f for f in validation.fits if f["label"] == "modified-bouc-wen"]
    for a, b in zip(spread.fits, serial):
        assert a["values"] == b["values"] and a["nrmse"] == b["nrmse"]


def test_bad_arguments_are_refused_before_any_fit(groups):
    with pytest.raises(ValueError, match="two named groups"):
        held_out({"m": "modified-bouc-wen"}, {"one": groups["small"]})
    with pytest.raises(TypeError, match="Candidate"):
        held_out({"m": 3}, groups)
    with pytest.raises(ValueError, match="skip"):
        held_out({"m": "modified-bouc-wen"}, groups, skip={"small": 0.1})
    with pytest.raises(ValueError, match="unique"):
        held_out({"m": "modified-bouc-wen"}, {"a": groups["small"], "b": groups["small"]})
    with pytest.raises(ValueError, match="not both"):
        held_out({"m": "modified-bouc-wen"}, groups, workers=2, scheduler="tcp://127.0.0.1:1")


def test_one_long_test_is_fitted_on_its_start_and_scored_on_the_rest():
    """held_out_in_time: a random-excitation test of Spencer's damper (eta
    120 1/s) cut at 70 %: the fit sees the first 2.1 s only; the fitted
    damper predicts the last 0.9 s at the noise floor (5 N of noise), scored
    on those samples alone; and a damper that is wrong (the preset's eta =
    190 against 120, everything else as fitted) scores worse there."""
    import numpy as np

    from mrsuspension.identify.synthetic import random_test
    from mrsuspension.identify.fitting import predict
    from mrsuspension.identify.validation import held_out_in_time
    true = ms.load_damper("spencer1997").with_values(eta=120.0)
    data = random_test(true, duration=3.0, step=1e-3, noise=5.0, seed=7)
    result, later = held_out_in_time("modified-bouc-wen", data, 0.7, start="spencer1997")
    assert result.success and result.datasets[0].t[-1] < data.t[0] + 0.7 * data.duration
    floor = 100 * 5.0 / np.std(data.force[data.t >= data.t[0] + 0.7 * data.duration])
    assert later.nrmse[data.name] == pytest.approx(floor, rel=0.15)
    cut = data.t[0] + 0.7 * data.duration
    wrong = predict(result.damper.with_values(eta=190.0), data, skip=float(cut - data.t[0]))
    assert wrong.nrmse[data.name] > 1.2 * later.nrmse[data.name]
