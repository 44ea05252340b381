"""Inverse reachability map (IRM): IK sets over a grid of base poses in the object frame.

The grid covers base positions on an annulus around the object (default 2 cm, 5 deg). Each cell
is computed with the fast IK-set path (analytic branches, then Drake SceneGraph collision
checks); only cells with a non-empty IK set are stored, with their IK count per grasp, best
Yoshikawa manipulability and solutions. Maps are cached on disk under a content hash of the
robot model, collision filters, grasp set and grid, written atomically and verified on load.

The object frame O here is the object's frame on the table top; a cell's pose (x, y, theta) is
the planar pose of the base frame B in O. For an object estimate X_WO the valid base poses in
the world are X_WO * X_OB (see :meth:`Irm.to_world`).

The map is foundation: the model-based planners query it (``optimization.irm``, their public
name for this module, re-exports it) and the learned layers' training reads it for layer 1's
shaped reward (:mod:`rl.reach`), neither importing the other.
"""

import dataclasses as dc
import hashlib
import json
import multiprocessing as mp
import os
import time
import warnings
from pathlib import Path

import numpy as np

from drake_mm.collision import CollisionChecker
from drake_mm.config import IrmConfig, Scenario
from drake_mm.distributed import cap_workers
from drake_mm.models import models_dir
from drake_mm.se2 import compose, planar_to_matrix
from drake_mm.station import _FILTER_GROUPS, Station, make_station
from drake_mm.ur_kinematics import analytic_ik, ur_manipulability

IRM_FORMAT = 1
_ARRAYS = (
    "poses",
    "counts",
    "best_manipulability",
    "best_q",
    "sol_offsets",
    "solutions",
    "sol_grasp",
)


class IrmCacheError(RuntimeError):
    """A cached map that is corrupt, stale or inconsistent."""


