"""Pareto fronts of controller families (mrsuspension.control.pareto)."""

import json
import math
import os
import re

import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.control import pareto as front_module
from mrsuspension.control import tuning
from mrsuspension.control.feedback import closed_loop
from mrsuspension.control.pareto import dominated, front
from mrsuspension.control.laws import controller
from mrsuspension.control.tuning import tune
from mrsuspension.cli import main
from mrsuspension.checks import BadInput, BadType

WK, TYRE = "body_acceleration_wk_rms", "tyre_load_rms_ratio"


@pytest.fixture(scope="module")
def skyhook_front(setting):
    # skyhook on the ideal device: one parameter and no switch, so each
    # point's optimum is the exact law's; on this road comfort is best near
    # c_sky = 4100 N s/m and the tyre load falls as c_sky grows past it, to
    # a minimum near 8600 N s/m
    car, mr = setting
    roads = [ms.iso8608("C", 20.0, seed=0)]
    c = controller("skyhook", "ideal", c_sky=5000.0)
    return front(car, mr, c, roads, ("comfort", "road-holding"), points=4, duration=1.0), roads, c


def test_dominance_is_both_no_worse_and_one_better():
    v = [[1.0, 3.0], [2.0, 2.0], [2.0, 2.5], [3.0, 1.0], [3.0, 1.0]]
    assert dominated(v).tolist() == [False, False, True, False, False]  # equal points do not dominate


def test_the_front_is_monotone(skyhook_front):
    f, _, _ = skyhook_front
    a = np.array([p["comfort"] for p in f.points])
    b = np.array([p["road-holding"] for p in f.points])
    assert [p["kind"] for p in f.points] == ["A-optimum", "epsilon", "epsilon", "B-optimum"]
    assert all(p["success"] and p["constraints_met"] for p in f.points)
    # no point dominates another, and the trade-off is strict: each level
    # costs comfort and buys road holding (an ignored level would repeat
    # the A-end)
    assert not dominated(np.c_[a, b]).any()
    assert np.all(np.diff(a) > 0) and np.all(np.diff(b) < 0), (a, b)
    assert len(f.front) == 4
    # each interior point sits on its level (a law without a switch: the
    # exact value is the optimiser's)
    for p in f.points[1:-1]:
        assert abs(p["level_error"]) <= 1e-5
    levels = [p["level"] for p in f.points[1:-1]]
    assert levels == pytest.approx(np.linspace(b[0], b[-1], 4)[1:-1], rel=1e-12)
    c_sky = [p["parameters"]["c_sky"] for p in f.points]
    assert np.all(np.diff(c_sky) > 0)


def test_the_gap_to_a_front_is_read_at_equal_road_holding(skyhook_front):
    """A front's gap to itself is zero at every point; to a copy whose
    comfort is 10 % better everywhere, +1/0.9 - 1 at every point (the
    interpolation is exact on a front scaled in A alone); a B outside the
    reference's range has no gap; other objectives are refused."""
    import copy
    from mrsuspension.control.pareto import FrontResult
    f, _, _ = skyhook_front
    assert all(g["gap"] == pytest.approx(0.0, abs=1e-15) for g in f.gap(f))
    better = copy.deepcopy(f)
    better.controller = None
    for p in better.points:
        p["comfort"] *= 0.9
    gaps = f.gap(better)
    assert [g["comfort"] for g in gaps] == [p["comfort"] for p in f.front]
    assert all(g["gap"] == pytest.approx(1 / 0.9 - 1, rel=1e-12) for g in gaps), gaps
    # at equal comfort: road holding compared, the copy's front scaled in A alone lies at 0.9 A,
    # so its B at this front's A is read further along it (no longer an exact ratio, but no gap
    # is None inside its range and every gap is finite)
    along_a = f.gap(better, at="A")
    assert [g["road-holding"] for g in along_a] == [p["road-holding"] for p in f.front]
    assert all(g["gap"] is None or math.isfinite(g["gap"]) for g in along_a)
    with pytest.raises(BadInput, match="at must"):
        f.gap(better, at="comfort")
    narrow = copy.deepcopy(better)
    narrow.points = [p for p in narrow.points if p["kind"] == "epsilon"]
    outside = [g for g in f.gap(narrow) if g["gap"] is None]
    assert len(outside) == 2 and all(g["reference"] is None for g in outside)  # the two ends
    other = copy.deepcopy(f)
    other.objectives = [f.objectives[0], {"name": "travel", "metric": "suspension_travel_rms", "unit": "m"}]
    with pytest.raises(BadInput, match="objectives"):
        f.gap(other)
    with pytest.raises(BadType, match="FrontResult"):
        f.gap("skyhook+ideal")
    assert isinstance(better, FrontResult)


