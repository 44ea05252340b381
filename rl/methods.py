"""The learned layered policies as registered methods of the evaluation (entry points in
``pyproject.toml``, group ``drake_mm.methods``)."""

from pathlib import Path

from drake_mm.execution import NO_RULES, Rules
from drake_mm.methods import MethodContext, MethodSpec
from drake_mm.scenes import Scene


class PolicyMethod:
    """The composite layered policy pi_base -> pi_grasp -> pi_arm in the gymnasium env,
    its commands carried out under execution rules (:mod:`drake_mm.execution`).

    Args:
        mc: Method context; ``mc.policy`` is the policy folder (default ``default``).
        default: The shipped policy folder of this method.
        arm_joints: The number of arm joints this method's pi_arm must command.
        name: Method name written into the rows.
        rules: The execution rules (default none: every decision carried out as made);
            ``"policy"``: those the policy was trained for (:func:`rl.execution.policy_rules`).
    """

    def __init__(
        self,
        mc: MethodContext,
        default: Path,
        arm_joints: int,
        name: str,
        rules: Rules | str = NO_RULES,
    ):
        import torch

        from rl.envs import PreGraspEnv
        from rl.execution import policy_rules, supervised

        torch.set_num_threads(1)
        self.policy = load_checked(mc, default, arm_joints, name)
        if isinstance(rules, str):
            if rules != "policy":
                raise ValueError(f"rules must be Rules or 'policy', got {rules!r}")
            rules = policy_rules(self.policy.folder, mc.scenario)
        self.rules = rules
        env = PreGraspEnv(mc.scenario, noise_scale=mc.noise_scale, arm_joints=arm_joints)
        self.env = supervised(env, rules)
        self.name = name

    def run(self, scene: Scene) -> dict:
        from rl.policy import run_policy_episode

        return run_policy_episode(self.env, self.policy, scene, method=self.name)

    def trace(self, scene: Scene, seed: int | None = None):
        """The episode as a :class:`~drake_mm.viz.recording.EpisodeTrace` (for recordings)."""
        from rl.show import policy_trace

        bpnet = self.policy.folder / "bpnet"
        return policy_trace(
            self.env,  # type: ignore[arg-type]  # a SupervisedEnv reads as its PreGraspEnv
            self.policy,
            scene,
            method=self.name,
            seed=seed,
            bpnet_dir=bpnet,
        )


def load_checked(mc: MethodContext, default: Path, arm_joints: int, name: str):
    """The policy of ``mc.policy`` (or ``default``), checked to command ``arm_joints`` joints.

    Raises:
        CheckpointError: missing/corrupt files or a policy of the other arm variant.
    """
    from rl.errors import CheckpointError
    from rl.policy import LayeredPolicy

    folder = Path(mc.policy or default)
    policy = mc.shared(
        f"rl.policy:{folder.resolve()}:{mc.trust_pickle}",
        lambda: LayeredPolicy(folder, trust_pickle=mc.trust_pickle),
    )
    if policy.arm_joints != arm_joints:
        raise CheckpointError(
            f"policy {policy.folder} moves {policy.arm_joints} arm joints; method {name!r} "
            f"needs a {arm_joints}-joint policy"
        )
    return policy


class SingleMethod(PolicyMethod):
    """HRL or CL: one trained policy over the full action (``rl.hrl_cl.SinglePolicy``),
    its grasp decisions carried out as made (the paper's baselines have no grasp check)."""

    def __init__(self, mc: MethodContext, method: str):
        import torch

        from rl.envs import PreGraspEnv

        torch.set_num_threads(1)
        self.policy = load_single(mc, method)
        self.env = PreGraspEnv(
            mc.scenario, noise_scale=mc.noise_scale, arm_joints=self.policy.arm_joints
        )
        self.name = method


def load_single(mc: MethodContext, method: str):
    """The HRL / CL policy of ``mc.policy`` (default: the shipped one), with a hint when the
    shipped one is missing."""
    from rl.errors import CheckpointError
    from rl.hrl_cl import SinglePolicy
    from rl.policy import RESULTS

    folder = Path(mc.policy) if mc.policy else RESULTS / f"policy-{method}"
    if not folder.is_dir():
        raise CheckpointError(
            f"no {method} policy at {folder}; train one (`drake-mm train --method {method} "
            f"--out DIR`) and pass --policy {method}=DIR"
        )
    return mc.shared(
        f"rl.single:{method}:{folder.resolve()}:{mc.trust_pickle}",
        lambda: SinglePolicy(folder, method, trust_pickle=mc.trust_pickle),
    )


def build_hrl(mc: MethodContext) -> SingleMethod:
    return SingleMethod(mc, "hrl")


def check_hrl(mc: MethodContext) -> None:
    load_single(mc, "hrl")


def build_cl(mc: MethodContext) -> SingleMethod:
    return SingleMethod(mc, "cl")


def check_cl(mc: MethodContext) -> None:
    load_single(mc, "cl")


def _folders():
    from rl.policy import DEFAULT_POLICY, DEFAULT_POLICY_3J

    return DEFAULT_POLICY, DEFAULT_POLICY_3J


def build_ours(mc: MethodContext) -> PolicyMethod:
    return PolicyMethod(mc, _folders()[0], 6, "ours", "policy")


def build_ours_nocheck(mc: MethodContext) -> PolicyMethod:
    return PolicyMethod(mc, _folders()[0], 6, "ours-nocheck")


def build_ours_eager(mc: MethodContext) -> PolicyMethod:
    rules = Rules(grasp_check=True, stall_grasp=True, eager_grasp=True)
    return PolicyMethod(mc, _folders()[0], 6, "ours-eager", rules)


def check_ours(mc: MethodContext) -> None:
    load_checked(mc, _folders()[0], 6, "ours")


def build_ours_3j(mc: MethodContext) -> PolicyMethod:
    return PolicyMethod(mc, _folders()[1], 3, "ours-3j")


def check_ours_3j(mc: MethodContext) -> None:
    load_checked(mc, _folders()[1], 3, "ours-3j")


OURS = MethodSpec(
    "ours",
    "layered RL, pi_arm pre-positions all six joints, under execution rules (a policy trained "
    "--execution ours: those it trained with, those it left out and the stall grasp on top; "
    "else the scenario's: grasps where IK on the "
    "estimate is robust, last-step arm servo, one-step base lookahead; shipped: results/policy)",
    build_ours,
    check_ours,
    takes_policy=True,
    bare_policy=True,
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
OURS_EAGER = MethodSpec(
    "ours-eager",
    "the policy of ours with the grasp check and eager grasp only: no last-step arm servo, "
    "no base lookahead (ablation)",
    build_ours_eager,
    check_ours,
    takes_policy=True,
    rank=3,
)
OURS_3J = MethodSpec(
    "ours-3j",
    "layered RL as in the paper, pi_arm moves shoulder and elbow (results/policy-3j)",
    build_ours_3j,
    check_ours_3j,
    takes_policy=True,
    rank=1,
)
HRL = MethodSpec(
    "hrl",
    "learning baseline: one hybrid-action SAC policy over all actions (results/policy-hrl)",
    build_hrl,
    check_hrl,
    takes_policy=True,
    rank=20,
)
CL = MethodSpec(
    "cl",
    "learning baseline: one policy, actions introduced in three boosted stages (results/policy-cl)",
    build_cl,
    check_cl,
    takes_policy=True,
    rank=21,
)