@dc.dataclass
class Irm:
    """An inverse reachability map (cells with |IK| > 0 only).

    Attributes:
        poses: Base poses (x, y, theta) in the object frame, shape (M, 3).
        counts: IK solutions per grasp, shape (M, G), uint8.
        best_manipulability: Best Yoshikawa manipulability over the cell's solutions, (M,).
        best_q: The solution with that manipulability, shape (M, 6).
        sol_offsets: Cell i's solutions are solutions[sol_offsets[i]:sol_offsets[i + 1]].
        solutions: All solutions, shape (S, 6), rad.
        sol_grasp: Grasp index of each solution, shape (S,).
        grasp_names: Names of the grasps (column order of counts).
        grid: The grid configuration the map was built on.
        cells_total: Number of grid cells evaluated (including empty ones).
        key: Content hash the map was built for.
        build_seconds: Wall time of the build.
    """

    poses: np.ndarray
    counts: np.ndarray
    best_manipulability: np.ndarray
    best_q: np.ndarray
    sol_offsets: np.ndarray
    solutions: np.ndarray
    sol_grasp: np.ndarray
    grasp_names: list[str]
    grid: dict
    cells_total: int
    key: str
    build_seconds: float = 0.0

    @property
    def total_counts(self) -> np.ndarray:
        """|IK| of every stored cell, shape (M,)."""
        return self.counts.sum(axis=1).astype(int)

    def __len__(self) -> int:
        return len(self.poses)

    def to_world(self, object_pose: np.ndarray) -> np.ndarray:
        """Cell poses as base poses in W for an object at planar pose (x, y, yaw), shape (M, 3)."""
        return compose(np.asarray(object_pose, float)[None, :], self.poses)

    def cell_solutions(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(solutions (k, 6), grasp index (k,)) of cell i."""
        a, b = self.sol_offsets[i], self.sol_offsets[i + 1]
        return self.solutions[a:b].astype(float), self.sol_grasp[a:b].astype(int)


# -- grid and key ---------------------------------------------------------------------------
def grid_poses(cfg: IrmConfig) -> np.ndarray:
    """All grid base poses (x, y, theta) in the object frame, shape (P, 3)."""
    n = int(np.floor(cfg.radius_max / cfg.position_step))
    ticks = np.arange(-n, n + 1) * cfg.position_step
    X, Y = np.meshgrid(ticks, ticks, indexing="ij")
    r = np.hypot(X, Y)
    keep = (r >= cfg.radius_min) & (r <= cfg.radius_max)
    xy = np.column_stack([X[keep], Y[keep]])
    yaws = np.deg2rad(np.arange(-180.0, 180.0 - 1e-9, cfg.yaw_step_deg))
    return np.column_stack([np.repeat(xy, len(yaws), axis=0), np.tile(yaws, len(xy))])


def _grid_dict(cfg: IrmConfig) -> dict:
    return {
        "position_step": cfg.position_step,
        "yaw_step_deg": cfg.yaw_step_deg,
        "radius_min": cfg.radius_min,
        "radius_max": cfg.radius_max,
    }


def irm_key(scenario: Scenario) -> str:
    """Content hash of everything a map depends on: models, filters, grasps, grid, format."""
    h = hashlib.sha256()
    h.update(f"irm-format-{IRM_FORMAT}".encode())
    for path in sorted(models_dir().glob("*")):
        if path.suffix in (".urdf", ".sdf", ".yaml", ".xml"):
            h.update(path.name.encode())
            h.update(path.read_bytes())
    h.update(repr(_FILTER_GROUPS).encode())
    h.update(scenario.directives.encode())
    h.update(json.dumps([dc.asdict(g) for g in scenario.grasps], sort_keys=True).encode())
    h.update(json.dumps(_grid_dict(scenario.irm), sort_keys=True).encode())
    return h.hexdigest()


# -- build ----------------------------------------------------------------------------------
def base_overlaps_table(station: Station, poses: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Whether the footprint box at base poses (N, 3) (relative to the table centre) overlaps
    the table cylinder grown by ``margin``; exact box-circle test, shape (N,)."""
    poses = np.atleast_2d(poses)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    # Table centre (origin) in the base frame.
    u = -(c * poses[:, 0] + s * poses[:, 1])
    w = -(-s * poses[:, 0] + c * poses[:, 1])
    a, b = station.footprint[0] / 2, station.footprint[1] / 2
    du, dw = np.maximum(np.abs(u) - a, 0.0), np.maximum(np.abs(w) - b, 0.0)
    return np.hypot(du, dw) < station.table_radius + margin


def _dedupe_rows(q: np.ndarray, tol: float) -> np.ndarray:
    if len(q) < 2:
        return q
    diff = np.abs(np.mod(q[:, None] - q[None] + np.pi, 2 * np.pi) - np.pi).max(axis=-1)
    return q[~np.tril(diff <= tol, -1).any(axis=1)]


def _build_chunk(station: Station, poses: np.ndarray) -> dict:
    """IK sets of a chunk of grid poses (object at the origin of the table top, yaw 0)."""
    G = len(station.X_OG)
    X_OF = np.stack([(X_OG @ station.X_FT.inverse()).GetAsMatrix4() for X_OG in station.X_OG])
    X_AB = station.X_BA.inverse().GetAsMatrix4()
    X_WTop = station.X_WTop.GetAsMatrix4()
    checker = CollisionChecker(station)
    plant, ctx = station.plant, checker.plant_context
    base_instance = plant.GetModelInstanceByName("mobile_base")
    plant.SetPositions(ctx, plant.GetModelInstanceByName("object"), np.zeros(3))
    tol = station.scenario.ik.duplicate_tolerance

    free = ~base_overlaps_table(station, poses)
    idx = np.flatnonzero(free)
    X_AW = X_AB[None] @ np.linalg.inv(planar_to_matrix(poses[idx]))  # (n, 4, 4)
    X_AF = (X_AW[:, None] @ (X_WTop @ X_OF)[None]).reshape(-1, 4, 4)  # (n * G, 4, 4)
    q_all, valid = analytic_ik(X_AF)
    q_all = q_all.reshape(len(idx), G, 8, 6)
    valid = valid.reshape(len(idx), G, 8)
    lo, hi = station.arm_lower, station.arm_upper

    out_pose, out_counts, out_best, out_bestq, out_sols, out_grasp = [], [], [], [], [], []
    for j in np.flatnonzero(valid.any(axis=(1, 2))):
        plant.SetPositions(ctx, base_instance, poses[idx[j]])
        counts = np.zeros(G, dtype=np.uint8)
        sols, grasp = [], []
        for g in range(G):
            branches = _dedupe_rows(q_all[j, g][valid[j, g]], 1e-9)
            accepted = []
            for q in branches:
                if np.any(q < lo) or np.any(q > hi):
                    continue
                checker.set_arm(q)
                if not checker.in_collision():
                    accepted.append(q)
            if accepted:
                acc = _dedupe_rows(np.array(accepted), tol)
                counts[g] = len(acc)
                sols.append(acc)
                grasp.append(np.full(len(acc), g, dtype=np.int8))
        if counts.sum() == 0:
            continue
        S = np.concatenate(sols)
        m = ur_manipulability(S)
        k = int(np.argmax(m))
        out_pose.append(poses[idx[j]])
        out_counts.append(counts)
        out_best.append(m[k])
        out_bestq.append(S[k])
        out_sols.append(S)
        out_grasp.append(np.concatenate(grasp))
    return {
        "poses": np.array(out_pose).reshape(-1, 3),
        "counts": np.array(out_counts, dtype=np.uint8).reshape(-1, G),
        "best_manipulability": np.array(out_best, dtype=np.float64),
        "best_q": np.array(out_bestq).reshape(-1, 6),
        "solutions": out_sols,
        "sol_grasp": out_grasp,
    }


_WORKER_STATION: Station | None = None


def _worker_init(scenario: Scenario, parent: int) -> None:
    global _WORKER_STATION
    import signal

    # Ctrl-C reaches the whole process group: the parent stops the pool, workers stay quiet.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from drake_mm.distributed import die_with_parent

    die_with_parent(parent)
    _WORKER_STATION = make_station(scenario)


def _worker_chunk(poses: np.ndarray) -> dict:
    assert _WORKER_STATION is not None
    return _build_chunk(_WORKER_STATION, poses)


def build_irm(
    scenario: Scenario, *, workers: int | None = None, progress: bool = True, chunk: int = 4000
) -> Irm:
    """Builds the map for a scenario (no cache involved).

    Args:
        scenario: Robot model, grasps and ``irm`` grid.
        workers: Processes (default ``scenario.irm.workers``); 1 builds in this process.
            At most one per chunk and per usable CPU (a note on stderr when capped, unless
            the count is the default one). The workers end with this process, also when it
            is killed.
        progress: Show a tqdm progress bar.
        chunk: Grid poses per work item.
    """
    from tqdm import tqdm

    t0 = time.perf_counter()
    poses = grid_poses(scenario.irm)
    chunks = [poses[i : i + chunk] for i in range(0, len(poses), chunk)]
    requested = scenario.irm.workers if workers is None else workers
    workers = cap_workers(
        requested,
        items=len(chunks),
        what="irm.workers",
        quiet=workers is None and requested == IrmConfig.workers,
    )
    parts = []
    # The bar closes before an interrupt propagates (its last line then precedes the message).
    with tqdm(
        total=len(poses), desc="IRM", unit="pose", disable=not progress, smoothing=0.1
    ) as bar:
        if workers <= 1:
            station = make_station(scenario)
            for c in chunks:
                parts.append(_build_chunk(station, c))
                bar.update(len(c))
        else:
            ctx = mp.get_context("spawn")
            init = (scenario, os.getpid())
            with ctx.Pool(workers, initializer=_worker_init, initargs=init) as pool:
                for c, part in zip(chunks, pool.imap(_worker_chunk, chunks)):
                    parts.append(part)
                    bar.update(len(c))
    sols = [s for p in parts for s in p["solutions"]]
    sizes = np.array([len(s) for s in sols], dtype=np.int64)
    irm = Irm(
        poses=np.concatenate([p["poses"] for p in parts]),
        counts=np.concatenate([p["counts"] for p in parts]),
        best_manipulability=np.concatenate([p["best_manipulability"] for p in parts]),
        best_q=np.concatenate([p["best_q"] for p in parts]),
        sol_offsets=np.r_[0, np.cumsum(sizes)].astype(np.int64),
        solutions=np.concatenate(sols) if sols else np.zeros((0, 6)),
        sol_grasp=np.concatenate([g for p in parts for g in p["sol_grasp"]]).astype(np.int8)
        if sols
        else np.zeros(0, np.int8),
        grasp_names=[g.name for g in scenario.grasps],
        grid=_grid_dict(scenario.irm),
        cells_total=len(poses),
        key=irm_key(scenario),
    )
    irm.build_seconds = time.perf_counter() - t0
    return irm


# -- cache ----------------------------------------------------------------------------------
def cache_dir(scenario: Scenario) -> Path:
    """The cache folder of a scenario's maps."""
    if scenario.irm.cache_dir:
        return Path(scenario.irm.cache_dir).expanduser()
    env = os.environ.get("DRAKE_MM_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "drake-mm"


def cache_path(scenario: Scenario) -> Path:
    return cache_dir(scenario) / f"irm-{irm_key(scenario)[:20]}.npz"


def _checksum(arrays: dict) -> str:
    h = hashlib.sha256()
    for name in _ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_irm(irm: Irm, path: Path) -> Path:
    """Writes a map atomically: a temporary file in the same folder, then a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {name: getattr(irm, name) for name in _ARRAYS}
    meta = {
        "format": IRM_FORMAT,
        "key": irm.key,
        "grasp_names": irm.grasp_names,
        "grid": irm.grid,
        "cells_total": irm.cells_total,
        "build_seconds": irm.build_seconds,
        "checksum": _checksum(arrays),
    }
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            np.savez(f, meta=np.array(json.dumps(meta)), **arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def load_irm(path: Path, expected_key: str | None = None) -> Irm:
    """Loads and verifies a cached map.

    Raises:
        IrmCacheError: unreadable, truncated, tampered, or built for another key.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {name: data[name] for name in _ARRAYS}
    except Exception as e:  # zipfile/np errors on corrupt files
        raise IrmCacheError(f"corrupt IRM cache {path}: {e}") from None
    if not isinstance(meta, dict):
        raise IrmCacheError(f"corrupt IRM cache {path}: its metadata is not a JSON object")
    if meta.get("format") != IRM_FORMAT:
        raise IrmCacheError(
            f"IRM cache {path} has format {meta.get('format')}, expected {IRM_FORMAT}"
        )
    _check_meta(meta, path)
    if expected_key is not None and meta.get("key") != expected_key:
        raise IrmCacheError(f"stale IRM cache {path}: built for another model/grasps/grid")
    if meta.get("checksum") != _checksum(arrays):
        raise IrmCacheError(f"corrupt IRM cache {path}: checksum mismatch")
    _check_shapes(arrays, len(meta["grasp_names"]), path)
    return Irm(
        grasp_names=meta["grasp_names"],
        grid=meta["grid"],
        cells_total=meta["cells_total"],
        key=meta["key"],
        build_seconds=meta.get("build_seconds", 0.0),
        **arrays,
    )


#: The metadata keys of a cached map and their JSON types.
_META_TYPES = {
    "format": int,
    "key": str,
    "grasp_names": list,
    "grid": dict,
    "cells_total": int,
    "checksum": str,
}


def _check_meta(meta, path: Path) -> None:
    """Raises IrmCacheError when a key of a map's metadata (an object) is missing or of
    another type."""
    for key, kind in _META_TYPES.items():
        value = meta.get(key)
        if not isinstance(value, kind) or isinstance(value, bool):
            what = "missing" if key not in meta else f"not a {kind.__name__}: {value!r:.40}"
            raise IrmCacheError(f"corrupt IRM cache {path}: metadata {key} {what}")
    if not all(isinstance(g, str) for g in meta["grasp_names"]):
        raise IrmCacheError(f"corrupt IRM cache {path}: metadata grasp_names not all names")
    if not isinstance(meta.get("build_seconds", 0.0), int | float):
        raise IrmCacheError(f"corrupt IRM cache {path}: metadata build_seconds not a number")


def _check_shapes(arrays: dict, grasps: int, path: Path) -> None:
    """Raises IrmCacheError when a map's arrays do not fit together (M cells, G grasps)."""
    m = len(arrays["poses"]) if arrays["poses"].ndim else 0
    s = len(arrays["sol_grasp"]) if arrays["sol_grasp"].ndim else 0
    expected = {
        "poses": (m, 3),
        "counts": (m, grasps),
        "best_manipulability": (m,),
        "best_q": (m, 6),
        "sol_offsets": (m + 1,),
        "solutions": (s, 6),
        "sol_grasp": (s,),
    }
    for name, shape in expected.items():
        if arrays[name].shape != shape:
            raise IrmCacheError(
                f"corrupt IRM cache {path}: {name} has shape {arrays[name].shape}, expected {shape}"
            )
    offsets = arrays["sol_offsets"]
    if offsets[0] != 0 or offsets[-1] != len(arrays["solutions"]) or np.any(np.diff(offsets) < 0):
        raise IrmCacheError(f"corrupt IRM cache {path}: sol_offsets do not index the solutions")


def load_or_build_irm(scenario: Scenario, *, progress: bool = True, rebuild: bool = False) -> Irm:
    """The scenario's map from the cache, building (and caching) it when missing or invalid."""
    path = cache_path(scenario)
    key = irm_key(scenario)
    _remove_stale_temporaries(path)
    if path.exists() and not rebuild:
        try:
            return load_irm(path, key)
        except IrmCacheError as e:
            warnings.warn(f"{e}; rebuilding", stacklevel=2)
    irm = build_irm(scenario, progress=progress)
    try:
        save_irm(irm, path)
    except OSError as e:  # an unwritable cache: the map built is still good
        msg = f"could not write the IRM cache {path} ({e}); using the map in memory"
        warnings.warn(msg, stacklevel=2)
    return irm


def _remove_stale_temporaries(path: Path) -> None:
    """Deletes temporary files of earlier saves whose process is gone (killed mid-save)."""
    if not path.parent.is_dir():
        return
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        try:
            pid = int(tmp.name.rsplit(".", 2)[-2])
            os.kill(pid, 0)  # still running: its save may be in progress
        except (ValueError, ProcessLookupError):
            tmp.unlink(missing_ok=True)
        except PermissionError:
            pass  # a live process of another user: not ours to remove


__all__ = [
    "IRM_FORMAT",
    "Irm",
    "IrmCacheError",
    "base_overlaps_table",
    "build_irm",
    "cache_dir",
    "cache_path",
    "grid_poses",
    "irm_key",
    "load_irm",
    "load_or_build_irm",
    "save_irm",
]
