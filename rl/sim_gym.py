"""``drake_mm/PreGraspSim-v0``: the pre-grasp task as a :class:`pydrake.gym.DrakeGymEnv` over
the simulation Diagram (:mod:`drake_mm.sim`), with the stepped environment's spaces.

The Diagram is :func:`drake_mm.sim.diagram.build_simulation` with an
:class:`~drake_mm.sim.systems.ActionStep` as the controller: its ``action`` input port takes
the normalised action of :class:`rl.envs.PreGraspEnv` (decoded by that environment's own
``decode``; sampled every ``control.dt``), its ``observation`` output port publishes
``(s_obj of the sensor's estimate, the measured moved joints)`` as there. One ``step`` advances
the Simulator by one control step; a grasp decision's step runs on until the grasp motion has
ended (the robot braking, then the arm along the time model's path, contacts checked while it
moves), so a grasp ends the episode in that step, as in the stepped environment.

* Reward: the named terms of :data:`rl.envs.TERMS` that a step of the simulator determines
  (``approach``, ``ik``, ``time``, ``collision``, ``arm_collision``; on a grasp ``grasp_ik``
  and ``arm_grasp``; ``no_grasp`` at the horizon), weighted by the scenario's ``rewards`` and
  scaled by ``rewards.scale`` as there; every raw term is in ``info["terms"]``.
* Termination: a collision (the contact monitor) or the end of a grasp (``terminated``); the
  horizon ``control.horizon`` is ``truncated``.
* Reset: a scene drawn from ``self.np_random`` (or ``options={"scene": Scene}``: its own noise
  seed), the sensor drawing from a generator seeded from it: one seed, one episode.

Register it with :func:`register_sim_env` (importing this module registers nothing).
"""

import dataclasses as dc

import gymnasium as gym
import numpy as np
from pydrake.gym import DrakeGymEnv
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, System

from drake_mm.config import Scenario, load_scenario
from drake_mm.execution import Command
from drake_mm.scenes import Scene, sample_scene
from drake_mm.sim.diagram import build_simulation, reset_episode
from drake_mm.sim.episode import episode_row, episode_time_limit
from drake_mm.sim.systems import DONE, GRASP, IK_COUNT, INTENT, MODE
from rl.envs import TERMS, PreGraspEnv, obs_from_pose

SIM_ENV_ID = "drake_mm/PreGraspSim-v0"


@dc.dataclass
class ActionMemory:
    steps: int = 0


class ActionDecoder:
    """The :class:`~drake_mm.sim.systems.ActionDecider` of the gym environment: the stepped
    environment's decoding and observation (its twin ``env``, never stepped)."""

    def __init__(self, env: PreGraspEnv):
        self.env = env
        self.joints = list(env.arm_joints)
        self.action_size = 3 + len(self.joints)  # env.action_space's
        self.observation_size = 4 + len(self.joints)  # env.observation_space's

    def initial_memory(self) -> ActionMemory:
        return ActionMemory()

    def decide(self, memory: ActionMemory, action, estimate_B, base_pose, q_arm):
        command: Command = self.env.decode(np.asarray(action, float))
        if not command.grasp:
            memory.steps += 1
        return memory, command

    def observe(self, estimate_B, base_pose, q_arm) -> np.ndarray:
        obs = np.r_[obs_from_pose(estimate_B), np.asarray(q_arm)[self.joints]]
        return np.clip(obs, self.env.obs_low, self.env.obs_high)

    def outcome(self, memory: ActionMemory) -> dict:
        return {"failure": "no grasp within the horizon", "grasp_by": "policy"}


