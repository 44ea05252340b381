"""The learned layered policies as registered methods of the evaluation (entry points in
``pyproject.toml``, group ``drake_mm.methods``)."""

from pathlib import Path

from drake_mm.methods import MethodContext, MethodSpec
from drake_mm.scenes import Scene


class PolicyMethod:
    """The composite layered policy pi_base -> pi_grasp -> pi_arm in the gymnasium env.

    Args:
        mc: Method context; ``mc.policy`` is the policy folder (default ``default``).
        default: The shipped policy folder of this method.
        arm_joints: The number of arm joints this method's pi_arm must command.
        name: Method name written into the rows.
        grasp_check: Carry out pi_grasp's decision only where the IK set for the object
            estimate is robustly non-empty, and grasp where the base has stopped and it is
            (:class:`rl.envs.PreGraspEnv`, ``grasp_check`` and ``stall_grasp``).
    """

    def __init__(
        self,
        mc: MethodContext,
        default: Path,
        arm_joints: int,
        name: str,
        grasp_check: bool = False,
    ):
        import torch

        from rl.envs import PreGraspEnv

        torch.set_num_threads(1)
        self.policy = load_checked(mc, default, arm_joints, name)
        self.env = PreGraspEnv(
            mc.scenario,
            noise_scale=mc.noise_scale,
            arm_joints=arm_joints,
            grasp_check=grasp_check,
            stall_grasp=grasp_check,
        )
        self.name = name

    def run(self, scene: Scene) -> dict:
        from rl.policy import run_policy_episode

        return run_policy_episode(self.env, self.policy, scene, method=self.name)

    def trace(self, scene: Scene, seed: int | None = None):
        """The episode as a :class:`~drake_mm.recording.EpisodeTrace` (for recordings)."""
        from rl.show import policy_trace

        bpnet = self.policy.folder / "bpnet"
        return policy_trace(
            self.env, self.policy, scene, method=self.name, seed=seed, bpnet_dir=bpnet
        )


def load_checked(mc: MethodContext, default: Path, arm_joints: int, name: str):
    """The policy of ``mc.policy`` (or ``default``), checked to command ``arm_joints`` joints.

    Raises:
        CheckpointError: missing/corrupt files or a policy of the other arm variant.
    """
    from rl.errors import CheckpointError
    from rl.policy import LayeredPolicy

    policy = LayeredPolicy(mc.policy or default, trust_pickle=mc.trust_pickle)
    if policy.arm_joints != arm_joints:
        raise CheckpointError(
            f"policy {policy.folder} moves {policy.arm_joints} arm joints; method {name!r} "
            f"needs a {arm_joints}-joint policy"
        )
    return policy


def _folders():
    from rl.policy import DEFAULT_POLICY, DEFAULT_POLICY_3J

    return DEFAULT_POLICY, DEFAULT_POLICY_3J


def build_ours(mc: MethodContext) -> PolicyMethod:
    return PolicyMethod(mc, _folders()[0], 6, "ours", grasp_check=True)


def build_ours_nocheck(mc: MethodContext) -> PolicyMethod:
    return PolicyMethod(mc, _folders()[0], 6, "ours-nocheck")


def check_ours(mc: MethodContext) -> None:
    load_checked(mc, _folders()[0], 6, "ours")


def build_ours_3j(mc: MethodContext) -> PolicyMethod:
    return PolicyMethod(mc, _folders()[1], 3, "ours-3j")


def check_ours_3j(mc: MethodContext) -> None:
    load_checked(mc, _folders()[1], 3, "ours-3j")


OURS = MethodSpec(
    "ours",
    "layered RL, pi_arm pre-positions all six joints, grasp checked by IK on the estimate "
    "(shipped: results/policy)",
    build_ours,
    check_ours,
    takes_policy=True,
    rank=0,
)
OURS_NOCHECK = MethodSpec(
    "ours-nocheck",
    "the policy of ours, every grasp decision carried out unchecked (ablation)",
    build_ours_nocheck,
    check_ours,
    takes_policy=True,
    rank=2,
)
OURS_3J = MethodSpec(
    "ours-3j",
    "layered RL as in the paper, pi_arm moves shoulder and elbow (results/policy-3j)",
    build_ours_3j,
    check_ours_3j,
    takes_policy=True,
    rank=1,
)
