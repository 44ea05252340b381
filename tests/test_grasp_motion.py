"""The grasp motion (drake_mm.grasp_motion) against independent references: Drake's forward
kinematics for where the pre-grasp and grasp configurations put the TCP, a collision check of
every returned motion at a quarter of the planner's spacing, a brute force over the direct
motions it passes over, and the stepped scene, the executor and the simulator reporting it."""

import numpy as np
import pytest

from drake_mm.config import load_scenario
from drake_mm.grasp_motion import PREGRASP_FRACTIONS, GraspMotionPlanner
from drake_mm.ik_set import IkSetSolver
from drake_mm.station import make_station
from drake_mm.timing import grasp_time, joint_motion_time

PREGRASP = "{grasp_motion: {path: pregrasp}}"
OBJECT = np.array([0.0, 0.0, 0.3])
# A base pose beside the table whose IK set has solutions for OBJECT, and arm configurations
# that grasp the object displaced sideways: from there the straight path to the grasp sweeps
# through the object (found by a search over base poses and displacements, noise-free).
BASE = np.array([-0.8, 0.0, -np.pi / 2])


@pytest.fixture(scope="module")
def setup():
    sc = load_scenario(scenario_text=PREGRASP)
    st = make_station(sc)
    solver = IkSetSolver(st)
    return st, solver, GraspMotionPlanner(st, solver)


def _beside(solver, shift) -> np.ndarray:
    """The first grasp solution for the object moved by ``shift`` (x, y in W)."""
    moved = OBJECT + np.array([*shift, 0.0])
    return solver.compute(BASE, moved, reasons=False).all_solutions()[0]


def _fk_in_grasp_frames(st, q_arm) -> list:
    """X_GT (Drake FK) of the TCP in every grasp frame of the object at OBJECT."""
    plant = st.plant
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, st.full_q(BASE, q_arm, OBJECT))
    tcp = st.frames["tcp"]
    return [plant.CalcRelativeTransform(ctx, st.frames[f"grasp_{n}"], tcp) for n in st.grasp_names]


def _dense_free(solver, q0, q1, spacing) -> bool:
    n = max(2, int(np.ceil(np.abs(q1 - q0).max() / spacing)) + 1)
    return not any(
        solver.in_collision(BASE, OBJECT, q0 + s * (q1 - q0)) for s in np.linspace(0, 1, n)
    )


def test_straight_is_the_time_models_unchecked_motion(setup):
    st, solver, _ = setup
    straight = GraspMotionPlanner(st, solver, path="straight")
    q_from = _beside(solver, (0.0, -0.1))
    ik = solver.compute(BASE, OBJECT, reasons=False)
    motion = straight.plan(BASE, OBJECT, q_from, ik)
    arm = st.scenario.arm
    ref = grasp_time(
        q_from, ik.all_solutions(), arm.velocity_limits(), arm.acceleration_limits(),
        st.arm_lower, st.arm_upper,
    )  # fmt: skip
    assert motion.ok and motion.time == ref.time and np.array_equal(motion.target, ref.target)
    # ... and that motion sweeps through the object here: what ``pregrasp`` exists for.
    assert not _dense_free(solver, q_from, motion.target, 0.005)


def test_pregrasp_motion_is_collision_free_and_backs_off_along_the_approach(setup):
    st, solver, planner = setup
    q_from = _beside(solver, (0.0, -0.1))
    motion = planner.plan(BASE, OBJECT, q_from)
    assert motion.ok and motion.collision == ""
    assert len(motion.waypoints) == 2  # pre-grasp, grasp
    # Every segment free at a quarter of the planner's spacing, the start included.
    q = q_from
    for target in motion.waypoints:
        assert _dense_free(solver, q, target, planner.resolution / 4)
        q = target
    # Drake FK: the grasp configuration puts the TCP on a grasp frame; the pre-grasp one on
    # the same frame moved back along its approach axis (z) by one of the offsets.
    X_grasp = _fk_in_grasp_frames(st, motion.waypoints[-1])
    # (the two side grasps share their TCP point and differ in orientation)
    error = [np.linalg.norm(X.GetAsMatrix4() - np.eye(4)) for X in X_grasp]
    g = int(np.argmin(error))
    assert error[g] < 1e-6
    X_pre = _fk_in_grasp_frames(st, motion.waypoints[0])[g]
    offsets = [planner.offset * f for f in PREGRASP_FRACTIONS]
    p = X_pre.translation()
    assert np.hypot(p[0], p[1]) < 1e-6 and min(abs(p[2] + d) for d in offsets) < 1e-6
    assert np.allclose(X_pre.rotation().matrix(), np.eye(3), atol=1e-6)
    # Its time: the rest-to-rest segments, each by the time model.
    arm = st.scenario.arm
    v, a = arm.velocity_limits(), arm.acceleration_limits()
    times = [joint_motion_time(q_from, motion.waypoints[0], v, a)]
    times.append(joint_motion_time(motion.waypoints[0], motion.waypoints[1], v, a))
    assert motion.time == pytest.approx(sum(times), rel=1e-12)


