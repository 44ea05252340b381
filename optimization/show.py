"""Recordings of planning episodes: the executed episode as an
:class:`~drake_mm.viz.recording.EpisodeTrace` (path, arm, plans, grasp target) and the IRM slice
for the first object estimate."""

import numpy as np

from drake_mm.timing import grasp_time
from drake_mm.viz.recording import EpisodeTrace
from optimization.executor import Episode, Executor
from optimization.planners import PlanningContext


def irm_slice(ctx: PlanningContext, object_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """IRM cell positions in W for an object pose (M, 2) and the best |IK| over the cell's
    yaws (M,)."""
    irm = ctx.irm
    world = irm.to_world(object_pose)
    key = np.round(world[:, :2], 4)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    best = np.zeros(len(first), dtype=int)
    np.maximum.at(best, inverse.ravel(), irm.total_counts)
    return world[first, :2], best


def plan_times(ctx: PlanningContext, episode: Episode) -> list[float]:
    """Episode time (s) at which each plan of ``episode`` was made: plan 1 at the start; each
    next one once the base has run the previous plan's commands (one per control step) and
    stood while the arm finished its pre-grasp motion (the executor's order of events)."""
    st = ctx.station
    base, dt = st.scenario.base, st.scenario.control.dt
    path = np.asarray(episode.path, float)
    last = len(path) - 1
    out, step = [], 0
    for plan in episode.plans:
        out.append(step * dt)
        step = min(step + len(plan.path.commands(base.v_max, base.omega_max, dt)), last)
        while step < last and np.allclose(path[step + 1], path[step], atol=1e-12):
            step += 1  # standing: the arm finishes its pre-grasp motion, then the re-plan
    return out


def trace_of(
    ctx: PlanningContext, episode: Episode, scene, seed: int | None, noise: str
) -> EpisodeTrace:
    """The trace of an executed planning episode (grasp target: the solution the grasp motion
    goes to, at its nearest 2 pi-equivalent)."""
    st = ctx.station
    obj = np.asarray(scene.object_pose, float)
    target, grasp_name = None, ""
    if episode.success:
        ik = ctx.solver.compute(episode.final_base_pose, obj, reasons=False)
        arm = st.scenario.arm
        choice = grasp_time(
            episode.arm_path[-1],
            ik.all_solutions(),
            arm.velocity_limits(),
            arm.acceleration_limits(),
            st.arm_lower,
            st.arm_upper,
        )
        target, grasp_name = choice.target, ik.solution_grasps()[choice.index]
    return EpisodeTrace(
        method=episode.method,
        scene=scene.index,
        seed=seed,
        success=episode.success,
        failure=episode.failure,
        nav_time=episode.nav_time,
        manip_time=episode.manip_time if episode.success else float("nan"),
        dt=st.scenario.control.dt,
        object_pose=obj,
        base_poses=np.asarray(episode.path, float),
        arm=np.asarray(episode.arm_path, float),
        grasp_target=target,
        plans=[np.asarray(p.base_goal, float) for p in episode.plans],
        noise=noise,
        first_estimate=(
            np.asarray(episode.plans[0].object_estimate, float) if episode.plans else None
        ),
        grasp_name=grasp_name,
        plan_times=plan_times(ctx, episode),
    )


def trace_episode(
    executor: Executor, ctx: PlanningContext, planner, scene, seed=None, noise="paper"
) -> tuple[EpisodeTrace, Episode]:
    """Runs one episode and returns its trace (and the executor's episode)."""
    episode = executor.run(planner, scene)
    return trace_of(ctx, episode, scene, seed, noise), episode
