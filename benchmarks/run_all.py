"""drake-mm benchmarks, each printed as a ratio against a reference run side by side.

Run ``make bench`` (or ``python benchmarks/run_all.py [--quick] [--only ik,mnmm,...]``).
Single-threaded numpy is enforced so "one core" means one core. Figures are recorded in
BENCHMARKS.md.
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import functools  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


def _best_rate(fn, n_items: int, repeats: int = 5) -> float:
    """Items per second of the fastest of ``repeats`` runs of fn()."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n_items / best


def bench_ik(quick: bool) -> list[tuple[str, float, str]]:
    from pydrake.all import InverseKinematics, RigidTransform, Solve

    from drake_mm.config import Scenario
    from drake_mm.station import make_station
    from drake_mm.ur_kinematics import analytic_ik, dh_forward_kinematics

    rng = np.random.default_rng(0)
    n = 20_000 if quick else 100_000
    X = np.ascontiguousarray(dh_forward_kinematics(rng.uniform(-np.pi, np.pi, (n, 6))))
    rate_batched = _best_rate(lambda: analytic_ik(X), n)

    rows = [("analytic IK, batched numpy (all 8 branches)", rate_batched, "poses/s")]
    try:
        from ur_analytic_ik import ur5e
    except ImportError:
        print("ur-analytic-ik not installed (pip install '.[dev]'); skipping that reference")
        rate_cpp = float("nan")
    else:
        m = n // 5
        rate_cpp = _best_rate(lambda: [ur5e.inverse_kinematics(X[i]) for i in range(m)], m)
        rows.append(("ur-analytic-ik (C++), one call per pose", rate_cpp, "poses/s"))

    # Drake InverseKinematics + SNOPT from a random seed, one pose at a time (one branch each).
    station = make_station(Scenario())
    plant = station.plant
    ctx = plant.CreateDefaultContext()
    f = station.frames
    q_base = station.full_q((0, 0, 0), np.zeros(6))
    m = 10 if quick else 30
    t0 = time.perf_counter()
    solved = 0
    for _ in range(m):
        q_arm = rng.uniform(-np.pi, np.pi, 6)
        plant.SetPositions(ctx, station.full_q((0, 0, 0), q_arm))
        X_WF = plant.CalcRelativeTransform(ctx, f["world"], f["flange"])
        ik = InverseKinematics(plant, ctx)
        qv = ik.q()
        ik.AddPositionConstraint(
            f["flange"],
            np.zeros(3),
            f["world"],
            X_WF.translation() - 1e-6,
            X_WF.translation() + 1e-6,
        )
        ik.AddOrientationConstraint(
            f["world"], X_WF.rotation(), f["flange"], RigidTransform().rotation(), 1e-6
        )
        prog = ik.get_mutable_prog()
        for k in list(station.base_q) + list(station.object_q):
            prog.AddBoundingBoxConstraint(q_base[k], q_base[k], qv[k])
        seed = q_base.copy()
        seed[station.arm_q] = rng.uniform(-np.pi, np.pi, 6)
        solved += Solve(prog, seed).is_success()
    rate_snopt = m / (time.perf_counter() - t0)
    rows.append(
        (
            f"Drake InverseKinematics + SNOPT, random seed ({solved}/{m} solved)",
            rate_snopt,
            "poses/s",
        )
    )
    print(
        f"\nbatched analytic IK / ur-analytic-ik per pose = {rate_batched / rate_cpp:.1f}x "
        "(target >= 5x)"
    )
    print(
        f"batched analytic IK / Drake IK (SNOPT) = {rate_batched / rate_snopt:.0f}x "
        "(and the analytic path returns all 8 branches, SNOPT one)"
    )
    return rows


