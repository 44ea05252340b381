"""The closed-loop simulation (drake_mm.sim) against independent references: the hand-computed
acceleration-limited transient of open-loop commands, the stepped scene's collision categories,
the noise model's draws and statistics, and the evaluation's row schema."""

import csv
import json

import numpy as np
import pytest

from drake_mm.config import load_scenario
from drake_mm.noise import PoseNoiseModel
from drake_mm.scenes import Scene
from drake_mm.se2 import relative, wrap_angle
from drake_mm.sim.controllers import OpenLoop, get_controller
from drake_mm.sim.diagram import build_simulation, reset_episode
from drake_mm.sim.episode import run_episode
from drake_mm.station import make_station
from drake_mm.stepped import SteppedScene, integrate_unicycle

#: Hand computations of the acceleration-limited arm: a few IEEE +, *, / (no transcendental
#: functions, which differ across CPUs) on angles below 2 pi, so rounding stays below ~1e-14
#: rad; 1e-12 leaves a 100x margin and is still 1e9 x smaller than any modelling error.
HAND_TOL = 1e-12

START = Scene(0, (-3.0, 0.0, 0.0), (0.0, 0.0, 0.3), 7)


def _simulate(commands, until: float, scenario=None, scene=START):
    """The plant's base pose and arm angles at ``until`` under open-loop commands (noise 0)."""
    sc = scenario or load_scenario()
    sim = build_simulation(sc, OpenLoop.of(commands), noise_scale=0.0)
    reset_episode(sim, scene)
    sim.simulator.AdvanceTo(until)
    q = sim.station.plant.GetPositions(sim.sub_context(sim.station.plant))
    return sim, q[sim.station.base_q], q[sim.station.arm_q]


def _ramp_distance(v: float, a: float, t: float) -> float:
    """Hand computation: distance after t s of a ramp at a up to v from rest."""
    t_ramp = v / a
    return 0.5 * a * t**2 if t <= t_ramp else v * t - v * v / (2 * a)


def test_straight_drive_lags_the_stepped_unicycle_by_the_acceleration_transient():
    sc = load_scenario()
    v, T = 0.1, 3.0
    h = sc.sim.time_step
    t0 = 2 * h  # the controller acts one plant step after the sample, the reference one more
    _, base, _ = _simulate([[v, 0.0] + [0.0] * 6] * 3, T, sc)
    stepped = integrate_unicycle(np.array(START.base_pose), v, 0.0, T)
    expected = START.base_pose[0] + _ramp_distance(v, sc.base.accel_max, T - t0)
    assert base[0] == pytest.approx(expected, abs=2e-3)
    assert abs(base[1]) < 1e-4 and abs(base[2]) < 1e-4
    # The stepped model is ahead by the transient v^2 / (2 a) (+ the start delay).
    lag = stepped[0] - base[0]
    assert lag == pytest.approx(v * v / (2 * sc.base.accel_max) + v * t0, abs=2e-3)


def test_turn_and_arm_follow_their_acceleration_limits():
    sc = load_scenario(scenario_text="{base: {alpha_max: 0.5}}")
    omega, qdot, T = 0.25, 0.4, 3.0
    h = sc.sim.time_step
    t0 = 2 * h
    _, base, q = _simulate([[0.0, omega, qdot, 0, 0, 0, 0, -qdot]] * 3, T, sc)
    expected_yaw = START.base_pose[2] + _ramp_distance(omega, 0.5, T - t0)
    assert base[2] == pytest.approx(expected_yaw, abs=5e-3)
    assert np.hypot(base[0] - START.base_pose[0], base[1]) < 1e-3  # turning in place
    a = sc.arm.acceleration_limits()
    tucked = np.asarray(sc.arm.tucked)
    tol = 1.5 * qdot * h + 1e-3  # the reference moves in plant steps: within one step's motion
    assert q[0] - tucked[0] == pytest.approx(_ramp_distance(qdot, a[0], T - t0), abs=tol)
    assert tucked[5] - q[5] == pytest.approx(_ramp_distance(qdot, a[5], T - t0), abs=tol)
    # The stepped scene's arm is ahead by the transient qdot^2 / (2 a) (+ the start delay).
    assert tucked[0] + qdot * T - q[0] == pytest.approx(qdot**2 / (2 * a[0]) + qdot * t0, abs=tol)
    assert np.allclose(q[1:5], tucked[1:5], atol=1e-3)


