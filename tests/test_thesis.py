"""Thesis chapter 5 reproduced: tables, reasons, computed values, files."""

import json
import math
import re

import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension import thesis
from mrsuspension.control.feedback import closed_loop
from mrsuspension.control.laws import constant, controller, modified_skyhook, no_force, sfm, sfm_thesis
from mrsuspension.fileio import OutputExistsError, OutputPathError

# The thesis's tables as printed (chapter 5), written out here independently of
# the module, so that a row or value dropped there fails here.
THESIS_5_1 = {"SBM": (2e-4, 0.0), "MBWM": (1e-4, 0.0), "MDM1": (3e-4, -8e-4), "MLGM2": (4e-3, -4e-3)}
THESIS_5_2 = {"Passive": (3.0, 2.5, None), "Semi-active": (1.2, 1.5, None)}
THESIS_5_3 = {"Without controle": (10, 30, None, 10, 10, None, 35, 30, None),
              "With controle": (15, 50, 30, 23, 43, 47, 30, 39, 10)}
COLUMNS_5_3 = tuple(f"{q}/{r}" for q in ("displacement", "velocity", "acceleration")
                    for r in ("bump", "step", "random"))
SHORT = 1.0  # s: runs for the tests that need only that values move


@pytest.fixture(scope="module")
def report():
    return thesis.reproduce()


def _cells(table, thesis_row):
    return [r for r in table.rows if r.thesis_row == thesis_row]


def test_every_thesis_row_and_value_is_present(report):
    assert [t.number for t in report.tables] == ["5-1", "5-2", "5-3"]
    t1, t2, t3 = (report.table(n) for n in ("5-1", "5-2", "5-3"))
    assert t1.thesis_rows() == list(THESIS_5_1)
    for row, values in THESIS_5_1.items():
        assert [c.thesis for c in t1.row(row).cells] == pytest.approx(list(values))
        assert [c.column for c in t1.row(row).cells] == ["bump", "step"]
    assert t2.thesis_rows() == list(THESIS_5_2)
    for row, values in THESIS_5_2.items():
        rows = _cells(t2, row)
        assert rows, row
        for r in rows:
            assert [c.thesis for c in r.cells] == list(values)
    assert t3.thesis_rows() == list(THESIS_5_3)
    for row, values in THESIS_5_3.items():
        for r in _cells(t3, row):
            assert tuple(c.column for c in r.cells) == COLUMNS_5_3
            assert tuple(c.thesis for c in r.cells) == values


def test_a_reason_wherever_ours_and_the_thesis_differ(report):
    checked = 0
    for t in report.tables:
        assert t.margin > 0
        for r in t.rows:
            for c in r.cells:
                assert c.margin == t.margin
                if c.ours is not None and c.thesis is not None:
                    assert c.differs == (abs(c.ours - c.thesis) > t.margin)
                elif (c.ours is None) != (c.thesis is None):
                    assert c.differs
                if c.differs:
                    assert c.reason and len(c.reason) > 20, (t.number, r.label, c.column)
                    checked += 1
                else:
                    assert c.reason is None
    assert checked > 20  # most values differ: the thesis read them off plots
    # the known causes are named where they apply
    t1 = report.table("5-1")
    assert "Coulomb stick" in t1.row("SBM").cell("bump").reason
    assert "23.1 mm" in t1.row("SBM").cell("bump").reason  # fc / K_b = 670 / 29000
    assert t1.row("MDM1").cell("bump").reason.startswith("not run")
    assert "extrapolation" in report.table("5-2").row("With control, SFM 12 V (thesis)").cell("bump").reason


