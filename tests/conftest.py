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

# Notebooks executed by nbmake inherit this: the interactive notebook falls back to static plots.
os.environ.setdefault("FLATDESIGN_HEADLESS", "1")
