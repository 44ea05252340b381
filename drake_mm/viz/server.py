"""Meshcat helpers: start a server with a clear error on a busy port, animate configurations,
and write self-contained HTML recordings."""

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams, Rgba, Sphere
from pydrake.math import RigidTransform

from drake_mm.station import Station


class MeshcatPortError(RuntimeError):
    """The requested Meshcat port cannot be opened."""


def start_meshcat(port: int | None = None, host: str = "localhost") -> Meshcat:
    """A Meshcat server on ``port`` (None: the first free port from 7000), listening on
    ``host`` only (default localhost: nothing outside this machine can reach it).

    Raises:
        MeshcatPortError: the port is busy or not in 1024-65535.
    """
    if port is not None and not 1024 <= int(port) <= 65535:
        raise MeshcatPortError(f"Meshcat port must be in 1024-65535, got {port}")
    params = MeshcatParams()
    params.host = host
    if port is not None:
        params.port = int(port)
    try:
        return Meshcat(params)
    except RuntimeError as e:
        where = f"port {port}" if port is not None else "any port in 7000-7099"
        raise MeshcatPortError(f"Meshcat could not listen on {where} (busy?): {e}") from None


def animate_configurations(
    station: Station, frames: Sequence[np.ndarray], seconds_per_frame: float = 1.0
) -> None:
    """Records the plant at each full configuration (shape (n_q,)) as a Meshcat animation.

    The station must have been built with a Meshcat; the recording replaces any earlier one.
    """
    if station.meshcat is None or station.visualizer is None:
        raise ValueError("the station was built without a Meshcat")
    vis = station.visualizer
    vis.DeleteRecording()
    vis.StartRecording(set_transforms_while_recording=False)
    context = station.diagram.CreateDefaultContext()
    plant_context = station.plant.GetMyMutableContextFromRoot(context)
    for k, q in enumerate(frames):
        station.plant.SetPositions(plant_context, q)
        context.SetTime(k * seconds_per_frame)
        station.diagram.ForcedPublish(context)
    vis.StopRecording()
    vis.PublishRecording()


def draw_points(
    meshcat: Meshcat, path: str, p_W: np.ndarray, rgba: Rgba, radius: float = 0.01
) -> None:
    """Small spheres at points p_W, shape (N, 3)."""
    for i, p in enumerate(np.atleast_2d(p_W)):
        meshcat.SetObject(f"{path}/{i}", Sphere(radius), rgba)
        meshcat.SetTransform(f"{path}/{i}", RigidTransform(np.asarray(p, float)))


def write_html(meshcat: Meshcat, path: str | Path) -> Path:
    """Writes the self-contained HTML of the current Meshcat scene (opens with no server)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(meshcat.StaticHtml())
    tmp.replace(path)
    return path
