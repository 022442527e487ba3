"""The command line's tables: rich on a terminal, the padded text elsewhere
(mrsuspension/cli/tables.py)."""

from __future__ import annotations

import io
import re

import numpy as np
import pytest

from mrsuspension.cli import main
from mrsuspension.cli.tables import print_comparison, print_rows, terminal
from mrsuspension.control.comparison import TABLE_NOTE, Comparison, Run
from mrsuspension.control.registry import DEFAULT_CONTROLLERS, controller_names

rich_console = pytest.importorskip("rich.console")

ROAD = "ISO 8608 class C at 20 m/s, 564 waves"
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def _metrics(rng, name):
    """A run's metrics, about the size the defaults give (SI)."""
    ideal = name == "active-lqr" or name.endswith("+ideal")
    return {"body_acceleration_wk_rms": rng.uniform(0.5, 1.5), "suspension_travel_rms": rng.uniform(0.007, 0.02),
            "tyre_load_rms_ratio": rng.uniform(0.17, 0.4), "body_acceleration_rms": rng.uniform(0.7, 1.9),
            "damping_energy": rng.uniform(700, 1100), "positive_work": 0.0 if name == "passive" else rng.uniform(0, 50),
            "energy_dissipated": rng.uniform(500, 1100), "command_range_violations": 0,
            "body_acceleration_peak": rng.uniform(2.5, 5.5), "suspension_travel_peak": rng.uniform(0.02, 0.05),
            "command_min": -rng.uniform(900, 1000) if ideal else 0.0,
            "command_max": rng.uniform(1000, 1100) if ideal else 2.25}


@pytest.fixture(scope="module")
def comparison():
    """The default controllers on 3 seeds, one of them failing on every seed
    and one on a seed: made of runs, so the layout is tested without
    simulating."""
    rng = np.random.default_rng(7)
    runs = []
    for seed in range(3):
        for name in DEFAULT_CONTROLLERS:
            runs.append(Run(name, ROAD, seed, _metrics(rng, name)))
        runs.append(Run("nmpc-ekf", ROAD, seed, error="IDAS failed at t = 0.25 s: the corrector did not converge"))
        runs.append(Run("skyhook+sfm+kalman", ROAD, seed, {} if seed == 1 else _metrics(rng, "skyhook+sfm"),
                        error="a bad seed" if seed == 1 else None))
    return Comparison(runs, {"duration": 10.0, "speed": 20.0, "seeds": 3, "command": 0.0, "command_unit": "V",
                             "period": 1e-3, "parallel_damping": False})


def _rich(result, width):
    out = io.StringIO()
    print_comparison(result, console=rich_console.Console(file=out, force_terminal=True, width=width))
    return ANSI.sub("", out.getvalue())


def _plain_cells(result):
    """Every word of the padded table's column headers and rows (unwrapped),
    and the controller names."""
    words, names = set(), set()
    for part in result.table_cells():
        names |= {r.name for r in part.blocks[0].rows}
    for line in result.table(width=10**6).splitlines():
        first = line.split(" ", 1)[0]
        if first in names or first == "controller" or line.startswith(" " * 24):  # a header's second line
            words |= set(line.split())
    return words - {"controller"}, names


@pytest.mark.parametrize("width", [80, 100, 120, 200, 400])
def test_on_a_terminal_the_tables_fit_its_width_and_hold_every_cell(comparison, width):
    """rich's tables: no line wider than the terminal, and every controller
    name and every number, unit and header word of the padded table's cells,
    whole (not folded or cut), and the verdict and footnote's words."""
    text = _rich(comparison, width)
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= width
    shown = set(text.split())
    words, names = _plain_cells(comparison)
    assert names == set(DEFAULT_CONTROLLERS) | {"nmpc-ekf", "skyhook+sfm+kalman"}
    assert names <= shown
    assert len(words) > 200  # 14 controllers, 11 metric columns: the check has something to check
    missing = words - shown
    assert not missing, sorted(missing)
    prose = set(" ".join(TABLE_NOTE).split())
    for part in comparison.table_cells():
        prose |= {w for line in part.header + part.verdict for w in line.split()}
    assert prose - shown == set()
    assert "nmpc-ekf failed: IDAS failed at t = 0.25 s: the corrector did not converge" in " ".join(text.split())
    assert "┃" not in text and "…" not in text  # no vertical rules; nothing elided