def test_no_faster_direct_motion_is_free(setup):
    st, solver, planner = setup
    q_from = _beside(solver, (0.0, -0.1))
    motion = planner.plan(BASE, OBJECT, q_from)
    arm = st.scenario.arm
    v, a = arm.velocity_limits(), arm.acceleration_limits()
    # Brute force over every solution's 2 pi-equivalents (each joint within its limits).
    faster = 0
    for q_g in solver.compute(BASE, OBJECT, reasons=False).all_solutions():
        options = [[q + 2 * np.pi * k for k in (-1, 0, 1)] for q in q_g]
        for combo in np.array(np.meshgrid(*options)).T.reshape(-1, 6):
            if np.any(combo < st.arm_lower) or np.any(combo > st.arm_upper):
                continue
            if joint_motion_time(q_from, combo, v, a) < motion.time - 1e-9:
                # Faster than the plan: must collide (the planner spacing, sampled 4x finer).
                # The elbow is held to its wrapped value (crossing +-pi folds the arm).
                if abs(combo[2] - q_g[2]) < 1e-9:
                    assert not _dense_free(solver, q_from, combo, planner.resolution / 4)
                    faster += 1
    assert faster > 0  # the straight motions it passed over


def test_a_tucked_arm_reaches_the_grasp_through_a_free_motion(setup):
    st, solver, planner = setup
    motion = planner.plan(BASE, OBJECT, np.array(st.scenario.arm.tucked))
    assert motion.ok
    q = np.array(st.scenario.arm.tucked)
    for target in motion.waypoints:
        assert _dense_free(solver, q, target, planner.resolution / 4)
        q = target


def test_a_motion_that_starts_in_collision_is_blocked_and_says_why(setup):
    _, solver, planner = setup
    q_from = _beside(solver, (0.0, 0.06))  # the gripper 6 cm aside: inside the object
    assert solver.in_collision(BASE, OBJECT, q_from)
    motion = planner.plan(BASE, OBJECT, q_from)
    assert not motion.ok and motion.time == np.inf and len(motion.waypoints) == 0
    assert motion.collision == "arm-object"


def test_unknown_path_is_refused_by_name():
    from drake_mm.config import ScenarioError

    with pytest.raises(
        ScenarioError, match=r"grasp_motion\.path must be one of straight, pregrasp"
    ):
        load_scenario(scenario_text="{grasp_motion: {path: curved}}")


def test_the_stepped_env_times_and_fails_grasps_by_the_motion(setup):
    from drake_mm.execution import Command
    from rl.envs import PreGraspEnv

    _, solver, planner = setup
    env = PreGraspEnv(load_scenario(scenario_text=PREGRASP), noise_scale=0.0)
    env.reset(seed=0)
    sim = env.scene
    sim.base_pose[:], sim.object_pose[:] = BASE, OBJECT
    for shift, ok in (((0.0, -0.1), True), ((0.0, 0.06), False)):
        sim.q_arm[:] = _beside(solver, shift)
        expected = planner.plan(BASE, OBJECT, sim.q_arm.copy())
        _, _, terminated, _, info = env.execute(Command(0.0, 0.0, np.zeros(6), True))
        assert terminated and info["grasped"] and info["success"] is ok
        if ok:
            assert info["manip_time"] == pytest.approx(expected.time, rel=1e-12)
        else:
            assert info["collided"] and info["categories"] == ["grasp motion: arm-object"]


def test_the_simulator_runs_the_motion_segment_by_segment(setup):
    from drake_mm.scenes import Scene
    from drake_mm.sim.controllers import OpenLoop
    from drake_mm.sim.diagram import build_simulation, reset_episode
    from drake_mm.sim.episode import episode_row

    st, solver, planner = setup
    q_from = _beside(solver, (0.0, -0.1))
    motion = planner.plan(BASE, OBJECT, q_from)
    sim = build_simulation(st.scenario, OpenLoop.of([], grasp_at_end=True), noise_scale=0.0)
    scene = Scene(0, tuple(BASE), tuple(OBJECT), 7)
    reset_episode(sim, scene, q_arm=q_from)
    sim.simulator.AdvanceTo(motion.time + 2.0)
    row = episode_row(sim, scene, "open-loop")
    assert row["success"] == 1 and row["failure"] == ""
    # At rest from the start: the grasp decided at t = 0 runs the planned segments, each at
    # most one plant step late (the reference acts on the step after the end of a segment).
    h = st.scenario.sim.time_step
    assert motion.time <= row["manip_time"] <= motion.time + (len(motion.waypoints) + 2) * h
    q = sim.station.plant.GetPositions(sim.sub_context(sim.station.plant))[sim.station.arm_q]
    assert q == pytest.approx(motion.target, abs=1e-3)


def test_the_executor_times_a_planners_grasp_by_the_motion():
    from drake_mm.methods import MethodContext, get_method
    from drake_mm.scenes import sample_scenes

    sc = load_scenario(scenario_text=PREGRASP)
    mc = MethodContext(scenario=sc, noise_scale=0.0, replan=True, cache={})
    method = get_method("mnmm").build(mc)
    scene = sample_scenes(sc.sampler, 1, 0)[0]
    ep = method.executor.run(method.planner, scene, "mnmm")
    assert ep.success
    motion = GraspMotionPlanner(make_station(sc)).plan(
        ep.final_base_pose, scene.object_pose, ep.arm_path[-1]
    )
    assert ep.manip_time == pytest.approx(motion.time, rel=1e-9)
