"""Shared fixtures: one station per test module family (building one takes ~0.1 s)."""

import pytest

from drake_mm.config import Scenario
from drake_mm.station import make_station


@pytest.fixture(scope="session")
def scenario() -> Scenario:
    return Scenario()


@pytest.fixture(scope="session")
def station(scenario):
    return make_station(scenario)


@pytest.fixture(scope="session")
def irm(scenario):
    """The default-resolution IRM (built once, ~40 s on 2 cores, then read from the cache)."""
    from optimization.irm import load_or_build_irm

    return load_or_build_irm(scenario, progress=False)


@pytest.fixture(scope="session")
def planning(station, irm):
    from optimization.planners import PlanningContext

    return PlanningContext.create(station, irm)


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread():
    """Small MLPs run fastest single-threaded, and tests share the machine's 2 cores."""
    import torch

    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def kin(station):
    from drake_mm.kinematics import Kinematics

    return Kinematics(station)


@pytest.fixture(scope="session")
def checker(station):
    from drake_mm.collision import CollisionChecker

    return CollisionChecker(station)


def pytest_collection_modifyitems(config, items):
    """Without Debian's chromium the browser tests are skipped with the command that installs
    it (``make test`` installs it where it may); under ``CI=true`` they run, and fail."""
    import os
    import shutil

    if (
        os.environ.get("CI") == "true"
        or shutil.which("chromium")
        or shutil.which("chromium-browser")
    ):
        return
    skip = pytest.mark.skip(
        reason="Debian's chromium is missing: run 'sudo apt-get install chromium' "
        "(make test installs it when run as root)"
    )
    for item in items:
        if "browser" in item.keywords:
            item.add_marker(skip)
