"""The execution rules (drake_mm.execution), for the learned policy (rl.execution.SupervisedEnv)
and for the planners' executor (the -servo methods)."""

import numpy as np
import pytest

from drake_mm.config import Scenario, ScenarioError, load_scenario
from drake_mm.execution import NO_RULES, Command, Rules
from drake_mm.ik_set import IkSetSolver
from drake_mm.noise import PoseNoiseModel
from drake_mm.scenes import Scene, sample_scenes
from drake_mm.se2 import compose, relative
from drake_mm.stepped import SteppedScene, integrate_unicycle
from drake_mm.timing import grasp_time
from rl.envs import PreGraspEnv
from rl.execution import SupervisedEnv, training_rules

EXEC = Scenario().execution
OBJECT = (0.0, 0.0, 0.4)


def _a(env, v=0.0, w=0.0, arm=None, grasp=-1.0):
    """A normalised full action of ``env`` (its n arm joints): base, arm, grasp score."""
    a = np.zeros(len(env.arm_joints))
    if arm is not None:
        a[: len(arm)] = arm
    return np.r_[v, w, a, grasp]


def _env_at(base_pose, noise=0.0, n=6, scenario=None, obj=OBJECT, **rules) -> SupervisedEnv:
    """A supervised env with the robot at ``base_pose`` and the object at ``obj``."""
    env = PreGraspEnv(scenario=scenario, noise_scale=noise, arm_joints=n)
    env = SupervisedEnv(env, Rules(**rules))
    env.reset(options={"scene": Scene(0, tuple(base_pose), tuple(obj), seed=1)})
    return env


def _finish(env, action) -> dict:
    """Steps ``action`` until the episode ends; the last info."""
    for _ in range(env.horizon):
        _, _, term, trunc, info = env.step(action)
        if term or trunc:
            break
    return info


def test_rules_are_named_and_need_what_they_build_on():
    every = [
        "grasp_check",
        "veto_guard",
        "stall_grasp",
        "eager_grasp",
        "final_servo",
        "base_lookahead",
        "arm_guard",
    ]
    assert list(Rules.of(EXEC.rules).names()) == EXEC.rules == every
    assert Rules.of(reversed(every)).names() == tuple(every)  # in the order they act
    planner = Rules(grasp_check=True, final_servo=True, arm_guard=True)
    assert Rules.of(EXEC.rules).for_planner() == planner
    for names, need in (
        (["eager_grasp"], "needs grasp_check"),
        (["veto_guard"], "needs grasp_check"),
        (["stall_grasp"], "needs grasp_check"),
        (["base_lookahead"], "needs final_servo"),
        (["servo"], "unknown rule 'servo'"),
        (["grasp_check", "grasp_check"], "named twice"),
    ):
        with pytest.raises(ValueError, match=need):
            Rules.of(names)
        with pytest.raises(ScenarioError, match=f"execution.rules: .*{need}"):
            load_scenario(scenario_text=f"{{execution: {{rules: {names}}}}}".replace("'", ""))
    with pytest.raises(ScenarioError, match=r"execution\.sigmas must be in"):
        load_scenario(scenario_text="{execution: {sigmas: -1}}")
    with pytest.raises(ValueError, match="execution must be one of ours, none"):
        training_rules("all", Scenario())


def test_ground_truth_check_accepts_exactly_where_the_true_ik_set_is_non_empty():
    """Zero noise: the estimate is the true pose and has no shifts, so the supervisor accepts a
    grasp exactly where an independent IK-set solver finds solutions for the true object; a
    vetoed grasp is a driving step with the same base command and the arm held."""
    solver = IkSetSolver(PreGraspEnv(noise_scale=0.0).station)
    rng = np.random.default_rng(5)
    poses = [(x, 0.05, 0.1) for x in np.linspace(-0.9, -1.5, 7)]
    poses += [
        (*(r * np.array([np.cos(b), np.sin(b)])), b + np.pi + e)
        for r, b, e in zip(
            rng.uniform(1.0, 1.5, 12), rng.uniform(-np.pi, np.pi, 12), rng.uniform(-0.6, 0.6, 12)
        )
    ]
    outcomes = set()
    for pose in poses:
        valid = solver.compute(pose, OBJECT, reasons=False).count > 0
        outcomes.add(valid)
        checked = _env_at(pose, grasp_check=True)
        assert checked.supervisor.grasp_is_robust() == valid
        plain = _env_at(pose)
        arm = [0.5, -0.3, 0.2, 0.0, 0.0, 0.1]
        _, _, term, _, info = checked.step(_a(checked, 0.5, 0.2, arm=arm, grasp=1.0))
        assert info["grasped"] == valid == info["success"]
        assert term == (valid or info["collided"])  # a vetoed grasp drives on
        assert info["grasp_vetoed"] == (not valid) and not info["grasp_by_rule"]
        if not valid:
            plain.step(_a(plain, 0.5, 0.2, grasp=-1.0))
            np.testing.assert_array_equal(checked.scene.base_pose, plain.scene.base_pose)
            np.testing.assert_array_equal(checked.scene.q_arm, plain.scene.q_arm)
    assert outcomes == {True, False}


def test_grasp_check_margin_is_in_noise_standard_deviations():
    env = _env_at((-0.95, 0.0, 0.0), noise=1.0, grasp_check=True)
    sup = env.supervisor
    assert env.ik_count() > 0
    # Paper noise at ~1 m (1 cm, 0.01 rad): the estimate and its 2-sigma shifts all have IK.
    assert sup.grasp_is_robust()
    est = env.estimate
    s_xy, s_yaw = env.scene.noise.sigmas(np.hypot(est[0], est[1]))
    base = env.scene.base_pose
    for axis, s in ((0, s_xy), (1, s_xy), (2, s_yaw)):
        for sign in (-1, 1):
            shifted = est + sign * EXEC.sigmas * s * np.eye(3)[axis]
            assert env.solver.compute(base, compose(base, shifted), reasons=False).count > 0
    # A margin of 100 sigma (1 m at this distance) puts a shifted object out of reach.
    assert not sup.grasp_is_robust(sigmas=100.0)
    # Ground truth: no shifts, the check is the true IK set.
    assert _env_at((-0.95, 0.0, 0.0), grasp_check=True).supervisor.grasp_is_robust(sigmas=100.0)


