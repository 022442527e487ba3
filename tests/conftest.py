"""Test-wide settings.

Hypothesis runs derandomized (a registered profile, ``ci``, the default):
the same examples on every run, so a failure in CI is reproduced by running
the same test again. Deadlines are off: on a loaded 2-core machine a valid
example can take seconds, and the property tests bound their own time with
a wall-clock alarm where a hang is the failure. ``HYPOTHESIS_PROFILE=explore``
draws fresh random examples (and keeps a database) for a search by hand.
"""

import os

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("ci", derandomize=True, deadline=None, database=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("explore", deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


# -- fixtures shared by the test files (one per module, as each file had its own) --

@pytest.fixture(scope="module")
def car():
    """The thesis quarter car (Table 3-1)."""
    import mrsuspension as ms
    return ms.load_vehicle("thesis")


@pytest.fixture(scope="module")
def spencer():
    """Spencer's 1997 modified Bouc-Wen damper, 0-2.25 V."""
    import mrsuspension as ms
    return ms.load_damper("spencer1997")


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    """Run in an empty folder, figures without a display."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    return tmp_path


#: The memory a test machine is said to have [bytes], whatever this one has.
MACHINE = 8e9


@pytest.fixture
def small_machine(monkeypatch):
    """A machine with :data:`MACHINE` bytes available: every module's own
    reference to ``available_memory`` is replaced."""
    import sys
    for name, module in list(sys.modules.items()):
        if name.startswith("mrsuspension") and hasattr(module, "available_memory"):
            monkeypatch.setattr(module, "available_memory", lambda: MACHINE)


@pytest.fixture
def no_work(monkeypatch):
    """Make any equilibrium solve, integrator or root finder construction,
    road sampling, comparison run or thesis reproduction fail loudly: a
    refusal under it proves the check came before the work."""
    import casadi

    from mrsuspension import thesis
    from mrsuspension.control import comparison as compare
    from mrsuspension.simulation import simulator as simulation
    from mrsuspension.model.vehicle import QuarterCarModel

    def boom(*args, **kwargs):
        raise AssertionError("work started before the input was checked")
    monkeypatch.setattr(QuarterCarModel, "equilibrium", boom)
    monkeypatch.setattr(casadi, "integrator", boom)
    monkeypatch.setattr(casadi, "rootfinder", boom)
    monkeypatch.setattr(simulation, "sampled", boom)
    monkeypatch.setattr(compare, "run_tasks", boom)
    monkeypatch.setattr(compare, "closed_loop", boom)
    monkeypatch.setattr(thesis, "reproduce", boom)


@pytest.fixture(scope="module")
def passive():
    """The passive damper (a linear dashpot)."""
    import mrsuspension as ms
    return ms.load_damper("passive")


@pytest.fixture(scope="module")
def setting():
    """The comparison's and the tuner's default setting: the passenger car
    and Spencer's damper scaled to it."""
    import mrsuspension as ms
    return ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car")


@pytest.fixture
def hide_rich(monkeypatch):
    """A call after which ``import rich...`` fails for the rest of the test,
    as where rich is not installed (the command line's optional tables and
    progress bar)."""
    import builtins
    real = builtins.__import__

    def no_rich(name, *a, **kw):
        if name.startswith("rich"):
            raise ImportError(name)
        return real(name, *a, **kw)
    return lambda: monkeypatch.setattr(builtins, "__import__", no_rich)
