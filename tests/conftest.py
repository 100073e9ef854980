"""Shared fixtures: the Puma loaded once, seeded RNGs, figures closed after each test."""

from __future__ import annotations

import os
import subprocess

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


# Compiled in a child while the parent builds the dynamics generator (g++, one core): numba's
# on-disk cache then serves the kernel, its stages and the fuzzy engine to every test. The
# child runs without the generated dynamics (PUMA_FUZZY_NATIVE=0): the compiled functions and
# their types are the same, only the plant is reached through the Python bindings.
_WARM_UP = """
import numpy as np
import puma_fuzzy as pf
robot = pf.load_puma()
for ctrl in (pf.fuzzy_ctc(robot), pf.classical_ctc(robot), pf.pd_gravity(robot)):
    pf.simulate(robot, ctrl, "paper", 0.01, 1e-3, progress=False)
pf.simulate(robot, pf.fuzzy_ctc(robot), "paper", 0.01, 1e-3, integrator="rk4", control="zoh",
            noise=pf.MeasurementNoise(1e-4, 1e-3, seed=1), progress=False)
pf.simulate_batch([robot, robot], pf.fuzzy_ctc(robot), "paper", 0.01, 1e-3, progress=False)
from puma_fuzzy.control.stacked import StackedScheduler  # the stages compiled at first use
for ctrl in (
    pf.sliding_mode_ctc(robot),
    pf.fuzzy_ctc(robot, scheduler=pf.paper_scheduler(tabulate=False)),
    pf.fuzzy_ctc(robot, scheduler=StackedScheduler([pf.paper_scheduler()] * 2, sizes=[1, 1])),
):
    pf.simulate_batch([robot, robot], ctrl, "paper", 0.01, 1e-3, progress=False)
pf.simulate(robot, pf.fuzzy_ctc(robot), "paper", 0.01, 1e-3, control="zoh", control_dt=2e-3,
            sensor=pf.Sensor(4096, "difference", 50.0, delay=1), progress=False)


class Own(type(pf.classical_ctc(robot))):  # a user's torque(): the Python-callback law
    def torque(self, t, q, v, q_d, v_d, a_d):
        return super().torque(t, q, v, q_d, v_d, a_d)


pf.simulate(robot, Own(robot), "paper", 0.01, 1e-3, progress=False)
z = np.zeros((4000, 3))
for rows in (z, z[:2]):  # the scheduler's parallel and serial kernels
    pf.fuzzy_ctc(robot).scheduler.gains(rows, rows)
"""


def _start_warm_up():
    """Start the child that fills numba's cache; None when it cannot start."""
    import sys

    import puma_fuzzy

    env = {**os.environ, "PUMA_FUZZY_NATIVE": "0", "PYTHONWARNINGS": "ignore"}
    root = os.path.dirname(os.path.dirname(puma_fuzzy.__file__))  # the package the tests import
    code = f"import sys; sys.path.insert(0, {root!r})\n{_WARM_UP}"
    try:
        return subprocess.Popen([sys.executable, "-c", code], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    except OSError:
        return None


_WARMING: list = []  # the warm-up child, while it runs


def _numba_cache_cold():
    """Tell whether numba's cache holds no kernel for the package's current source."""
    try:
        from puma_fuzzy.sim import kernel

        return not kernel.advance._cache._cache_file._load_index()  # {} when stale or missing
    except Exception:  # numba's internals moved: assume warm (no child)
        return False


def pytest_sessionstart(session):
    """Build the dynamics generator and the Puma's library once (about 40 s the first time).

    Meanwhile, when the generator is to be built or numba's cache holds no kernel for the
    current source, a child compiles the kernel into numba's cache (about 70 s the first
    time): the tests start when the build is done, on the core the compiler leaves, and load
    from the cache what the child has written by then (numba writes its cache files whole).
    Without a compiler the tests that need the build skip, except in CI, where that is an
    error.

    Under pytest-xdist (the README's command runs ``-n auto``) this runs first in the
    controller, before any worker starts; the controller then waits for the child, so that
    the workers load the kernel from the cache instead of each compiling it again.
    """
    from puma_fuzzy.model import native
    from puma_fuzzy.model import native_cache as cache

    try:  # a fresh machine: the generator is to be built, numba's cache is likely empty too
        fresh = cache.damage(native.generator_path()) is not None
    except native.NativeBuildError:
        fresh = False
    fresh = fresh or _numba_cache_cold()  # say, the package's compiled code was just edited
    warm = _start_warm_up() if fresh else None
    if warm is not None:
        _WARMING.append(warm)
    try:
        native.build()
    except native.NativeBuildError:
        if IN_CI:
            raise
    if warm is not None and session.config.pluginmanager.has_plugin("dsession"):
        try:
            warm.wait(timeout=300)
        except subprocess.TimeoutExpired:  # the workers compile what they still need
            pass


def pytest_sessionfinish(session, exitstatus):
    """Stop the warm-up child if it still runs (a short session); say if it failed."""
    for warm in _WARMING:
        if warm.poll() is None:
            warm.kill()
            warm.wait()
        elif warm.returncode != 0:  # the tests compiled what they needed themselves
            print(f"conftest: the numba warm-up child exited with {warm.returncode}")
    _WARMING.clear()


@pytest.fixture(scope="module", autouse=True)
def _module_chunk_length(request):
    """A module that sets ``CHUNK_MAX`` runs with chunks of at most that many steps.

    Single runs take chunks of up to 10 000 steps (``sim.core.CHUNK_MAX``); the tests of
    what crosses a chunk boundary (control updates, noise blocks, the sensor state, a stop at
    a boundary) use short runs with 1000-step chunks instead.
    """
    from puma_fuzzy.sim import core

    steps = getattr(request.module, "CHUNK_MAX", None)
    if steps is None:
        yield
        return
    default, core.CHUNK_MAX = core.CHUNK_MAX, int(steps)
    try:
        yield
    finally:
        core.CHUNK_MAX = default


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