def test_no_sign_flip_or_factor_of_two_is_put_down_to_reading_plots(report):
    """A sign flip or a factor of two is not a reading error: each names a
    computed cause, or says the cause is unknown."""
    flips = [(t.number, r.label, c) for t in report.tables if t.number != "5-1" for r in t.rows for c in r.cells
             if c.contradiction]
    assert len(flips) >= 10
    kinds = {c.contradiction for _, _, c in flips}
    assert kinds == {"sign", "factor"}
    for number, label, c in flips:
        assert "off its plot" not in c.reason and "off a plot" not in c.reason, (number, label, c.column)
        # a cause is a computed alternative (a number) or the thesis's own text; else it is unknown
        assert "unknown" in c.reason or re.search(r"\d+(\.\d+)? (%|s\b)", c.reason) or "own text" in c.reason
    for t in report.tables:
        for r in t.rows:
            for c in r.cells:
                if c.ours is not None and c.thesis is not None and c.differs:
                    opposite = (c.ours > 0) != (c.thesis > 0) and c.ours != 0 and c.thesis != 0
                    inside = c.spread is not None and abs(c.ours - c.thesis) <= c.spread
                    assert (c.contradiction == "sign") == (opposite and not inside), (t.number, r.label, c.column)


def test_the_step_sign_flip_is_what_more_damping_does(report, car):
    """Independent of the MR model: the passive car with its linear damping
    raised by Spencer's viscous c0 at 1.5 V passes more of the step to the
    body, as the report says in its reasons."""
    p = ms.load_damper("spencer1997").parameters.valuesdict()
    c = car.parameters.valuesdict()["c_b"] + p["c0a"] + p["c0b"] * 1.5
    soft = ms.simulate(car, ms.load_damper("passive"), ms.step(), duration=thesis.DEFAULT_DURATION)
    hard = ms.simulate(car, ms.damper("passive", {"c": c}), ms.step(), duration=thesis.DEFAULT_DURATION)
    for q in ("velocity", "acceleration"):
        a, b = soft.metrics[f"body_{q}_peak"], hard.metrics[f"body_{q}_peak"]
        assert b > 1.2 * a  # more damping: a larger peak on the step
        reason = report.table("5-3").row("With control, SFM 2.25 V").cell(f"{q}/step").reason
        assert f"{c:g} N s/m" in reason and f"{100 * (b - a) / a:+.0f} %" in reason


def test_the_linear_check_against_a_transfer_function(report, car):
    """The linear check the step's reasons quote, against the linear quarter
    car's own transfer function z_b / z_r (scipy, no library integrator):
    the passive car and the one with its damping raised, on the 50 mm step."""
    from scipy import signal
    p = car.parameters.valuesdict()
    mb, mw, kb, kw, cw = p["m_b"], p["m_w"], p["k_b"], p["k_w"], p["c_w"]
    t = np.linspace(0.0, thesis.DEFAULT_DURATION - 0.5, 200001)
    for run, c in (("open/step/passive", p["c_b"]), ("open/step/linear", report.settings["linear_equivalent"])):
        num = np.polymul([c, kb], [cw, kw])
        den = np.polysub(np.polymul(np.polyadd([mb, 0, 0], [c, kb]), np.polyadd([mw, 0, 0], [c + cw, kb + kw])),
                         np.polymul([c, kb], [c, kb]))
        for q, power in (("displacement", 0), ("velocity", 1), ("acceleration", 2)):
            _, y = signal.step(signal.TransferFunction(0.05 * np.polymul(num, [1] + [0] * power), den), T=t)
            assert report.runs[run][f"body_{q}_peak"] == pytest.approx(np.max(np.abs(y)), rel=1e-3), (run, q)


def test_without_control_rows_are_simulate_runs(report, car, spencer):
    """Each cell of the 'without control' rows is the decrease of a peak of
    the MR car at its constant command against the passive car, from runs
    made here: passive and MR swapped, or another road, fail."""
    d = thesis.DEFAULT_DURATION
    t3 = report.table("5-3")
    for label, damper, command in (("Without control, MBWM 1.5 V", spencer, 1.5),
                                   ("Without control, SBM", ms.load_damper("thesis-bingham"), 0.0)):
        for road in ("bump", "step"):
            surface = ms.bump() if road == "bump" else ms.step()
            p = ms.simulate(car, ms.load_damper("passive"), surface, duration=d).metrics
            m = ms.simulate(car, damper, surface, duration=d, command=command).metrics
            for q in ("displacement", "velocity", "acceleration"):
                name = f"body_{q}_peak"
                expected = 100 * (p[name] - m[name]) / p[name]
                assert t3.row(label).cell(f"{q}/{road}").ours == pytest.approx(expected, rel=1e-6, abs=1e-6), \
                    (label, road, q)
        assert all(t3.row(label).cell(f"{q}/random").ours is None for q in ("displacement", "velocity"))


