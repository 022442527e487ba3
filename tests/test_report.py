"""Tests of mrsuspension.report: a controller comparison as a report folder."""

from __future__ import annotations

import dataclasses
import json
import math
import re

import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.control.comparison import TABLE_METRICS, Comparison, Run, compare
from mrsuspension.report import REPORT_FILES, check_report, write_report

CONTROLLERS = ["passive", "skyhook+sfm", "active-lqr"]
FIGURES = ("time-responses.png", "commands.png", "relative-metrics.png", "trade-off.png")
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def cmp():
    c = compare(ms.load_vehicle("thesis"), ms.load_damper("spencer1997"), "iso-C", duration=0.5,
                controllers=CONTROLLERS, traces=True)
    assert all(r.error is None for r in c.runs), [r.error for r in c.runs]
    return c


@pytest.fixture(scope="module")
def written(cmp, tmp_path_factory):
    folder = tmp_path_factory.mktemp("report") / "out"  # missing: write_report creates it
    paths = write_report(cmp, folder, title="vehicle thesis, damper spencer1997 (spencer)")
    return folder, paths, (folder / "report.md").read_text(encoding="utf-8")


def _listing(folder):
    return sorted((p.name, p.read_bytes()) for p in folder.iterdir())


def _tables(text):
    """Every Markdown table: a list of rows, each a list of cells (escaped pipes kept in the cell)."""
    tables, rows = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            rows.append([c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]])
        elif rows:
            tables.append(rows)
            rows = []
    return tables


def _metrics_table(text):
    return next(t for t in _tables(text) if t[0][0] == "controller" and t[0][1] == "seeds")


def _row(table, name):
    return dict(zip(table[0], next(r for r in table[2:] if r[0] == f"`{name}`")))


def test_every_file_is_written_and_non_empty(written):
    folder, paths, _ = written
    assert [p.name for p in paths] == list(REPORT_FILES[:2]) + list(FIGURES)
    assert sorted(p.name for p in folder.iterdir()) == sorted(p.name for p in paths)  # no temporary files left
    for p in paths:
        assert p.parent == folder and p.stat().st_size > 0, p
    for name in FIGURES:
        assert (folder / name).read_bytes().startswith(PNG), name


def test_the_report_references_only_files_that_exist_and_every_controller(written, cmp):
    folder, paths, text = written
    links = re.findall(r"\]\(([^)\s]+)\)", text)
    assert links
    for link in links:
        assert (folder / link).is_file(), link
    for name in FIGURES:
        assert f"]({name})" in text, f"{name} is not embedded"
    assert len(re.findall(r"^\*Figure \d+: .+\*$", text, flags=re.M)) == len(FIGURES)
    for r in cmp.runs:
        assert f"`{r.controller}`" in text, r.controller
    assert "vehicle thesis, damper spencer1997 (spencer)" in text
    assert "ISO 8608 class C" in text
    assert "0.5 s" in text  # the run length, from the traces
    assert "1 ms" in text  # the control period, from the runs' statistics


def test_the_json_is_the_comparisons_dict(written, cmp):
    folder, _, _ = written
    raw = (folder / "comparison.json").read_text()
    assert json.loads(raw) == cmp.to_dict()
    assert raw == json.dumps(cmp.to_dict(), allow_nan=False)


def test_the_metrics_table_holds_the_comparisons_numbers(written, cmp):
    _, _, text = written
    table = _metrics_table(text)
    assert all(len(r) == len(table[0]) for r in table), "a row has a wrong number of cells"
    assert [r[0] for r in table[2:]] == [f"`{n}`" for n in CONTROLLERS]
    row = _row(table, "skyhook+sfm")
    run = next(r for r in cmp.runs if r.controller == "skyhook+sfm")
    rel = cmp.relative(run)
    cells = list(row.values())[2:2 + len(TABLE_METRICS)]
    for metric, cell in zip(TABLE_METRICS, cells):
        m = re.fullmatch(r"(?P<v>[-+0-9.eE]+)(?: \((?P<c>[-+0-9.]+) %\))?", cell)
        assert m, (metric, cell)
        assert float(m["v"]) == pytest.approx(run.metrics[metric], rel=1e-3, abs=1e-12), metric
        if math.isfinite(rel[metric]):
            assert m["c"] is not None, (metric, cell)
            assert float(m["c"]) == pytest.approx(rel[metric], abs=0.051), metric
        else:
            assert m["c"] is None, (metric, cell)
    # the body acceleration column really is that metric: passive differs from skyhook+sfm
    passive = _row(table, "passive")
    assert float(passive[table[0][2]]) == pytest.approx(cmp.runs[0].metrics[TABLE_METRICS[0]], rel=1e-3)