def test_the_ends_are_the_single_objective_optima(setting, skyhook_front):
    car, mr = setting
    f, roads, c = skyhook_front
    spacing = 250.0
    grid = np.arange(3000.0, 10000.0 + 1, spacing)
    runs = [[closed_loop(car, mr, c.with_values(c_sky=v), r, duration=1.0).metrics for r in roads] for v in grid]
    for end, key, label in ((f.points[0], WK, "comfort"), (f.points[-1], TYRE, "road-holding")):
        values = np.array([np.mean([m[key] for m in ms_]) for ms_ in runs])
        best = grid[int(np.argmin(values))]
        assert grid[0] < best < grid[-1]  # an interior optimum, which the grid brackets
        assert abs(end["parameters"]["c_sky"] - best) <= spacing, (label, end["parameters"], best)
        # one seed of 1 s is rough at 1e-3 (the exact law's ideal device
        # switches at the edge of dissipation): tune's end lies within that
        # of the grid's best
        assert end[label] <= values.min() * (1 + 2e-3)
        # the exact law's value at the tuned parameters
        exact = np.mean([closed_loop(car, mr, c.with_values(**end["parameters"]), r, duration=1.0).metrics[key]
                         for r in roads])
        assert end[label] == pytest.approx(exact, rel=1e-12)
    # and they are what tune gives for each objective alone
    alone = tune(car, mr, c, roads, "road-holding", duration=1.0)
    assert f.points[-1]["road-holding"] == pytest.approx(alone.objective["tuned_exact"], rel=1e-9)
    assert f.points[-1]["parameters"]["c_sky"] == pytest.approx(alone.parameters["c_sky"]["tuned"], rel=1e-9)


def test_the_fronts_frame_has_a_row_per_traced_point(skyhook_front):
    pytest.importorskip("pandas")
    f, _, _ = skyhook_front
    df = f.to_dataframe()
    assert len(df) == len(f.points)
    for (_, row), p in zip(df.iterrows(), f.points):
        assert row["kind"] == p["kind"] and row["c_sky"] == p["parameters"]["c_sky"]
        assert row["comfort"] == p["comfort"] == row[WK] and row["road-holding"] == p["road-holding"] == row[TYRE]
        assert row["dominated"] == p["dominated"]


def test_references_and_json(setting, skyhook_front):
    car, mr = setting
    f, roads, _ = skyhook_front
    from mrsuspension.control.registry import controller_by_name
    pc, pd = controller_by_name("passive", car, mr)
    passive = [closed_loop(car, pd, pc, r, duration=1.0).metrics for r in roads]
    assert f.references["passive"]["comfort"] == pytest.approx(np.mean([m[WK] for m in passive]), rel=1e-12)
    assert f.references["passive"]["road-holding"] == pytest.approx(np.mean([m[TYRE] for m in passive]),
                                                                    rel=1e-12)
    assert f.references["active-lqr"]["comfort"] < f.points[0]["comfort"]  # the active bound
    d = f.to_dict()
    json.dumps(d, allow_nan=False)
    for key in ("controller", "objective", "parameters", "constraints", "evaluations", "gradient_evaluations",
                "seconds", "front", "references"):
        assert key in d
    assert d["objective"]["metric"] == WK  # the A-end's tuning
    assert [set(p) for p in d["front"]] == [{"parameters", "comfort", "road-holding"}] * 4
    assert f.at(1).parameters[0].value == f.points[1]["parameters"]["c_sky"]
    fig = f.plot()
    assert "m/s²" in fig.axes[0].get_xlabel()
    import matplotlib.pyplot as plt
    plt.close(fig)


def test_command_line_writes_the_fronts(tmp_path, capsys, skyhook_front):
    out, png, rep = tmp_path / "front.json", tmp_path / "front.png", tmp_path / "rep"
    code = main(["tune", "--controller", "skyhook+ideal", "--controller", "hybrid+ideal",
                          "--front", "comfort:road-holding", "--points", "2", "--seeds", "1", "--duration", "1",
                          "--workers", "2", "--json", str(out), "--plot", str(png), "--report", str(rep)])
    d = json.loads(out.read_text())
    assert [f["controller"] for f in d["fronts"]] == ["skyhook+ideal", "hybrid+ideal"]
    assert code == (0 if all(p["success"] for f in d["fronts"] for p in f["points"]) else 1)
    for f in d["fronts"]:
        for key in ("controller", "objective", "parameters", "evaluations", "gradient_evaluations", "seconds"):
            assert key in f
        assert f["front"] and all(set(p) == {"parameters", "comfort", "road-holding"} for p in f["front"])
    assert set(d["references"]) == {"passive", "active-lqr"}
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in rep.iterdir()) == ["front.json", "front.md", "front.png"]
    assert json.loads((rep / "front.json").read_text()) == d
    assert "hybrid+ideal: front comfort vs road-holding" in capsys.readouterr().out
    # the same road as the fixture's: the ends run on two processes equal the serial ones
    f, _, _ = skyhook_front
    ends = d["fronts"][0]["points"]
    for k in (0, -1):
        assert ends[k]["parameters"] == f.points[k]["parameters"]
        assert ends[k]["comfort"] == f.points[k]["comfort"]


