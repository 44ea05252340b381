"""A Meshcat scene that is only ever written to a file: no server, no port, no socket.

:class:`StaticMeshcat` keeps the scene tree the way Drake's :class:`~pydrake.geometry.Meshcat`
does (objects, transforms, properties, one animation) and writes the same self-contained page
as ``Meshcat.StaticHtml()``: Drake's own ``meshcat.html`` and ``meshcat.js`` with the scene's
messages inlined. The messages are the ones Drake's server would send (three.js JSON in
msgpack; ``tests/test_static_meshcat.py`` compares them with Drake's, message for message), so
a page written here plays in the browser exactly as one written through a live Meshcat.

Only what the recordings use is implemented: boxes, spheres, cylinders and capsules, line
strips, point clouds, transforms, properties, deletion, and a transform animation. A station
built with a :class:`StaticMeshcat` draws its illustration geometry through
:meth:`StaticMeshcat.publish_station` instead of a ``MeshcatVisualizer``.
"""

from __future__ import annotations

import base64
import math
import uuid
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
from pydrake.geometry import Box, Capsule, Cylinder, Rgba, Role, Sphere
from pydrake.math import RigidTransform, RotationMatrix

# Drake's defaults (geometry/meshcat.cc and MeshcatVisualizerParams).
DEFAULT_RGBA = (0.9, 0.9, 0.9, 1.0)
LOOP_REPEAT = 2201  # THREE.LoopRepeat
_FLOAT32_ARRAY = 0x17  # meshcat's msgpack extension type for a Float32Array
_Y_UP_TO_Z_UP = RotationMatrix.MakeXRotation(math.pi / 2)  # three.js cylinders run along y


def _matrix(X: RigidTransform) -> list[float]:
    return [float(v) for v in X.GetAsMatrix4().T.reshape(-1)]


def _color(rgba: Sequence[float]) -> int:
    r, g, b = (int(255 * float(c)) for c in rgba[:3])
    return (r << 16) | (g << 8) | b


def material_hex(rgba: Sequence[float]) -> str:
    """ "#RRGGBB" of the material colour Meshcat sends for an (r, g, b[, a]) in [0, 1]: what
    the viewer renders for a geometry of that colour (the viewer reads it as sRGB)."""
    return f"#{_color(rgba):06X}"


def _float32(a: np.ndarray) -> msgpack.ExtType:
    return msgpack.ExtType(_FLOAT32_ARRAY, np.asarray(a, "<f4").tobytes(order="F"))


def _rgba(rgba: Rgba | Sequence[float] | None) -> tuple[float, float, float, float]:
    if rgba is None:
        return DEFAULT_RGBA
    if isinstance(rgba, Rgba):
        return (rgba.r(), rgba.g(), rgba.b(), rgba.a())
    r, g, b, a = (float(c) for c in rgba)
    return (r, g, b, a)


def _object(geometry: dict, material: dict, kind: str, matrix: list[float]) -> dict:
    geometry["uuid"] = str(uuid.uuid4())
    material["uuid"] = str(uuid.uuid4())
    return {
        "metadata": {"type": "Object", "version": 4.5},
        "geometries": [geometry],
        "materials": [material],
        "object": {
            "uuid": str(uuid.uuid4()),
            "type": kind,
            "geometry": geometry["uuid"],
            "material": material["uuid"],
            "matrix": matrix,
        },
    }


def _phong(rgba: tuple[float, float, float, float]) -> dict:
    return {
        "type": "MeshPhongMaterial",
        "color": _color(rgba),
        "vertexColors": False,
        "linewidth": 1.0,
        "opacity": rgba[3],
        "reflectivity": 0.5,
        "side": 2,
        "transparent": rgba[3] != 1.0,
        "wireframe": False,
        "wireframeLineWidth": 1.0,
    }


def shape_object(shape: Any, rgba: tuple[float, float, float, float]) -> dict:
    """The three.js object Drake's Meshcat sends for a primitive shape."""
    identity = _matrix(RigidTransform())
    along_z = _matrix(RigidTransform(_Y_UP_TO_Z_UP))
    if isinstance(shape, Box):
        geometry = {
            "type": "BoxGeometry",
            "width": shape.width(),
            "height": shape.depth(),
            "depth": shape.height(),
        }
        return _object(geometry, _phong(rgba), "Mesh", identity)
    if isinstance(shape, Sphere):
        geometry = {
            "type": "SphereGeometry",
            "radius": shape.radius(),
            "widthSegments": 20.0,
            "heightSegments": 20.0,
        }
        return _object(geometry, _phong(rgba), "Mesh", identity)
    if isinstance(shape, Cylinder):
        geometry = {
            "type": "CylinderGeometry",
            "radiusBottom": shape.radius(),
            "radiusTop": shape.radius(),
            "height": shape.length(),
            "radialSegments": 50.0,
        }
        return _object(geometry, _phong(rgba), "Mesh", along_z)
    if isinstance(shape, Capsule):
        geometry = {
            "type": "CapsuleGeometry",
            "radius": shape.radius(),
            "height": shape.length(),
            "radialSegments": 20.0,
            "capSegments": 10.0,
        }
        return _object(geometry, _phong(rgba), "Mesh", along_z)
    raise TypeError(f"StaticMeshcat cannot draw a {type(shape).__name__}")