def bench_ik_set(quick: bool) -> list[tuple[str, float, str]]:
    from drake_mm.config import Scenario
    from drake_mm.ik_set import IkSetSolver, drake_program_ik_set
    from drake_mm.station import make_station

    station = make_station(Scenario())
    solver = IkSetSolver(station)
    rng = np.random.default_rng(1)
    poses = []
    while len(poses) < 200:
        r, b = rng.uniform(0.9, 1.3), rng.uniform(-np.pi, np.pi)
        poses.append((r * np.cos(b), r * np.sin(b), b + np.pi + rng.uniform(-0.5, 0.5)))
    objs = [(0.0, 0.0, y) for y in rng.uniform(-np.pi, np.pi, len(poses))]
    reps = 2 if quick else 5
    rate = _best_rate(
        lambda: [solver.compute(p, o, reasons=False) for p, o in zip(poses, objs)], len(poses), reps
    )
    m = 3 if quick else 10
    t0 = time.perf_counter()
    for p, o in zip(poses[:m], objs[:m]):
        drake_program_ik_set(station, p, o, solver=solver)
    ref = m / (time.perf_counter() - t0)
    print(
        f"\nIK set (analytic + SceneGraph): {1e3 / rate:.3f} ms per base pose "
        f"(target <= 0.5 ms); {rate / ref:.0f}x the Drake-program IK set"
    )
    return [
        ("IK set of one base pose, analytic + SceneGraph filtering", 1e3 / rate, "ms"),
        ("IK set of one base pose, Drake InverseKinematics programs", 1e3 / ref, "ms"),
    ]


def bench_step(quick: bool) -> list[tuple[str, float, str]]:
    from drake_mm.collision import CollisionChecker
    from drake_mm.config import Scenario
    from drake_mm.scenes import sample_scenes
    from drake_mm.station import make_station
    from drake_mm.stepped import SteppedScene

    station = make_station(Scenario())
    scene = SteppedScene(station)
    scenes = sample_scenes(station.scenario.sampler, 20, seed=0)
    rng = np.random.default_rng(2)
    cmds = rng.uniform(-1, 1, (25, 8)) * np.r_[0.1, 0.25, np.full(6, 0.5)]
    n = 20 * 25

    def run():
        for s in scenes:
            scene.reset(s)
            for c in cmds:
                scene.step(c[0], c[1], c[2:])

    rate = _best_rate(run, n, 3 if quick else 5)
    checker = CollisionChecker(station)
    q = station.full_q((2.0, 0.0, 0.0), station.scenario.arm.tucked)

    def query():
        for i in range(n):
            q[station.arm_q[0]] = 1e-4 * i
            checker.set_positions(q)
            checker.in_collision()

    ref = _best_rate(query, n, 5)
    sub = station.scenario.control.collision_substeps
    print(
        f"\nstepped scene: {1e3 / rate:.3f} ms per control step (target <= 0.5 ms), "
        f"= {ref / rate:.1f}x one SceneGraph set-positions+HasCollisions query "
        f"({sub} queries per step)"
    )
    return [
        ("one control step of the stepped scene", 1e3 / rate, "ms"),
        ("one SceneGraph set-positions + HasCollisions", 1e3 / ref, "ms"),
    ]


def bench_irm(quick: bool) -> list[tuple[str, float, str]]:
    import tempfile

    from drake_mm.config import Scenario
    from drake_mm.ik_set import IkSetSolver
    from drake_mm.station import make_station
    from optimization.irm import build_irm, grid_poses

    scenario = Scenario()
    if quick:
        scenario.irm.position_step = 0.05
    with tempfile.TemporaryDirectory() as tmp:
        scenario.irm.cache_dir = tmp
        t0 = time.perf_counter()
        irm = build_irm(scenario, progress=False)
        build = time.perf_counter() - t0
    # Reference: the per-pose IK-set call (reasons off) on a sample of the same grid.
    poses = grid_poses(scenario.irm)
    sample = poses[np.random.default_rng(0).choice(len(poses), 3000, replace=False)]
    solver = IkSetSolver(make_station(scenario))
    t0 = time.perf_counter()
    for p in sample:
        solver.compute(p, reasons=False)
    per_pose = (time.perf_counter() - t0) / len(sample)
    ref = per_pose * len(poses)
    print(
        f"\nIRM build ({irm.cells_total:,} cells at {scenario.irm.position_step * 100:.0f} cm / "
        f"{scenario.irm.yaw_step_deg:.0f} deg, {scenario.irm.workers} workers): {build:.1f} s "
        f"(target <= 60 s at 2 cm); {ref / build:.1f}x one IkSetSolver call per cell "
        f"({ref:.0f} s, extrapolated from 3,000 cells)"
    )
    return [
        ("IRM build, default grid, 2 workers", build, "s"),
        ("same grid, one IkSetSolver.compute per cell (extrapolated)", ref, "s"),
    ]


