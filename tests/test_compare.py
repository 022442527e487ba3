"""Tests of mrsuspension.compare and the `compare` command."""

from __future__ import annotations

import json
import math

import pytest

import mrsuspension as ms
from mrsuspension import compare as compare_module
from mrsuspension.cli import main
from mrsuspension.compare import DEFAULT_CONTROLLERS, compare
from mrsuspension.integrate import SimulationError


@pytest.fixture(scope="module")
def car():
    return ms.load_vehicle("thesis")


@pytest.fixture(scope="module")
def spencer():
    return ms.load_damper("spencer1997")


@pytest.fixture(scope="module")
def iso_c(car, spencer):
    return compare(car, spencer, "iso-C", speed=20.0, duration=0.5)


def test_every_controller_runs_on_iso_c(iso_c):
    names = [r.controller for r in iso_c.runs]
    assert names == list(DEFAULT_CONTROLLERS)
    assert all(r.error is None for r in iso_c.runs), [r.error for r in iso_c.runs if r.error]


def test_the_table_is_consistent_with_the_runs(iso_c):
    passive = iso_c.runs[0]
    assert passive.controller == "passive"
    rel = iso_c.relative(passive)
    assert rel["body_acceleration_rms"] == 0.0 and rel["suspension_travel_rms"] == 0.0
    for run in iso_c.runs[1:]:
        rel = iso_c.relative(run)
        for m in ("body_acceleration_rms", "body_acceleration_wk_rms", "suspension_travel_rms", "tyre_load_rms_ratio"):
            a, b = run.metrics[m], passive.metrics[m]
            assert rel[m] == pytest.approx(100 * (a - b) / abs(b), rel=1e-12)
    text = iso_c.table()
    assert "passive" in text and "(+0%)" in text


def test_semi_active_checks_hold_in_the_comparison(iso_c):
    for run in iso_c.runs:
        m = run.metrics
        if run.controller == "active-lqr":
            continue  # active: it may put energy in
        assert m["command_range_violations"] == 0, run.controller
        assert m["energy_dissipated"] > 0, run.controller
        if run.controller.endswith("+ideal"):
            assert m["positive_work"] == 0.0


def test_json_form(iso_c):
    d = json.loads(json.dumps(iso_c.to_dict(), allow_nan=False))
    assert set(d) == {"runs"}
    first = d["runs"][0]
    assert set(first) == {"controller", "road", "seed", "metrics"}
    assert "body_acceleration_wk_rms" in first["metrics"]


def test_seeds_and_workers_give_the_serial_result(car, spencer):
    kw = dict(duration=0.3, seeds=2, controllers=["passive", "skyhook+sfm", "lqr+ideal"])
    serial = compare(car, spencer, "iso-D", **kw)
    parallel = compare(car, spencer, "iso-D", workers=2, **kw)
    assert [r.seed for r in serial.runs] == [0, 0, 0, 1, 1, 1]
    assert serial.to_dict() == parallel.to_dict()
    # two seeds are two roads
    assert serial.runs[0].metrics["body_acceleration_rms"] != serial.runs[3].metrics["body_acceleration_rms"]


def test_a_sweep_on_a_dask_cluster_gives_the_serial_result(car, spencer):
    """Three seeds on a LocalCluster of two worker processes on loopback,
    through the scheduler's address as a user gives it: the same runs and
    metrics as the serial sweep, in the same order."""
    distributed = pytest.importorskip("distributed")
    kw = dict(duration=0.2, seeds=3, controllers=["passive", "modified-skyhook+sfm", "skyhook+ideal"])
    serial = compare(car, spencer, "iso-C", **kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=":0") as cluster:
        done = []
        on_cluster = compare(car, spencer, "iso-C", scheduler=cluster.scheduler_address,
                             progress=lambda k, n: done.append((k, n)), **kw)
    assert on_cluster.to_dict() == serial.to_dict()
    assert done[-1] == (9, 9)


def test_a_bad_scheduler_is_refused_before_any_run(car, spencer):
    with pytest.raises(ValueError, match="scheduler"):
        compare(car, spencer, "bump", scheduler="", duration=0.1)
    with pytest.raises(ValueError, match="not both"):
        compare(car, spencer, "bump", scheduler="tcp://127.0.0.1:1", workers=2, duration=0.1)