def test_a_stopped_base_grasps_where_the_check_passes():
    for pose, valid in (((-0.95, 0.0, 0.0), True), ((-1.6, 0.0, 0.0), False)):
        for stall in (True, False):
            env = _env_at(pose, grasp_check=True, stall_grasp=stall)
            assert (env.ik_count() > 0) == valid
            # v = 0 (a_base[0] = -1), no turn, pi_grasp says no: the base stands still.
            _, _, term, _, info = env.step(_a(env, -1.0, 0.0, grasp=-1.0))
            assert not term and not info["grasp_on_stall"]  # one step to see it stopped
            _, _, term, _, info = env.step(_a(env, -1.0, 0.0, grasp=-1.0))
            assert info["grasp_on_stall"] == info["grasped"] == term == (stall and valid)
            assert info["grasp_by_rule"] == info["grasp_on_stall"]
            if term:
                assert info["success"] and info["manip_time"] > 0
    # A base still moving (10 cm per step) does not count as stopped.
    env = _env_at((-1.3, 0.0, 0.0), grasp_check=True, stall_grasp=True)
    for _ in range(2):
        _, _, _, _, info = env.step(_a(env, 1.0, 0.0, grasp=-1.0))
        assert not info["grasp_on_stall"]


def test_eager_grasp_takes_the_first_pose_where_the_check_passes():
    """Driving straight at the object with pi_grasp saying no: the eager rule grasps at the
    first base pose where the robust check passes, and not one step earlier."""
    for noise in (0.0, 1.0):
        env = _env_at((-1.9, 0.0, 0.0), noise=noise, grasp_check=True, eager_grasp=True)
        robust_before = []
        for _ in range(env.horizon):
            robust_before.append(env.supervisor.grasp_is_robust())
            _, _, term, trunc, info = env.step(_a(env, 0.0, 0.0, grasp=-1.0))
            if term or trunc:
                break
        assert info["grasp_eager"] and info["grasped"] and info["success"], info
        assert robust_before[-1] and not any(robust_before[:-1])
        assert len(robust_before) > 1  # it started out of reach
        assert info["manip_time"] >= 0 and info["grasp_by_rule"]


def _servo_env(pose, noise, servo=True, lookahead=False, scenario=None, obj=OBJECT):
    return _env_at(
        pose,
        noise=noise,
        scenario=scenario,
        obj=obj,
        grasp_check=True,
        eager_grasp=True,
        final_servo=servo,
        base_lookahead=lookahead,
    )


#: The object's collision box is 5 x 5 cm about its yaw axis (models/object.urdf): a point
#: of it lies at most 2.5 sqrt 2 cm from that axis.
OBJECT_RADIUS = 0.025 * np.sqrt(2.0)


def _servo_margin(env, estimate_B) -> float:
    """The clearance the servo's path must keep from the object at the estimate (base frame),
    computed here from the noise model's numbers: k sigma_xy + k sigma_yaw * OBJECT_RADIUS at
    the estimate's distance (k = ``execution.servo_sigmas``)."""
    noise, d, k = env.scenario.noise, np.hypot(*estimate_B[:2]), EXEC.servo_sigmas
    return k * noise.position_per_m * d + k * noise.yaw_per_m * d * OBJECT_RADIUS


def _robot_object_distance(env, base_pose, object_pose, q_arm, cap) -> float:
    """The smallest signed distance between the object and the robot, straight from Drake's
    SceneGraph on a context of its own, the pairs told apart by model instance (capped)."""
    st = env.station
    plant, ctx = st.plant, st.diagram.CreateDefaultContext()
    plant_ctx = plant.GetMyMutableContextFromRoot(ctx)
    plant.SetPositions(plant_ctx, st.full_q(base_pose, q_arm, object_pose))
    query = plant.get_geometry_query_input_port().Eval(plant_ctx)
    inspector = query.inspector()

    def model(gid):
        return plant.GetModelInstanceName(
            plant.GetBodyFromFrameId(inspector.GetFrameId(gid)).model_instance()
        )

    best = cap
    for pair in query.ComputeSignedDistancePairwiseClosestPoints(cap):
        names = {model(pair.id_A), model(pair.id_B)}
        if "object" in names and names & {"ur5e", "gripper", "mobile_base"}:
            best = min(best, pair.distance)
    return best


def _substeps(env, base_pose, q_arm, v, w, qdot):
    """(base pose, arm) at each collision substep of the step under (v, w, qdot) from
    ``base_pose`` and ``q_arm``: the exact unicycle, the arm linear, clipped to its limits."""
    sim, st = env.scene, env.station
    for k in range(1, sim.substeps + 1):
        t = sim.dt * k / sim.substeps
        q = np.clip(q_arm + qdot * t, st.arm_lower, st.arm_upper)
        yield integrate_unicycle(base_pose, v, w, t), q


def _servo_path_free(env, state, v, w, qdot) -> bool:
    """Whether the servo may take the step under (v, w, qdot) from ``state`` (base pose, arm,
    estimate in the base frame): at every collision substep no collision with the object at
    the estimate, and the robot at least :func:`_servo_margin` from it."""
    base, q_arm, estimate_B = state
    solver, margin = IkSetSolver(env.station), _servo_margin(env, estimate_B)
    estimate = compose(base, estimate_B)
    for pose, q in _substeps(env, base, q_arm, v, w, qdot):
        if solver.in_collision(pose, estimate, q):
            return False
        if margin > 0 and _robot_object_distance(env, pose, estimate, q, margin) < margin:
            return False
    return True