def test_semi_active_checks_pass_and_active_is_exempt(written):
    _, _, text = written
    checks = next(t for t in _tables(text) if "kind" in t[0])
    result = {r[0]: r[-1] for r in checks[2:]}
    assert result["`skyhook+sfm`"] == "ok"
    assert result["`passive`"] == "ok"
    assert result["`active-lqr`"].startswith("exempt")


def test_a_command_out_of_range_or_no_dissipation_fails_the_check(cmp, tmp_path):
    runs = [dataclasses.replace(r, metrics=dict(r.metrics)) for r in cmp.runs]
    bad = next(r for r in runs if r.controller == "skyhook+sfm")
    bad.metrics["command_range_violations"] = 3
    bad.metrics["energy_dissipated"] = -1.0
    active = next(r for r in runs if r.controller == "active-lqr")
    assert active.metrics["energy_dissipated"] < 0  # puts energy in: exempt, not a failure
    write_report(Comparison(runs), tmp_path)
    text = (tmp_path / "report.md").read_text()
    checks = next(t for t in _tables(text) if "kind" in t[0])
    result = {r[0]: r[-1] for r in checks[2:]}
    assert "FAIL" in result["`skyhook+sfm`"] and "3 commands out of range" in result["`skyhook+sfm`"]
    assert "not > 0" in result["`skyhook+sfm`"]
    assert result["`active-lqr`"].startswith("exempt")
    assert "1 of 2 passive and semi-active controllers pass" in text


def test_an_existing_report_is_not_replaced_without_overwrite(cmp, tmp_path):
    (tmp_path / "report.md").write_text("mine")
    (tmp_path / "notes.txt").write_text("keep")
    before = _listing(tmp_path)
    with pytest.raises(FileExistsError, match="report.md"):
        write_report(cmp, tmp_path)
    with pytest.raises(FileExistsError, match="report.md"):
        check_report(tmp_path)
    assert _listing(tmp_path) == before  # nothing written, no temporary files


def test_any_report_file_existing_is_refused(cmp, tmp_path):
    (tmp_path / "commands.png").write_bytes(b"old")
    with pytest.raises(FileExistsError, match="commands.png"):
        write_report(cmp, tmp_path)
    assert _listing(tmp_path) == [("commands.png", b"old")]


def test_overwrite_replaces_the_report(cmp, tmp_path):
    write_report(cmp, tmp_path, title="first")
    assert "first" in (tmp_path / "report.md").read_text()
    (tmp_path / "comparison.json").write_text("stale")
    paths = write_report(cmp, tmp_path, title="second", overwrite=True)
    text = (tmp_path / "report.md").read_text()
    assert "second" in text and "first" not in text
    assert json.loads((tmp_path / "comparison.json").read_text()) == cmp.to_dict()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths)


def test_without_traces_only_the_bar_chart_and_a_note(cmp, tmp_path):
    plain = Comparison([dataclasses.replace(r, traces=None) for r in cmp.runs])
    paths = write_report(plain, tmp_path)
    assert [p.name for p in paths] == ["report.md", "comparison.json", "relative-metrics.png", "trade-off.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["comparison.json", "relative-metrics.png", "report.md",
                                                          "trade-off.png"]
    text = (tmp_path / "report.md").read_text()
    assert "traces=True" in text
    assert "time-responses.png" not in text and "commands.png" not in text
    assert "](relative-metrics.png)" in text
    assert "0.5 s" in text  # the run length, from samples x period


def test_a_failed_run_is_shown_as_failed(cmp, tmp_path):
    road = cmp.runs[0].road
    failed = Run(controller="x+y", road=road, seed=0, error="ValueError: no such | thing\nsecond line")
    paths = write_report(Comparison([*cmp.runs, failed]), tmp_path)
    assert [p.name for p in paths] == list(REPORT_FILES[:2]) + list(FIGURES)
    text = (tmp_path / "report.md").read_text()
    table = _metrics_table(text)
    assert all(len(r) == len(table[0]) for r in table), "the error's pipe broke the table"
    row = _row(table, "x+y")
    assert row["seeds"] == "0/1"
    assert "failed" in row[table[0][2]]
    assert "failed: ValueError: no such | thing second line" in row["notes"]
    assert "### Failed runs" in text and "ValueError: no such | thing second line" in text.split("### Failed runs")[1]
    checks = next(t for t in _tables(text) if "kind" in t[0])
    assert any(r[0] == "`x+y`" and "failed" in r[-1] for r in checks[2:])
    assert json.loads((tmp_path / "comparison.json").read_text())["runs"][-1]["error"] == failed.error