def test_a_failed_run_is_reported_and_the_others_finish(car, spencer, monkeypatch):
    real = compare_module.closed_loop

    def failing(car_, damper_, ctrl, *a, **kw):
        if ctrl.name == "skyhook+hsf":
            raise SimulationError("IDA_TOO_MUCH_WORK", 0.25, "raise max_steps")
        return real(car_, damper_, ctrl, *a, **kw)
    monkeypatch.setattr(compare_module, "closed_loop", failing)
    c = compare(car, spencer, "bump", duration=0.3, controllers=["skyhook+hsf", "skyhook+sfm"])
    bad = [r for r in c.runs if r.error]
    assert [r.controller for r in bad] == ["skyhook+hsf"]
    assert "IDA_TOO_MUCH_WORK" in bad[0].error
    assert all(r.metrics for r in c.runs if not r.error)
    assert "failed" in c.table()
    assert c.to_dict()["runs"][1]["error"].startswith("SimulationError")


def test_bad_names_are_refused_before_any_run(car, spencer):
    with pytest.raises(ValueError, match="unknown controller 'skyhook'"):
        compare(car, spencer, "bump", controllers=["skyhook"])
    with pytest.raises(ValueError, match="unknown controller 'skyhook\\+pid'"):
        compare(car, spencer, "bump", controllers=["passive", "skyhook+pid"])
    with pytest.raises(ValueError, match="seeds"):
        compare(car, spencer, "bump", seeds=0)
    with pytest.raises(TypeError, match="damper"):
        compare(car, "spencer1997", "bump")
    with pytest.raises(ValueError, match="integration"):
        compare(car, spencer, "bump", integration="rk4")
    with pytest.raises(ValueError, match="substeps"):
        compare(car, spencer, "bump", substeps=0)


def test_every_listed_name_is_accepted():
    """`mrsuspension controllers` lists only names compare accepts."""
    car, damper = ms.load_vehicle("thesis"), ms.load_damper("spencer1997")
    names = [n for n, _ in compare_module.controller_names()]
    assert set(DEFAULT_CONTROLLERS) <= set(names)
    for n in names:
        if n.startswith("mpc-control"):  # builds python-control's problem: checked once below
            continue
        compare_module.controller_by_name(n, car, damper)
    compare_module.controller_by_name("mpc-control+sfm", car, damper)


def test_cli_compare_writes_json(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "cmp.json"
    assert main(["compare", "--road", "bump", "--duration", "0.3", "--controllers", "modified-skyhook+sfm",
                 "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "modified-skyhook+sfm" in text and "passive" in text
    runs = json.loads(out.read_text())["runs"]
    assert [r["controller"] for r in runs] == ["passive", "modified-skyhook+sfm"]
    assert math.isfinite(runs[1]["metrics"]["body_acceleration_rms"])


def test_cli_compare_writes_a_report_and_refuses_to_overwrite_it(tmp_path, monkeypatch, capsys):
    """--report DIR: the Markdown report, its figures and the JSON; a second
    run into the same folder is refused before any run (exit 2) and leaves
    the files as they were, unless --overwrite."""
    monkeypatch.chdir(tmp_path)
    args = ["compare", "--road", "bump", "--duration", "0.3", "--controllers", "skyhook+sfm", "--report", "rep"]
    assert main(args) == 0
    names = sorted(p.name for p in (tmp_path / "rep").iterdir())
    assert names == ["commands.png", "comparison.json", "relative-metrics.png", "report.md", "time-responses.png"]
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "skyhook+sfm" in md and "thesis" in md  # the title names the vehicle
    before = (tmp_path / "rep" / "report.md").stat().st_mtime_ns
    capsys.readouterr()
    assert main(args) == 2
    assert "exists" in capsys.readouterr().err
    assert (tmp_path / "rep" / "report.md").stat().st_mtime_ns == before
    assert main(args + ["--overwrite"]) == 0


def test_cli_controllers_lists_the_names(capsys):
    assert main(["controllers"]) == 0
    out = capsys.readouterr().out
    for name in DEFAULT_CONTROLLERS:
        assert name in out
    assert "mpc-control+sfm" in out


def test_cli_compare_refuses_an_unknown_controller(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["compare", "--controllers", "sky+sfm", "--json", "x.json"]) == 2
    assert "unknown controller 'sky+sfm'" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