def _moved_objects(env, state, n, rng) -> list[np.ndarray]:
    """``n`` object poses (W) drawn within k sigma_xy of the estimate of ``state`` in position
    and k sigma_yaw in yaw (k = ``execution.servo_sigmas``), a third on the rim of both."""
    base, _, est = state
    noise, d, k = env.scenario.noise, np.hypot(*est[:2]), EXEC.servo_sigmas
    r = k * noise.position_per_m * d * np.sqrt(rng.uniform(size=n))
    r[: n // 3] = k * noise.position_per_m * d
    phi = rng.uniform(0, 2 * np.pi, n)
    yaw = k * noise.yaw_per_m * d * rng.choice([-1.0, 1.0], n)
    yaw[n // 3 :] *= rng.uniform(size=n - n // 3)
    return [compose(base, est + o) for o in np.c_[r * np.cos(phi), r * np.sin(phi), yaw]]


def _path_collides(env, v, w, qdot, objects=None) -> bool:
    """Whether the straight arm path under (v, w, qdot) from here collides, at the collision
    substeps, with the object at the estimate or at any of its shifts (default: the grasp
    check's; checked on a separate solver of the same station)."""
    sim, solver = env.scene, IkSetSolver(env.station)
    objects = env.supervisor.estimate_and_shifts() if objects is None else objects
    for k in range(1, sim.substeps + 1):
        t = sim.dt * k / sim.substeps
        pose = integrate_unicycle(sim.base_pose, v, w, t)
        q = np.clip(sim.q_arm + qdot * t, env.station.arm_lower, env.station.arm_upper)
        if any(solver.in_collision(pose, o, q) for o in objects):
            return True
    return False


def _tcp_in_grasp_frames(st, base_pose, q_arm, object_pose) -> list:
    """X_GT (Drake FK) of the TCP in every grasp frame of the object at ``object_pose``."""
    plant = st.plant
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, st.full_q(base_pose, q_arm, object_pose))
    tcp = st.frames["tcp"]
    return [plant.CalcRelativeTransform(ctx, st.frames[f"grasp_{n}"], tcp) for n in st.grasp_names]


#: An arm fast enough (8 rad/s) to reach any servo target in one step, the object turned so
#: that the servo heads for a standoff: where the standoff is reached, Drake FK checks it.
FAST_ARM = "{arm: {velocity_max: 8.0}}"


@pytest.mark.parametrize(
    "noise, arm, obj", [(0.0, "", OBJECT), (1.0, "", OBJECT), (1.0, FAST_ARM, (0.0, 0.0, 0.0))]
)
def test_final_servo_heads_for_the_grasp_on_the_predicted_last_step(noise, arm, obj):
    """Driving straight in with pi_arm still: on the step after which the robust check is
    predicted to pass, and on no other step, the arm servos toward the grasp for the estimate
    at the predicted pose. Against an independent reference: its path misses the estimate and
    its ``servo_sigmas`` shifts (diagonals included); it leaves no more grasp time for the
    estimate than the arm held, nor than any free fraction of the straight step toward the
    fastest IK solution (the servo before its standoffs, recomputed here); where it heads for
    a standoff and gets there, Drake FK puts the TCP that far back along a grasp's approach
    axis, in the grasp's orientation. The episode then grasps sooner after the base stops
    than without the servo."""
    scenario = load_scenario(scenario_text=arm) if arm else None
    env = _servo_env((-1.9, 0.0, 0.0), noise, scenario=scenario, obj=obj)
    st, sim, sup = env.station, env.scene, env.supervisor
    v = 0.5 * env.scenario.base.v_max  # a_v = 0
    servoed = standoffs = 0

    def left(q, sols):
        return grasp_time(q, sols, env.v_arm, env.a_arm, st.arm_lower, st.arm_upper).time

    for _ in range(env.horizon):
        q0 = sim.q_arm.copy()
        pred = integrate_unicycle(sim.base_pose, v, 0.0, sim.dt)
        predicted = not sup.grasp_is_robust() and sup.grasp_is_robust(base_pose=pred)
        if predicted:
            state = (sim.base_pose.copy(), q0, sup.estimate.copy())
            estimate = compose(sim.base_pose, sup.estimate)
            sols = IkSetSolver(st).compute(pred, estimate, reasons=False).all_solutions()
            target = grasp_time(q0, sols, env.v_arm, env.a_arm, st.arm_lower, st.arm_upper).target
            full = np.clip((target - q0) / sim.dt, -env.v_arm, env.v_arm)
            free = [
                f for f in EXEC.servo_fractions if _servo_path_free(env, state, v, 0.0, f * full)
            ]
            best_fraction = min((left(q0 + f * full * sim.dt, sols) for f in free), default=None)
        _, _, term, trunc, info = env.step(_a(env, 0.0, 0.0, grasp=-1.0))
        if term or trunc:
            break
        if not predicted or info["arm_servo"] == 0.0:
            assert info["arm_servo"] == 0.0 and np.array_equal(sim.q_arm, q0)
            # No servo on a predicted step: no free fraction leaves less than the arm held.
            assert not predicted or best_fraction is None or best_fraction >= left(q0, sols)
            continue
        servoed += 1
        qdot = (sim.q_arm - q0) / sim.dt
        assert _servo_path_free(env, state, v, 0.0, qdot)
        # What the margin is for: no object pose within its sigmas touches the path.
        solver = IkSetSolver(st)
        for obj_pose in _moved_objects(env, state, 30, np.random.default_rng(servoed)):
            for pose, q in _substeps(env, state[0], q0, v, 0.0, qdot):
                assert not solver.in_collision(pose, obj_pose, q), (obj_pose, pose)
        # grasp_time is a min over piecewise-smooth times of joint gaps; the arm lands on
        # q0 + qdot dt to a few ulps (~1e-15 rad), which moves a time by ~1e-13 s at the
        # accelerating start (t ~ sqrt(gap)): 1e-9 s is far above that, far below any step.
        assert left(sim.q_arm, sols) <= left(q0, sols) + 1e-9
        if best_fraction is not None:
            assert left(sim.q_arm, sols) <= best_fraction + 1e-9
        d = info["servo_standoff"]
        assert d == 0.0 or d in EXEC.servo_standoffs
        if d > 0 and np.all(np.abs(qdot) < env.v_arm - 1e-9):  # not clipped: reached
            standoffs += 1
            X_GT = _tcp_in_grasp_frames(st, pred, sim.q_arm, estimate)
            # Analytic IK and Drake FK of the same kinematics agree to ~1e-12 m / rad over
            # ~1 m of arm (tests/test_kinematics.py); 1e-8 leaves four orders of magnitude.
            assert any(
                np.allclose(X.translation(), [0.0, 0.0, -d], atol=1e-8)
                and X.rotation().ToAngleAxis().angle() < 1e-8
                for X in X_GT
            ), [X.translation() for X in X_GT]
    assert servoed >= 1 and info["grasp_eager"] and info["success"], info
    if arm:
        assert standoffs >= 1, "the fast arm must reach a standoff"
    plain = _servo_env((-1.9, 0.0, 0.0), noise, servo=False, scenario=scenario, obj=obj)
    plain_info = _finish(plain, _a(env, 0.0, 0.0))
    assert plain_info["nav_time"] == info["nav_time"]  # the same drive, the arm apart
    assert info["manip_time"] < plain_info["manip_time"]


@pytest.mark.parametrize("noise", [0.0, 1.0])
def test_a_servo_whose_prediction_fails_is_undone(noise):
    """After the servo has moved the arm, a step that neither grasps nor servos (pi_grasp says
    no and the base turns away, so the check is not predicted to pass) does not carry out
    pi_arm's command: the arm heads straight back to where pi_arm left it (within the velocity
    limits), the base turning by the largest fraction whose path an independent check finds
    free — of the estimate and its shifts, and, with noise, keeping the servo's clearance from
    the estimate (the way back starts next to the object); once the arm is back, pi_arm's
    commands are carried out again."""
    env = _env_at((-1.9, 0.0, 0.0), noise=noise, grasp_check=True, final_servo=True)
    sim, v_arm = env.scene, env.v_arm
    arm = np.full(6, 0.2)
    q0 = sim.q_arm.copy()
    _, _, _, _, info = env.step(_a(env, 0.0, 0.0, arm=arm))
    assert info["arm_servo"] == 0.0 and not info["servo_undo"]
    assert not np.array_equal(sim.q_arm, q0)  # pi_arm's own command, carried out
    for _ in range(env.horizon):
        handed = sim.q_arm.copy()
        _, _, term, _, info = env.step(_a(env, 0.0, 0.0))
        assert not term
        if info["arm_servo"] > 0:
            break
    assert info["arm_servo"] > 0, "the drive must reach a servoed last step"
    w_max = env.scenario.base.omega_max
    q, start = sim.q_arm.copy(), sim.base_pose.copy()
    assert not env.supervisor.grasp_is_robust(base_pose=integrate_unicycle(start, 0, w_max, sim.dt))
    back = np.clip((handed - q) / sim.dt, -v_arm, v_arm)
    assert np.any(np.abs(handed - q) > 0)
    fractions = sorted({0.0, 1.0, *EXEC.servo_fractions})
    state = (start, q, env.supervisor.estimate.copy())
    free = [
        f
        for f in fractions
        if not _path_collides(env, 0.0, f * w_max, back)
        and _servo_path_free(env, state, 0.0, f * w_max, back)
    ]
    assert free, "the way back must be free for the scene to test the undo"
    _, _, term, _, info = env.step(_a(env, -1.0, 1.0, arm=arm))
    assert info["servo_undo"] and not info["undo_held"] and info["arm_servo"] == 0.0
    assert info["undo_guard"] == max(free) and not info["collided"]
    # The arm integrates q + qdot dt, clipped to the joint limits: joint values of magnitude
    # ~3 agree to a few ulps (~1e-15) on any CPU; 1e-12 leaves three orders of magnitude.
    np.testing.assert_allclose(sim.q_arm, q + back * sim.dt, atol=1e-12)
    # The scene integrates the same closed form (see the veto guard's test for the tolerance).
    expected = integrate_unicycle(start, 0.0, max(free) * w_max, sim.dt)
    np.testing.assert_allclose(sim.base_pose, expected, atol=1e-12)
    while info["servo_undo"]:
        q = sim.q_arm.copy()
        _, _, term, _, info = env.step(_a(env, -1.0, 0.0, arm=arm))
        assert not term
    # The last undo step adds (handed - q) / dt * dt to q: handed to a few ulps, as above.
    np.testing.assert_allclose(q, handed, atol=1e-12)  # back, and pi_arm's again
    assert info["arm_servo"] == 0.0 and not np.array_equal(sim.q_arm, q)


def _guarded_env(dynamics: str, base_pose=(3.0, 0.0, 0.0)) -> SupervisedEnv:
    """A ground-truth env under the arm guard alone, the arm moving as ``dynamics`` says."""
    sc = load_scenario(scenario_text=f"{{control: {{arm_dynamics: {dynamics}}}}}")
    env = SupervisedEnv(PreGraspEnv(sc, noise_scale=0.0), Rules(arm_guard=True))
    env.reset(options={"scene": Scene(0, tuple(base_pose), OBJECT, seed=1)})
    return env


def _brakes_free_after(fraction: float, qdot) -> bool:
    """Replayed on a fresh scene without rules: whether the step under ``fraction * qdot`` is
    free and the scene's own braking after it (``SteppedScene.brake``) touches nothing."""
    env = _guarded_env("accel_limited")
    r = env.scene.step(0.0, 0.0, fraction * np.asarray(qdot))
    return not r.collided and env.scene.brake()[1] == []


def test_the_arm_guard_keeps_the_largest_fraction_the_arm_can_brake_from():
    """Wrist 2 swung toward the upper arm at 0.5 rad/s: under ``accel_limited`` the step is
    free but braking after it is not (tests/test_stepped.py); the guard keeps the largest
    fraction after which the scene's own braking touches nothing — the next larger one
    brakes into the arm (replayed without rules) — and a slow command whole."""
    qdot = np.array([0.0, 0.0, 0.0, 0.0, -0.5, 0.0])
    env = _guarded_env("accel_limited")
    command, d = env.supervisor.supervise(Command(0.0, 0.0, qdot, False))
    fractions = sorted({1.0, 0.0, *EXEC.servo_fractions})
    assert d.arm_guard in fractions and d.arm_guard < 1.0
    np.testing.assert_array_equal(command.qdot, d.arm_guard * qdot)
    assert _brakes_free_after(d.arm_guard, qdot)
    larger = fractions[fractions.index(d.arm_guard) + 1]
    assert not _brakes_free_after(larger, qdot)
    slow = 0.1 * qdot
    command, d = _guarded_env("accel_limited").supervisor.supervise(Command(0, 0, slow, False))
    assert d.arm_guard == 1.0 and np.array_equal(command.qdot, slow)
    assert _brakes_free_after(1.0, slow)


def _steps_free(fraction: float, qdot) -> bool:
    """Replayed on a fresh ``instant`` scene without rules: whether the step under
    ``fraction * qdot`` is collision free (the scene's own collision check)."""
    env = _guarded_env("instant")
    return not env.scene.step(0.0, 0.0, fraction * np.asarray(qdot)).collided


def test_the_arm_guard_keeps_the_largest_free_fraction_of_an_arm_that_stops_at_once():
    """Under ``instant`` there is no braking to guard, but the step itself can drive the arm
    into something: wrist 2 swung toward the upper arm at full speed for a whole step collides
    (replayed without rules), the guard keeps the largest fraction whose step the scene finds
    free — the next larger one collides — and a command whose step is free whole."""
    env = _guarded_env("instant")
    qdot = np.zeros(6)
    qdot[4] = -env.env.v_arm[4]
    assert not _steps_free(1.0, qdot)
    command, d = env.supervisor.supervise(Command(0.0, 0.0, qdot, False))
    fractions = sorted({1.0, 0.0, *EXEC.servo_fractions})
    assert d.arm_guard in fractions and d.arm_guard < 1.0
    np.testing.assert_array_equal(command.qdot, d.arm_guard * qdot)
    assert _steps_free(d.arm_guard, qdot)
    assert not _steps_free(fractions[fractions.index(d.arm_guard) + 1], qdot)
    free = np.array([0.0, 0.0, 0.0, 0.0, -0.05, 0.0])  # 0.075 rad in the step
    assert _steps_free(1.0, free)
    command, d = _guarded_env("instant").supervisor.supervise(Command(0.0, 0.0, free, False))
    assert d.arm_guard == 1.0 and np.array_equal(command.qdot, free)


def test_an_arm_guard_that_holds_the_arm_guards_the_base_too():
    """Backed up to the table, facing away, turning in place at the full rate with the arm
    commanded: no fraction of the arm command is free (the base's turn alone swings it into
    the table), so the guard holds the arm — and, as the veto guard does, keeps the largest
    fraction of the base command whose path with the arm held an independent check finds free.
    Before, the held arm was carried on by the base (3x budget policy, seed 777: 4 of 500
    scenes ended in arm–object collisions so)."""
    pose, a_w = (-0.93, 0.0, np.pi), 1.0  # v = 0 (a_v = -1), omega = omega_max
    plain = _env_at(pose)
    qdot_a = np.full(6, 0.2)
    _, _, _, _, info = plain.step(_a(plain, -1.0, a_w, arm=qdot_a))
    assert info["collided"]
    env = _env_at(pose, arm_guard=True)
    w_max = env.scenario.base.omega_max
    fractions = sorted({0.0, 1.0, *EXEC.servo_fractions})
    free = [f for f in fractions if not _path_collides(env, 0.0, f * w_max, np.zeros(6))]
    q0 = env.scene.q_arm.copy()
    _, _, _, _, info = env.step(_a(env, -1.0, a_w, arm=qdot_a))
    assert info["arm_guard"] == 0.0 and not info["collided"]
    assert info["guard_base"] == max(free) < 1.0
    np.testing.assert_array_equal(env.scene.q_arm, q0)


def test_the_arm_guard_stops_the_base_carrying_an_arm_at_rest_into_the_table():
    """Backed up to the table, facing away, turning in place at the full rate with the arm at
    rest and commanded to stay: the turn alone swings the arm into the table (replayed without
    rules). The guard checks such a step too (before 2026-12-21 it let an arm at rest and
    commanded to stay pass unchecked) and scales the base command as the veto guard does —
    for ``ours`` and, the same supervisor, for a planner's step (``Executor.guarded``: MNMM's
    last path step carrying its pre-grasp arm into the object was 11 of ``mnmm-servo``'s 12
    failures on 300 scenes of the lever seed 777)."""
    from types import SimpleNamespace

    from drake_mm.station import make_station
    from optimization.executor import Executor
    from optimization.irm import load_or_build_irm
    from optimization.planners import PlanningContext

    pose, a_w = (-0.93, 0.0, np.pi), 1.0  # v = 0 (a_v = -1), omega = omega_max
    plain = _env_at(pose)
    _, _, _, _, info = plain.step(_a(plain, -1.0, a_w))
    assert info["collided"]
    env = _env_at(pose, arm_guard=True)
    w_max = env.scenario.base.omega_max
    fractions = sorted({0.0, 1.0, *EXEC.servo_fractions})
    free = [f for f in fractions if not _path_collides(env, 0.0, f * w_max, np.zeros(6))]
    assert 0.0 < max(free) < 1.0
    _, _, _, _, info = env.step(_a(env, -1.0, a_w))
    assert info["arm_guard"] == 0.0 and info["guard_base"] == max(free) and not info["collided"]

    scenario = Scenario()
    station = make_station(scenario)
    ctx = PlanningContext.create(station, load_or_build_irm(scenario, progress=False))
    noise = PoseNoiseModel.from_config(scenario.noise, 0.0)
    ex = Executor(ctx, SteppedScene(station, noise), rules=Rules(arm_guard=True))
    obs = ex.scene.reset(Scene(0, pose, OBJECT, seed=1))
    u, qdot = ex.guarded(np.array([0.0, w_max]), np.zeros(6), obs)
    assert not qdot.any()
    check = SimpleNamespace(scene=ex.scene, station=station, supervisor=ex.supervisor)
    planner_free = [f for f in fractions if not _path_collides(check, 0.0, f * w_max, np.zeros(6))]
    np.testing.assert_array_equal(u, [0.0, max(planner_free) * w_max])
    free_turn = np.array([0.0, -0.05])  # a slight turn the other way is free: left whole
    assert not _path_collides(check, 0.0, free_turn[1], np.zeros(6))
    np.testing.assert_array_equal(ex.guarded(free_turn, np.zeros(6), obs)[0], free_turn)


def test_the_base_guard_of_a_held_arm_brakes_it_under_accel_limited():
    """Under ``accel_limited`` an arm swinging at 0.5 rad/s needs 2 s to stop (0.25 rad/s^2),
    longer than the 1.5 s step. Beside the table, turning, the shoulder swinging: no fraction of
    the arm command is free, so the guard holds the arm — it brakes within the step and after
    it — and keeps the largest base fraction whose step, replayed on a fresh scene without
    rules, touches nothing and whose braking after it (``SteppedScene.brake``) touches nothing;
    the next larger fraction's step collides, as the unguarded step does. (The guard checks
    the braking after the step too, ``Supervisor.arm_can_stop``; in a search over 300 random
    states near the table, 12 where the guard held the arm and moved the base, the step-only
    check of before had kept a fraction the arm could stop from in all 12.)"""
    sc = load_scenario(scenario_text="{control: {arm_dynamics: accel_limited}}")
    pose, (v, w) = (-0.9386, 0.3367, 2.2953), (-0.0705, 0.1956)
    swing = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])

    def fresh(rules: Rules) -> SupervisedEnv:
        env = SupervisedEnv(PreGraspEnv(sc, noise_scale=0.0), rules)
        env.reset(options={"scene": Scene(0, pose, OBJECT, seed=1)})
        env.scene.arm_velocity = swing.copy()  # moving from the step before
        return env

    def free(f: float, qdot) -> bool:
        scene = fresh(Rules()).scene
        return not scene.step(f * v, f * w, qdot).collided and scene.brake()[1] == []

    assert not free(1.0, swing)
    command, d = fresh(Rules(arm_guard=True)).supervisor.supervise(Command(v, w, swing, False))
    assert d.arm_guard == 0.0 and np.array_equal(command.qdot, np.zeros(6))
    fractions = sorted({0.0, 1.0, *EXEC.servo_fractions})
    assert 0.0 < d.guard_base < 1.0 and (command.v, command.omega) == (
        d.guard_base * v,
        d.guard_base * w,
    )
    assert free(d.guard_base, np.zeros(6))
    assert not free(fractions[fractions.index(d.guard_base) + 1], np.zeros(6))


