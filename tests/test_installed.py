"""The package as a user installs it, not the source tree.

``pytest`` from a clone imports the clone's ``mrsuspension/`` and finds the
clone's ``models/`` first. Here the wheel is built, installed into a folder
of its own, and run from outside the clone: its presets are the ones
shipped inside it, and its command line works.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The wheel, and a folder it is installed in (dependencies come from this environment)."""
    tmp = tmp_path_factory.mktemp("wheel")
    # build from a copy, so the build leaves nothing in the clone
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, src / name)
    for name in ("mrsuspension", "models", "identification"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp / "dist"),
                            str(src)], capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr[-3000:]
    wheel = next((tmp / "dist").glob("mrsuspension-*.whl"))
    site = tmp / "site"
    inst = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site),
                           str(wheel)], capture_output=True, text=True, timeout=600)
    assert inst.returncode == 0, inst.stderr[-3000:]
    return wheel, site, tmp


def _run(site, cwd, *args):
    env = {**os.environ, "PYTHONPATH": str(site), "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def test_the_wheel_ships_every_preset(installed):
    wheel, _, _ = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = sorted(p.relative_to(ROOT / "models").as_posix() for p in (ROOT / "models").rglob("*.toml"))
    assert shipped, "no presets in models/"
    for rel in shipped:
        member = f"mrsuspension/_models/{rel}"
        assert member in names, f"{rel} is not in the wheel"
        assert zipfile.ZipFile(wheel).read(member) == (ROOT / "models" / rel).read_bytes(), rel


def test_the_installed_copy_finds_its_own_presets(installed):
    _, site, tmp = installed
    code = ("import mrsuspension as ms, mrsuspension.model.presets as p; "
            "print(ms.__file__); print(p.models_dir()); "
            "print(sorted(x.name for x in ms.list_presets()))")
    out = _run(site, tmp, "-c", code)
    assert out.returncode == 0, out.stderr
    module, models, names = out.stdout.strip().splitlines()
    assert Path(module).resolve().is_relative_to(site.resolve()), module
    assert Path(models).resolve() == (site / "mrsuspension" / "_models").resolve()
    for name in ("thesis", "spencer1997", "thesis-bingham", "passive"):
        assert name in names


def test_the_installed_command_line_runs(installed):
    _, site, tmp = installed
    out = _run(site, tmp, "-m", "mrsuspension", "simulate", "--duration", "0.5", "--no-plot",
               "--json", str(tmp / "run.json"))
    assert out.returncode == 0, out.stderr
    assert "body_acceleration_wk_rms" in out.stdout
    assert (tmp / "run.json").stat().st_size > 1000
    assert "_models" not in out.stderr and "Traceback" not in out.stderr


def test_the_installed_copy_reads_its_own_sine_tests(installed):
    """The measured tests ship in the wheel, with their licence."""
    wheel, site, tmp = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "mrsuspension/_sine_tests/LICENSE" in names and "mrsuspension/_sine_tests/README.md" in names
    code = ("from mrsuspension.identify.data import sine_tests, sine_tests_folder; "
            "print(sine_tests_folder()); print(len(sine_tests()))")
    out = _run(site, tmp, "-c", code)
    assert out.returncode == 0, out.stderr
    folder, count = out.stdout.strip().splitlines()
    assert Path(folder).resolve().is_relative_to(site.resolve()) and count == "10"
