"""The inverse reachability map against the IK-set paths, and its on-disk cache."""

import contextlib
import dataclasses as dc
import os
import warnings

import numpy as np
import pytest

from drake_mm.collision import CollisionChecker
from drake_mm.config import IrmConfig, Scenario
from drake_mm.ik_set import IkSetSolver, drake_program_ik_set
from drake_mm.irm import (
    IrmCacheError,
    base_overlaps_table,
    build_irm,
    cache_path,
    grid_poses,
    irm_key,
    load_irm,
    load_or_build_irm,
    save_irm,
)
from drake_mm.kinematics import Kinematics


def test_grid_covers_the_annulus_at_the_configured_resolution():
    cfg = IrmConfig(position_step=0.1, yaw_step_deg=30.0, radius_min=0.7, radius_max=1.5)
    P = grid_poses(cfg)
    r = np.hypot(P[:, 0], P[:, 1])
    assert r.min() >= 0.7 and r.max() <= 1.5
    assert len(np.unique(P[:, 2])) == 12
    xs = np.unique(np.round(P[:, 0], 9))
    np.testing.assert_allclose(np.diff(xs), 0.1, atol=1e-9)


def test_cells_match_the_ik_set_solver(station, irm):
    solver = IkSetSolver(station)
    rng = np.random.default_rng(0)
    for i in rng.choice(len(irm), 60, replace=False):
        ik = solver.compute(irm.poses[i], (0.0, 0.0, 0.0), reasons=False)
        np.testing.assert_array_equal([len(g.solutions) for g in ik.grasps], irm.counts[i])


def test_cells_match_the_drake_program_ik_set(station, irm):
    rng = np.random.default_rng(1)
    solver = IkSetSolver(station)
    for i in rng.choice(len(irm), 4, replace=False):
        ref = drake_program_ik_set(station, irm.poses[i], (0.0, 0.0, 0.0), solver=solver)
        assert ref.count == irm.total_counts[i]


def test_cells_left_out_are_empty(station, irm, scenario):
    solver = IkSetSolver(station)
    stored = {tuple(np.round(p, 6)) for p in irm.poses}
    grid = grid_poses(scenario.irm)
    rng = np.random.default_rng(2)
    checked = 0
    for i in rng.choice(len(grid), 400, replace=False):
        if tuple(np.round(grid[i], 6)) in stored:
            continue
        assert solver.count(grid[i]) == 0
        checked += 1
    assert checked > 300


def test_best_manipulability_is_drakes(station, irm):
    kin = Kinematics(station)
    for i in np.random.default_rng(3).choice(len(irm), 20, replace=False):
        assert irm.best_manipulability[i] == pytest.approx(
            kin.manipulability(irm.best_q[i]), rel=1e-6
        )
        sols, _ = irm.cell_solutions(i)
        assert max(kin.manipulability(q) for q in sols) == pytest.approx(
            irm.best_manipulability[i], rel=1e-6
        )


def test_to_world_moves_cells_with_the_object(station, irm):
    # Exact for a turned object at the table centre (the map is built there); for an estimate
    # off the centre the table does not move with the object, which the planners re-check.
    solver = IkSetSolver(station)
    obj = np.array([0.0, 0.0, 1.2])
    world = irm.to_world(obj)
    for i in np.random.default_rng(4).choice(len(irm), 20, replace=False):
        assert solver.count(world[i], obj) == irm.total_counts[i]


def test_footprint_prefilter_matches_scenegraph(station):
    checker = CollisionChecker(station)
    rng = np.random.default_rng(5)
    poses = np.column_stack([rng.uniform(-1.3, 1.3, (3000, 2)), rng.uniform(-np.pi, np.pi, 3000)])
    fast = base_overlaps_table(station, poses)
    tucked = station.scenario.arm.tucked
    ref = []
    for p in poses:
        checker.set_positions(station.full_q(p, tucked))
        ref.append(any(c.category == "base-table" for c in checker.contacts()))
    assert fast.sum() > 100 and (~fast).sum() > 100
    np.testing.assert_array_equal(fast, np.array(ref))


@pytest.fixture()
def coarse(tmp_path):
    s = Scenario()
    s.irm = IrmConfig(position_step=0.1, yaw_step_deg=30.0, cache_dir=str(tmp_path), workers=1)
    return s