@pytest.mark.parametrize("noise", [0.0, 1.0])
def test_the_veto_guard_keeps_the_largest_free_fraction_of_a_vetoed_drive_on(noise):
    """Backed up to the table, facing away, turning in place at the full rate with a grasp
    decided where the check fails: without the guard the vetoed step swings the base into the
    table; with it the step turns by the largest fraction of 1 and ``servo_fractions`` whose
    path (the arm held) an independent check finds free — of the estimate and its shifts; the
    arm is the method's own, not servoed, so no clearance is asked of it, with noise or
    without — the next larger one is not — and touches nothing. A free drive-on is left
    whole."""
    pose, a_w = (-0.93, 0.0, np.pi), 1.0  # v = 0 (a_v = -1), omega = omega_max
    plain = _env_at(pose, noise=noise, grasp_check=True)
    _, _, _, _, info = plain.step(_a(plain, -1.0, a_w, grasp=1.0))
    assert info["grasp_vetoed"] and info["collided"] and "base-table" in info["categories"]
    env = _env_at(pose, noise=noise, grasp_check=True, veto_guard=True)
    w_max = env.scenario.base.omega_max
    fractions = sorted({0.0, 1.0, *EXEC.servo_fractions})
    free = [f for f in fractions if not _path_collides(env, 0.0, f * w_max, np.zeros(6))]
    q0 = env.scene.q_arm.copy()
    _, _, term, _, info = env.step(_a(env, -1.0, a_w, grasp=1.0))
    assert info["grasp_vetoed"] and not info["collided"] and not term
    assert info["veto_guard"] == max(free) < 1.0
    assert fractions[fractions.index(max(free)) + 1] not in free
    expected = integrate_unicycle(pose, 0.0, max(free) * w_max, env.scene.dt)
    # The scene integrates the same closed form: poses of magnitude ~3 agree to a few ulps
    # (~1e-15) on any CPU; 1e-12 leaves three orders of magnitude.
    np.testing.assert_allclose(env.scene.base_pose, expected, atol=1e-12)
    np.testing.assert_array_equal(env.scene.q_arm, q0)  # the arm held, as for any veto
    far = _env_at((-3.0, 0.0, 0.0), noise=noise, grasp_check=True, veto_guard=True)
    _, _, _, _, info = far.step(_a(far, 1.0, 0.0, grasp=1.0))
    assert info["grasp_vetoed"] and info["veto_guard"] == 1.0
    v_max = far.scenario.base.v_max
    np.testing.assert_allclose(far.scene.base_pose, (-3.0 + v_max * far.scene.dt, 0, 0), atol=1e-12)


