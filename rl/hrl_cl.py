"""The learning baselines of the paper (Section V-B), HRL and CL: one policy for all actions —
their view of the robot (:class:`StageEnv`) and the trained policy acting (:class:`SinglePolicy`);
:mod:`rl.learn.hrl_cl` trains them.

Both act on the same state and full action as ``ours`` (s_obj, s_arm; a_base, a_arm, a_grasp)
and learn from the paper's extrinsic rewards only (no BP-Net shaped term, no ``wait`` term):

* **HRL** (``hrl``): one hybrid-action SAC policy (:class:`rl.hybrid.HybridSAC`) over all
  actions at once, on the sum of eqs. (2), (4), (6), for as many environment steps as all
  layers of ``ours`` together.
* **CL** (``cl``): three stages with the layers' step budgets, a new policy from scratch in
  each, its action space growing — a_base; a_base + a_grasp; all three (the actions not yet
  introduced are held: arm still, no grasp) — and each stage's extrinsic reward added when its
  action is: (2); (2) + (4); (2) + (4) + (6). The previous stage's frozen Q-function guides
  exploration as a *boosting prior* (BHyRL, Jauhri et al. 2022): the new critic is
  Q_prior(s, a restricted to the previous stage's actions) + a learned residual, so the new
  actor starts out maximising what the previous stage learned (see :mod:`rl.hybrid`).

Layer 2 of ``ours`` starts grasp-averse (its grasp would otherwise end almost every
exploration episode before the base arrives); the grasp heads of HRL and CL start with the
same initial grasp probability (:func:`rl.hybrid.grasp_logit_bias`), so the comparison
differs in the layering only.

Run folder (``drake-mm train --method hrl|cl --out DIR``): ``DIR/hrl/`` or
``DIR/stage{1,2,3}/`` with the files of a layer of ``ours`` (model.zip, policy.pt/json,
curve.csv, checkpoints/, done.json), ``DIR/train.json``, ``DIR/curve.csv`` (every stage on one
axis of environment steps) and ``DIR/tb/``.
"""

from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rl.envs import TERMS, PreGraspEnv
from rl.errors import CheckpointError
from rl.layers import check_policy_spaces, frozen
from rl.policy_io import load_layer_policy

# The extrinsic terms of eqs. (2), (4), (6), in the order rl.envs.TERMS lists them.
STAGE_TERMS = {1: TERMS[:4], 2: TERMS[:6], 3: TERMS[:8]}
assert STAGE_TERMS[3][-4:] == ("grasp_ik", "no_grasp", "arm_grasp", "arm_collision")
STAGE_ACTIONS = {1: "a_base", 2: "a_base + a_grasp", 3: "a_base + a_arm + a_grasp"}


class StageEnv(gym.Env):
    """One policy's view of the robot in a CL stage (3: also HRL): the full observation, the
    actions introduced so far, the extrinsic rewards of those actions.

    Actions: stage 1 (v, omega); stage 2 (v, omega, grasp); stage 3 the full action (v, omega,
    a_arm, grasp). The grasp entry is the environment's (grasp when (a + 1) / 2 > tau_grasp).
    """

    metadata = {"render_modes": []}  # noqa: RUF012 (gymnasium's convention)

    def __init__(self, env: PreGraspEnv, stage: int):
        super().__init__()
        if stage not in STAGE_TERMS:
            raise ValueError(f"stage must be 1, 2 or 3, got {stage!r}")
        self.env, self.stage = env, stage
        self.n_arm = len(env.arm_joints)
        self.terms = STAGE_TERMS[stage]
        self.observation_space = env.observation_space
        self.dim = {1: 2, 2: 3, 3: 3 + self.n_arm}[stage]
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.dim,), dtype=np.float32)

    def full_action(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=float).ravel()
        n = self.dim
        if a.shape != (n,) or not np.all(np.isfinite(a)):
            raise ValueError(
                f"stage {self.stage} action must be {n} finite numbers, got {a.tolist()}"
            )
        if self.stage == 1:
            return np.r_[a, np.zeros(self.n_arm), -1.0]
        if self.stage == 2:
            return np.r_[a[:2], np.zeros(self.n_arm), a[2]]
        return a

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(self.full_action(action))
        reward = self.env.rw.scale * float(sum(info["terms"][t] for t in self.terms))
        return obs, reward, terminated, truncated, info


def stage_names(method: str) -> list[str]:
    """Folders of a method's trained policies, in training order."""
    return {"hrl": ["hrl"], "cl": ["stage1", "stage2", "stage3"]}.get(
        method, ["layer1", "layer2", "layer3"]
    )


def stage_budgets(method: str, steps_per_layer: list[int]) -> list[int]:
    """Environment steps per trained policy: HRL gets all layers' steps at once."""
    return [sum(steps_per_layer)] if method == "hrl" else list(steps_per_layer)


class SinglePolicy:
    """The trained single policy of HRL or CL (the last stage) acting on the full env.

    Raises:
        CheckpointError: missing or damaged files, or spaces that are not those of the full
            environment (:func:`rl.layers.check_policy_spaces`).
    """

    def __init__(self, folder: str | Path, method: str, trust_pickle: bool = False):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise CheckpointError(f"policy folder not found: {self.folder}")
        name = stage_names(method)[-1]
        policy = load_layer_policy(self.folder / name, trust_pickle=trust_pickle)
        n = int(policy.action_space.shape[0]) - 3
        if n not in (3, 6):
            raise CheckpointError(
                f"{self.folder}/{name} acts on {n + 3} dimensions; expected a full action"
            )
        check_policy_spaces(policy, name, n, self.folder / name)
        self.pi = frozen(policy)
        self.arm_joints = n

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.clip(self.pi(np.asarray(obs, np.float32)), -1.0, 1.0)


__all__ = [
    "STAGE_ACTIONS",
    "STAGE_TERMS",
    "SinglePolicy",
    "StageEnv",
    "stage_budgets",
    "stage_names",
]
