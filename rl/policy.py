"""The composite layered policy "ours": pi_base -> pi_grasp -> pi_arm (eqs. (1), (3), (5)),
and its episode runner for the shared evaluation harness."""

import time
from pathlib import Path

import numpy as np

from drake_mm.scenes import Scene
from rl.envs import PreGraspEnv
from rl.errors import CheckpointError
from rl.execution import SupervisedEnv
from rl.layers import check_policy_spaces, clip_base_action, frozen
from rl.policy_io import load_layer_policy

RESULTS = Path(__file__).resolve().parent.parent / "results"
DEFAULT_POLICY = RESULTS / "policy"  # the shipped six-joint ``ours``
DEFAULT_POLICY_3J = RESULTS / "policy-3j"  # the paper-faithful ``ours-3j``


class LayeredPolicy:
    """The three trained layers acting together on the full environment observation.

    Args:
        folder: Policy folder holding ``layer{1,2,3}/policy.pt`` + ``policy.json``.
        trust_pickle: Also accept layers stored only as SB3 ``model.zip`` / ``policy.zip``
            (pickle: they can run code when loaded; only for folders you made).

    Attributes:
        arm_joints: Number of arm joints pi_arm commands (3 or 6), read off its action space.

    Raises:
        CheckpointError: a layer is missing or corrupt, or its spaces are not those of its
            layer's environment (:func:`rl.layers.check_policy_spaces`).
    """

    def __init__(self, folder: str | Path = DEFAULT_POLICY, trust_pickle: bool = False):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise CheckpointError(f"policy folder not found: {self.folder}")
        t = trust_pickle
        layers = [load_layer_policy(self.folder / f"layer{k}", trust_pickle=t) for k in (1, 2, 3)]
        self.arm_joints = int(layers[2].action_space.shape[0])
        if self.arm_joints not in (3, 6):
            raise CheckpointError(
                f"{self.folder}/layer3 commands {self.arm_joints} arm joints; expected 3 or 6"
            )
        for k, layer in enumerate(layers, 1):  # each fits the environment it was trained in
            check_policy_spaces(layer, f"layer{k}", self.arm_joints, self.folder / f"layer{k}")
        self.pi_base, self.pi_grasp, self.pi_arm = (frozen(layer) for layer in layers)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Full action (3 + n,) for the full observation (4 + n,), n = ``arm_joints``."""
        obs = np.asarray(obs, dtype=np.float32)
        s_obj = obs[:4]
        a_base = clip_base_action(self.pi_base(s_obj))
        a_grasp = np.clip(self.pi_grasp(np.r_[s_obj, a_base]), -1, 1)
        a_arm = np.clip(self.pi_arm(np.r_[obs, a_base, a_grasp]), -1, 1)
        return np.r_[a_base, a_arm, a_grasp]


def run_policy_episode(
    env: PreGraspEnv | SupervisedEnv,
    policy: LayeredPolicy,
    scene: Scene,
    method: str = "ours",
    on_step=None,
) -> dict:
    """One episode of the composite policy; a row in the harness's episodes.csv format.

    ``on_step(env)``, if given, is called after the reset and after every step (recordings).
    ``grasp_by`` is ``rule`` for a grasp an execution rule fired (``env`` a
    :class:`~rl.execution.SupervisedEnv`), ``policy`` for one pi_grasp decided.
    """
    obs, _ = env.reset(options={"scene": scene})
    compute = 0.0
    info: dict = {}
    if on_step is not None:
        on_step(env)
    while True:
        t0 = time.perf_counter()
        action = policy.act(obs)
        compute += time.perf_counter() - t0
        obs, _, term, trunc, info = env.step(action)
        if on_step is not None:
            on_step(env)
        if term or trunc:
            break
    if info["success"]:
        failure = ""
    elif info["collided"]:
        failure = "collision: " + ", ".join(info["categories"])
    elif info["grasped"]:
        failure = "no IK solution for the true object pose"
    else:
        failure = "no grasp within the horizon"
    base = env.scene.base_pose
    manip = info["manip_time"] if info["success"] else float("nan")
    grasp_by = ("rule" if info.get("grasp_by_rule") else "policy") if info["grasped"] else ""
    return {
        "method": method,
        "scene": scene.index,
        "success": int(info["success"]),
        "failure": failure,
        "nav_time": env.scene.time,
        "manip_time": manip,
        "total_time": env.scene.time + manip,
        "replans": 0,
        "steps": env.scene.steps,
        "plan_compute_s": compute,
        "ik_true": info["ik_count"],
        "final_x": base[0],
        "final_y": base[1],
        "final_theta": base[2],
        "grasp_by": grasp_by,
    }