def _left_after_servo(env, end):
    """Grasp time a full one-step servo toward ``end`` leaves (hand computation)."""
    st, sim = env.station, env.scene
    est = env.supervisor.estimate_and_shifts()[0]
    sols = IkSetSolver(st).compute(end, est, reasons=False).all_solutions()
    lim = (env.v_arm, env.a_arm, st.arm_lower, st.arm_upper)
    q = sim.q_arm
    step = np.clip((grasp_time(q, sols, *lim).target - q) / sim.dt, -env.v_arm, env.v_arm)
    return grasp_time(q + step * sim.dt, sols, *lim).time


def test_base_lookahead_takes_the_command_leaving_the_least_grasp_time():
    """In front of the object, pi_base says "stop": the lookahead drives, among the grid
    commands whose end pose passes the check (brute force over the whole grid here), to the one
    that leaves the servoed arm the least grasp time, and the next step grasps; a base far away
    keeps its command."""
    env = _servo_env((-1.3, 0.0, 0.0), 1.0, lookahead=True)
    sim, sc, sup = env.scene, env.scenario, env.supervisor
    assert not sup.grasp_is_robust()
    start = sim.base_pose.copy()
    ok = []
    for a_v in np.linspace(-1, 1, EXEC.lookahead_grid[0]):
        for a_w in np.linspace(-1, 1, EXEC.lookahead_grid[1]):
            vc, wc = (a_v + 1) / 2 * sc.base.v_max, a_w * sc.base.omega_max
            end = integrate_unicycle(start, vc, wc, sim.dt)
            if sup.grasp_is_robust(base_pose=end) and not _path_collides(env, vc, wc, np.zeros(6)):
                ok.append((_left_after_servo(env, end), end))
    assert len(ok) >= 2, "the scene must offer a choice of robust poses within one step"
    assert not sup.grasp_is_robust(base_pose=start)  # "stop" reaches none
    best = min(ok, key=lambda x: x[0])[1]
    _, _, term, _, info = env.step(_a(env, -1.0, 0.0, grasp=-1.0))
    assert info["base_lookahead"] and not term
    np.testing.assert_allclose(sim.base_pose, best, atol=1e-12)
    _, _, term, _, info = env.step(_a(env, -1.0, 0.0, grasp=-1.0))
    assert term and info["grasp_eager"] and info["success"]
    # Far from the table no command is changed.
    env = _servo_env((-3.5, 0.0, 0.0), 1.0, lookahead=True)
    _, _, _, _, info = env.step(_a(env, -1.0, 0.0, grasp=-1.0))
    assert not info["base_lookahead"]
    np.testing.assert_allclose(env.scene.base_pose, (-3.5, 0.0, 0.0), atol=1e-12)