def test_the_accel_limited_stepped_arm_is_the_simulated_arm():
    """``control.arm_dynamics: accel_limited``: the stepped scene's arm after each of three
    steps of changing joint velocities is where the simulator's arm is (one start delay later),
    within one plant step's motion; the default stepped arm is ahead by the ramps."""
    sc = load_scenario(scenario_text="{control: {arm_dynamics: accel_limited}}")
    h, dt = sc.sim.time_step, sc.control.dt
    t0 = 2 * h  # as above: the plant follows a step's command two plant steps late
    arm = [[0.4, 0.0, 0.0, 0.0, 0.0, -0.3], [-0.2, 0.0, 0.0, 0.0, 0.0, 0.4], [0.0] * 6]
    stepped = SteppedScene(make_station(sc), PoseNoiseModel(0, 0))
    instant = SteppedScene(make_station(load_scenario()), PoseNoiseModel(0, 0))
    for s in (stepped, instant):
        s.reset(START)
    tol = 1.5 * 0.4 * h + 1e-3
    for k, qdot in enumerate(arm, start=1):
        r, r_instant = stepped.step(0.0, 0.0, qdot), instant.step(0.0, 0.0, qdot)
        _, _, q = _simulate([[0.0, 0.0, *c] for c in arm], k * dt + t0, sc)
        np.testing.assert_allclose(r.q_arm, q, atol=tol)
        assert np.abs(r_instant.q_arm - q).max() > 10 * tol
        # Joint 6 by hand: -0.3 rad/s after 1.2 s of ramp; then 1.5 s of ramp toward +0.4
        # (0.075 rad/s); then 0.3 s back to rest.
        assert stepped.arm_velocity[5] == pytest.approx([-0.3, 0.075, 0.0][k - 1], abs=HAND_TOL)


def test_the_accel_limited_stepped_base_is_the_simulated_base():
    """``control.base_dynamics: accel_limited``: the stepped scene's base after each of three
    steps of changing twists is where the simulator's base is (one start delay later), within
    one plant step's motion; the default stepped base is ahead or behind by the ramps."""
    sc = load_scenario(scenario_text="{control: {base_dynamics: accel_limited}}")
    h, dt = sc.sim.time_step, sc.control.dt
    t0 = 2 * h  # as above: the plant follows a step's command two plant steps late
    twists = [[0.1, 0.2], [0.05, -0.25], [0.0, 0.0]]
    commands = [[*u, *[0.0] * 6] for u in twists]
    stepped = SteppedScene(make_station(sc), PoseNoiseModel(0, 0))
    instant = SteppedScene(make_station(load_scenario()), PoseNoiseModel(0, 0))
    for s in (stepped, instant):
        s.reset(START)
    tol_xy, tol_yaw = 1.5 * 0.1 * h + 1e-3, 1.5 * 0.25 * h + 1e-3
    for k, u in enumerate(twists, start=1):
        r, r_instant = stepped.step(*u), instant.step(*u)
        _, base, _ = _simulate(commands, k * dt + t0, sc)
        assert np.hypot(*(r.base_pose[:2] - base[:2])) < tol_xy
        assert abs(wrap_angle(r.base_pose[2] - base[2])) < tol_yaw
        err = abs(wrap_angle(r_instant.base_pose[2] - base[2]))
        assert err > 3 * tol_yaw  # the turn's ramp (0.25^2 / 2 rad at 1 rad/s^2 and more)
    assert not np.any(stepped.base_twist)  # at rest after the last step


