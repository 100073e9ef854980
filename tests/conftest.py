"""Shared fixtures: the Puma loaded once, seeded RNGs, figures closed after each test."""

from __future__ import annotations

import os

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def pytest_sessionstart(session):
    """Build the dynamics generator and the Puma's library once (about 40 s the first time).

    Without a compiler the tests that need them skip, except in CI, where that is an error.
    """
    from puma_fuzzy.model import native

    try:
        native.build()
    except native.NativeBuildError:
        if IN_CI:
            raise


@pytest.fixture(scope="session")
def native_lib():
    """The Puma's generated dynamics, or skip (never in CI: see pytest_sessionstart)."""
    import puma_fuzzy
    from puma_fuzzy.model import native

    if not native.available():
        pytest.skip(native.status())
    return native.dynamics_for(puma_fuzzy.load_puma().model)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def puma():
    import puma_fuzzy

    return puma_fuzzy.load_puma()


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import matplotlib.pyplot as plt

    plt.close("all")


@pytest.fixture(scope="session")
def ur5():
    """example-robot-data UR5 as a puma_fuzzy Robot (about 1 s to load, once per session)."""
    import puma_fuzzy

    return puma_fuzzy.load_robot("ur5")


@pytest.fixture(scope="session")
def panda():
    """example-robot-data Panda (nq = 9 with its two finger joints), once per session."""
    import puma_fuzzy

    return puma_fuzzy.load_robot("panda", mimic="independent")  # finger 2 mimics 1


def pytest_collection_modifyitems(config, items):
    """Browser and notebook tests belong to the slow tier (``-m "not slow"`` is the fast one)."""
    for item in items:
        if item.get_closest_marker("browser") or item.get_closest_marker("notebook"):
            item.add_marker(pytest.mark.slow)