class PreGraspSimEnv(DrakeGymEnv):
    """``drake_mm/PreGraspSim-v0`` (see the module docstring).

    Args:
        scenario: The scenario (default: ``load_scenario()``).
        noise_scale: Multiplies the scenario's pose noise (0 = ground truth).
        arm_joints: 6 or 3 pre-actively moved arm joints (as :class:`rl.envs.PreGraspEnv`).
        render_mode: None only (the environment does not render).

    Raises:
        ValueError: a render mode.
    """

    metadata: dict = {"render_modes": []}  # noqa: RUF012 (gymnasium's convention)

    def __init__(
        self,
        scenario: Scenario | None = None,
        noise_scale: float = 1.0,
        arm_joints: int = 6,
        render_mode: str | None = None,
    ):
        if render_mode is not None:
            raise ValueError(
                f"render_mode {render_mode!r}: PreGraspSim-v0 does not render (draw the "
                "simulation with drake-mm simulate, or build_simulation(..., meshcat=...))"
            )
        sc = scenario or load_scenario()
        self.twin = PreGraspEnv(sc, noise_scale, arm_joints)
        self.sim = build_simulation(
            sc, ActionDecoder(self.twin), noise_scale=noise_scale, action_port=True
        )
        self.scenario, self.rw, self.horizon = sc, sc.rewards, sc.control.horizon
        super().__init__(
            simulator=self.sim.simulator,
            time_step=sc.control.dt,
            action_space=self.twin.action_space,
            observation_space=self.twin.observation_space,
            reward=self._reward,
            action_port_id="action",
            observation_port_id="observation",
            reset_handler=self._reset_handler,
        )
        self.render_mode = None
        self.metadata = {"render_modes": []}  # DrakeGymEnv listed modes this env has not
        self._scene_option: Scene | None = None
        self.scene: Scene | None = None
        self._distance = 0.0  # base-object distance (m) before the step
        self._ik_before = 0
        self.last_terms: dict = dict.fromkeys(TERMS, 0.0)

    # -- the state of the simulation ----------------------------------------------------------
    def _poses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        st = self.sim.station
        q = st.plant.GetPositions(self.sim.sub_context(st.plant))
        return q[st.base_q], q[st.arm_q], q[st.object_q]

    def _distance_now(self) -> float:
        base, _, obj = self._poses()
        return float(np.hypot(*(base[:2] - obj[:2])))

    def _ik_true(self, base, obj) -> np.ndarray:
        return self.twin.ik_solutions(base, obj)

    # -- DrakeGymEnv's handlers ---------------------------------------------------------------
    def _reset_handler(self, simulator: Simulator, context: Context, seed) -> None:
        if self._scene_option is not None:
            scene, rng = self._scene_option, self._scene_option.rng()
        else:
            scene = sample_scene(self.scenario.sampler, self.np_random)
            rng = np.random.default_rng(int(self.np_random.integers(0, 2**63 - 1)))
        self.scene = scene
        reset_episode(self.sim, scene, rng=rng)
        self.action_port.FixValue(context, np.zeros(self.action_space.shape))
        # Half a plant step in: the sensor's first sample is taken, the controller (one plant
        # step after it) reads the action that step() fixes.
        simulator.AdvanceTo(0.5 * self.scenario.sim.time_step)
        self._distance, self._ik_before = self._distance_now(), 0

    def _reward(self, system: System, context: Context) -> float:
        """The weighted, scaled sum of this step's terms (kept in :attr:`last_terms`)."""
        rw, sim = self.rw, self.sim
        terms = dict.fromkeys(TERMS, 0.0)
        base, q_arm, obj = self._poses()
        reference = sim.sub_context(sim.reference).get_discrete_state(0).get_value()
        monitor = sim.sub_context(sim.monitor)
        decided = sim.controller.memory(sim.sub_context(sim.controller)).decided_at is not None
        if sim.monitor.collision_time(monitor) is not None:
            cats = {c.category for c in sim.monitor.contacts(monitor)}
            if {"base-table", "arm-table"} & cats:
                terms["collision"] = rw.alpha2
            if {"arm-self", "arm-base", "arm-object"} & cats:
                terms["arm_collision"] = rw.alpha6
        if decided and reference[INTENT] == GRASP:
            if int(reference[MODE]) == DONE:
                n_ik = int(reference[IK_COUNT])
                terms["grasp_ik"] = rw.alpha4 * n_ik
                sols = self._ik_true(base, obj)
                if n_ik and len(sols):
                    gap = self.twin.arm_gap(sols, q_arm)
                    terms["arm_grasp"] = rw.alpha5 / (1.0 + gap)
        else:
            d_after = float(np.hypot(*(base[:2] - obj[:2])))
            terms["approach"] = rw.alpha1 * (self._distance - d_after)
            terms["ik"] = rw.alpha3 * len(self._ik_true(base, obj))
            terms["time"] = -rw.tau_time
        self.last_terms = terms
        return float(rw.scale * sum(terms.values()))

    # -- gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        options = dict(options or {})
        self._scene_option = options.pop("scene", None)
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; known: scene")
        obs, _ = super().reset(seed=seed)
        return np.asarray(obs, np.float32), {"scene": self.scene}

    def step(self, action):
        sim = self.sim
        self._distance = self._distance_now()
        obs, reward, terminated, truncated, _ = super().step(np.asarray(action, float))
        memory = sim.controller.memory(sim.sub_context(sim.controller))
        if memory.decided_at is not None and not terminated:
            # A grasp: brake, then the grasp motion, within this step.
            sim.simulator.AdvanceTo(episode_time_limit(sim))
            obs = self.observation_port.Eval(sim.context)
            reward = self._reward(sim.diagram, sim.context)
            terminated = True
        terms = dict(self.last_terms)
        if not terminated and not truncated and memory.steps >= self.horizon:
            truncated = True
            terms["no_grasp"] = self.rw.no_grasp_penalty
            reward += self.rw.scale * self.rw.no_grasp_penalty
        info = self._info(terms, memory, terminated or truncated)
        return np.asarray(obs, np.float32), float(reward), bool(terminated), truncated, info

    def _info(self, terms: dict, memory, done: bool) -> dict:
        """The step's raw terms; at the end of an episode its outcome (the simulator's row:
        ``success``, ``failure``, ``nav_time``, ``manip_time``; None while it runs)."""
        sim = self.sim
        row = episode_row(sim, self.scene, SIM_ENV_ID) if done and self.scene else {}
        manip = row.get("manip_time")
        return {
            "terms": terms,
            "steps": memory.steps,
            "time": sim.context.get_time(),
            "success": bool(row.get("success", 0)),
            "failure": row.get("failure"),
            "nav_time": row.get("nav_time"),
            "manip_time": None if manip is None or np.isnan(manip) else manip,
        }

    def render(self):
        return None


