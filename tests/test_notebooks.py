"""Execute every notebook so the worked examples cannot rot, and check what a reader relies on in them."""

import re
from pathlib import Path

import pytest

import nbclient  # test dependencies: a missing one must fail, not skip, the notebook tests
import nbformat

from mrsuspension.model.presets import list_presets

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))
BY_STEM = {p.stem.split("-")[0]: p for p in NOTEBOOKS}

#: Each notebook's checks in one test process (pytest-xdist's group): a
#: notebook is executed once per process that checks it, and notebook 04
#: takes minutes.
EACH = [pytest.param(p, id=p.stem, marks=pytest.mark.xdist_group(p.stem)) for p in NOTEBOOKS]

#: Longest line of printed output a browser shows without scrolling sideways.
MAX_LINE = 120


@pytest.fixture(scope="module")
def executed():
    """The notebooks, each executed once for every check of this module."""
    done = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MPLBACKEND", "Agg")

        def run(path):
            if path not in done:
                nb = nbformat.read(path, as_version=4)
                nbclient.NotebookClient(nb, timeout=900, kernel_name="python3",
                                        resources={"metadata": {"path": str(path.parent)}}).execute()
                done[path] = nb
            return done[path]

        yield run


def _outputs(nb):
    return [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]


def _printed(nb) -> list[str]:
    """Every line the notebook's code printed (tables shown as HTML are not printed text)."""
    return [line for o in _outputs(nb) if o.get("output_type") == "stream" for line in o["text"].splitlines()]


def _markdown(nb) -> str:
    return "\n".join(c.source for c in nb.cells if c.cell_type == "markdown")


@pytest.mark.parametrize("path", EACH)
def test_notebook_runs(path, executed):
    nb = executed(path)
    errors = [o for o in _outputs(nb) if o.get("output_type") == "error"]
    assert not errors


@pytest.mark.parametrize("path", EACH)
def test_printed_lines_fit_a_browser(path, executed):
    long = [line for line in _printed(executed(path)) if len(line) > MAX_LINE]
    assert not long, f"{len(long)} printed line(s) over {MAX_LINE} characters, the first: {long[0][:60]}..."


@pytest.mark.xdist_group(BY_STEM["01"].stem)
def test_damper_models_notebook_lists_every_shipped_preset(executed):
    shown = "\n".join(str(o.get("data", {}).get("text/html", "")) + str(o.get("text", ""))
                      for o in _outputs(executed(BY_STEM["01"])))
    missing = [p.name for p in list_presets() if p.name not in shown]
    assert not missing, f"notebook 01 does not list the presets {missing}"


@pytest.mark.xdist_group(BY_STEM["02"].stem)
def test_comparison_notebook_explains_every_column_it_prints(executed):
    nb = executed(BY_STEM["02"])
    columns = {name.partition(" [")[0] for line in _printed(nb) if line.startswith("controller ")
               for name in re.split(r"\s{2,}", line.strip())[1:]}
    assert {"Wk acc rms", "travel rms", "tyre load"} <= columns  # the parse found the table
    text = _markdown(nb)
    unexplained = sorted(c for c in columns if f"| {c} |" not in text)
    assert not unexplained, f"notebook 02 prints the columns {unexplained} without explaining them"
    assert "positive_work" in text


@pytest.mark.xdist_group(BY_STEM["03"].stem)
def test_identification_notebook_names_nrmse_in_every_table_of_errors(executed):
    tables = [o["data"]["text/html"] for o in _outputs(executed(BY_STEM["03"])) if "text/html" in o.get("data", {})]
    errors = [t for t in tables if "held" in t]  # the fits' tables, not the table of the measured tests
    assert len(errors) >= 4
    assert all("NRMSE [%]" in t for t in errors)


def test_there_is_a_notebook():
    assert any(p.stem.startswith("01-damper-models") for p in NOTEBOOKS)