def test_cache_roundtrip_and_corruption_is_detected_and_rebuilt(coarse):
    irm = load_or_build_irm(coarse, progress=False)
    path = cache_path(coarse)
    assert path.exists()
    again = load_irm(path, irm_key(coarse))
    np.testing.assert_array_equal(again.solutions, irm.solutions)
    # Truncated file (as a killed copy would leave it).
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(IrmCacheError, match="corrupt"):
        load_irm(path, irm_key(coarse))
    with pytest.warns(UserWarning, match="rebuilding"):
        rebuilt = load_or_build_irm(coarse, progress=False)
    np.testing.assert_array_equal(rebuilt.counts, irm.counts)
    # A flipped byte inside an array (zip CRC or our checksum catches it).
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(IrmCacheError):
        load_irm(path, irm_key(coarse))


def test_stale_cache_is_rebuilt(coarse):
    irm = load_or_build_irm(coarse, progress=False)
    other = dc.replace(coarse, grasps=coarse.grasps[:2])
    assert irm_key(other) != irm_key(coarse)
    # Plant the old map where the new key's cache would be: detected as stale.
    save_irm(irm, cache_path(other))
    with pytest.raises(IrmCacheError, match="stale"):
        load_irm(cache_path(other), irm_key(other))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fresh = load_or_build_irm(other, progress=False)
    assert any("stale" in str(w.message) for w in caught)
    assert fresh.counts.shape[1] == 2


def test_interrupted_write_leaves_no_valid_file(coarse, monkeypatch):
    irm = build_irm(coarse, workers=1, progress=False)
    path = cache_path(coarse)

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("drake_mm.irm.os.replace", boom)
    with pytest.raises(KeyboardInterrupt):
        save_irm(irm, path)
    assert not path.exists()
    assert not list(path.parent.glob(".*.tmp"))


def test_parallel_build_equals_serial(coarse):
    a = build_irm(coarse, workers=1, progress=False)
    b = build_irm(coarse, workers=2, progress=False, chunk=500)
    np.testing.assert_array_equal(a.poses, b.poses)
    np.testing.assert_array_equal(a.counts, b.counts)
    np.testing.assert_array_equal(a.solutions, b.solutions)


def test_an_unwritable_cache_keeps_the_map_in_memory(coarse, tmp_path):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("a file where the cache folder should be")
    coarse.irm.cache_dir = str(blocker / "cache")
    with pytest.warns(UserWarning, match="could not write the IRM cache"):
        irm = load_or_build_irm(coarse, progress=False)
    assert irm.counts.sum() > 0 and not (blocker / "cache").exists()


def test_a_save_killed_midway_leaves_no_temporary_behind(coarse):
    import subprocess
    import sys

    irm = load_or_build_irm(coarse, progress=False)
    path = cache_path(coarse)
    # A temporary file of a process that no longer exists (as kill -9 mid-save leaves it).
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    stale = path.with_name(f".{path.name}.{int(dead.stdout)}.tmp")
    stale.write_bytes(b"half a map")
    # One of a live process (this one) is left alone: its save may be in progress.
    live = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    live.write_bytes(b"being written")
    again = load_or_build_irm(coarse, progress=False)
    assert not stale.exists() and live.exists()
    np.testing.assert_array_equal(again.counts, irm.counts)
    live.unlink()


def _irm_command(cache: str) -> list[str]:
    import sys

    text = f"irm: {{position_step: 0.06, yaw_step_deg: 30, cache_dir: {cache}}}"
    return [sys.executable, "-m", "drake_mm.cli", "irm", "--scenario-text", text]


def _wait_for_bar(proc, done, timeout: float = 120.0) -> tuple[int, int]:
    """Reads the ``IRM`` progress bar that ``proc`` writes to stderr until ``done(n, total)``
    holds for the poses it reports built; returns (n, total). The bar is tqdm's: ``\r``-separated
    updates of ``n/total``, the first one (0/total) printed before any work."""
    import re
    import select
    import time

    seen, deadline = b"", time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stderr], [], [], 0.5)
        if not ready:
            continue
        chunk = os.read(proc.stderr.fileno(), 65536)
        assert chunk, f"irm exited before the bar got there: {seen.decode(errors='replace')}"
        seen += chunk
        bars = re.findall(rb"IRM:.*?(\d+)/(\d+)", seen)
        if bars and done(int(bars[-1][0]), int(bars[-1][1])):
            return int(bars[-1][0]), int(bars[-1][1])
    raise AssertionError(f"no such progress within {timeout} s: {seen.decode(errors='replace')}")


