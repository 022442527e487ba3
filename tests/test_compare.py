"""Tests of mrsuspension.control.comparison and the `compare` command."""

from __future__ import annotations

import json
import math

import pytest

import mrsuspension as ms
from mrsuspension.control import comparison as compare_module
from mrsuspension.control import registry
from mrsuspension.cli import main
from mrsuspension.control.comparison import Comparison, Run, compare
from mrsuspension.control.registry import DEFAULT_CONTROLLERS
from mrsuspension.simulation.stepper import SimulationError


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
        compare(car, 3.0, "bump")  # a damper preset's name is read, as everywhere
    with pytest.raises(ValueError, match="integration"):
        compare(car, spencer, "bump", integration="rk4")
    with pytest.raises(ValueError, match="substeps"):
        compare(car, spencer, "bump", substeps=0)


def test_every_listed_name_is_accepted():
    """`mrsuspension controllers` lists only names compare accepts."""
    car, damper = ms.load_vehicle("thesis"), ms.load_damper("spencer1997")
    names = [n for n, _ in registry.controller_names()]
    assert set(DEFAULT_CONTROLLERS) <= set(names)
    for n in names:
        if n.startswith("mpc-control"):  # builds python-control's problem: checked once below
            continue
        registry.controller_by_name(n, car, damper)
    registry.controller_by_name("mpc-control+sfm", car, damper)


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


