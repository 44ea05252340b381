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
