"""Recordings: real-time keyframes dense enough that no link separates, the legend and title
inside the page, the top-view PNG, compare-episode, and clean errors."""

import itertools
import json
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from drake_mm.cli import main
from drake_mm.config import Scenario
from drake_mm.station import make_station
from drake_mm.timing import joint_motion_time, motion_progress
from drake_mm.viz.recording import EpisodeTrace, Recording, record_episodes
from drake_mm.viz.server import start_meshcat


@pytest.fixture(scope="module")
def meshcat():
    return start_meshcat()


def test_motion_progress_keeps_every_joint_within_its_limits():
    q0 = np.zeros(6)
    for q1, v, a in (
        (np.array([2.0, 0.3, -1.0, 0.2, 0.0, 0.1]), 0.5, 0.25),  # cruises (trapezoid)
        (np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]), 0.5, 0.25),  # never cruises (triangle)
        (np.array([0.5, 0.5, 0.5, 3.0, 3.0, 3.0]), [0.5] * 3 + [1.0] * 3, [0.25] * 3 + [0.5] * 3),
    ):
        T = float(joint_motion_time(q0, q1, v, a))
        t = np.linspace(0.0, T, 4001)
        q = q0 + motion_progress(q0, q1, t, v, a)[:, None] * (q1 - q0)
        np.testing.assert_allclose(q[-1], q1, atol=1e-12)
        vel = np.diff(q, axis=0) / np.diff(t)[:, None]
        acc = np.diff(vel, axis=0) / np.diff(t)[1:, None]
        assert np.all(np.abs(vel) <= np.asarray(v) * (1 + 1e-6))
        assert np.all(np.abs(acc) <= np.asarray(a) * (1 + 1e-3))
        # Time-optimal: some joint reaches its velocity or acceleration limit.
        assert np.max(np.abs(acc) / np.asarray(a)) > 0.99


def _joint_separation(station, poses_at) -> float:
    """Largest gap between the two sides of any revolute or weld joint, computed from the
    body poses ``poses_at[body index] = (R (3, 3), p (3,))`` (an independent reference: scipy
    rotations, the plant's joint frames)."""
    plant = station.plant
    worst = 0.0
    for j in range(plant.num_joints()):
        from pydrake.multibody.tree import JointIndex

        joint = plant.get_joint(JointIndex(j))
        if joint.type_name() not in ("revolute", "weld"):
            continue
        P, C = int(joint.parent_body().index()), int(joint.child_body().index())
        if P not in poses_at or C not in poses_at:
            continue
        X_PF = joint.frame_on_parent().GetFixedPoseInBodyFrame()
        if joint.type_name() == "weld":
            X_PF = X_PF.multiply(joint.X_FM())
        X_CM = joint.frame_on_child().GetFixedPoseInBodyFrame()
        Rp, pp = poses_at[P]
        Rc, pc = poses_at[C]
        a = pp + Rp @ X_PF.translation()
        b = pc + Rc @ X_CM.translation()
        worst = max(worst, float(np.linalg.norm(a - b)))
    return worst


def _max_separation_as_meshcat_plays(rec: Recording, track, samples=8) -> float:
    """Samples every keyframe interval the way Meshcat interpolates each link (positions
    linearly, orientations by slerp) and returns the worst joint separation."""
    keys = rec.keyframe_poses(track)
    world = int(track.station.plant.world_body().index())
    by_body = {b: keys[p] for p, b in track.paths.items()}
    times = sorted({t for seq in by_body.values() for t, _ in seq})
    worst = 0.0
    interps = {}
    for b, seq in by_body.items():
        ts = np.array([t for t, _ in seq])
        rots = Rotation.from_matrix([X.rotation().matrix() for _, X in seq])
        ps = np.array([X.translation() for _, X in seq])
        interps[b] = (ts, Slerp(ts, rots), ps)
    for t0, t1 in itertools.pairwise(times):
        for u in np.linspace(0, 1, samples + 2)[1:-1]:
            t = t0 + u * (t1 - t0)
            at = {world: (np.eye(3), np.zeros(3))}
            for b, (ts, slerp, ps) in interps.items():
                p = np.array([np.interp(t, ts, ps[:, k]) for k in range(3)])
                at[b] = (slerp([t]).as_matrix()[0], p)
            worst = max(worst, _joint_separation(track.station, at))
    return worst


@pytest.fixture(scope="module")
def policy_trace():
    from drake_mm.methods import MethodContext, get_method
    from drake_mm.scenes import sample_scenes

    sc = Scenario()
    runner = get_method("ours").build(MethodContext(scenario=sc))
    scene = sample_scenes(sc.sampler, 2, 1)[1]
    return runner.trace(scene, 1)