def test_a_drive_into_the_table_is_a_base_table_collision_in_both():
    sc = load_scenario()
    scene = Scene(0, (-1.2, 0.0, 0.0), (0.0, 0.0, 0.0), 3)
    commands = [[0.1, 0.0] + [0.0] * 6] * 6
    stepped = SteppedScene(make_station(sc), PoseNoiseModel(0.0, 0.0))
    stepped.reset(scene)
    cats: set[str] = set()
    for c in commands:
        r = stepped.step(c[0], c[1], np.array(c[2:]))
        if r.collided:
            cats = r.categories()
            break
    sim = build_simulation(sc, OpenLoop.of(commands), noise_scale=0.0)
    row = run_episode(sim, scene, "open-loop")
    assert cats == {"base-table"}
    assert row["failure"] == "collision: base-table" and not row["success"]
    # The simulator checks every plant step: it sees the contact no later than the stepped
    # scene's substeps (the base front reaches the table edge after 0.325 m, ~3.3 s).
    gap = 1.2 - 0.45 - sim.station.table_radius
    assert stepped.time >= row["nav_time"] > gap / 0.1


def test_the_sensor_draws_the_noise_model_with_the_scenes_seed():
    sc = load_scenario(scenario_text="{control: {dt: 0.1}}")
    n = 150
    sim = build_simulation(sc, OpenLoop.of([[0.0] * 8] * n))
    reset_episode(sim, START)
    samples = []
    for k in range(n):
        sim.simulator.AdvanceTo(k * sc.control.dt + 0.5 * sc.sim.time_step)
        samples.append(sim.diagram.GetOutputPort("estimate").Eval(sim.context).copy())
    got = np.array(samples)
    noise = PoseNoiseModel.from_config(sc.noise)
    truth = relative(np.array(START.base_pose), np.array(START.object_pose))
    rng = START.rng()
    want = np.array([noise.observe(truth, rng) for _ in range(n)])
    assert np.allclose(got, want, atol=1e-9)  # same seed, same draws, in order
    s_xy, s_yaw = noise.sigmas(np.hypot(truth[0], truth[1]))
    err = got - truth
    assert np.std(err[:, 0]) == pytest.approx(s_xy, rel=0.25)
    assert np.std(err[:, 2]) == pytest.approx(s_yaw, rel=0.25)
    assert abs(np.mean(err[:, 1])) < 4 * s_xy / np.sqrt(n)


def test_same_scene_same_episode_and_tracking_errors_are_small():
    sc = load_scenario()
    commands = [[0.1, 0.1, 0.2, 0.0, 0.0, 0.0, 0.0, -0.2]] * 2
    rows = []
    for _ in range(2):
        sim = build_simulation(sc, OpenLoop.of(commands))
        rows.append(run_episode(sim, START, "open-loop"))
    a, b = ({k: v for k, v in r.items() if k != "realtime_factor"} for r in rows)
    assert a.keys() == b.keys()
    assert all(a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]) for k in a)  # NaN == NaN
    assert a["track_base_max"] < 5e-3 and a["track_arm_max"] < 0.02
    assert a["failure"].startswith("open loop")


def test_bad_input_is_one_line():
    with pytest.raises(ValueError, match="finite"):
        OpenLoop.of([[np.nan] * 8])
    with pytest.raises(ValueError, match="no simulator controller"):
        get_controller("no-such-method")
    sim = build_simulation(load_scenario(), OpenLoop.of([]))
    with pytest.raises(ValueError, match="off the table"):
        reset_episode(sim, Scene(0, (-3.0, 0.0, 0.0), (0.5, 0.0, 0.0), 1))


