"""Recordings of the composite layered policy: one episode as an
:class:`~drake_mm.viz.recording.EpisodeTrace` (base path, the arm moving toward its pre-grasp
configuration while driving, the grasp target) with BP-Net's predicted grasp base pose."""

from pathlib import Path

import numpy as np

from drake_mm.scenes import Scene
from drake_mm.timing import grasp_time
from drake_mm.viz.recording import EpisodeTrace
from rl.envs import PreGraspEnv
from rl.policy import LayeredPolicy, run_policy_episode


def policy_trace(
    env: PreGraspEnv,
    policy: LayeredPolicy,
    scene: Scene,
    *,
    method: str = "ours",
    seed: int | None = None,
    bpnet_dir: Path | None = None,
) -> EpisodeTrace:
    """Runs one episode of ``policy`` in ``env`` (the row is the harness's) and its trace."""
    poses: list[np.ndarray] = []
    arms: list[np.ndarray] = []
    first_obs: list[np.ndarray] = []

    def on_step(e: PreGraspEnv) -> None:
        if not first_obs:
            first_obs.append(e._obs()[:4].copy())  # what the policy saw first
        poses.append(e.scene.base_pose.copy())
        arms.append(e.scene.q_arm.copy())

    row = run_policy_episode(env, policy, scene, method=method, on_step=on_step)
    # One pose per control step (a grasp step does not move the robot).
    poses, arms = poses[: row["steps"] + 1], arms[: row["steps"] + 1]
    obj = np.asarray(env.scene.object_pose, float)
    target, grasp_name = None, ""
    if row["success"]:
        st = env.station
        ik = env.solver.compute(poses[-1], obj, reasons=False)
        choice = grasp_time(
            arms[-1], ik.all_solutions(), env.v_arm, env.a_arm, st.arm_lower, st.arm_upper
        )
        target, grasp_name = choice.target, ik.solution_grasps()[choice.index]
    ghost = None
    if bpnet_dir is not None and any(
        (Path(bpnet_dir) / f).exists() for f in ("bpnet.pt", "bpnet_compact.pt")
    ):
        from rl.bpnet import BpNet

        ghost = BpNet.load(bpnet_dir).grasp_base_pose(poses[0], first_obs[0])
    scale = env.scene.noise.position_per_m / 0.01 if env.scene.noise.position_per_m else 0.0
    noise = (
        "none (ground truth)" if scale == 0 else ("paper" if scale == 1 else f"{scale:g} x paper")
    )
    return EpisodeTrace(
        method=method,
        scene=scene.index,
        seed=seed,
        success=bool(row["success"]),
        failure=row["failure"],
        nav_time=float(row["nav_time"]),
        manip_time=float(row["manip_time"]),
        dt=env.scenario.control.dt,
        object_pose=obj,
        base_poses=np.array(poses),
        arm=np.array(arms),
        grasp_target=target,
        predicted_pose=None if ghost is None else np.asarray(ghost, float),
        noise=noise,
        grasp_name=grasp_name,
    )