@pytest.mark.parametrize("signame", ["SIGTERM", "SIGKILL"])
def test_irm_killed_in_the_build_and_at_its_end_then_rerun_builds_the_same_map(tmp_path, signame):
    """kill -TERM / -KILL of a running ``irm`` at two instants chosen by what the command itself
    reports, so that each lands inside the work on any machine: while the pool builds (after a
    seeded number of poses, before the last) and the moment the build's bar closes (the save,
    the report or the exit follow). The cache is never left half-written, TERM exits 130 with
    one line and leaves no worker behind, and running the command again writes the map an
    uninterrupted run writes (the build is deterministic, so equal array for array)."""
    import signal
    import subprocess
    import time

    sig = getattr(signal, signame)
    ref_dir = tmp_path / "ref"
    done = subprocess.run(_irm_command(str(ref_dir)), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    (ref_file,) = ref_dir.glob("irm-*.npz")
    ref = load_irm(ref_file)
    # Mid-build: the first update past a seeded share of the poses (every update but the last
    # precedes the end of the build); then the end of the build.
    share = float(np.random.default_rng(20261213 + sig).uniform(0.0, 0.5))
    instants = {
        "build": lambda n, total: share * total < n < total,
        "end": lambda n, total: n == total,
    }
    for name, when in instants.items():
        d = tmp_path / name
        p = subprocess.Popen(
            _irm_command(str(d)),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            start_new_session=True,
        )
        try:
            n, total = _wait_for_bar(p, when)
            p.send_signal(sig)
            _, raw = p.communicate(timeout=60)
        finally:
            if sig == signal.SIGKILL:  # the killed parent's pool workers (see the TERM case)
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
        err = raw.decode(errors="replace")
        finished = [load_irm(f) for f in d.glob("irm-*.npz")]  # whatever is there is whole
        if name == "build":
            assert n < total and p.returncode == (130 if sig == signal.SIGTERM else -sig), err
            assert not finished, "a map was written before the build finished"
        if sig == signal.SIGTERM and p.returncode == -sig:
            # Only in the instant between the command's last line and the interpreter's exit.
            assert finished, err
        elif sig == signal.SIGTERM and p.returncode != 0:  # 0: it had finished already
            assert p.returncode == 130, err
            assert err.strip().splitlines()[-1].startswith("drake-mm irm: interrupted")
            assert "Traceback" not in err
            deadline = time.monotonic() + 10
            while True:  # the pool's workers are gone with it
                try:
                    os.killpg(p.pid, 0)
                except ProcessLookupError:
                    break
                assert time.monotonic() < deadline, "irm workers outlived SIGTERM"
                time.sleep(0.1)
        again = subprocess.run(_irm_command(str(d)), capture_output=True, text=True)
        assert again.returncode == 0, again.stderr
        (f,) = d.glob("irm-*.npz")
        got = load_irm(f)
        for field in ("poses", "counts", "best_manipulability", "best_q", "solutions"):
            np.testing.assert_array_equal(getattr(got, field), getattr(ref, field))
        assert not list(d.glob(".*.tmp")), "a temporary file was left behind"


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda m: [m], "metadata is not a JSON object"),
        (lambda m: {k: v for k, v in m.items() if k != "grasp_names"}, "grasp_names missing"),
        (lambda m: {**m, "grid": [1, 2]}, "metadata grid not a dict"),
        (lambda m: {**m, "grasp_names": m["grasp_names"][:-1]}, "counts has shape"),
    ],
)
def test_damaged_cache_metadata_is_an_irm_cache_error_and_rebuilt(coarse, edit, message):
    """Failed before: a list as metadata, or one without grasp_names, raised AttributeError /
    KeyError (a traceback) instead of IrmCacheError, and the map was not rebuilt."""
    import json

    irm = load_or_build_irm(coarse, progress=False)
    path = cache_path(coarse)
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = edit(json.loads(str(arrays.pop("meta"))))
    with open(path, "wb") as f:
        np.savez(f, meta=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(IrmCacheError, match=message):
        load_irm(path, irm_key(coarse))
    with pytest.warns(UserWarning, match="rebuilding"):
        rebuilt = load_or_build_irm(coarse, progress=False)
    np.testing.assert_array_equal(rebuilt.counts, irm.counts)
    assert load_irm(path, irm_key(coarse)).grasp_names == irm.grasp_names


def test_the_planners_module_name_is_the_same_map():
    """``optimization.irm`` (the name the planners, the examples and users import) gives the
    very objects of ``drake_mm.irm``, every public one."""
    import drake_mm.irm as foundation
    import optimization.irm as planners

    assert planners.__all__
    for name in planners.__all__:
        assert getattr(planners, name) is getattr(foundation, name), name