def test_random_column_is_the_mean_over_seeds_paired_by_seed(car, spencer):
    """Table 5-3's random cells: each seed's decrease against the passive car
    on the same seed, averaged, with the 95 % t-interval, from runs made here."""
    from scipy.stats import t as student
    r = thesis.reproduce(duration=SHORT, seeds=3)
    law = controller(modified_skyhook(), sfm())
    passive = controller(no_force(), constant(0.0))
    per_seed = {q: [] for q in ("displacement", "velocity", "acceleration")}
    for seed in range(3):
        road = ms.random_road(seed)
        p = closed_loop(car, ms.load_damper("passive"), passive, road, duration=SHORT).metrics
        m = closed_loop(car, spencer, law, road, duration=SHORT).metrics
        assert r.runs[f"closed/random-seed{seed}/{law.name}"]["body_velocity_peak"] == pytest.approx(
            m["body_velocity_peak"], rel=1e-9)
        for q in per_seed:
            per_seed[q].append(100 * (p[f"body_{q}_peak"] - m[f"body_{q}_peak"]) / p[f"body_{q}_peak"])
    for q, values in per_seed.items():
        cell = r.table("5-3").row("With control, SFM 2.25 V").cell(f"{q}/random")
        x = np.asarray(values)
        assert cell.seeds == 3
        assert cell.ours == pytest.approx(x.mean(), rel=1e-6, abs=1e-6)
        assert cell.spread == pytest.approx(student.ppf(0.975, 2) * x.std(ddof=1) / math.sqrt(3), rel=1e-6)
        # seed 0 alone is not the mean (the table was one seed before)
        assert abs(cell.ours - values[0]) > 1e-6
    assert r.settings["switches"]["seeds"] == 3 and "seeds 0-2" in r.settings["roads"]["random"]


def test_two_sine_bump_and_ramp_step_against_their_formulas():
    h, w = 0.05, 2 * math.pi
    t = np.linspace(0.0, 3.0, 3001)
    half, lib = thesis.TwoSineBump(delay=0.5), ms.bump()
    assert np.allclose(half(t)[0], lib(t)[0], atol=1e-15) and np.allclose(half(t)[1], lib(t)[1], atol=1e-12)
    assert half.final_height() == 0.0
    late = thesis.TwoSineBump(delay=0.523)
    after = t[t >= 0.523]
    assert np.allclose(late(after)[0], 2 * h * math.cos(w * 0.523 / 2) * np.sin(w * (after - 0.523 / 2)), atol=1e-15)
    assert late.residual() == pytest.approx(2 * h * abs(math.cos(math.pi * 0.523)))
    assert 7.1e-3 < late.residual() < 7.3e-3 and math.isnan(late.final_height())
    ramp = thesis.RampStep(rise=0.05)
    z, v = ramp(np.array([0.49, 0.5, 0.525, 0.55, 0.6]))
    assert z == pytest.approx([0.0, 0.0, 0.025, 0.05, 0.05]) and v[2] == pytest.approx(1.0)
    # in a simulation, the half-period construction is the library's bump
    car = ms.load_vehicle("thesis")
    a = ms.simulate(car, ms.load_damper("passive"), half, duration=4.0).metrics
    b = ms.simulate(car, ms.load_damper("passive"), lib, duration=4.0).metrics
    assert math.isfinite(b["settling_time"])
    for name in ("body_displacement_peak", "body_acceleration_peak", "settling_time"):
        assert a[name] == pytest.approx(b[name], rel=1e-6)


@pytest.mark.parametrize("kw, word", [({"seeds": 0}, "seeds"), ({"seeds": 2.5}, "seeds"), ({"seeds": True}, "seeds"),
                                      ({"seeds": 101}, "seeds"), ({"parallel_damping": "no"}, "parallel_damping"),
                                      ({"step_rise": -0.01}, "step_rise"), ({"step_rise": 0.0005}, "step_rise"),
                                      ({"step_rise": math.nan}, "step_rise"), ({"step_rise": 3.0}, "step_rise"),
                                      ({"bump_delay": 0.0}, "bump_delay"), ({"bump_delay": 0.5234}, "bump_delay"),
                                      ({"bump_delay": "0.523"}, "bump_delay"), ({"sensitivity": 1}, "sensitivity")])