def test_a_wide_terminal_has_one_table_per_road_a_narrow_one_a_table_per_block(comparison):
    """Every metric in one table when its cells fit on one line; else at
    most three metric columns a table, as the padded text has them."""
    blocks = len(comparison.table_cells()[0].blocks)
    assert blocks == 4
    rules = {w: sum(1 for line in _rich(comparison, w).splitlines() if line.startswith("─")) for w in (80, 120, 400)}
    assert rules[400] == 1
    assert rules[120] >= blocks and rules[80] >= rules[120]


def test_a_row_that_does_not_fit_puts_its_change_under_its_value(comparison):
    """At 90 columns three metrics with value and change side by side do not
    fit (about 24 + 3 x 30); with the change under the value they do."""
    text = _rich(comparison, 90)
    row = next(i for i, line in enumerate(text.splitlines()) if line.startswith("passive "))
    below = text.splitlines()[row + 1]
    assert below.startswith(" ") and "(+0+-0%)" in below


def test_a_pipe_gets_the_padded_text_byte_for_byte(comparison):
    out = io.StringIO()  # not a terminal
    print_comparison(comparison, stream=out)
    assert out.getvalue() == comparison.table() + "\n"
    assert terminal(out) is None and terminal(_Terminal()) is not None


def test_without_rich_a_terminal_gets_the_padded_text(comparison, hide_rich):
    hide_rich()
    term = _Terminal()
    assert terminal(term) is None
    print_comparison(comparison, stream=term)
    assert term.getvalue() == comparison.table() + "\n"
    assert max(len(line) for line in term.getvalue().splitlines()) == 120


def test_compare_on_a_terminal_prints_rich_tables_and_in_a_pipe_the_padded_text(monkeypatch, capsys):
    """The command itself: a short bump run of two controllers."""
    argv = ["compare", "--road", "bump", "--duration", "0.5", "--controllers", "passive", "skyhook+ideal"]
    assert main(argv) == 0
    piped = capsys.readouterr().out
    assert "-" * 80 in piped  # the padded table's rule
    monkeypatch.setenv("COLUMNS", "72")
    term = _Terminal()
    monkeypatch.setattr("sys.stdout", term)
    assert main(argv) == 0
    text = ANSI.sub("", term.getvalue())
    assert "─" * 30 in text and "-" * 80 not in text
    assert max(len(line) for line in text.splitlines()[1:]) <= 72  # after the vehicle line
    assert text.splitlines()[0] == piped.splitlines()[0]
    for name in ("passive", "skyhook+ideal", "verdict", "cells:"):
        assert name in text


def test_the_controller_listing_wraps_on_a_terminal_and_is_padded_in_a_pipe(capsys):
    assert main(["controllers"]) == 0
    piped = capsys.readouterr().out
    padded = piped.splitlines()[1:]
    assert max(len(line) for line in padded) > 120  # the listing this was made for
    rows = [(line[2], line[4:36].rstrip(), line[37:]) for line in padded]
    assert [(n, w) for _, n, w in rows] == controller_names()
    out = io.StringIO()
    print_rows(rows, "\n".join(padded), console=rich_console.Console(file=out, force_terminal=True, width=70))
    text = ANSI.sub("", out.getvalue())
    assert max(len(line) for line in text.splitlines()) <= 70
    words = set(text.split())
    for mark, name, what in rows:
        assert name in words and set(what.split()) <= words, name
    plain = io.StringIO()
    print_rows(rows, "\n".join(padded), stream=plain)
    assert plain.getvalue() == "\n".join(padded) + "\n"


def test_the_preset_listing_fits_a_terminal_and_is_padded_in_a_pipe(monkeypatch, capsys):
    from mrsuspension.model.presets import list_presets
    assert main(["presets"]) == 0
    piped = capsys.readouterr().out.splitlines()
    assert max(len(line) for line in piped) > 120  # the listing this was made for
    monkeypatch.setenv("COLUMNS", "130")
    term = _Terminal()
    monkeypatch.setattr("sys.stdout", term)
    assert main(["presets"]) == 0
    text = ANSI.sub("", term.getvalue())
    assert max(len(line) for line in text.splitlines()[1:]) <= 130  # after the folder line
    words = set(text.split())
    for p in list_presets():
        assert p.name in words and p.model in words, p.name