def bench_env(quick: bool) -> list[tuple[str, float, str]]:
    from drake_mm.stepped import SteppedScene
    from rl.envs import PreGraspEnv

    env = PreGraspEnv()
    rng = np.random.default_rng(3)
    episodes = 20 if quick else 60
    # Drive toward the object with random turns and a still arm, never grasp: full-length
    # episodes that enter the IK region, where |IK| is computed every step.
    actions = np.column_stack(
        [
            np.full(25, 1.0),
            rng.uniform(-0.3, 0.3, 25),
            np.zeros((25, len(env.arm_joints))),
            -np.ones(25),
        ]
    )

    def run() -> int:
        steps = 0
        for ep in range(episodes):
            env.reset(seed=ep)
            for a in actions:
                _, _, term, trunc, _ = env.step(a)
                steps += 1
                if term or trunc:
                    break
        return steps

    n = run()
    rate = _best_rate(run, n, 3)
    scene = SteppedScene(env.station)

    def bare():
        for ep in range(episodes):
            scene.reset(base_pose=(2.8, 0.1 * ep / episodes, np.pi))
            for a in actions[: n // episodes]:
                scene.step(0.1, 0.25 * a[1])

    ref = _best_rate(bare, (n // episodes) * episodes, 3)
    print(
        f"\ngymnasium env step: {1e3 / rate:.3f} ms (target <= 0.5 ms) = "
        f"{ref / rate:.2f}x the bare stepped-scene step (the env adds rewards and |IK|)"
    )
    return [
        ("gymnasium PreGrasp-v0 step (driving in, |IK| every step)", 1e3 / rate, "ms"),
        ("bare stepped-scene step, same commands", 1e3 / ref, "ms"),
    ]


class _TimedPlanner:
    """A planner whose plan() calls are timed in wall and CPU seconds (lists of floats)."""

    def __init__(self, planner):
        self.planner, self.name = planner, planner.name
        self.wall: list[float] = []
        self.cpu: list[float] = []

    def plan(self, start, object_estimate):
        w0, c0 = time.perf_counter(), time.process_time()
        plan = self.planner.plan(start, object_estimate)
        self.wall.append(time.perf_counter() - w0)
        self.cpu.append(time.process_time() - c0)
        return plan


def bench_mnmm(quick: bool) -> list[tuple[str, float, str]]:
    """MNMM's fast path against the reference SNOPT programs, in one process on the same
    scenes, in the evaluation's setting (paper noise, re-planning); the two alternate scene by
    scene so that a change of the machine's load hits both."""
    from drake_mm.config import Scenario
    from drake_mm.noise import PoseNoiseModel
    from drake_mm.scenes import sample_scenes
    from drake_mm.station import make_station
    from drake_mm.stepped import SteppedScene
    from optimization.executor import Executor
    from optimization.irm import load_or_build_irm
    from optimization.planners import PlanningContext
    from optimization.planners.mnmm import MnmmPlanner

    scenario = Scenario()
    station = make_station(scenario)
    ctx = PlanningContext.create(station, load_or_build_irm(scenario, progress=False))
    noise = PoseNoiseModel.from_config(scenario.noise)
    executor = Executor(ctx, SteppedScene(station, noise), replan=True)
    n = 20 if quick else 100
    scenes = sample_scenes(scenario.sampler, n, seed=1)
    planners = {
        "fast": _TimedPlanner(MnmmPlanner(ctx)),
        "reference": _TimedPlanner(MnmmPlanner(ctx, fast=False)),
    }
    episodes: dict[str, list] = {k: [] for k in planners}
    for scene in scenes:
        for k, planner in planners.items():
            episodes[k].append(executor.run(planner, scene))
    both = [i for i in range(n) if all(episodes[k][i].success for k in planners)]
    total = {k: float(np.mean([episodes[k][i].total_time for i in both])) for k in planners}
    success = {k: sum(e.success for e in episodes[k]) for k in planners}
    wall = {k: 1e3 * float(np.median(p.wall)) for k, p in planners.items()}
    cpu = {k: 1e3 * float(np.median(p.cpu)) for k, p in planners.items()}
    mean = {k: 1e3 * float(np.mean(p.wall)) for k, p in planners.items()}
    plans = {k: len(p.wall) for k, p in planners.items()}
    print(
        f"\nMNMM plan, {n} scenes (paper noise, re-planning): fast path {wall['fast']:.1f} ms "
        f"median (target <= 50 ms), reference SNOPT programs {wall['reference']:.0f} ms: "
        f"{wall['reference'] / wall['fast']:.1f}x faster (CPU time {cpu['fast']:.1f} ms vs "
        f"{cpu['reference']:.0f} ms, {cpu['reference'] / cpu['fast']:.1f}x; "
        f"{plans['fast']} vs {plans['reference']} plans with the re-plans; mean "
        f"{mean['fast']:.1f} ms vs {mean['reference']:.0f} ms, "
        f"{mean['reference'] / mean['fast']:.1f}x)"
    )
    print(
        f"  success: fast {success['fast']}/{n}, reference {success['reference']}/{n}; mean total "
        f"time on the {len(both)} scenes both solve: fast {total['fast']:.2f} s, reference "
        f"{total['reference']:.2f} s ({100 * (total['fast'] / total['reference'] - 1):+.2f} %)"
    )
    return [
        ("MNMM plan, fast path (median wall time)", wall["fast"], "ms"),
        ("MNMM plan, reference SNOPT programs (median wall time)", wall["reference"], "ms"),
        ("MNMM plan, fast path (mean wall time)", mean["fast"], "ms"),
        ("MNMM plan, reference SNOPT programs (mean wall time)", mean["reference"], "ms"),
        ("MNMM plan, fast path (median CPU time)", cpu["fast"], "ms"),
        ("MNMM plan, reference SNOPT programs (median CPU time)", cpu["reference"], "ms"),
        (f"MNMM success, fast path (of {n})", success["fast"], "episodes"),
        (f"MNMM success, reference (of {n})", success["reference"], "episodes"),
        ("MNMM total time, fast path (scenes both solve)", total["fast"], "s (mean)"),
        ("MNMM total time, reference (scenes both solve)", total["reference"], "s (mean)"),
    ]


def bench_eval(quick: bool) -> list[tuple[str, float, str]]:
    """The evaluation of the five methods of Table I (the planners and ``ours``) on 2000 paired
    scenes with 2 workers, as ``drake-mm evaluate`` runs it, against the same evaluation with
    MNMM on its reference SNOPT programs (``planners.mnmm_solver: snopt``, the implementation
    before the fast path), one after the other in this process."""
    from drake_mm.config import load_scenario
    from drake_mm.evaluation import EvaluationConfig, evaluate

    n = 200 if quick else 2000
    methods = ["pbp", "mdi", "mni", "mnmm", "ours"]
    cfg = EvaluationConfig(methods=methods, episodes=n, seed=0, workers=2)
    wall, success, total = {}, {}, {}
    for label, text in (("fast", None), ("reference", "planners: {mnmm_solver: snopt}")):
        scenario = load_scenario(None, None, text)
        t0 = time.perf_counter()
        summary = evaluate(cfg, scenario, progress=False)
        wall[label] = time.perf_counter() - t0
        success[label] = summary["methods"]["mnmm"]["success_rate"]
        total[label] = summary["methods"]["mnmm"]["total_time"]["mean"]
    print(
        f"\nevaluation, {n} paired scenes x {len(methods)} methods ({', '.join(methods)}), "
        f"2 workers: {wall['fast'] / 60:.1f} min (target <= 5 min for 2000), with MNMM's "
        f"reference SNOPT programs {wall['reference'] / 60:.1f} min: "
        f"{wall['reference'] / wall['fast']:.2f}x faster; MNMM success "
        f"{100 * success['fast']:.2f} % vs {100 * success['reference']:.2f} %, mean total time "
        f"{total['fast']:.2f} s vs {total['reference']:.2f} s"
    )
    return [
        (f"evaluate {n} x 5 methods, 2 workers, MNMM fast path", wall["fast"], "s"),
        (f"evaluate {n} x 5 methods, 2 workers, MNMM reference", wall["reference"], "s"),
        ("MNMM success in that evaluation, fast path", 100 * success["fast"], "%"),
        ("MNMM success in that evaluation, reference", 100 * success["reference"], "%"),
    ]


def _interleaved(runs: dict, repeats: int = 2) -> tuple[dict, dict]:
    """Each of ``runs`` (label -> a call) ``repeats`` times in turn: (the fastest wall time
    per label, the last result per label)."""
    wall, out = dict.fromkeys(runs, np.inf), {}
    for _ in range(repeats):
        for label, run in runs.items():
            t0 = time.perf_counter()
            out[label] = run()
            wall[label] = min(wall[label], time.perf_counter() - t0)
    return wall, out


def _per_method(summary: dict, methods, names: dict, metric, unit: str) -> tuple[list, list]:
    """The table rows and the printed comparison of one figure per method across the runs
    of :func:`_interleaved` (``names``: run label -> row name; ``metric``: a method's summary
    entry -> the figure)."""
    rows, parts = [], []
    for m in methods:
        v = {label: metric(summary[label]["methods"][m]) for label in names}
        parts.append(f"{m} " + " vs ".join(f"{x:.2f}" for x in v.values()) + f" {unit}")
        rows += [(f"{m} {name}", v[label], unit) for label, name in names.items()]
    return rows, parts


def bench_guard(quick: bool) -> list[tuple[str, float, str]]:
    """The cost of the arm guard's check of an arm at rest carried by a moving base (the
    `-servo` planners' driving steps): ``mnmm-servo`` and ``pbp-servo`` evaluated on the same
    scenes of the lever seed 777 (one process) with today's guard and with the reference guard
    before that check (an arm at rest and commanded to stay passed unchecked, whatever the
    base did: patched in this process only), twice each in turn, the faster run kept."""
    from drake_mm.config import load_scenario
    from drake_mm.evaluation import EvaluationConfig, evaluate
    from drake_mm.execution import Supervisor

    checked = Supervisor.guard_command

    def unchecked(self, v, omega, qdot):
        if not np.any(qdot) and not np.any(self.scene.arm_velocity):
            return np.asarray(qdot, float), 1.0
        return checked(self, v, omega, qdot)

    n = 20 if quick else 100
    methods = ["mnmm-servo", "pbp-servo"]
    cfg = EvaluationConfig(methods=methods, episodes=n, seed=777, workers=1)
    scenario = load_scenario(None, None, None)

    def run_with(fn):
        def run():
            Supervisor.guard_command = fn
            return evaluate(cfg, scenario, progress=False)

        return run

    try:
        wall, summary = _interleaved(
            {"checked": run_with(checked), "reference": run_with(unchecked)}
        )
    finally:
        Supervisor.guard_command = checked
    rows = [
        (f"evaluate {n} scenes x {', '.join(methods)}, today's arm guard", wall["checked"], "s"),
        ("same, the guard before the resting-arm check", wall["reference"], "s"),
    ]
    more, parts = _per_method(
        summary,
        methods,
        {"checked": "success, today's guard", "reference": "success, the guard before"},
        lambda row: 100 * row["success_rate"],
        "%",
    )
    rows += more
    print(
        f"\narm guard, {n} scenes of seed 777 x {', '.join(methods)}: {wall['checked']:.1f} s "
        f"with the resting-arm check against {wall['reference']:.1f} s without "
        f"({wall['checked'] / wall['reference']:.2f}x the time); " + "; ".join(parts)
    )
    return rows


def bench_servo(quick: bool) -> list[tuple[str, float, str]]:
    """The cost of the last-step servo's standoff candidates (``execution.servo_standoffs``):
    ``ours`` (the shipped policy) and ``mnmm-servo`` evaluated on the same scenes of the lever
    seed 777 (one process) with today's servo and with the standoffs off (the fractions
    alone, the same clearance check), twice each in turn, the faster run kept."""
    from drake_mm.config import load_scenario
    from drake_mm.evaluation import EvaluationConfig, evaluate

    n = 20 if quick else 100
    methods = ["ours", "mnmm-servo"]
    cfg = EvaluationConfig(methods=methods, episodes=n, seed=777, workers=1)
    scenarios = {
        "standoffs": load_scenario(None, None, None),
        "fractions": load_scenario(None, None, "{execution: {servo_standoffs: []}}"),
    }
    wall, summary = _interleaved(
        {k: functools.partial(evaluate, cfg, sc, progress=False) for k, sc in scenarios.items()}
    )
    rows = [
        (
            f"evaluate {n} scenes x {', '.join(methods)}, the servo with standoffs",
            wall["standoffs"],
            "s",
        ),
        ("same, the servo's fractions alone", wall["fractions"], "s"),
    ]
    more, parts = _per_method(
        summary,
        methods,
        {
            "standoffs": "mean total time, with standoffs",
            "fractions": "mean total time, fractions alone",
        },
        lambda row: row["total_time"]["mean"],
        "s (mean)",
    )
    rows += more
    print(
        f"\nservo, {n} scenes of seed 777 x {', '.join(methods)}: {wall['standoffs']:.1f} s with "
        f"the standoffs against {wall['fractions']:.1f} s without "
        f"({wall['standoffs'] / wall['fractions']:.2f}x the time); " + "; ".join(parts)
    )
    return rows


def bench_bpnet(quick: bool) -> list[tuple[str, float, str]]:
    """BP-Net's stage of ``train`` on 2 cores (``--workers 2``) against one core: its data
    (episodes of the shipped layers 1-2) on two worker processes against one process, and one
    epoch of its fit on two torch threads against one."""
    import torch

    from drake_mm.config import Scenario
    from rl.bpnet import BpNet, collect_pairs, collect_pairs_parallel
    from rl.envs import PreGraspEnv
    from rl.layers import frozen
    from rl.learn.pipeline import FrozenLayers
    from rl.policy import DEFAULT_POLICY
    from rl.policy_io import load_layer_policy

    n = 2000 if quick else 20_000
    scenario = Scenario()
    lower = [load_layer_policy(DEFAULT_POLICY / f"layer{k}") for k in (1, 2)]
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    X, Y, _ = collect_pairs(
        PreGraspEnv(scenario), frozen(lower[0]), frozen(lower[1]), n, 1000, progress=False
    )
    one = n / (time.perf_counter() - t0)
    source = FrozenLayers.of(scenario, 1.0, [DEFAULT_POLICY / f"layer{k}" for k in (1, 2)], lower)
    t0 = time.perf_counter()
    X2, Y2, _ = collect_pairs_parallel(source, n, 1000, workers=2, progress=False)
    two = n / (time.perf_counter() - t0)  # includes starting the two worker processes
    same = bool(np.array_equal(X, X2) and np.array_equal(Y, Y2))
    fit = {}
    for threads in (1, 2):
        torch.set_num_threads(threads)
        t0 = time.perf_counter()
        BpNet(seed=0).fit(X, Y, epochs=1, progress=False)
        fit[threads] = time.perf_counter() - t0
    torch.set_num_threads(1)
    print(
        f"\nBP-Net data, {n} pairs: {one:.0f} pairs/s in one process, {two:.0f} pairs/s on two "
        f"worker processes ({two / one:.2f}x; the same pairs: {same}); one epoch of the fit: "
        f"{fit[1]:.1f} s on one thread, {fit[2]:.1f} s on two ({fit[1] / fit[2]:.2f}x)"
    )
    return [
        ("BP-Net data, one process", one, "pairs/s"),
        ("BP-Net data, two worker processes", two, "pairs/s"),
        (f"BP-Net fit, one epoch of {n} pairs, one thread", fit[1], "s"),
        (f"BP-Net fit, one epoch of {n} pairs, two threads", fit[2], "s"),
    ]


BENCHMARKS = {
    "ik": bench_ik,
    "ik-set": bench_ik_set,
    "step": bench_step,
    "env": bench_env,
    "irm": bench_irm,
    "mnmm": bench_mnmm,
    "eval": bench_eval,
    "bpnet": bench_bpnet,
    "guard": bench_guard,
    "servo": bench_servo,
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="smaller sizes (CI smoke run)")
    p.add_argument(
        "--only",
        default=",".join(BENCHMARKS),
        help=f"comma-separated benchmarks to run (default all: {','.join(BENCHMARKS)})",
    )
    args = p.parse_args()
    names = [b.strip() for b in args.only.split(",") if b.strip()]
    unknown = [b for b in names if b not in BENCHMARKS]
    if unknown:
        p.error(f"unknown benchmark(s) {', '.join(unknown)}; known: {', '.join(BENCHMARKS)}")
    print(
        f"python {platform.python_version()} on {platform.machine()}, "
        f"{os.cpu_count()} cores visible, numpy threads = 1"
    )
    rows = [row for b in names for row in BENCHMARKS[b](args.quick)]
    print("\n| benchmark | value | unit |\n|---|---:|---|")
    for name, value, unit in rows:
        fmt = {"ms": ",.3f", "s (mean)": ",.2f", "s": ",.1f", "%": ".2f"}.get(unit, ",.0f")
        print(f"| {name} | {value:{fmt}} | {unit} |")


if __name__ == "__main__":
    main()