def test_evaluate_backend_simulator_writes_the_shared_schema(tmp_path):
    from drake_mm.evaluation import EvaluationConfig, evaluate
    from drake_mm.methods import ROW_FIELDS
    from drake_mm.sim.episode import SIM_FIELDS

    sc = load_scenario()
    cfg = EvaluationConfig(methods=["ours"], episodes=1, seed=0, backend="simulator")
    summary = evaluate(cfg, sc, tmp_path, progress=False)
    with open(tmp_path / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1
    assert set(ROW_FIELDS) | set(SIM_FIELDS) <= set(rows[0])
    assert summary["config"]["backend"] == "simulator"
    assert "ours" in summary["tracking"]
    assert (tmp_path / "table.md").exists()


def test_evaluate_refuses_an_unknown_backend(tmp_path):
    from drake_mm.evaluation import EvaluationConfig, evaluate

    cfg = EvaluationConfig(methods=["ours"], episodes=1, seed=0, backend="physx")
    with pytest.raises(ValueError, match="unknown backend"):
        evaluate(cfg, load_scenario(), tmp_path, progress=False)


def test_simulate_cli_names_the_problem_in_one_line(capsys):
    from drake_mm.cli import main
    from drake_mm.methods import MethodSpec, get_method, register_method, unregister_method

    # A registered method without a controller (every shipped method has one).
    register_method(MethodSpec("pbp-uncontrolled", "PBP, no controller", get_method("pbp").build))
    try:
        assert main(["simulate", "--method", "no-such-method", "--no-meshcat"]) == 2
        assert main(["simulate", "--method", "pbp-uncontrolled", "--no-meshcat"]) == 2
    finally:
        unregister_method("pbp-uncontrolled")
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2
    assert "unknown method 'no-such-method'" in err[0]
    assert "'pbp-uncontrolled' has no simulator controller" in err[1]


# -- the planners as controllers (optimization/sim_control.py) --------------------------------


def _planner_pair(name: str, scene: Scene, sc, noise_scale: float = 0.0):
    """The stepped executor's episode and the simulated row of planner method ``name``."""
    from drake_mm.methods import MethodContext, get_method
    from drake_mm.sim.episode import SimulatedMethod

    mc = MethodContext(scenario=sc, noise_scale=noise_scale, replan=True, cache={})
    stepped = get_method(name).build(mc)
    episode = stepped.executor.run(stepped.planner, scene, name)
    return episode, SimulatedMethod(name, mc).run(scene)


@pytest.mark.parametrize(("name", "index"), [("mnmm", 2), ("pbp", 0), ("mdi", 1)])
def test_a_planner_in_the_simulator_stops_where_the_stepped_executor_does(name, index):
    from drake_mm.scenes import sample_scenes

    # An idealised tracker (accelerations 10x the defaults), no noise: the same plan, the same
    # steps and the same arrival decision as the stepped executor.
    sc = load_scenario(scenario_text="{base: {accel_max: 5.0, alpha_max: 10.0}}")
    scene = sample_scenes(sc.sampler, index + 1, 0)[index]
    episode, row = _planner_pair(name, scene, sc)
    assert episode.success and not row["failure"].startswith("collision: base")
    assert (row["steps"], row["replans"]) == (episode.steps, episode.replans)
    assert row["nav_time"] == pytest.approx(episode.nav_time, abs=1e-9)
    # Hand computation of the acceleration transient. Each path segment starts and ends at
    # rest; ramping between its step speeds (0 -> v -> v' -> 0) at a instead of switching
    # instantly moves its end by |v' (v' - v)| / a <= v^2 / (4 a) (a turn likewise, by
    # omega^2 / (4 alpha)); a heading error e carried over a drive of length L moves the end
    # sideways by L e. The simulated base tracks its reference within 2 mm.
    path = episode.plans[0].path
    turns = [s for s in path.segments if s.kind == "turn"]
    drives = [s for s in path.segments if s.kind != "turn"]
    tol_theta = len(turns) * sc.base.omega_max**2 / (4 * sc.base.alpha_max)
    length = sum(abs(s.amount) for s in drives)
    tol_xy = len(drives) * sc.base.v_max**2 / (4 * sc.base.accel_max) + length * tol_theta
    final = episode.final_base_pose
    assert np.hypot(row["final_x"] - final[0], row["final_y"] - final[1]) <= tol_xy + 2e-3
    assert abs(wrap_angle(row["final_theta"] - final[2])) <= tol_theta + 1e-3


def test_planner_rows_in_the_simulator_have_the_shared_schema(tmp_path):
    from drake_mm.evaluation import EvaluationConfig, evaluate
    from drake_mm.methods import ROW_FIELDS
    from drake_mm.sim.episode import SIM_FIELDS

    cfg = EvaluationConfig(methods=["mnmm", "pbp-servo"], episodes=1, seed=0, backend="simulator")
    summary = evaluate(cfg, load_scenario(), tmp_path, progress=False)
    with open(tmp_path / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["method"] for r in rows] == ["mnmm", "pbp-servo"]
    for r in rows:
        assert set(ROW_FIELDS) | set(SIM_FIELDS) <= set(r)
        assert float(r["plan_compute_s"]) > 0  # it planned
        assert int(r["steps"]) > 0 and float(r["sim_time"]) >= float(r["nav_time"]) > 0
        assert r["grasp_by"] in ("planner", "")
    assert set(summary["tracking"]) == {"mnmm", "pbp-servo"}


def test_the_stopping_pose_is_where_the_reference_comes_to_rest():
    from drake_mm.sim.systems import stopping_pose

    sc = load_scenario()
    h, v, omega = sc.sim.time_step, 0.1, 0.2
    sim = build_simulation(sc, OpenLoop.of([[v, omega] + [0.0] * 6], grasp_at_end=False))
    reset_episode(sim, START)
    t_decide = sc.control.dt + h  # the second control step decides the stop
    sim.simulator.AdvanceTo(t_decide)
    ctx = sim.sub_context(sim.station.plant)
    at_decision = sim.station.plant.GetPositions(ctx)[sim.station.base_q].copy()
    sim.simulator.AdvanceTo(t_decide + 2.0)
    rest = sim.station.plant.GetPositions(ctx)[sim.station.base_q]
    limits = np.array([sc.base.accel_max, sc.base.alpha_max])
    predicted = stopping_pose(at_decision, np.array([v, omega]), limits, h)
    assert np.hypot(*(predicted[:2] - rest[:2])) < 2e-3
    assert abs(wrap_angle(predicted[2] - rest[2])) < 2e-3
    # Braking from v at a travels v^2 / (2 a) beyond the decision (plus the held step).
    travelled = np.hypot(*(predicted[:2] - at_decision[:2]))
    assert travelled == pytest.approx(v * h + v * v / (2 * sc.base.accel_max), rel=0.1)


def test_a_failed_arrival_check_replans_from_where_the_moving_base_is():
    from drake_mm.methods import MethodContext
    from optimization.sim_control import PlannerMemory, build_planner_decider

    # The check is judged where the base comes to rest, but the robot does not brake for a
    # re-plan: the new path starts where the base is, with the twist it has — as the stepped
    # executor's re-plan does (planner.plan(sim.base_pose), the base's twist carried over).
    sc = load_scenario(scenario_text="{control: {base_dynamics: accel_limited}}")
    decider = build_planner_decider("mdi", MethodContext(scenario=sc, cache={}))
    starts = []
    plan = decider.planner.plan

    def recorded(start, estimate):
        starts.append(np.array(start, float))
        return plan(start, estimate)

    decider.planner.plan = recorded  # the real planner, its start poses recorded
    twist = np.array([sc.base.v_max, 0.0])
    memory = PlannerMemory(started=True, last_u=twist)  # the path driven, the base moving
    base = np.array([-1.2, 0.0, 0.0])
    far = np.array([2.0, 0.0, 0.0])  # the estimate out of reach: the check fails
    memory, _ = decider.decide(memory, far, base, np.asarray(sc.arm.tucked, float))
    assert memory.replans == 1
    np.testing.assert_array_equal(starts[0], base)
    # ... not the pose it would brake to, v^2 / (2 a) = 1 cm (and one plant step) ahead.
    np.testing.assert_array_equal(decider.model.base_twist, twist)


def test_the_sim2sim_table_pairs_scenes_and_sorts_failures(tmp_path):
    from drake_mm.cli import main
    from drake_mm.sim.compare import Sim2SimError, compare, order_agreement, time_order

    head = "method,scene,success,failure,nav_time,manip_time,total_time,steps,grasp_by"
    stepped, simulated, other = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for folder in (stepped, simulated, other):
        folder.mkdir()
    (stepped / "episodes.csv").write_text(
        head + "\nm,0,1,,18,2,20,12,planner\n"
        "m,1,0,collision: braking: arm-object,21,nan,nan,14,planner\n"
        "m,2,0,collision: grasp motion: arm-object,15,nan,nan,10,planner\n"
        "m,3,1,,15,1,16,10,planner\n"  # scene 3 is not simulated: not compared
        "n,0,1,,10,1,11,7,planner\n"
    )
    (simulated / "episodes.csv").write_text(
        head + ",sim_time\nm,0,1,,18,3,21,12,planner,21\n"
        "m,1,0,collision: arm-object,21,nan,nan,14,planner,22\n"  # at the decision instant
        "m,2,0,collision: base-table,14.2,nan,nan,10,,14.2\n"  # before it: while driving
        "n,0,1,,10,2,12,7,planner,12\n"
    )
    result = compare([("stepped", stepped), ("simulator", simulated)], dt=1.5)
    m = result["m"]
    assert (m["scenes"], m["solved_by_all"]) == (3, 1)
    assert m["stepped"]["success_pct"] == pytest.approx(100 / 3, abs=0.01)
    assert m["simulator"]["total_time"] == 21 and m["stepped"]["total_time"] == 20
    assert m["stepped"]["failures"] == {
        "no free grasp motion": 1,
        "collision after the grasp decision (arm-object)": 1,  # braking, accel_limited
    }
    assert m["simulator"]["failures"] == {
        "collision after the grasp decision (arm-object)": 1,
        "collision while driving (base-table)": 1,
    }
    assert time_order(result, "simulator") == ["n", "m"]
    assert order_agreement(result, "stepped", "simulator") == {
        "pairs": 1,
        "kept": 1,
        "swapped": [],
        "kendall_tau": 1.0,
    }
    # A third run pairs over the scenes all three have: only scene 0 of m.
    (other / "episodes.csv").write_text(head + "\nm,0,1,,17,2,19,11,planner\n")
    three = compare([("a", stepped), ("b", simulated), ("c", other)])
    assert list(three) == ["m"] and (three["m"]["scenes"], three["m"]["solved_by_all"]) == (1, 1)
    assert three["m"]["c"]["total_time"] == 19
    with pytest.raises(Sim2SimError, match="different labels"):
        compare([("a", stepped), ("a", simulated)])
    with pytest.raises(Sim2SimError, match=r"episodes\.csv"):
        compare([("a", stepped), ("b", tmp_path / "missing")])
    # The command writes the table and the record of how it was made.
    out = tmp_path / "out"
    assert main(["sim2sim", str(stepped), str(simulated), "--out", str(out)]) == 0
    record = json.loads((out / "summary.json").read_text())
    assert record["methods"] == result and record["command"].startswith("drake-mm sim2sim ")
    assert "| M | stepped | 33.33 |" in (out / "table.md").read_text()
    assert main(["sim2sim", str(stepped), str(simulated), str(other), "--out", str(out)]) == 2


def test_order_agreement_counts_kept_and_swapped_pairs_by_hand():
    from drake_mm.sim.compare import order_agreement

    def run(x, y):
        return {"x": {"total_time": x}, "y": {"total_time": y}}

    # a < b < c in x; in y b < a < c: (a, b) swaps, (a, c) and (b, c) keep; d has no y time.
    result = {"a": run(1, 2), "b": run(2, 1), "c": run(3, 3), "d": run(0.5, None)}
    agreement = order_agreement(result, "x", "y")
    assert agreement == {"pairs": 3, "kept": 2, "swapped": [("a", "b")], "kendall_tau": 1 / 3}


def test_a_policy_controller_predicts_the_arm_velocity_as_the_accel_limited_stepped_arm():
    """Under ``accel_limited`` the policy controller's model arm starts every step at the
    velocity the stepped scene's arm has after the same commands."""
    from drake_mm.methods import MethodContext
    from rl.sim_control import build_policy_decider

    sc = load_scenario(scenario_text="{control: {arm_dynamics: accel_limited}}")
    decider = build_policy_decider("ours-nocheck", MethodContext(scenario=sc, noise_scale=0.0))
    stepped = SteppedScene(make_station(sc), PoseNoiseModel(0, 0))
    obs = stepped.reset(START)
    memory = decider.initial_memory()
    for _ in range(4):
        memory, command = decider.decide(memory, obs, stepped.base_pose, stepped.q_arm)
        assert command is not None and not command.grasp
        r = stepped.step(command.v, command.omega, command.qdot)
        obs = r.observation
        np.testing.assert_allclose(memory.arm_vel, stepped.arm_velocity, atol=HAND_TOL)
    assert np.any(memory.arm_vel)  # the policy does move its arm while driving