def test_bad_switches_are_refused_before_any_work(kw, word, monkeypatch):
    monkeypatch.setattr(thesis, "_reproduce", lambda *a, **k: pytest.fail("ran although a switch was bad"))
    with pytest.raises((ValueError, TypeError), match=word):
        thesis.reproduce(**kw)


def test_sensitivity_reports_each_contradiction_under_each_switch():
    """With sensitivity=True each contradiction carries its value under each
    switch, the same as a run made with that switch alone."""
    r = thesis.reproduce(duration=SHORT, seeds=2, sensitivity=True)
    alone = thesis.reproduce(duration=SHORT, seeds=2, parallel_damping=False)
    sens = r.sensitivity
    assert set(sens["variants"]) == set(thesis._VARIANTS) and len(sens["contradictions"]) >= 5
    assert sens["variants"]["C_b replaced"]["switches"] == {"parallel_damping": False}
    for x in sens["contradictions"]:
        c = r.table(x["table"]).row(x["row"]).cell(x["column"])
        assert c.contradiction == x["kind"] and "sensitivity: " in c.reason
        u = x["under"]["C_b replaced"]
        v = alone.table(x["table"]).row(x["row"]).cell(x["column"])
        assert u["ours"] == pytest.approx(v.ours) and u["kind"] == v.contradiction
        assert u["survives"] == (None if v.ours is None else v.contradiction is not None)
    robust = sum(all(u["survives"] for u in x["under"].values()) for x in sens["contradictions"])
    assert sens["robust"] == robust
    assert "Sensitivity: which contradictions" in r.text() and "## Sensitivity" in r.markdown()
    assert json.loads(json.dumps(r.to_dict(), allow_nan=False))["sensitivity"]["robust"] == robust
    # the step's switch changes the step, the bump's the bump
    assert r.runs["open/step/passive"] != thesis.reproduce(duration=SHORT, seeds=1, step_rise=0.05).runs[
        "open/step/passive"]


def test_ours_are_computed_by_the_library(report):
    car, mr = ms.load_vehicle("thesis"), ms.load_damper("spencer1997")
    d = thesis.DEFAULT_DURATION
    direct = ms.simulate(car, mr, ms.bump(), duration=d, command=1.5)
    assert report.table("5-1").row("MBWM").cell("bump").ours == pytest.approx(
        direct.metrics["steady_state_error"], rel=1e-9, abs=1e-12)
    passive = closed_loop(car, ms.load_damper("passive"), controller(no_force(), constant(0.0)), ms.step(),
                          duration=d)
    held = closed_loop(car, mr, controller(modified_skyhook(), sfm()), ms.step(), duration=d)
    t2 = report.table("5-2")
    assert t2.row("Passive").cell("step").ours == pytest.approx(passive.metrics["settling_time"])
    assert t2.row("With control, SFM 2.25 V").cell("step").ours == pytest.approx(held.metrics["settling_time"])
    p, s = passive.metrics["body_displacement_peak"], held.metrics["body_displacement_peak"]
    cell = report.table("5-3").row("With control, SFM 2.25 V").cell("displacement/step")
    assert cell.ours == pytest.approx(100 * (p - s) / p)
    thesis12 = closed_loop(car, mr, controller(modified_skyhook(), sfm_thesis()), ms.step(), duration=d)
    p, s = passive.metrics["body_acceleration_peak"], thesis12.metrics["body_acceleration_peak"]
    cell = report.table("5-3").row("With control, SFM 12 V (thesis)").cell("acceleration/step")
    assert cell.ours == pytest.approx(100 * (p - s) / p)


def test_values_follow_the_car():
    base = thesis.reproduce(duration=SHORT)
    heavy = thesis.reproduce(car=ms.quarter_car(m_b=500.0, m_w=31.0, k_b=29000.0, k_w=228000.0, c_b=1500.0,
                                                c_w=110.0), duration=SHORT)
    assert heavy.settings["car"]["parameters"]["m_b"] == 500.0
    a = base.table("5-3").row("With control, SFM 2.25 V").cell("acceleration/bump").ours
    b = heavy.table("5-3").row("With control, SFM 2.25 V").cell("acceleration/bump").ours
    assert a is not None and b is not None and abs(a - b) > 0.1
    assert base.runs["open/bump/MBWM"]["body_acceleration_peak"] != heavy.runs["open/bump/MBWM"]["body_acceleration_peak"]