def test_base_lookahead_keeps_the_methods_command_when_it_is_best():
    """The method's own command is kept when no grid command leaves less grasp time (ties
    included): driving on at the command the lookahead itself chose is not changed."""
    env = _servo_env((-1.3, 0.0, 0.0), 0.0, lookahead=True)
    probe = _servo_env((-1.3, 0.0, 0.0), 0.0, lookahead=True)
    choice = probe.supervisor.lookahead_command(0.0, 0.0)
    assert choice is not None
    assert env.supervisor.lookahead_command(*choice) is None
    a_v, a_w = 2 * choice[0] / env.scenario.base.v_max - 1, choice[1] / env.scenario.base.omega_max
    _, _, _, _, info = env.step(_a(env, a_v, a_w, grasp=-1.0))
    assert not info["base_lookahead"]
    np.testing.assert_allclose(
        env.scene.base_pose, integrate_unicycle((-1.3, 0.0, 0.0), *choice, env.scene.dt), atol=1e-12
    )


def test_the_rules_read_no_true_object_pose():
    """One episode of the shipped ``ours`` (every rule on) in which a rule changes a command,
    then its observation stream replayed to a second supervisor whose scene holds the object
    8 cm and 0.3 rad away from where it truly was: every command and decision is the same."""
    from rl.policy import LayeredPolicy

    scenario = Scenario()
    policy = LayeredPolicy()
    env = SupervisedEnv(PreGraspEnv(scenario), Rules.of(scenario.execution.rules))

    def episode(scene):
        obs, _ = env.reset(options={"scene": scene})
        records = []
        prev = env.scene.base_pose.copy()
        while True:
            state = (env.scene.base_pose.copy(), env.scene.q_arm.copy(), env.estimate, prev.copy())
            command = env.decode(policy.act(obs))
            out = env.supervisor.supervise(command)
            records.append((state, command, out))
            prev = env.scene.base_pose.copy()
            # Carry the supervised command out as SupervisedEnv.step does.
            obs, _, term, trunc, _ = env.execute(out[0])
            if not out[0].grasp:
                env.supervisor.observe(env.estimate, moved=env.scene.base_pose - prev)
            if term or trunc:
                return records

    # The first scene (of a fixed seed) where the lookahead, the servo or the eager grasp acts:
    # an episode where no rule changes anything would replay trivially.
    for scene in sample_scenes(scenario.sampler, 8, seed=11):
        records = episode(scene)
        if any(o[1].base_lookahead or o[1].arm_servo or o[1].grasp_eager for *_, o in records):
            break
    else:
        pytest.fail("no rule acted in 8 episodes of the shipped policy")

    replay = SupervisedEnv(PreGraspEnv(scenario), Rules.of(scenario.execution.rules))
    moved_object = tuple(np.asarray(scene.object_pose) + np.array([0.08, -0.08, 0.3]))
    sup = replay.supervisor
    for i, ((base, q, est, before), command, (out_cmd, out_dec)) in enumerate(records):
        replay.scene.reset(Scene(0, tuple(base), moved_object, seed=1), q_arm=q)
        if i == 0:
            sup.reset(est)
        else:
            sup.observe(est, moved=base - before)
        got_cmd, got_dec = sup.supervise(command)
        assert got_dec == out_dec, i
        assert (got_cmd.v, got_cmd.omega, got_cmd.grasp) == (
            out_cmd.v,
            out_cmd.omega,
            out_cmd.grasp,
        )
        np.testing.assert_array_equal(got_cmd.qdot, out_cmd.qdot)


