"""Meshcat playback of one episode of the composite layered policy: the base path, the arm
moving toward its pre-grasp configuration while driving, the grasp, and BP-Net's predicted
grasp base pose drawn as a translucent ghost footprint."""

from pathlib import Path

import numpy as np
from pydrake.geometry import Box, Rgba
from pydrake.math import RigidTransform, RotationMatrix

from drake_mm.scenes import Scene
from drake_mm.station import make_station
from drake_mm.timing import grasp_time
from drake_mm.viz import animate_configurations
from rl.envs import PreGraspEnv
from rl.policy import LayeredPolicy


def show_policy_episode(
    env: PreGraspEnv,
    policy: LayeredPolicy,
    scene: Scene,
    meshcat,
    bpnet_dir: Path | None = None,
    seconds_per_step: float = 0.5,
) -> dict:
    """Runs one episode in ``env`` and records it in ``meshcat``; returns a summary dict."""
    obs, _ = env.reset(options={"scene": scene})
    first_obs, start = obs.copy(), env.scene.base_pose.copy()
    poses, arms = [env.scene.base_pose.copy()], [env.scene.q_arm.copy()]
    info: dict = {}
    while True:
        obs, _, term, trunc, info = env.step(policy.act(obs))
        poses.append(env.scene.base_pose.copy())
        arms.append(env.scene.q_arm.copy())
        if term or trunc:
            break
    station = make_station(env.scenario, meshcat)
    obj = env.scene.object_pose
    frames = [station.full_q(p, q, obj) for p, q in zip(poses, arms)]
    if info["success"]:
        sols = env.ik_solutions(poses[-1], obj)
        target = grasp_time(
            arms[-1], sols, env.v_arm, env.a_arm, station.arm_lower, station.arm_upper
        ).target
        for s in np.linspace(0.0, 1.0, 6)[1:]:
            frames.append(station.full_q(poses[-1], arms[-1] + s * (target - arms[-1]), obj))
    meshcat.Delete("/drake_mm")
    P = np.array(poses)
    meshcat.SetLine(
        "/drake_mm/base_path",
        np.column_stack([P[:, 0], P[:, 1], np.full(len(P), 0.02)]).T,
        3.0,
        Rgba(0.1, 0.1, 0.1, 1.0),
    )
    ghost = None
    if bpnet_dir is not None and any(
        (Path(bpnet_dir) / f).exists() for f in ("bpnet.pt", "bpnet_compact.pt")
    ):
        from rl.bpnet import BpNet

        ghost = BpNet.load(bpnet_dir).grasp_base_pose(start, first_obs[:4])
        a, b, _ = station.footprint
        meshcat.SetObject("/drake_mm/bpnet_ghost", Box(a, b, 0.35), Rgba(0.2, 0.8, 0.3, 0.25))
        meshcat.SetTransform(
            "/drake_mm/bpnet_ghost",
            RigidTransform(RotationMatrix.MakeZRotation(ghost[2]), [ghost[0], ghost[1], 0.175]),
        )
    animate_configurations(station, frames, seconds_per_frame=seconds_per_step)
    return {
        "success": bool(info["success"]),
        "nav_time": env.scene.time,
        "manip_time": info["manip_time"],
        "steps": env.scene.steps,
        "bpnet_ghost": None if ghost is None else ghost.tolist(),
        "final_base_pose": poses[-1].tolist(),
    }
