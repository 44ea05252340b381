"""The server-less Meshcat of ``--html``: the page it writes equals Drake's own
``Meshcat.StaticHtml()`` of the same recording (the reference: Drake's live Meshcat and
MeshcatVisualizer), message for message, and no server is started for ``--html``."""

import base64
import re

import msgpack
import numpy as np
import pytest
from pydrake.geometry import Box, Capsule, Cylinder, Mesh, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.perception import BaseField, Fields, PointCloud

from drake_mm.cli import main
from drake_mm.config import Scenario
from drake_mm.viz.recording import record_episodes
from drake_mm.viz.server import start_meshcat
from drake_mm.viz.static_meshcat import StaticMeshcat

_MESSAGE = re.compile(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]*)"\)')


def _messages(page: str) -> list:
    return [
        _normalise(msgpack.unpackb(base64.b64decode(m), strict_map_key=False))
        for m in _MESSAGE.findall(page)
    ]


def _normalise(x):
    """uuids are random per run; typed arrays compared as float32 values."""
    if isinstance(x, dict):
        return {k: _normalise(v) for k, v in x.items() if k not in ("uuid", "geometry", "material")}
    if isinstance(x, list):
        return [_normalise(v) for v in x]
    if isinstance(x, msgpack.ExtType):
        return (x.code, np.frombuffer(x.data, "<f4").tolist())
    if isinstance(x, float):
        return round(x, 12)
    return x


@pytest.fixture(scope="module")
def traces():
    from drake_mm.methods import MethodContext, get_method
    from drake_mm.scenes import sample_scenes

    sc = Scenario()
    scene = sample_scenes(sc.sampler, 4, 3)[3]
    return [get_method(m).build(MethodContext(scenario=sc)).trace(scene, 3) for m in ("pbp", "mdi")]


def test_page_equals_drakes_static_html_of_the_same_recording(traces):
    sc = Scenario()
    live = start_meshcat()
    static = StaticMeshcat()
    pages = []
    for m in (live, static):
        record_episodes(sc, traces, m, title="t")
        pages.append(m.StaticHtml())
    drake, ours = (_messages(p) for p in pages)
    assert len(drake) > 100  # two robots, paths, plans, one animation
    assert [(m["type"], m.get("path")) for m in ours] == [(m["type"], m.get("path")) for m in drake]
    for a, b in zip(ours, drake):
        assert a == b, (a.get("type"), a.get("path"))
    # Outside the messages the page is Drake's, byte for byte.
    assert _MESSAGE.sub("", pages[0]) == _MESSAGE.sub("", pages[1])


def test_primitives_lines_points_and_properties_equal_drakes():
    live, static = start_meshcat(), StaticMeshcat()
    cloud = PointCloud(5, Fields(BaseField.kXYZs | BaseField.kRGBs))
    cloud.mutable_xyzs()[:] = np.arange(15.0).reshape(3, 5) / 7
    cloud.mutable_rgbs()[:] = np.arange(15).reshape(3, 5) * 17
    X = RigidTransform(RotationMatrix.MakeZRotation(0.3), [0.1, -0.2, 0.3])
    for m in (live, static):
        m.SetObject("/s/box", Box(0.1, 0.2, 0.3), Rgba(0.2, 0.4, 0.6, 0.5))
        m.SetObject("/s/ball", Sphere(0.05), Rgba(1, 0, 0, 1))
        m.SetObject("/s/can", Cylinder(0.03, 0.2), Rgba(0.123, 0.456, 0.789, 1))
        m.SetObject("/s/pill", Capsule(0.02, 0.1))
        m.SetObject("/s/cloud", cloud, point_size=0.02)
        m.SetLine("/s/line", np.array([[0, 1, 2], [0, 1, 0], [0, 0, 1.0]]), 3.0, Rgba(0, 1, 0, 1))
        m.SetTransform("/s/box", X)
        m.SetProperty("/s/ball", "visible", False)
        m.SetProperty("/s/box", "color", [0.1, 0.2, 0.3, 1.0])
        m.SetObject("/gone/box", Box(1, 1, 1))
        m.Delete("/gone")
    assert _messages(static.StaticHtml()) == _messages(live.StaticHtml())


def test_bad_input_is_refused_by_name(tmp_path):
    m = StaticMeshcat()
    (tmp_path / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(TypeError, match="Mesh"):
        m.SetObject("/a", Mesh(str(tmp_path / "m.obj")))
    with pytest.raises(ValueError, match=r"\(3, N\)"):
        m.SetLine("/a", np.zeros((2, 4)))
    with pytest.raises(ValueError, match="absolute"):
        m.SetTransform("a", RigidTransform())


def test_html_mode_starts_no_server(tmp_path, monkeypatch, capsys):
    import drake_mm.viz.server

    def refuse(*args, **kwargs):
        raise AssertionError("--html must not start a Meshcat server")

    monkeypatch.setattr(drake_mm.viz.server, "start_meshcat", refuse)
    out = tmp_path / "plan.html"
    assert main(["show-plan", "--method", "pbp", "--scene", "0", "--html", str(out)]) == 0
    page = out.read_text()
    assert "listening" not in capsys.readouterr().err
    assert len(_messages(page)) > 50 and "set_animation" in str(_messages(page)[-1]["type"])
