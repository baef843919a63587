"""Shared fixtures: canonical plants and their derivations (derived once per session)."""

import os

import matplotlib
import pytest

matplotlib.use("Agg")


@pytest.fixture(scope="session")
def ddwmr_derivation():
    from flatdesign.plants import ddwmr
    return ddwmr.derivation()


@pytest.fixture(scope="session")
def dynamic_derivation():
    from flatdesign.plants import ddwmr_dynamic
    return ddwmr_dynamic.derivation()


@pytest.fixture
def replace_extras(monkeypatch):
    """``replace_extras(model, **fields)``: the model's ``PlantExtras`` with those fields replaced, for one test.

    ``PlantModel`` and ``PlantExtras`` are frozen: the new extras (validated like any) go into the
    model's instance dictionary, and monkeypatch puts the old ones back after the test.
    """
    import dataclasses

    def replace(model, **fields):
        monkeypatch.setitem(vars(model), "extras", dataclasses.replace(model.extras, **fields))
    return replace


# Notebooks executed by nbmake inherit this: the interactive notebook falls back to static plots.
os.environ.setdefault("FLATDESIGN_HEADLESS", "1")


# A per-test time limit that fails the test and keeps the xdist worker. pytest-timeout's "thread"
# method (pyproject.toml) ends the whole worker; it stays as the last resort, HARD_TIMEOUT_GRACE_S
# later, for code that never returns to the interpreter (a C loop). Before it, SIGALRM raises in the
# test's own frame, so the test fails with its stack and the worker runs the next test.
HARD_TIMEOUT_GRACE_S = 60


def _hard_timeout_s(item) -> float:
    marker = item.get_closest_marker("timeout")
    if marker is not None and marker.args:
        return float(marker.args[0])
    return float(item.config.getini("timeout") or 0)


class SoftTimeout(BaseException):
    """Raised in a test that ran past its time limit; a BaseException, as pytest's own ``Failed``, so no
    ``except Exception`` in the code under test swallows it."""


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    import signal
    import threading

    limit = _hard_timeout_s(item) - HARD_TIMEOUT_GRACE_S
    if limit <= 0 or threading.current_thread() is not threading.main_thread() or not hasattr(signal, "setitimer"):
        yield
        return

    def expire(signum, frame):
        raise SoftTimeout(f"{item.nodeid}: still running after its {limit:.0f} s limit (tests/conftest.py)")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, limit)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