def test_cli_compare_takes_names_separated_by_commas_or_spaces(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for names in (["skyhook+sfm,groundhook+hsf"], ["skyhook+sfm", "groundhook+hsf"]):
        assert main(["compare", "--road", "bump", "--duration", "0.2", "--controllers", *names,
                     "--json", "c.json", "--overwrite"]) == 0
        runs = json.loads((tmp_path / "c.json").read_text())["runs"]
        assert [r["controller"] for r in runs] == ["passive", "skyhook+sfm", "groundhook+hsf"]
    capsys.readouterr()


def test_cli_compare_writes_a_report_and_refuses_to_overwrite_it(tmp_path, monkeypatch, capsys):
    """--report DIR: the Markdown report, its figures and the JSON; a second
    run into the same folder is refused before any run (exit 2) and leaves
    the files as they were, unless --overwrite."""
    monkeypatch.chdir(tmp_path)
    args = ["compare", "--road", "bump", "--duration", "0.3", "--controllers", "skyhook+sfm", "--report", "rep"]
    assert main(args) == 0
    names = sorted(p.name for p in (tmp_path / "rep").iterdir())
    assert names == ["commands.png", "comparison.json", "relative-metrics.png", "report.md", "time-responses.png",
                     "trade-off.png"]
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


# -- the default scenario: a passenger car whose MR damper replaces c_b ----------------------------------------------

DEFAULT_VEHICLE, DEFAULT_DAMPER = "passenger-car", "spencer1997-passenger-car"


def _force_at_peak_velocity(damper, command, peak, frequency=1.5):
    """Half the difference of the forces at the peak extension and
    compression velocities of a sine stroke (the static offset, Spencer's
    accumulator force, drops out) [N]."""
    from mrsuspension.simulation.hysteresis import loop
    lp = loop(damper, amplitude=peak / (2 * math.pi * frequency), frequency=frequency, command=command, cycles=3)
    return 0.5 * (lp.force[lp.v.argmax()] - lp.force[lp.v.argmin()])


PEAKS = (0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5)  # m/s


def test_the_default_damper_brackets_the_passive_damper_of_its_car():
    """Over 0.01-0.5 m/s the car's MR damper at its lowest command is softer
    than the passive damper it replaces, and at its highest harder; the
    preset says the MR damper replaces c_b."""
    car, mr = ms.load_vehicle(DEFAULT_VEHICLE), ms.load_damper(DEFAULT_DAMPER)
    assert car.parallel_damping is False
    for v in PEAKS:
        passive = car.c_b * v
        low = _force_at_peak_velocity(mr, mr.command.min, v)
        high = _force_at_peak_velocity(mr, mr.command.max, v)
        assert 0 < low < passive < high, (v, low, passive, high)


def test_the_bracket_check_fails_for_spencers_damper_on_the_thesis_car():
    """The same check on the thesis setting: Spencer's 0 V force alone is
    above the car's passive damper at every one of these velocities (the
    check can fail)."""
    car, mr = ms.load_vehicle("thesis"), ms.load_damper("spencer1997")
    assert car.parallel_damping is True
    assert all(_force_at_peak_velocity(mr, 0.0, v) > car.c_b * v for v in PEAKS)


def test_replacing_or_keeping_c_b_is_the_only_difference_from_the_thesis_car():
    """passenger-car with parallel_damping=True is the thesis car, run for run;
    closed_loop's option does the same as the preset's."""
    thesis, car = ms.load_vehicle("thesis"), ms.load_vehicle(DEFAULT_VEHICLE)
    mr = ms.load_damper("spencer1997")
    kw = dict(duration=0.3, seeds=2, controllers=["passive", "skyhook+sfm", "lqr+ideal", "active-lqr"])
    kept = compare(car, mr, "iso-C", parallel_damping=True, **kw)
    assert kept.to_dict() == compare(thesis, mr, "iso-C", **kw).to_dict()
    replaced = compare(thesis, mr, "iso-C", parallel_damping=False, **kw)
    assert replaced.to_dict() == compare(car, mr, "iso-C", **kw).to_dict()
    assert replaced.settings["parallel_damping"] is False and kept.settings["parallel_damping"] is True
    # the passive row is the same car either way; the MR rows are not
    assert replaced.runs[0].metrics == kept.runs[0].metrics
    assert replaced.runs[1].metrics["damping_energy"] != kept.runs[1].metrics["damping_energy"]
    from mrsuspension.control.feedback import closed_loop
    from mrsuspension.control.laws import controller
    road = ms.iso8608("C", 20.0, seed=1)
    a = closed_loop(thesis, mr, controller("skyhook", "sfm"), road, duration=0.3, parallel_damping=False)
    b = closed_loop(car, mr, controller("skyhook", "sfm"), road, duration=0.3)
    assert a.metrics == b.metrics
    with pytest.raises(TypeError, match="parallel_damping"):
        compare(car, mr, "bump", parallel_damping="no", duration=0.1)
    with pytest.raises(TypeError, match="parallel_damping"):
        closed_loop(car, mr, controller("skyhook", "sfm"), road, duration=0.1, parallel_damping=1)


def test_the_passive_row_is_the_cars_own_damper():
    import dataclasses
    from mrsuspension.control.feedback import closed_loop
    from mrsuspension.control.laws import constant, controller, no_force
    base = ms.load_vehicle(DEFAULT_VEHICLE)
    car = dataclasses.replace(base, parameters=base.parameters.with_values(c_b=2500.0))
    c = compare(car, ms.load_damper(DEFAULT_DAMPER), "bump", duration=1.0, controllers=["passive"])
    ref = closed_loop(car, ms.damper("passive", {"c": 2500.0}), controller(no_force(), constant(0.0)), ms.bump(),
                      duration=1.0)
    assert c.runs[0].metrics == ref.metrics
    other = closed_loop(car, ms.damper("passive", {"c": 1500.0}), controller(no_force(), constant(0.0)), ms.bump(),
                        duration=1.0)
    assert c.runs[0].metrics["body_acceleration_rms"] != other.metrics["body_acceleration_rms"]


def test_a_vehicle_preset_says_whether_the_damper_replaces_c_b(tmp_path):
    text = (ms.model.presets.models_dir() / "vehicles" / "passenger-car.toml").read_text()
    bad = tmp_path / "car.toml"
    bad.write_text(text.replace("\nparallel_damping = false\n", '\nparallel_damping = "no"\n'))
    with pytest.raises(ms.PresetError, match="parallel_damping"):
        ms.load_vehicle(bad)
    kept = tmp_path / "kept.toml"
    kept.write_text(text.replace("\nparallel_damping = false\n", "\nparallel_damping = true\n"))
    assert ms.load_vehicle(kept).parallel_damping is True
    gone = tmp_path / "gone.toml"
    gone.write_text(text.replace("\nparallel_damping = false\n", "\n"))
    assert ms.load_vehicle(gone).parallel_damping is True  # the thesis's default


# -- textbook checks on the default scenario ------------------------------------------------------------------------

TEXTBOOK_SEEDS = 5


@pytest.fixture(scope="module")
def textbook():
    """The ideal bounds on the default scenario: ISO C at 20 m/s, 10 s, five seeds."""
    return compare(ms.load_vehicle(DEFAULT_VEHICLE), ms.load_damper(DEFAULT_DAMPER), "iso-C", duration=10.0,
                   seeds=TEXTBOOK_SEEDS, controllers=["passive", "skyhook+ideal", "lqr+ideal", "active-lqr"])


def _road(c):
    (road,) = c.roads()
    return road


def _below(c, a, b, metric="body_acceleration_wk_rms"):
    """``a`` has a lower metric than ``b`` on every seed's pair, in the mean
    and with the paired 95 % interval of ``a - b`` below zero."""
    d, hw, n = c.difference(a, b, _road(c), metric)
    assert n == TEXTBOOK_SEEDS
    return d + hw < 0


def test_karnopp_skyhook_on_the_ideal_semi_active_damper_beats_passive_comfort(textbook):
    assert all(r.error is None for r in textbook.runs)
    assert _below(textbook, "skyhook+ideal", "passive")


def test_ideal_active_lqr_beats_skyhook_and_passive_comfort(textbook):
    assert _below(textbook, "active-lqr", "skyhook+ideal")
    assert _below(textbook, "active-lqr", "passive")


def test_clipped_lqr_on_the_ideal_device_lies_between_active_lqr_and_passive(textbook):
    assert _below(textbook, "active-lqr", "lqr+ideal")
    assert _below(textbook, "lqr+ideal", "passive")


def test_the_ideal_semi_active_runs_never_put_energy_in(textbook):
    for r in textbook.runs:
        if r.controller.endswith("+ideal"):
            assert r.metrics["positive_work"] == 0.0 and r.metrics["energy_dissipated"] > 0


# -- statistics over seeds ------------------------------------------------------------------------------------------

def _runs(values: dict) -> Comparison:
    """A comparison from made-up metrics: {controller: [value per seed]}."""
    runs = []
    for seed in range(len(next(iter(values.values())))):
        for name, vals in values.items():
            runs.append(Run(name, "ISO 8608 class C at 20 m/s, 564 waves", seed,
                            {"body_acceleration_wk_rms": vals[seed], "suspension_travel_rms": 0.01,
                             "tyre_load_rms_ratio": 0.2}))
    return Comparison(runs, {"duration": 10.0, "speed": 20.0, "command": 0.0, "command_unit": "V",
                             "period": 1e-3, "parallel_damping": False})


def test_each_seed_is_compared_with_its_own_passive_run():
    """The change of a seed is against the passive run on the same seed: a
    controller 10 % better on every seed is -10 +- 0 %, whatever the
    seeds' spread (against seed 0's passive run it would be -10 % and +80 %)."""
    c = _runs({"passive": [1.0, 2.0, 4.0], "a": [0.9, 1.8, 3.6]})
    road = _road(c)
    for r in c.runs:
        if r.controller == "a":
            assert c.relative(r)["body_acceleration_wk_rms"] == pytest.approx(-10.0, abs=1e-12)
    st = c.stat("a", road, "body_acceleration_wk_rms")
    assert st.n == 3 and st.change == pytest.approx(-10.0) and st.change_half_width == pytest.approx(0.0, abs=1e-9)
    assert "(-10+-0%)" in c.table()
    summary = c.summary()["roads"][road]["controllers"]["a"]["metrics"]["body_acceleration_wk_rms"]
    assert summary["change"] == pytest.approx(-10.0) and summary["mean"] == pytest.approx(2.1)


def test_paired_changes_of_a_real_comparison_use_each_seeds_passive_run():
    car, mr = ms.load_vehicle(DEFAULT_VEHICLE), ms.load_damper(DEFAULT_DAMPER)
    c = compare(car, mr, "iso-C", duration=0.5, seeds=3, controllers=["passive", "skyhook+sfm"])
    road = _road(c)
    p = {r.seed: r.metrics for r in c.runs if r.controller == "passive"}
    assert len({round(m["body_acceleration_wk_rms"], 12) for m in p.values()}) == 3  # the seeds differ
    changes = []
    for r in c.runs:
        if r.controller == "skyhook+sfm":
            for m in ("body_acceleration_wk_rms", "suspension_travel_rms", "tyre_load_rms_ratio"):
                expect = 100 * (r.metrics[m] - p[r.seed][m]) / abs(p[r.seed][m])
                assert c.relative(r)[m] == pytest.approx(expect, rel=1e-12)
            changes.append(100 * (r.metrics["body_acceleration_wk_rms"] / p[r.seed]["body_acceleration_wk_rms"] - 1))
    from scipy.stats import t
    st = c.stat("skyhook+sfm", road, "body_acceleration_wk_rms")
    assert st.change == pytest.approx(sum(changes) / 3, rel=1e-12)
    sd = float(__import__("numpy").std(changes, ddof=1))
    assert st.change_half_width == pytest.approx(t.ppf(0.975, 2) * sd / math.sqrt(3), rel=1e-9)


def test_the_table_shows_the_mean_over_seeds_not_the_first_seed():
    c = _runs({"passive": [1.0, 1.0, 1.0], "a": [1.0, 2.0, 3.0]})
    row = next(line for line in c.table().splitlines() if line.startswith("a "))
    # mean 2, half-width t(0.975, 2) * 1 / sqrt(3) = 2.48; the first seed is 1
    assert row.split()[1] == "2+-2", row
    assert "(+100+-248%)" in row.replace(" ", "")


def test_a_controller_tied_with_a_best_passive_is_within_its_noise():
    """The verdict's two lists judge by one statistic (the paired
    difference): here the relative changes (+30 %, +31 %, +29 %) exclude 0
    but the paired differences (0.3, 0.31, 29) do not, and the table said
    'tied with the best, passive' and 'told apart from passive' at once."""
    c = _runs({"passive": [1.0, 1.0, 100.0], "a": [1.3, 1.31, 129.0]})
    (comfort,) = [v for v in c.verdict(_road(c)) if v["objective"] == "comfort"]
    assert comfort["best"] == "passive" and comfort["tied_with_best"] == ["a"]
    assert comfort["within_noise_of_passive"] == ["a"]


def test_interval_is_the_t_interval():
    from mrsuspension.control.comparison import interval
    mean, hw = interval([1.0, 2.0, 3.0, 4.0, 5.0])
    assert mean == 3.0 and hw == pytest.approx(2.776445105 * math.sqrt(2.5) / math.sqrt(5), rel=1e-9)
    assert math.isnan(interval([1.0])[1]) and interval([1.0])[0] == 1.0
    assert all(math.isnan(x) for x in interval([]))


def test_the_verdict_names_the_best_and_the_ties():
    c = _runs({"passive": [1.0, 1.1, 0.9, 1.05, 0.95], "skyhook+ideal": [0.6, 0.7, 0.5, 0.65, 0.55],
               "skyhook+sfm": [0.8, 0.9, 0.7, 0.85, 0.75], "skyhook+hsf": [0.81, 0.88, 0.72, 0.84, 0.76],
               "mr-constant": [1.0, 1.12, 0.88, 1.04, 0.96]})
    (comfort,) = [v for v in c.verdict(_road(c)) if v["objective"] == "comfort"]
    assert comfort["best"] == "skyhook+ideal" and comfort["tied_with_best"] == []
    assert comfort["best_mr"] == "skyhook+sfm" and comfort["tied_with_best_mr"] == ["skyhook+hsf"]
    assert comfort["within_noise_of_passive"] == ["mr-constant"]
    text = c.table()
    assert "best skyhook+ideal" in text and "best with the MR damper skyhook+sfm (tied: skyhook+hsf)" in text


def test_cli_compare_default_table_fits_120_columns_and_says_what_it_ran(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "cmp.json"
    assert main(["compare", "--duration", "0.5", "--seeds", "2", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= 120, max(lines, key=len)
    assert "vehicle passenger-car, damper spencer1997-passenger-car" in text
    assert "0.5 s per run" in text and "at 20 m/s" in text and "seeds 0-1 (2)" in text
    assert "mr-constant at 0 V" in text and "replace the car's c_b" in text
    assert "564 cosines" in text and "waves" not in text
    for head in ("Wk acc rms [m/s2]", "travel rms [mm]", "tyre load [% static]", "lower is better", "verdict"):
        assert head in text
    d = json.loads(out.read_text())
    assert set(d) == {"runs", "summary"}
    assert set(d["runs"][0]) == {"controller", "road", "seed", "metrics"}
    (road,) = d["summary"]["roads"]
    block = d["summary"]["roads"][road]
    assert block["seeds"] == [0, 1] and d["summary"]["settings"]["parallel_damping"] is False
    assert {v["objective"] for v in block["verdict"]} == {"comfort", "road holding", "suspension travel"}
    wk = [r["metrics"]["body_acceleration_wk_rms"] for r in d["runs"] if r["controller"] == "skyhook+sfm"]
    assert block["controllers"]["skyhook+sfm"]["metrics"]["body_acceleration_wk_rms"]["mean"] == \
        pytest.approx(sum(wk) / 2, rel=1e-12)
    # keep: the thesis topology on the same car
    capsys.readouterr()
    assert main(["compare", "--duration", "0.2", "--seeds", "1", "--controllers", "skyhook+sfm",
                 "--passive-damper", "keep"]) == 0
    assert "in parallel with the car's c_b" in capsys.readouterr().out


def test_a_fitted_damper_commanded_in_amperes_runs_with_every_controller():
    """Fit, then compare: the fitted sine-tests preset (0-1 A) in the
    passenger car, every default controller, the laws within its range and
    reaching its top."""
    car = ms.load_vehicle(DEFAULT_VEHICLE)
    fitted = ms.load_damper("sine-tests-modified-bouc-wen-shear-thinning")
    assert fitted.command.unit == "A" and (fitted.command.min, fitted.command.max) == (0.0, 1.0)
    c = compare(car, fitted, "iso-C", duration=0.5, seeds=1)
    assert [r.controller for r in c.runs] == list(DEFAULT_CONTROLLERS)
    assert all(r.error is None for r in c.runs), [r.error for r in c.runs if r.error]
    for r in c.runs:
        if r.controller.partition("+")[2] in ("sfm", "hsf", "inverse"):
            m = r.metrics
            assert m["command_range_violations"] == 0 and 0.0 <= m["command_min"] <= m["command_max"] <= 1.0
    sky = next(r for r in c.runs if r.controller == "skyhook+sfm")
    assert sky.metrics["command_max"] == 1.0 and sky.metrics["command_min"] == 0.0
    assert "mr-constant at 0 A" in c.table()