def test_ours_nocheck_carries_out_every_grasp_decision_as_made():
    """The policy without rules: each episode ends at the first step where pi_grasp's score
    says grasp (or earlier by a collision, or at the horizon), and its row says so."""
    from drake_mm.evaluation import policy_grasp_share
    from drake_mm.methods import MethodContext
    from rl.methods import build_ours_nocheck

    scenario = Scenario()
    method = build_ours_nocheck(MethodContext(scenario=scenario))
    assert isinstance(method.env, PreGraspEnv)  # no rules: the bare environment
    decided: list[int] = []
    act = method.policy.act

    def recording(obs):
        a = act(obs)
        decided.append(int((a[-1] + 1) / 2 > scenario.rewards.tau_grasp))
        return a

    method.policy.act = recording
    rows = []
    for scene in sample_scenes(scenario.sampler, 6, seed=23):
        decided.clear()
        row = method.run(scene)
        rows.append(row)
        first = decided.index(1) + 1 if 1 in decided else None
        if row["grasp_by"] == "policy":
            assert first == row["steps"] + 1  # the grasp step does not move the robot
        else:
            assert row["grasp_by"] == "" and (first is None or row["failure"].startswith("coll"))
    assert policy_grasp_share(rows) == 1.0


def test_mnmm_servo_never_grasps_where_the_robust_check_fails():
    """MNMM under the planner's rules on noisy scenes: every grasp it commits passes the check
    recomputed independently (a fresh IK-set solver, the noise model's sigmas) for the
    estimate it was decided on; a servoed last step appears; rows carry the method's name."""
    from drake_mm.station import make_station
    from optimization.executor import Executor
    from optimization.irm import load_or_build_irm
    from optimization.planners import PlanningContext, make_planner

    scenario = Scenario()
    station = make_station(scenario)
    ctx = PlanningContext.create(station, load_or_build_irm(scenario, progress=False))
    noise = PoseNoiseModel.from_config(scenario.noise, 3.0)  # often not robust on arrival
    rules = Rules.of(scenario.execution.rules)
    ex = Executor(ctx, SteppedScene(station, noise), rules=rules)
    assert ex.rules == Rules(grasp_check=True, final_servo=True, arm_guard=True)
    planner = make_planner("mnmm", ctx)
    solver = IkSetSolver(station)
    servoed = replanned = 0
    for scene in sample_scenes(scenario.sampler, 8, seed=31):
        ep = ex.run(planner, scene, "mnmm-servo")
        assert ep.row()["method"] == "mnmm-servo"
        servoed += ep.servo_steps
        replanned += ep.replans
        if not ep.grasped:
            assert ep.row()["grasp_by"] == ""
            continue
        assert ep.row()["grasp_by"] == "planner"
        base, est = ep.final_base_pose, ep.grasp_estimate
        est_B = relative(base, est)
        s_xy, s_yaw = noise.sigmas(np.hypot(est_B[0], est_B[1]))
        shifts = [np.zeros(3)] + [
            sign * EXEC.sigmas * s * np.eye(3)[axis]
            for axis, s in ((0, s_xy), (1, s_xy), (2, s_yaw))
            for sign in (-1.0, 1.0)
        ]
        for d in shifts:
            assert solver.compute(base, compose(base, est_B + d), reasons=False).count > 0
    assert servoed >= 1