def test_only_failed_runs_still_make_a_report(tmp_path):
    runs = [Run(controller=n, road="bump", seed=0, error="SimulationError: stopped") for n in CONTROLLERS]
    paths = write_report(Comparison(runs), tmp_path)
    assert [p.name for p in paths] == ["report.md", "comparison.json", "relative-metrics.png", "trade-off.png"]
    assert "every run failed" in (tmp_path / "report.md").read_text()


def test_refusals_come_before_any_work(cmp, tmp_path):
    missing = tmp_path / "a" / "b"
    with pytest.raises(ValueError, match="no runs"):
        write_report(Comparison([]), missing)
    assert not (tmp_path / "a").exists()
    afile = tmp_path / "file"
    afile.write_text("x")
    with pytest.raises(ValueError, match="existing file"):
        write_report(cmp, afile)
    with pytest.raises(ValueError, match="is a file"):
        write_report(cmp, afile / "sub")
    with pytest.raises(ValueError, match="empty"):
        write_report(cmp, "")
    with pytest.raises(TypeError, match="Comparison"):
        write_report(cmp.to_dict(), tmp_path / "c")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
    assert afile.read_text() == "x"


def test_the_folder_and_its_parents_are_created(cmp, tmp_path):
    folder = tmp_path / "x" / "y"
    assert check_report(folder) == folder and not folder.exists()  # checking creates nothing
    paths = write_report(cmp, str(folder))
    assert all(p.parent == folder for p in paths) and folder.is_dir()


def test_the_mean_over_seeds_groups_seeds_of_one_road(cmp, tmp_path):
    """Two seeds of a random road are one road in the table (their descriptions differ by the seed)."""
    runs = []
    for seed, scale in ((0, 1.0), (1, 3.0)):
        for r in cmp.runs:
            m = {k: v * scale for k, v in r.metrics.items()}
            runs.append(dataclasses.replace(r, road=r.road.replace("seed 0", f"seed {seed}"), seed=seed,
                                            metrics=m, traces=r.traces if seed == 0 else None))
    write_report(Comparison(runs), tmp_path)
    text = (tmp_path / "report.md").read_text()
    tables = [t for t in _tables(text) if t[0][1:2] == ["seeds"]]
    assert len(tables) == 1, "one table per road, not per seed"
    row = _row(tables[0], "skyhook+sfm")
    assert row["seeds"] == "2/2"
    want = np.mean([r.metrics[TABLE_METRICS[0]] for r in runs if r.controller == "skyhook+sfm"])
    assert float(row[tables[0][0][2]].split()[0]) == pytest.approx(want, rel=1e-3)
    assert "seeds 0, 1" in text


def test_the_trade_off_figure_places_each_controller_at_its_mean_over_seeds():
    """Two seeds: each controller's point is the mean of its seeds' Wk RMS
    (y) against their mean tyre-load ratio and travel in mm (x), and its bars
    span the seeds' lowest and highest values; passive is there as the
    reference. (Showing seed 0's value, or the travel in m, fails.)"""
    from mrsuspension.report import trade_off_figure
    c = compare(ms.load_vehicle("thesis"), ms.load_damper("spencer1997"), "iso-C", duration=0.3, seeds=2,
                controllers=["passive", "skyhook+ideal"])
    fig = trade_off_figure(c)
    left, right = fig.axes[:2]
    for ax, metric, scale in ((left, "tyre_load_rms_ratio", 1.0), (right, "suspension_travel_rms", 1e3)):
        points = {}
        for container in ax.containers:  # one errorbar per controller, in the runs' order
            (line, caps, bars) = container
            points[container.get_label()] = (line.get_xdata()[0], line.get_ydata()[0])
        assert set(points) == {"passive", "skyhook+ideal"}
        for name, (x, y) in points.items():
            runs = [r for r in c.runs if r.controller == name]
            assert len(runs) == 2 and runs[0].metrics[metric] != runs[1].metrics[metric]
            assert x == pytest.approx(np.mean([r.metrics[metric] * scale for r in runs]), rel=1e-12)
            assert y == pytest.approx(np.mean([r.metrics["body_acceleration_wk_rms"] for r in runs]), rel=1e-12)