@pytest.mark.parametrize("kwargs, words", [
    ({"objectives": ("comfort", "comfort")}, "same metric"),
    ({"objectives": ("comfort", WK)}, "same metric"),
    ({"objectives": ("comfort",)}, "between two objectives"),
    ({"objectives": ("comfort", "speed")}, "'speed' is not one of"),
    ({"objectives": "comfort-road-holding"}, "'A:B'"),
    ({"points": 1}, "points"),
    ({"points": 10_000}, "points"),
    ({"points": 3.5}, "points"),
    ({"constraints": [f"{TYRE}<=0.2"]}, "one of the front's objectives"),
    ({"workers": 0}, "workers"),
    ({"workers": 2, "scheduler": "tcp://127.0.0.1:1"}, "not both"),
    ({"workers": 2}, "by name"),
    ({"duration": -1.0}, "duration"),
    ({"roads": []}, "non-empty list of Roads"),
    ({"parameters": ["c_gnd"]}, "not a parameter"),
])
def test_bad_input_is_refused_before_any_run(setting, monkeypatch, kwargs, words):
    car, mr = setting

    def no_run(*a, **k):
        raise AssertionError("a run started before the input was checked")
    for module, name in ((front_module, "_point"), (front_module, "closed_loop"), (tuning, "closed_loop"),
                         (tuning, "_Case")):
        monkeypatch.setattr(module, name, no_run)
    args = {"roads": [ms.iso8608("C", 20.0, seed=0)], "points": 3}
    args.update(kwargs)
    with pytest.raises((ValueError, TypeError), match=words):
        front(car, mr, controller("skyhook", "sfm"), args.pop("roads"), **args)


@pytest.mark.parametrize("argv, words", [
    (["--points", "3"], "--points belongs to --front"),
    (["--workers", "2"], "--workers belongs to --front"),
    (["--controller", "groundhook+sfm"], "several are for --front"),
    (["--front", "comfort:road-holding", "--objective", "travel"], "--objective"),
    (["--front", "comfort:comfort"], "same metric"),
    (["--front", "comfort:road-holding", "--points", "1"], "--points"),
    (["--front", "comfort:road-holding", "--plot", "x.txt"], "--plot"),
    (["--front", "comfort:road-holding", "--controller", "mpc-preview+sfm"], "MPC.*preview"),
])
def test_command_line_refuses_bad_input_before_any_run(monkeypatch, tmp_path, capsys, argv, words):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(front_module, "_point", lambda *a, **k: pytest.fail("ran"))
    monkeypatch.setattr(tuning, "tune", lambda *a, **k: pytest.fail("ran"))
    assert main(["tune", "--controller", "skyhook+sfm", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mrsuspension tune: error:") and re.search(words, err), err
    assert os.listdir(tmp_path) == []


def test_a_front_on_a_dask_cluster_gives_the_serial_points(setting):
    """Three points of skyhook on the ideal device, one seed of 1 s, on a
    LocalCluster of two single-threaded worker processes on loopback,
    through the scheduler's address as a user gives it: the same points,
    bit for bit, in the same order, as the serial front."""
    distributed = pytest.importorskip("distributed")
    car, mr = setting
    roads = [ms.iso8608("C", 20.0, seed=0)]
    kw = dict(points=3, duration=1.0)
    serial = front(car, mr, "skyhook+ideal", roads, ("comfort", "road-holding"), **kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=":0") as cluster:
        done = []
        on_cluster = front(car, mr, "skyhook+ideal", roads, ("comfort", "road-holding"),
                           scheduler=cluster.scheduler_address, progress=lambda k, n: done.append((k, n)), **kw)
        ran = cluster.scheduler.task_prefixes.get("point")  # the points ran as the cluster's tasks (_point)
        assert ran is not None and sum(ran.state_counts.values()) >= len(serial.points), ran
    assert len(serial.points) == 3 and serial.conflict  # an interior point ran, not only the ends
    timing = ("seconds",)
    for a, b in zip(on_cluster.points, serial.points, strict=True):
        assert {k: v for k, v in a.items() if k not in timing} == {k: v for k, v in b.items() if k not in timing}
    assert on_cluster.references == serial.references
    assert done and done[-1][0] == len(serial.points)