def test_command_is_what_decode_returns():
    env = PreGraspEnv()
    env.reset(seed=0)
    c = env.decode(np.r_[1.0, -1.0, np.zeros(6), 1.0])
    assert isinstance(c, Command) and c.grasp and c.v == env.scenario.base.v_max
    assert c.omega == -env.scenario.base.omega_max and not c.qdot.any()


def test_training_executions_and_the_rules_a_policy_is_deployed_with(tmp_path):
    """``train --execution ours`` trains a policy under the scenario's rules without those
    that fire a grasp and without ``train_without`` (default: the servo, the lookahead and the
    arm guard), and ``ours`` executes it with the evaluation scenario's rules without
    ``eager_grasp`` (the left-out ones and ``stall_grasp`` act on top of it); a policy trained
    as the paper (or one without a record) is executed with every rule of the scenario."""
    import dataclasses as dc
    import json

    from rl.errors import CheckpointError
    from rl.execution import policy_rules
    from rl.learn.config import TrainConfig
    from rl.learn.pipeline import make_layer_env
    from rl.learn.runfiles import scenario_record

    scenario = Scenario()
    ours = training_rules("ours", scenario)
    assert ours == Rules(
        grasp_check=True, veto_guard=True, final_servo=True, base_lookahead=True, arm_guard=True
    )
    assert training_rules("none", scenario) == NO_RULES
    custom = load_scenario(scenario_text="{execution: {rules: [grasp_check, eager_grasp]}}")
    assert training_rules("ours", custom) == Rules(grasp_check=True)
    from rl.policy import DEFAULT_POLICY
    from rl.policy_io import load_layer_policy

    # train's default leaves the servo, the lookahead and the arm guard out too
    # (TrainConfig.train_without).
    cfg = TrainConfig()
    assert cfg.train_without == ["final_servo", "base_lookahead", "arm_guard"]
    trains = dc.replace(ours, final_servo=False, base_lookahead=False, arm_guard=False)
    lower = {k: load_layer_policy(DEFAULT_POLICY / f"layer{k}") for k in (1, 2)}
    for layer in (1, 2, 3):
        env = make_layer_env(layer, cfg.training_scenario(scenario), cfg, lower).env
        assert isinstance(env, SupervisedEnv) and env.rules == trains
        none = TrainConfig(execution="none")
        bare = make_layer_env(layer, none.training_scenario(scenario), none, lower).env
        assert isinstance(bare, PreGraspEnv)
    # Deployed, a policy trained under rules keeps stall_grasp (the standstill breaker), never
    # eager_grasp.
    deployed = dc.replace(ours, stall_grasp=True)
    for execution, expected in (("ours", deployed), ("none", Rules.of(EXEC.rules))):
        (tmp_path / "train.json").write_text(json.dumps({"config": {"execution": execution}}))
        assert policy_rules(tmp_path, scenario) == expected
    # The rules training leaves out act on top of the policy at execution.
    record = {"config": dc.asdict(cfg), "scenario": scenario_record(scenario)}
    (tmp_path / "train.json").write_text(json.dumps(record))
    assert policy_rules(tmp_path, scenario) == deployed
    custom = load_scenario(scenario_text="{execution: {rules: [grasp_check, eager_grasp]}}")
    assert policy_rules(tmp_path, custom) == Rules(grasp_check=True)  # the scenario's rules
    with pytest.raises(ValueError, match="base_lookahead needs final_servo"):
        dc.replace(cfg, train_without=["final_servo"]).training_scenario(scenario)
    lookahead_only = dc.replace(cfg, train_without=["base_lookahead"]).training_scenario(scenario)
    assert training_rules("ours", lookahead_only) == dc.replace(ours, base_lookahead=False)
    with pytest.raises(ValueError, match=r"train_without \(--train-without\) must name rules"):
        dc.replace(cfg, train_without=["fly"]).validate()
    (tmp_path / "train.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="corrupt"):
        policy_rules(tmp_path, scenario)
    (tmp_path / "train.json").unlink()
    assert policy_rules(tmp_path, scenario) == Rules.of(EXEC.rules)  # no record
    with pytest.raises(ValueError, match=r"execution \(--execution\) must be one of ours, none"):
        TrainConfig(execution="all").validate()
    with pytest.raises(ValueError, match="hrl trains as the paper's baseline"):
        TrainConfig(method="hrl", execution="ours").validate()
    assert TrainConfig(method="hrl").validate().execution == "none"  # the baselines' default
    assert TrainConfig().execution == "ours"