def test_recording_plays_in_episode_time_without_links_coming_apart(meshcat, policy_trace):
    tr = policy_trace
    assert tr.success
    sc = Scenario()
    rec, page = record_episodes(sc, [tr], meshcat, title="t")
    track = rec.tracks[0]
    # Real time: the episode lasts exactly its time (to one animation frame), then a hold.
    assert rec.episode_end == pytest.approx(tr.nav_time + tr.manip_time, abs=1 / 64)
    assert rec.duration - rec.episode_end >= 1.5
    assert page["speed"] == 1.0
    assert _max_separation_as_meshcat_plays(rec, track) <= 0.005
    # The same episode with one keyframe per control step (the old recordings) separates:
    # the test can fail.
    coarse = Recording(meshcat)
    st = make_station(sc, meshcat, prefix="coarse")
    times, bases, arms = tr.keyframes(sc.arm.velocity_limits(), sc.arm.acceleration_limits())
    t = coarse.add("coarse", st, times[:1], bases[:1], arms[:1], tr.object_pose)
    qs = np.array([st.full_q(b, a, tr.object_pose) for b, a in zip(bases, arms)])
    t.times, t.q = times, qs
    assert _max_separation_as_meshcat_plays(coarse, t) > 0.005


def _numbers(text: str) -> list[str]:
    return re.findall(r"\d+\.\d", text)


def test_show_policy_page_has_title_legend_times_and_a_top_view(tmp_path, capsys):
    html = tmp_path / "policy.html"
    assert main(["show-policy", "--seed", "1", "--scene", "1", "--html", str(html)]) == 0
    out = capsys.readouterr().out
    first = out.splitlines()[0]  # "ours on scene 1 of seed 1: success, navigation 21.0 s ..."
    page = html.read_text()
    assert "<title>drake-mm show-policy: ours on scene 1 of seed 1</title>" in page
    legend = page[page.index('<div id="drake-mm-legend">') :]
    outcome = "success" if "success" in first else "failure"
    assert f"ours: {outcome}" in legend
    for number in _numbers(first):  # navigation and manipulation times the CLI printed
        assert f"{number} s" in legend, number
    assert "Plays in real episode time" in legend
    assert "BP-Net" in legend
    png = tmp_path / "policy.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import matplotlib.image as mpimg

    img = mpimg.imread(png)[..., :3]
    blue = np.array([0x00, 0x72, 0xB2]) / 255  # the track colour draws the path
    assert (np.abs(img - blue).max(axis=-1) < 0.05).sum() > 200


def test_speed_flag_reaches_the_page(tmp_path):
    html = tmp_path / "fast.html"
    args = ["show", "--base-pose", "-0.95", "0", "0", "--html", str(html), "--speed", "3"]
    assert main([*args, "--seconds-per-solution", "0.5"]) == 0
    page = html.read_text()
    assert '"speed": 3.0' in page and "3x real episode time" in page
    assert "solution 1 of" in page  # the schedule names grasp and solution


def test_compare_episode_records_both_methods(tmp_path, capsys):
    html = tmp_path / "cmp.html"
    argv = ["compare-episode", "--methods", "ours,pbp", "--seed", "1", "--scene", "0"]
    assert main([*argv, "--html", str(html)]) == 0
    out = capsys.readouterr().out
    page = html.read_text()
    for line in out.splitlines()[:2]:  # "ours: success; navigation ..." per method
        assert line.split(":")[0] in ("ours", "pbp")
        assert line in page
    assert "ours: robot base" in page and "pbp: robot base" in page
    assert (tmp_path / "cmp.png").stat().st_size > 10_000


def _animation(page: str) -> dict:
    """The page's set_animation message (decoded from the inlined msgpack)."""
    import base64

    import msgpack

    for m in re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]*)"\)', page):
        msg = msgpack.unpackb(base64.b64decode(m), strict_map_key=False)
        if msg["type"] == "set_animation":
            return msg
    raise AssertionError("no animation in the page")