class _Node:
    __slots__ = ("children", "object", "properties", "transform")

    def __init__(self) -> None:
        self.object: dict | None = None
        self.transform: list[float] | None = None
        self.properties: dict[str, Any] = {}
        self.children: dict[str, _Node] = {}


def _split(path: str) -> list[str]:
    if not path.startswith("/"):
        raise ValueError(f"Meshcat paths are absolute, got {path!r}")
    return [p for p in path.split("/") if p]


class StaticMeshcat:
    """Drake's Meshcat API subset of the recordings, kept in memory and written as a page."""

    def __init__(self) -> None:
        self._root = _Node()
        self._animation: dict | None = None

    # -- the scene tree ----------------------------------------------------------------------
    def _node(self, path: str) -> _Node:
        node = self._root
        for part in _split(path):
            node = node.children.setdefault(part, _Node())
        return node

    def SetObject(
        self,
        path: str,
        shape: Any,
        rgba: Rgba | Sequence[float] | None = None,
        *,
        point_size: float = 0.001,
    ) -> None:
        """A primitive shape, or a :class:`~pydrake.perception.PointCloud` (xyz, optional
        rgb) drawn as points of ``point_size``."""
        colour = _rgba(rgba)
        if hasattr(shape, "xyzs"):
            xyz = np.asarray(shape.xyzs(), float)
            attributes = {"position": self._attribute(xyz)}
            if shape.has_rgbs():
                attributes["color"] = self._attribute(np.asarray(shape.rgbs(), float) / 255.0)
            geometry = {"type": "BufferGeometry", "data": {"attributes": attributes}}
            material = {
                "type": "PointsMaterial",
                "color": _color(colour),
                "vertexColors": bool(shape.has_rgbs()),
                "opacity": colour[3],
                "size": float(point_size),
                "transparent": colour[3] != 1.0,
            }
            obj = _object(geometry, material, "Points", _matrix(RigidTransform()))
        else:
            obj = shape_object(shape, colour)
        self._node(path).object = {"type": "set_object", "path": path, "object": obj}

    @staticmethod
    def _attribute(values: np.ndarray) -> dict:
        return {
            "itemSize": 3,
            "type": "Float32Array",
            "array": _float32(values),
            "normalized": False,
        }

    def SetLine(
        self,
        path: str,
        vertices: np.ndarray,
        line_width: float = 1.0,
        rgba: Rgba | Sequence[float] | None = None,
    ) -> None:
        """A line strip through the columns of ``vertices`` (3, N)."""
        vertices = np.asarray(vertices, float)
        if vertices.ndim != 2 or vertices.shape[0] != 3:
            raise ValueError(f"SetLine needs vertices of shape (3, N), got {vertices.shape}")
        colour = _rgba(rgba)
        geometry = {
            "type": "BufferGeometry",
            "data": {"attributes": {"position": self._attribute(vertices)}},
        }
        material = {
            "type": "LineBasicMaterial",
            "color": _color(colour),
            "vertexColors": False,
            "linewidth": float(line_width),
        }
        obj = _object(geometry, material, "Line", _matrix(RigidTransform()))
        self._node(path).object = {"type": "set_object", "path": path, "object": obj}

    def SetTransform(self, path: str, X_ParentPath: RigidTransform) -> None:
        self._node(path).transform = _matrix(X_ParentPath)

    def SetProperty(self, path: str, property: str, value: Any) -> None:
        if isinstance(value, np.ndarray):
            value = value.tolist()
        self._node(path).properties[property] = value

    def Delete(self, path: str = "/") -> None:
        """Removes ``path`` and everything below it (``/`` clears the scene)."""
        parts = _split(path)
        if not parts:
            self._root = _Node()
            self._animation = None
            return
        node = self._root
        for part in parts[:-1]:
            if part not in node.children:
                return
            node = node.children[part]
        node.children.pop(parts[-1], None)

    # -- animation ---------------------------------------------------------------------------
    def SetTransformAnimation(
        self,
        keyframes: Mapping[str, Iterable[tuple[int, RigidTransform]]],
        fps: float,
        *,
        repetitions: int = 1_000_000,
    ) -> None:
        """One looping, autoplaying clip: for each path, (frame, pose) keyframes, as Drake's
        ``MeshcatAnimation.SetTransform`` records them (position and quaternion tracks; a
        later pose at the same frame replaces the earlier one; paths and keys in order)."""
        animations = []
        for path, keys in sorted(keyframes.items()):
            positions, quaternions = [], []
            by_frame = {int(frame): X for frame, X in keys}
            for frame, X in sorted(by_frame.items()):
                q = X.rotation().ToQuaternion()
                positions.append({"time": int(frame), "value": [float(v) for v in X.translation()]})
                quaternions.append({"time": int(frame), "value": [q.x(), q.y(), q.z(), q.w()]})
            tracks = [
                {"name": ".position", "type": "vector3", "keys": positions},
                {"name": ".quaternion", "type": "quaternion", "keys": quaternions},
            ]
            animations.append(
                {"path": path, "clip": {"fps": float(fps), "name": "default", "tracks": tracks}}
            )
        self._animation = {
            "type": "set_animation",
            "animations": animations,
            "options": {
                "play": True,
                "loopMode": LOOP_REPEAT,
                "repetitions": int(repetitions),
                "clampWhenFinished": True,
            },
        }

    # -- stations ----------------------------------------------------------------------------
    def publish_station(self, station, plant_context, prefix: str) -> None:
        """Draws the station's illustration geometry under ``/drake/<prefix>`` at the poses of
        ``plant_context``, with the paths, colours and properties Drake's
        ``MeshcatVisualizer`` gives them."""
        from pydrake.multibody.tree import BodyIndex

        plant, inspector = station.plant, station.scene_graph.model_inspector()
        root = f"/drake/{prefix}"
        self.SetProperty(root, "visible", True)
        for b in range(plant.num_bodies()):
            body = plant.get_body(BodyIndex(b))
            fid = plant.GetBodyFrameIdIfExists(body.index())
            if fid is None:
                continue
            geometries = inspector.GetGeometries(fid, Role.kIllustration)
            if not geometries:
                continue
            frame_path = f"{root}/{inspector.GetName(fid).replace('::', '/')}"
            if fid != inspector.world_frame_id():
                self.SetTransform(frame_path, plant.EvalBodyPoseInWorld(plant_context, body))
            for gid in geometries:
                path = f"{frame_path}/{inspector.GetName(gid).replace('::', '/')}"
                props = inspector.GetIllustrationProperties(gid)
                colour = DEFAULT_RGBA
                if props is not None and props.HasProperty("phong", "diffuse"):
                    colour = _rgba(props.GetProperty("phong", "diffuse"))
                self.SetObject(path, inspector.GetShape(gid), colour)
                self.SetTransform(path, inspector.GetPoseInFrame(gid))
                self.SetProperty(path, "modulated_opacity", 1.0)

    # -- output ------------------------------------------------------------------------------
    def messages(self) -> list[dict]:
        """The scene as Drake's StaticHtml orders it: depth first, children by name; at each
        node its object, transform, then properties by name; the animation last."""
        out: list[dict] = []

        def walk(node: _Node, path: str) -> None:
            if node.object is not None:
                out.append(node.object)
            if node.transform is not None:
                out.append({"type": "set_transform", "path": path, "matrix": node.transform})
            for name in sorted(node.properties):
                out.append(
                    {
                        "type": "set_property",
                        "path": path,
                        "property": name,
                        "value": node.properties[name],
                    }
                )
            for name in sorted(node.children):
                walk(node.children[name], f"{path}/{name}")

        for name in sorted(self._root.children):
            walk(self._root.children[name], f"/{name}")
        if self._animation is not None:
            out.append(self._animation)
        return out

    def StaticHtml(self) -> str:
        """The self-contained page: Drake's viewer with this scene inlined."""
        share = _drake_share()
        page = (share / "meshcat.html").read_text()
        script = '<script type="text/javascript" src="meshcat.js"></script>'
        if script not in page:
            raise RuntimeError(f"unexpected {share / 'meshcat.html'}: no {script}")
        js = (share / "meshcat.js").read_text()
        page = page.replace(script, '<script type="text/javascript">' + js + "</script>", 1)
        begin, end = "<!-- CONNECTION BLOCK BEGIN -->", "<!-- CONNECTION BLOCK END -->"
        i, j = page.find(begin), page.find(end)
        if i < 0 or j < i:
            raise RuntimeError(f"unexpected {share / 'meshcat.html'}: no connection block")
        # As Drake writes it: no mesh assets here, so the URL table stays empty.
        commands = _ASSETS + "".join(
            'fetch("data:application/octet-binary;base64,'
            + base64.b64encode(msgpack.packb(m, use_bin_type=True)).decode()
            + '")\n    .then(res => res.arrayBuffer())\n'
            "    .then(buffer => viewer.handle_command_bytearray(new Uint8Array(buffer)));\n\n"
            for m in self.messages()
        )
        return page[:i] + commands.rstrip("\n") + page[j + len(end) :]


_ASSETS = """casAssets = {};

          MeshCat.THREE.DefaultLoadingManager.setURLModifier(url => {
              if (url in casAssets) {
                  return casAssets[url];
              }
              return url;
          });

"""


def _drake_share() -> Path:
    import pydrake

    share = Path(pydrake.__file__).parent / "share" / "drake" / "geometry"
    if not (share / "meshcat.js").is_file():
        raise RuntimeError(f"Drake's Meshcat viewer is missing from {share}")
    return share