def test_missing_models_are_listed_not_invented(report):
    # a preset counts only in the thesis's command (volts) or with no command:
    # the presets fitted to the measured sine tests take a current (another damper)
    kinds = {p.name: ms.load_damper(p.name).command.kind for p in ms.list_presets() if p.kind == "damper"}
    have = {p.model for p in ms.list_presets() if p.kind == "damper" and kinds[p.name] in ("voltage", "none")}
    expected = [m.abbreviation for m in thesis.THESIS_MODELS if m.catalogue not in have]
    assert [m.abbreviation for m in report.missing] == expected
    assert {"MDM1", "MLGM2"} <= set(expected)  # no published parameters for them yet
    fitted = {p.model for p in ms.list_presets() if p.kind == "damper" and kinds[p.name] == "current"}
    for m in report.missing:
        # the reason is the thesis's own gap, first; a fitted preset of the
        # model is named as another damper, not offered as the thesis's
        assert m.reason.startswith("the thesis prints no parameters for it")
        if m.catalogue in fitted:
            assert "commanded by a current: not the thesis's damper" in m.reason
    for m in report.missing:
        assert m.abbreviation in report.text() and m.reason in report.text()
        row = report.table("5-1").row(m.abbreviation)
        assert all(c.ours is None and c.reason == f"not run: {m.reason}" for c in row.cells)
    assert {m["abbreviation"] for m in report.models} == {"SBM", "MBWM"}


def test_table_and_figures_say_the_same_about_missing_models(report):
    """The loop figures' empty panels and captions give the reason the table gives."""
    reason = "the thesis prints no parameters for it"
    for several, name in ((False, "fig5-4.png"), (True, "fig5-5.png")):
        fig = thesis._loop_panels(report.series, several)
        for ax, tm in zip(fig.axes, thesis.THESIS_MODELS):
            said = " ".join(t.get_text().replace("\n", " ") for t in ax.texts)
            if tm.abbreviation in {m.abbreviation for m in report.missing}:
                assert said == f"not run: {reason}"
            else:
                assert said == "" and ax.lines
        caption = thesis.FIGURES[name]
        assert "MDM1 and (d) MLGM2 not run: the thesis prints no parameters for them" in caption


def test_sfm_both_as_the_thesis_set_it_and_within_range(report):
    thesis12 = [k for k in report.runs if k.startswith("closed/") and k.endswith("+sfm-thesis")]
    within = [k for k in report.runs if k.startswith("closed/") and k.endswith("+sfm")]
    assert len(thesis12) == len(within) == 2 + thesis.DEFAULT_SEEDS  # bump, step, each random seed
    assert max(report.runs[k]["command_max"] for k in thesis12) == pytest.approx(12.0)
    assert any(report.runs[k]["command_range_violations"] > 0 for k in thesis12)
    for k in within:
        assert report.runs[k]["command_max"] <= 2.25 + 1e-12
        assert report.runs[k]["command_range_violations"] == 0
    assert any("12 V" in f and "extrapolation" in f for f in report.flags)
    labels = [r.label for r in report.table("5-3").rows]
    assert "With control, SFM 12 V (thesis)" in labels and "With control, SFM 2.25 V" in labels


def test_settling_band_helper_matches_the_metric(report):
    run = report.series["closed"]["bump"]["sfm"]
    road = ms.bump()
    ours = thesis._settling(run["t"], run["displacement"], road, 0.0, 0.02)
    assert ours == pytest.approx(report.table("5-2").row("With control, SFM 2.25 V").cell("bump").ours, rel=1e-9)
    assert thesis._settling(run["t"], run["displacement"], road, 0.0, 0.05) < ours


