"""The real-robot path: the layered policy as three ONNX graphs plus a JSON spec of the glue
between them, so a robot runs it with onnxruntime alone (no Python training stack, no SB3).

Each graph maps one layer's observation (float32, shape (N, d)) to its deterministic action
(float32, (N, k)): SB3's actor ``tanh(mu(latent_pi(obs)))``, rescaled to the action box.
``composite.json`` spells out how the three are chained, how the full action is decoded into
base, arm and grasp commands, and the grasp check of the registered method ``ours``.
"""

import json
import os
from pathlib import Path

import numpy as np

from drake_mm.extras import require
from rl.errors import CheckpointError

SPEC_FORMAT = "drake-mm-onnx-policy/1"


def _actor_module(policy):
    """A plain torch module: observation -> deterministic action of an SB3 SACPolicy."""
    import torch

    actor = policy.actor
    low = torch.as_tensor(policy.action_space.low, dtype=torch.float32)
    high = torch.as_tensor(policy.action_space.high, dtype=torch.float32)

    class Actor(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.latent_pi = actor.latent_pi
            self.mu = actor.mu
            self.register_buffer("low", low)
            self.register_buffer("span", high - low)

        def forward(self, obs):
            a = torch.tanh(self.mu(self.latent_pi(obs)))
            return self.get_buffer("low") + 0.5 * (a + 1.0) * self.get_buffer("span")

    return Actor().eval()


def export_layer(policy, path: Path) -> Path:
    """Writes one layer's actor as an ONNX graph (input ``obs``, output ``action``)."""
    import torch

    module = _actor_module(policy)
    d = int(np.prod(policy.observation_space.shape))
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with torch.no_grad():
        torch.onnx.export(
            module,
            (torch.zeros(1, d),),
            str(tmp),
            input_names=["obs"],
            output_names=["action"],
            dynamic_axes={"obs": {0: "batch"}, "action": {0: "batch"}},
            opset_version=17,
            dynamo=False,
        )
    tmp.replace(path)
    return path


def composite_spec(folder: Path, scenario, n_arm: int) -> dict:
    """The glue of the three graphs, for a robot-side implementation."""
    from rl.envs import arm_joint_indices

    sc = scenario
    ex = sc.execution
    return {
        "format": SPEC_FORMAT,
        "source": str(folder),
        "arm_joints": list(arm_joint_indices(n_arm)),
        "observation": (
            f"obs = [x, y, cos psi, sin psi, q_1..q_{n_arm}]: the noisy object pose in the base "
            "frame, then the pre-actively moved arm joint angles (rad)"
        ),
        "layers": {
            "layer1.onnx": {"input": "obs[0:4]", "output": "a_base (2)"},
            "layer2.onnx": {"input": "concat(obs[0:4], a_base)", "output": "a_grasp (1)"},
            "layer3.onnx": {
                "input": "concat(obs, a_base, a_grasp)",
                "output": f"a_arm ({n_arm})",
            },
        },
        "clip": "clip every layer's action to [-1, 1] before it is fed on or decoded",
        "action": "concat(a_base, a_arm, a_grasp)",
        "decode": {
            "v": f"(a_base[0] + 1) / 2 * {sc.base.v_max} m/s",
            "omega": f"a_base[1] * {sc.base.omega_max} rad/s",
            "qdot": {
                "joints": list(arm_joint_indices(n_arm)),
                "rad_per_s": [float(sc.arm.velocity_limits()[j]) for j in arm_joint_indices(n_arm)],
                "rule": "qdot[j] = a_arm[i] * rad_per_s[i]; other joints 0",
            },
            "grasp": f"(a_grasp + 1) / 2 > {sc.rewards.tau_grasp}",
        },
        "control_period_s": sc.control.dt,
        "execution_rules": list(ex.rules),
        "grasp_check": (
            "method 'ours' grasps at the first base pose where the IK set is non-empty for "
            "the object estimate and for the estimate moved by "
            f"+-{ex.sigmas} noise standard deviations along x, y and yaw (sigma_xy = "
            f"{sc.noise.position_per_m} * d, sigma_yaw = {sc.noise.yaw_per_m} * d), whatever "
            "the grasp decision says (the check runs before each step; a base that moved less "
            f"than {ex.stall_distance} m in its last step counts the same); a grasp decision "
            "where the check fails is vetoed: that step drives with v, omega and holds the "
            "arm (qdot = 0)"
        ),
        "final_servo": (
            "method 'ours', on a step after which that check is predicted to pass at the base "
            "pose (v, omega) reaches in one control period, replaces qdot by "
            "f * clip((q* - q) / control_period_s, -rad_per_s, rad_per_s), q* the IK solution "
            "for the estimate at that pose with the shortest grasp time (nearest 2 pi-"
            f"equivalent), f the largest of {list(ex.servo_fractions)} whose straight joint path "
            "is collision free along the base path with the object at the estimate and at "
            "its shifts; the arm's other commands are kept where none is; once it has moved "
            "the arm, a later step that neither grasps nor servos moves the arm straight back "
            "toward where the policy left it (v, omega scaled by the largest free fraction of "
            "1, those fractions and 0; else qdot = 0 and v, omega as a vetoed step's) and the "
            "policy's qdot is carried out again once it is back"
        ),
        "base_lookahead": (
            "method 'ours', on a step whose (v, omega) does not reach a base pose where that "
            "check passes, takes the command of the grid a_v, a_omega in "
            f"linspace(-1, 1, {ex.lookahead_grid[0]}) x linspace(-1, 1, {ex.lookahead_grid[1]}) "
            "or pi_base's own whose end pose passes it and whose base path (arm held) is "
            "collision free for the estimate and its shifts, the one that leaves the least "
            "grasp time after a full one-step servo toward its end pose (pi_base's on ties), "
            "if any; only where the estimate is within reach + v_max * control_period_s"
        ),
        "arm_guard": (
            "under control.arm_dynamics accel_limited only (joint velocities ramping within "
            f"{[float(a) for a in sc.arm.acceleration_limits()]} rad/s^2 and carried over "
            "between steps): qdot is scaled by the largest of "
            f"{sorted({1.0, *ex.servo_fractions}, reverse=True)} for which the step's path and "
            "then braking every joint to rest at its acceleration limit from the state the "
            "step reaches (under control.base_dynamics accel_limited with the base coming to "
            "rest from its twist at base.accel_max, alpha_max meanwhile) are collision free "
            "with the object at the estimate and at its shifts; 0 where none is"
        ),
    }


def export_onnx(folder: str | Path, out: str | Path, scenario) -> list[Path]:
    """Writes ``out/layer{1,2,3}.onnx`` and ``out/composite.json`` for the policy folder.

    Raises:
        CheckpointError: the folder's layers are missing or damaged.
        MissingExtraError: ``onnx`` (the extra ``drake-mm[onnx]``) is not installed.
    """
    from rl.policy_io import load_layer_policy

    require("onnx", "onnx", "export-policy --onnx")  # torch's exporter writes through it

    folder, out = Path(folder), Path(out)
    if out.exists() and not out.is_dir():
        raise CheckpointError(f"--onnx {out} exists and is not a directory")
    policies = [load_layer_policy(folder / f"layer{k}") for k in (1, 2, 3)]
    out.mkdir(parents=True, exist_ok=True)
    written = [export_layer(p, out / f"layer{k}.onnx") for k, p in enumerate(policies, 1)]
    n_arm = int(policies[2].action_space.shape[0])
    spec = composite_spec(folder, scenario, n_arm)
    js = out / "composite.json"
    tmp = js.with_name(f".{js.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(spec, indent=2) + "\n")
    tmp.replace(js)
    return [*written, js]


class OnnxLayeredPolicy:
    """The composite policy run by onnxruntime from an exported folder (the glue of
    ``composite.json``); ``act`` equals :meth:`rl.policy.LayeredPolicy.act`.

    Raises:
        MissingExtraError: ``onnxruntime`` (the extra ``drake-mm[onnx]``) is not installed.
    """

    def __init__(self, folder: str | Path):
        ort = require("onnxruntime", "onnx", "OnnxLayeredPolicy")

        folder = Path(folder)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        self.sessions = []
        for k in (1, 2, 3):
            f = folder / f"layer{k}.onnx"
            if not f.exists():
                raise CheckpointError(f"ONNX layer missing: {f}")
            self.sessions.append(ort.InferenceSession(str(f), opts))

    def _run(self, k: int, x: np.ndarray) -> np.ndarray:
        return self.sessions[k].run(None, {"obs": np.asarray(x, np.float32)})[0]

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Full actions (N, 3 + n) for full observations (N, 4 + n)."""
        obs = np.asarray(obs, np.float32)
        s_obj = obs[:, :4]
        a_base = np.clip(self._run(0, s_obj), -1, 1)
        a_grasp = np.clip(self._run(1, np.concatenate([s_obj, a_base], 1)), -1, 1)
        a_arm = np.clip(self._run(2, np.concatenate([obs, a_base, a_grasp], 1)), -1, 1)
        return np.concatenate([a_base, a_arm, a_grasp], 1)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.act_batch(np.asarray(obs)[None])[0].astype(float)
