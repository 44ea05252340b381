"""A headless Meshcat receives the scene, and a busy port is a clear error."""

import numpy as np
import pytest

from drake_mm.config import Scenario
from drake_mm.station import make_station
from drake_mm.stepped import SteppedScene
from drake_mm.viz import MeshcatPortError, animate_configurations, start_meshcat


@pytest.fixture(scope="module")
def meshcat():
    return start_meshcat()


def test_headless_meshcat_receives_the_scene(meshcat):
    station = make_station(Scenario(), meshcat)
    scene = SteppedScene(station)
    scene.reset(base_pose=(2.0, 0.0, np.pi))
    scene.step(0.1, 0.0)
    scene.publish()
    for path in (
        "/drake/visualizer/mobile_base",
        "/drake/visualizer/ur5e",
        "/drake/visualizer/table",
        "/drake/visualizer/object",
        "/drake/visualizer/gripper",
    ):
        assert meshcat.HasPath(path), path
    q = station.full_q((2.0, 0.0, np.pi), station.scenario.arm.tucked)
    animate_configurations(station, [q, q])
    assert "animation" in meshcat.StaticHtml().lower()


def test_busy_port_is_a_clear_error(meshcat):
    with pytest.raises(MeshcatPortError, match=f"port {meshcat.port()}"):
        start_meshcat(meshcat.port())
