"""The execution rules around the gymnasium environment: :class:`SupervisedEnv` carries out each
decoded action through the :class:`~drake_mm.execution.Supervisor` (the rules themselves live in
:mod:`drake_mm.execution`, shared with the planners' executor)."""

import json
from pathlib import Path

import gymnasium as gym

from drake_mm.config import EXECUTIONS, Scenario
from drake_mm.execution import NO_RULES, Decision, Rules, Supervisor
from rl.envs import PreGraspEnv
from rl.errors import CheckpointError

#: Rules that fire a grasp on their own: a policy trains under rules without them (pi_grasp
#: learns to decide its grasps; the check may only veto).
GRASP_FIRING = ("stall_grasp", "eager_grasp")
#: Of those, the one a policy trained under rules is deployed with: ``stall_grasp`` grasps only
#: where the base has stopped at a pose where the check passes. Without noise the observation of
#: a stopped robot no longer changes and the deterministic pi_grasp scores the same below
#: tau_grasp at every step to the horizon (the base lookahead holds the base at the robust
#: pose): 23 of 200 ground-truth scenes of the report ended without a grasp. The rule breaks
#: that standstill; ``policy_grasp_share`` counts the grasps it fires.
DEPLOYED_GRASP_FIRING = ("stall_grasp",)


def training_rules(execution: str, scenario: Scenario) -> Rules:
    """The rules a policy of ``train --execution EXECUTION`` trains and is deployed with:
    ``ours``: the scenario's ``execution.rules`` without :data:`GRASP_FIRING` (the check may
    veto pi_grasp's decision, no rule makes it); ``none``: no rule."""
    if execution == "none":
        return NO_RULES
    if execution == "ours":
        return Rules.of(r for r in scenario.execution.rules if r not in GRASP_FIRING)
    raise ValueError(f"execution must be one of {', '.join(EXECUTIONS)}, got {execution!r}")


def policy_rules(folder: Path, scenario: Scenario) -> Rules:
    """The rules ``ours`` executes the policy of ``folder`` with: for a policy trained under
    rules (its ``train.json``'s ``config.execution`` is ``ours``), ``scenario``'s
    ``execution.rules`` less the :data:`GRASP_FIRING` rules not in
    :data:`DEPLOYED_GRASP_FIRING` (pi_grasp decides the grasps, as in training; a base that
    stopped where the check passes grasps) — with the rules training left out
    (``config.train_without``, e.g. the base lookahead): those replace a layer's decision, so
    the layer learns that decision without them and they act on top of it here;
    ``scenario``'s ``execution.rules`` for a policy trained as the paper (``none``, or no
    record)."""
    path = Path(folder) / "train.json"
    execution = "none"
    if path.exists():
        try:
            execution = json.loads(path.read_text())["config"].get("execution", "none")
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
            raise CheckpointError(f"corrupt {path}: {e}") from None
    if execution == "none":
        return Rules.of(scenario.execution.rules)
    try:
        trained = training_rules(execution, scenario)
    except ValueError as e:
        raise CheckpointError(f"{path}: {e}") from None
    on_top = [r for r in DEPLOYED_GRASP_FIRING if r in scenario.execution.rules]
    return Rules.of([*trained.names(), *on_top])


class SupervisedEnv(gym.Wrapper):
    """A :class:`~rl.envs.PreGraspEnv` whose actions are carried out under execution rules.

    Each ``step`` decodes the action, lets the supervisor change the command (veto or fire a
    grasp, replace the base or arm command) and carries out the result; ``info`` gains the
    keys of :class:`~drake_mm.execution.Decision` (``grasp_vetoed``, ``veto_guard``,
    ``grasp_on_stall``, ``grasp_eager``, ``arm_servo``, ``servo_standoff``, ``base_lookahead``,
    ``servo_undo``, ``undo_held``, ``undo_guard``, ``arm_guard``, ``guard_base``) and
    ``grasp_by_rule``.
    Attributes of the environment read through (``wrapped.scene`` is the environment's
    scene).

    Args:
        env: The environment (unwrapped: the supervisor reads its scene).
        rules: The rules that are on.
    """

    def __init__(self, env: PreGraspEnv, rules: Rules):
        if not isinstance(env, PreGraspEnv):
            raise TypeError(f"SupervisedEnv wraps a PreGraspEnv, got {type(env).__name__}")
        super().__init__(env)
        self.rules = rules
        self.supervisor = Supervisor(
            env.station, env.scene, env.solver, rules, arm_joints=env.arm_joints
        )
        self.last_decision = Decision()

    def __getattr__(self, name: str):
        # Only called for names the wrapper lacks: the environment's attributes read through.
        if name.startswith("__") or name in ("env", "supervisor"):
            raise AttributeError(name)
        return getattr(self.env, name)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.supervisor.reset(self.env.estimate)  # type: ignore[attr-defined]
        self.last_decision = Decision()
        return obs, info

    def step(self, action):
        env: PreGraspEnv = self.env  # type: ignore[assignment]
        command, decision = self.supervisor.supervise(env.decode(action))
        before = env.scene.base_pose.copy()
        obs, reward, terminated, truncated, info = env.execute(command)
        if not command.grasp:
            self.supervisor.observe(env.estimate, moved=env.scene.base_pose - before)
        self.last_decision = decision
        info.update(vars(decision), grasp_by_rule=decision.grasp_by_rule)
        return obs, reward, terminated, truncated, info


def supervised(env: PreGraspEnv, rules: Rules) -> PreGraspEnv | SupervisedEnv:
    """``env`` under ``rules``: a :class:`SupervisedEnv`, or ``env`` itself without rules."""
    return SupervisedEnv(env, rules) if rules != NO_RULES else env


__all__ = [
    "DEPLOYED_GRASP_FIRING",
    "EXECUTIONS",
    "GRASP_FIRING",
    "SupervisedEnv",
    "policy_rules",
    "supervised",
    "training_rules",
]
