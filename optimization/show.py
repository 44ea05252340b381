"""Meshcat playback of one executed planning episode: the IRM slice for the first estimate,
every planned base pose (re-plans in other colours), the executed path, and the arm moving to
its pre-grasp configuration while driving, then to the grasp."""

import numpy as np
from pydrake.geometry import Box, Rgba
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.perception import BaseField, Fields, PointCloud

from drake_mm.stepped import SteppedScene
from drake_mm.timing import grasp_time
from drake_mm.viz import animate_configurations
from optimization.executor import Episode, Executor
from optimization.planners import PlanningContext, make_planner

_PLAN_COLOURS = [
    Rgba(0.1, 0.6, 1.0, 0.35),
    Rgba(1.0, 0.6, 0.1, 0.35),
    Rgba(0.9, 0.2, 0.9, 0.35),
    Rgba(0.2, 0.9, 0.3, 0.35),
]


def irm_point_cloud(ctx: PlanningContext, object_pose: np.ndarray) -> PointCloud:
    """IRM cell positions in W for an object pose, coloured by |IK| (yellow low, red high),
    one point per position (the best yaw)."""
    irm = ctx.irm
    world = irm.to_world(object_pose)
    key = np.round(world[:, :2], 4)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    best = np.zeros(len(first), dtype=int)
    np.maximum.at(best, inverse.ravel(), irm.total_counts)
    xyz = np.column_stack([world[first, :2], np.full(len(first), 0.01)])
    top = max(int(best.max()), 1)
    t = best / top
    rgb = np.column_stack([255 * np.ones_like(t), 255 * (1 - t), 40 * np.ones_like(t)])
    cloud = PointCloud(len(first), Fields(BaseField.kXYZs | BaseField.kRGBs))
    cloud.mutable_xyzs()[:] = xyz.T
    cloud.mutable_rgbs()[:] = rgb.T.astype(np.uint8)
    return cloud


def show_episode(
    ctx: PlanningContext, method: str, scene, replan: bool = True, seconds_per_step: float = 0.5
) -> Episode:
    """Runs one episode and records it in the station's Meshcat (station built with one)."""
    st = ctx.station
    meshcat = st.meshcat
    if meshcat is None:
        raise ValueError("show_episode needs a station built with a Meshcat")
    executor = Executor(ctx, SteppedScene(st), replan=replan)
    planner = make_planner(method, ctx)
    episode = executor.run(planner, scene)

    meshcat.Delete("/drake_mm")
    # The IRM slice around the first plan's object estimate.
    estimate = episode.plans[0].object_estimate if episode.plans else np.asarray(scene.object_pose)
    meshcat.SetObject("/drake_mm/irm", irm_point_cloud(ctx, estimate), point_size=0.012)
    a, b, _ = st.footprint
    for k, plan in enumerate(episode.plans):
        path = f"/drake_mm/plans/{k}"
        meshcat.SetObject(path, Box(a, b, 0.02), _PLAN_COLOURS[k % len(_PLAN_COLOURS)])
        x, y, th = plan.base_goal
        meshcat.SetTransform(path, RigidTransform(RotationMatrix.MakeZRotation(th), [x, y, 0.01]))
    pts = episode.path
    if len(pts) >= 2:
        line = np.column_stack([pts[:, 0], pts[:, 1], np.full(len(pts), 0.02)]).T
        meshcat.SetLine("/drake_mm/executed_path", line, 3.0, Rgba(0.1, 0.1, 0.1, 1.0))

    obj = np.asarray(scene.object_pose)
    frames = [st.full_q(p, q, obj) for p, q in zip(episode.path, episode.arm_path)]
    if episode.success:
        sols = ctx.solver.compute(episode.final_base_pose, obj, reasons=False).all_solutions()
        arm = st.scenario.arm
        q0 = episode.arm_path[-1]
        q1 = grasp_time(
            q0, sols, arm.velocity_limits(), arm.acceleration_limits(), st.arm_lower, st.arm_upper
        ).target
        for s in np.linspace(0.0, 1.0, 6)[1:]:
            frames.append(st.full_q(episode.final_base_pose, q0 + s * (q1 - q0), obj))
    animate_configurations(st, frames, seconds_per_frame=seconds_per_step)
    return episode