def test_text_and_dict(report):
    text = report.text()
    for n in ("Table 5-1", "Table 5-2", "Table 5-3"):
        assert n in text
    assert "2 x 10^-4" in text and "2.5 s" in text and "47%" in text
    d = report.to_dict()
    s = json.dumps(d, allow_nan=False)
    back = json.loads(s)
    assert [t["number"] for t in back["tables"]] == ["5-1", "5-2", "5-3"]
    cell = back["tables"][1]["rows"][0]["cells"][2]  # passive, random: no settling time
    assert cell["ours"] is None and cell["thesis"] is None


def test_write(report, tmp_path):
    out = tmp_path / "chapter5"
    written = report.write(out)
    names = {p.name for p in written}
    assert names == set(thesis.OUTPUT_FILES)
    assert {"report.md", "thesis.json"} <= names
    for name in thesis.FIGURES:
        assert re.fullmatch(r"fig5-\d+\.png", name)
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "report.md").read_text()
    links = re.findall(r"\]\(([^)]+)\)", md)
    assert set(links) == set(thesis.FIGURES)
    assert all((out / link).is_file() for link in links)
    assert json.loads((out / "thesis.json").read_text()) == json.loads(json.dumps(report.to_dict()))
    # again: refused without overwrite, nothing changed; replaced with it
    before = (out / "report.md").read_bytes()
    with pytest.raises(OutputExistsError):
        report.write(out)
    assert (out / "report.md").read_bytes() == before
    report.write(out, overwrite=True)


def test_run_refuses_before_any_work(tmp_path, monkeypatch):
    (tmp_path / "notes.txt").write_text("not ours")
    (tmp_path / "fig5-3.png").write_bytes(b"someone else's")
    calls = []

    def boom(**kw):
        calls.append(kw)
        raise AssertionError("reproduce ran although the folder was refused")
    monkeypatch.setattr(thesis, "reproduce", boom)
    with pytest.raises(OutputExistsError):
        thesis.run(tmp_path)
    assert calls == []
    assert (tmp_path / "fig5-3.png").read_bytes() == b"someone else's"
    assert not (tmp_path / "report.md").exists()
    with pytest.raises(OutputPathError):
        thesis.run(tmp_path / "notes.txt")          # a file, not a folder
    with pytest.raises(OutputPathError):
        thesis.run(tmp_path / "notes.txt" / "dir")    # under a file (missing parents are made, as --report's)
    assert calls == []


def test_run_writes_into_a_new_folder(tmp_path):
    seen = []
    report = thesis.run(tmp_path / "new", duration=SHORT, progress=lambda done, total, what: seen.append((done, total)))
    assert (tmp_path / "new" / "report.md").is_file()
    assert [d for d, _ in seen] == list(range(1, len(seen) + 1)) and seen[-1][0] == seen[-1][1]
    assert report.settings["duration"] == SHORT


@pytest.mark.parametrize("duration", [0.0, -1.0, 0.0005, math.nan, "5"])
def test_bad_duration_is_refused(duration):
    with pytest.raises(ValueError):
        thesis.reproduce(duration=duration)


def test_cli_thesis_writes_the_report(tmp_path, capsys):
    """`mrsuspension thesis --out DIR` is a thin shell over thesis.run: it
    prints the tables and writes the folder; an existing report is refused."""
    from mrsuspension.cli import main
    out = tmp_path / "thesis"
    assert main(["thesis", "--out", str(out), "--duration", "1"]) == 0
    text = capsys.readouterr().out
    assert "Table 5-1" in text and "Table 5-3" in text
    assert (out / "report.md").exists() and (out / "thesis.json").exists() and (out / "fig5-6.png").exists()
    assert main(["thesis", "--out", str(out), "--duration", "1"]) == 2


def test_cli_thesis_switches(capsys):
    from mrsuspension.cli import main
    assert main(["thesis", "--duration", "1", "--seeds", "2", "--passive-damper", "replace", "--step-rise", "0.05",
                 "--bump-delay", "0.523"]) == 0
    text = capsys.readouterr().out
    assert ("Switches: MR damper in place of C_b; step rising over 50 ms; bump delay 0.523 s; random road seeds 0-1"
            in text)
    assert main(["thesis", "--step-rise", "0.0005"]) == 2
    err = capsys.readouterr().err
    assert "--step-rise must be a whole number of 1 ms steps" in err and "step_rise" not in err