def test_compare_page_runs_one_timeline_to_a_held_end(tmp_path):
    from drake_mm.methods import MethodContext, get_method
    from drake_mm.scenes import sample_scenes

    html = tmp_path / "cmp.html"
    argv = ["compare-episode", "--methods", "ours,mnmm", "--seed", "1", "--scene", "0"]
    assert main([*argv, "--html", str(html)]) == 0
    page = html.read_text()
    cfg = json.loads(re.search(r"var cfg = (\{.*?\});", page).group(1))
    # The episodes, run again (same seed, same scene): the reference for the timeline.
    sc = Scenario()
    scene = sample_scenes(sc.sampler, 1, 1)[0]
    traces = {
        m: get_method(m).build(MethodContext(scenario=sc)).trace(scene, 1) for m in ("ours", "mnmm")
    }
    longest = max(t.nav_time + t.manip_time for t in traces.values())
    assert cfg["duration"] >= longest + 1.5
    # Every path of every robot is keyed to the same last frame: all loop together.
    anim = _animation(page)
    fps = anim["animations"][0]["clip"]["fps"]
    ends = {
        a["path"]: max(k["time"] for k in a["clip"]["tracks"][0]["keys"])
        for a in anim["animations"]
    }
    assert {p.split("/")[2] for p in ends} == {"robot0_ours", "robot1_mnmm"}
    assert set(ends.values()) == {round(cfg["duration"] * fps)}

    # The clock at 28.5 s (ours done, MNMM still at work) says so for each; at the end both
    # grasps are reached and held.
    def clock(t):
        return [label for at, label in cfg["events"] if at <= t + 1e-6][-1]

    ours, mnmm = traces["ours"], traces["mnmm"]
    t = 0.5 * (ours.nav_time + ours.manip_time + len(mnmm.base_poses) * mnmm.dt)
    assert "ours: grasp reached" in clock(t) and "mnmm: driving" not in clock(t)
    end = clock(cfg["duration"])
    for m, tr in traces.items():
        assert f"{m}: grasp reached at {tr.nav_time + tr.manip_time:.1f} s, held" in end


def test_replans_are_on_the_clock_when_the_base_reached_the_previous_goal():
    from drake_mm.methods import MethodContext, get_method
    from drake_mm.scenes import sample_scenes
    from drake_mm.viz.recording import trace_events

    sc = Scenario()
    tr = (
        get_method("mnmm")
        .build(MethodContext(scenario=sc))
        .trace(sample_scenes(sc.sampler, 1, 1)[0], 1)
    )
    assert len(tr.plans) >= 2 and len(tr.plan_times) == len(tr.plans)
    assert tr.plan_times[0] == 0.0
    for i in range(1, len(tr.plans)):
        k = round(tr.plan_times[i] / tr.dt)
        # Made where the previous plan had taken the base, which then moves again.
        np.testing.assert_allclose(tr.base_poses[k][:2], tr.plans[i - 1][:2], atol=0.03)
        assert not np.allclose(tr.base_poses[k + 1], tr.base_poses[k])
    labels = [label for _, label in trace_events(tr)]
    assert any(label.startswith("re-plan 1 at") for label in labels)


def test_pages_name_no_absolute_path(tmp_path):
    from drake_mm.viz.recording import PROJECT_ROOT, display_path, no_absolute_paths

    html = tmp_path / "policy.html"
    assert main(["show-policy", "--seed", "1", "--html", str(html)]) == 0
    page = html.read_text()
    legend = page[page.index('<div id="drake-mm-legend">') :]
    for root in {str(PROJECT_ROOT), str(tmp_path), str(Path.home())} - {"/"}:
        assert root not in legend, root
    assert "Policy: " in legend
    # Inside the project: relative; elsewhere: by name.
    assert display_path(PROJECT_ROOT / "results" / "policy") == "results/policy"
    assert display_path(tmp_path / "my_policy") == "my_policy"
    assert no_absolute_paths(f"Policy: {tmp_path}/p (6 joints), 1/2 m/s") == (
        "Policy: p (6 joints), 1/2 m/s"
    )


@pytest.mark.parametrize(
    "argv, message",
    [
        (["show", "--base-pose", "-0.95", "0", "0", "--seconds-per-solution", "-1"], ">= 0"),
        (["show", "--base-pose", "-0.95", "0", "0", "--speed", "0"], "must be > 0"),
        (["show-plan", "--method", "pbp", "--scene", "-1"], "must be in 0-"),
        (["compare-episode", "--methods", "ours,ours"], "more than once"),
        (["compare-episode", "--methods", "pbp", "--policy", "x"], "not compared"),
    ],
)
def test_bad_recording_flags_are_one_line_errors(argv, message, capsys):
    assert main([*argv, "--no-wait"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_html_onto_a_directory_is_an_error_before_any_work(tmp_path, capsys):
    argv = ["show-plan", "--method", "mnmm", "--html", str(tmp_path)]
    assert main(argv) == 2
    assert "is a directory" in capsys.readouterr().err


def test_trace_summary_matches_its_numbers():
    tr = EpisodeTrace(
        "m", 3, 7, True, "", 12.0, 3.25, 1.5, np.zeros(3), np.zeros((9, 3)), np.zeros((9, 6))
    )
    assert tr.summary() == "m: success; navigation 12.0 s, manipulation 3.2 s, total 15.2 s"
    t, _b, _a = tr.keyframes(0.5, 0.25)
    assert t[-1] == pytest.approx(12.0) and len(t) == 9  # no grasp target: no grasp motion
