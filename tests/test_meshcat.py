"""A headless Meshcat receives the scene, and a busy port is a clear error."""

import numpy as np
import pytest

from drake_mm.config import Scenario
from drake_mm.station import make_station
from drake_mm.stepped import SteppedScene
from drake_mm.viz.server import MeshcatPortError, animate_configurations, start_meshcat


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


def _listening_addresses(port: int) -> set[str]:
    """Local addresses (hex, as /proc/net/tcp{,6} write them) of sockets listening on port."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = open(table).read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.split(":")
            if state == "0A" and int(p, 16) == port:  # 0A: LISTEN
                found.add(addr)
    return found


def test_meshcat_listens_on_loopback_only():
    from drake_mm.viz.server import start_meshcat

    m = start_meshcat()
    addrs = _listening_addresses(m.port())
    assert addrs, "no listening socket found"
    assert addrs <= {"0100007F", "00000000000000000000000001000000"}, addrs  # 127.0.0.1, ::1


@pytest.mark.parametrize("port", [80, -1, 70000])
def test_bad_ports_are_clear_errors(port):
    from drake_mm.viz.server import MeshcatPortError, start_meshcat

    with pytest.raises(MeshcatPortError, match="1024-65535"):
        start_meshcat(port)


def test_host_flag_opens_meshcat_to_others_only_on_request(capsys):
    import argparse

    from drake_mm.cli import open_meshcat

    m = open_meshcat(argparse.Namespace(port=None, host="localhost"))
    assert capsys.readouterr().err == ""
    assert _listening_addresses(m.port()) <= {"0100007F", "00000000000000000000000001000000"}
    other = open_meshcat(argparse.Namespace(port=None, host="0.0.0.0"))
    assert "warning: Meshcat listens on 0.0.0.0" in capsys.readouterr().err
    assert "00000000" in _listening_addresses(other.port())