class BaseLayerSimEnv(gym.Env):
    """Layer 1 (the approaching base motion, pi_base) on ``PreGraspSim-v0``: the stepped
    :class:`rl.layers.BaseLayerEnv`'s spaces and reward in the simulator. The action is
    (v, omega) normalised to [-1, 1]; the arm is held and no grasp is ever decided (the
    episode ends in a collision or at the horizon); the observation is s_obj of the sensor's
    estimate; the reward is eq. (2)'s terms of the step (:attr:`BaseLayerEnv.terms`: approach,
    collision, |IK| of the true object, time), weighted and scaled as there.

    Args:
        env: The simulated environment (default: a new one on the packaged scenario).
    """

    def __init__(self, env: PreGraspSimEnv | None = None):
        from rl.layers import BaseLayerEnv

        super().__init__()
        env = env if env is not None else PreGraspSimEnv()
        self.env = env
        self.terms = BaseLayerEnv.terms
        self._pad = np.r_[np.zeros(len(env.twin.arm_joints)), -1.0]
        lo, hi = env.twin.obs_low[:4], env.twin.obs_high[:4]
        self.observation_space = gym.spaces.Box(lo, hi, dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    metadata: dict = {"render_modes": []}  # noqa: RUF012 (gymnasium's convention)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, info = self.env.reset(seed=seed, options=options)
        return obs[:4].copy(), info

    def step(self, action):
        a = np.asarray(action, dtype=float).ravel()
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"BaseLayerSimEnv action must be 2 finite numbers, got {a.tolist()}")
        obs, _, terminated, truncated, info = self.env.step(np.r_[a, self._pad])
        reward = self.env.rw.scale * float(sum(info["terms"][t] for t in self.terms))
        return obs[:4].copy(), reward, terminated, truncated, info


def register_sim_env() -> None:
    """Registers ``drake_mm/PreGraspSim-v0`` with gymnasium (idempotent; an explicit call)."""
    if SIM_ENV_ID not in gym.registry:
        gym.register(id=SIM_ENV_ID, entry_point="rl.sim_gym:PreGraspSimEnv")


__all__ = [
    "SIM_ENV_ID",
    "ActionDecoder",
    "BaseLayerSimEnv",
    "PreGraspSimEnv",
    "register_sim_env",
]
