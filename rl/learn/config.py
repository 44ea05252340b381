"""What a training run is asked to do: :class:`TrainConfig` and the validation seed.

Beyond the paper (the shipped six-joint ``ours``; each a ``TrainConfig`` field):

* ``arm_joints = 6``: pi_arm commands and observes all six joints (3: the paper's ``ours-3j``).
* ``layer2_wait_penalty``: layer 2 also pays eq. (2)'s time penalty tau_time for every step it
  drives on from a base pose where the IK set was robustly non-empty (the env's ``wait``
  term), so that pi_grasp does not wait once the IK set is there (the README's "Layered
  learning" table gives the trial runs behind each change).
* ``select_best``: each layer keeps the checkpoint with the best validation result on the fixed
  validation scenes (seed :data:`EVAL_SEED`, never an evaluation seed) instead of the last one.
* ``arm_learning_rate = 3e-4`` for layer 3 (layers 1-2 keep the paper's 1e-4).
* ``shaping = False`` trains pi_arm without the BP-Net reward (Fig. 6 of the paper).
* ``steps_per_layer = [60_000, 20_000, 100_000]``: layer 1 at 60k steps (3x the 20k
  budget of the default before; the budget study's "layer 1 x 3", ``results/learning/budget/``)
  and layer 3 at 100k (the grasp motion pi_arm leaves falls from 5.6 s at 10k steps to 2.9 s
  at 100k; ``results/learning/levers/``).
* ``alpha2_scale = 3``: the layers of ``ours`` train with eq. (2)'s (and (5)'s) table-collision
  penalty alpha2 three times the scenario's ``rewards.alpha2`` (the paper's -1e5 stays the
  scenario's number; 1 trains with it as it is). A 1 % collision risk is otherwise worth a
  faster last approach step to pi_base (the levers README's "Lever 5").
* ``layer1_reach``: layer 1's episode ends at the first base pose where the true object's IK
  set is robustly non-empty (+-``execution.sigmas`` noise standard deviations), paying eq. (2)'s
  |IK| term there once instead of at every step (:class:`rl.layers.BaseLayerEnv`); the paper's
  eq. (2) when False. On by default, as are the two below (``train --no-layer1-reach`` etc.
  turn them off: the shipped ``results/policy`` was trained without them).
* ``layer2_wait_robust``: layer 2's wait penalty is charged from the first base pose robust by
  ``execution.sigmas`` (where ``layer1_reach`` ends) instead of from the second step inside the
  IK set (:class:`rl.layers.GraspLayerEnv`).
* ``layer2_grasp_success``: layer 2's grasp term is +alpha4 for a grasp that succeeds and
  -alpha4 for one that fails, instead of eq. (4)'s alpha4 |IK| (which pays for waiting while
  the IK set grows).
* ``layer2_veto_penalty``: under ``execution = "ours"``, layer 2 pays -alpha4 for a grasp
  decision the grasp check vetoes (:class:`rl.layers.GraspLayerEnv`), so that pi_grasp decides
  where the grasp is robust itself rather than trying at every step and leaving it to the
  check (no effect under ``"none"``, where nothing is vetoed). On by default since lever 7
  (below); alone (with the lookahead in training) it made the hybrid slower and less reliable
  (the levers README's "Lever 6"). ``layer2_veto_scale`` (``train --layer2-veto-scale``,
  default 1) scales that penalty: -scale alpha4.
* ``train_without = ["final_servo", "base_lookahead", "arm_guard"]``: under ``execution =
  "ours"`` the layers train without these rules of the scenario (``ours`` adds them at
  execution, on top of the policy): the lookahead replaces pi_base's command and the servo
  pi_arm's wherever they find a better one, so a layer trained under them never learns its
  last approach or its last arm motion and fails without them (the levers README's "Lever 7":
  with the veto penalty, 99.2 % and 0.861 x MNMM without any rule on the lever seed); the arm
  guard scales pi_arm's command wherever the estimate shows it colliding, so under it pi_arm
  would not learn to keep the arm clear. (The guard joined the list when it began to guard an
  arm that stops at once, which it had left alone: for such an arm, training is what it was.)
* ``layer1_shaping = 0``: C > 0 adds potential-based shaping to layer 1's reward, C times
  gamma Phi(s') - Phi(s) with Phi = -tau_time x (the time to the nearest IRM base pose robust
  by ``execution.sigmas``) / dt (:mod:`rl.reach`): pi_base is told where the robust region is
  instead of finding it by trial. Off by default: on lever seed 777 it removed layer 1's few
  collisions at 20k steps but arrived later, and changed nothing at 60k (the levers README's
  "Lever 9").
* ``layer1_hold = 3``: K > 0 lets layer 1's episode go on K steps after the first robust base
  pose (``layer1_reach``'s end; its |IK| still paid there once), a collision in them paying
  eq. (2)'s alpha2: pi_base learns what to do past that pose, where the composite policy
  drives on whenever pi_grasp waits (:class:`rl.layers.BaseLayerEnv`'s ``hold``; 0: layer 1
  ends at the reach; the levers README's "Lever 10"). On by default since the five-seed check
  of it with ``alpha6_scale`` below.
* ``alpha6_scale = 3``: layer 3 trains with eq. (6)'s arm-collision penalty alpha6 this many
  times the scenario's ``rewards.alpha6`` (as ``alpha2_scale`` for the table; the scenario keeps
  the paper's number). With ``layer1_hold`` the base stops short of the table where pi_grasp
  waits, and pi_arm's pre-active motion then touched the object; at 3 (with the hold) the
  policy without rules reached 99.6-100 % on two training seeds x five fresh scene seeds
  (the levers README's "Lever 10b"); the default since the five-seed check of the two
  together (1: the paper's alpha6).
* ``layer1_headroom = 0.15``: h > 0 widens layer 1's action space to [-(1 + h), 1 + h]^2, the
  environment clipping it to [-1, 1] (:class:`rl.layers.BaseLayerEnv`'s ``headroom``): SAC's
  squashed Gaussian keeps its mean short of the bound of its space (its entropy term pulls it
  back), so without headroom pi_base drives at about 0.97 of v_max where it means full speed
  (the levers README's "Lever 11"). The default since its five-seed check (0: the paper's).
* ``layer3_pregrasp``: layer 3's eqs. (6), (7) measure the gap to the IK solutions' pre-grasp
  configurations (5 cm back along the approach axis) instead of to the solutions, for the
  collision-checked grasp motion (``grasp_motion.path: pregrasp``; :class:`rl.layers.ArmLayerEnv`).
* ``execution = "ours"`` (the layered methods' default): the layers (and BP-Net's data) train
  under the execution rules they are deployed with (:func:`rl.execution.training_rules`: the
  scenario's rules except those that fire a grasp on their own, so pi_grasp decides every
  grasp); ``"none"``: as the paper, every action carried out as decided (the shipped
  ``results/policy`` was trained so, and the learning baselines HRL and CL always train so).
"""

import dataclasses as dc
import math

from drake_mm.config import EXECUTIONS, RULES, Range, Scenario, check_rules, first_out_of_range

#: Seed of the fixed validation scenes of the learning curves (never an evaluation seed).
EVAL_SEED = 12345


def _int(low: int, high: float = math.inf) -> Range:
    return Range(low, high, integral=True)


#: Fewest BP-Net pairs a run may ask for: what :meth:`rl.bpnet.BpNet.fit` needs (its
#: ``MIN_SAMPLES``; a test keeps the two equal, this module stays free of torch).
BPNET_MIN_SAMPLES = 10

#: The range of every numeric field and the ``train`` flag that sets it, where one does (the
#: scenario's :class:`~drake_mm.config.Range`, checked by the same loop). The upper bounds keep
#: a run within a machine: BP-Net's pairs are held in memory (64 bytes each), and an epoch over
#: them takes seconds.
RANGES: dict[str, tuple[Range, str]] = {
    "seed": (_int(0, 2**32 - 1), "--seed"),
    "learning_rate": (Range(1e-12, 1.0), ""),
    "arm_learning_rate": (Range(1e-12, 1.0), ""),
    "gamma": (Range(0.0, 1.0), ""),
    "batch_size": (_int(1, 1_000_000), "--batch-size"),
    "learning_starts": (_int(0), "--learning-starts"),
    "train_freq": (_int(1), "--train-freq"),
    "gradient_steps": (_int(1, 1000), "--gradient-steps"),
    "buffer_size": (_int(1), ""),
    "eval_every": (_int(1), "--eval-every"),
    "eval_episodes": (_int(1, 100_000), "--eval-episodes"),
    "checkpoint_every": (_int(1), "--checkpoint-every"),
    "bpnet_samples": (_int(BPNET_MIN_SAMPLES, 10_000_000), "--bpnet-samples"),
    "bpnet_epochs": (_int(1, 10_000), ""),
    "noise_scale": (Range(0.0, 100.0), ""),
    "grasp_bias": (Range(-20.0, 20.0), ""),
    "layer2_learning_starts": (_int(0), ""),
    "workers": (_int(1, 1024), "--workers"),
    "alpha2_scale": (Range(0.0, 1000.0), "--alpha2-scale"),
    "alpha6_scale": (Range(0.0, 1000.0), "--alpha6-scale"),
    "ent_coef_init": (Range(1e-6, 100.0), "--ent-coef-init"),
    "layer1_shaping": (Range(0.0, 100.0), "--layer1-shaping"),
    "layer1_hold": (_int(0, 100), "--layer1-hold"),
    "layer1_headroom": (Range(0.0, 1.0), "--layer1-headroom"),
    "layer2_veto_scale": (Range(0.0, 100.0), "--layer2-veto-scale"),
}

#: Fields added after runs were recorded, with the value those runs trained with: a
#: ``--resume`` of a run whose ``train.json`` lacks one compares against this value.
ADDED_FIELDS: dict[str, object] = {
    "alpha2_scale": 1.0,
    "layer2_veto_penalty": False,
    "ent_coef_init": 1.0,
    "train_without": [],
    "layer1_shaping": 0.0,
    "layer1_hold": 0,
    "alpha6_scale": 1.0,
    "layer2_veto_scale": 1.0,
    "layer1_headroom": 0.0,
}

#: The rules ``train --execution ours`` leaves out by default (:attr:`TrainConfig.train_without`):
#: those that replace a layer's command. The base lookahead takes over pi_base's command, the
#: last-step servo pi_arm's, wherever they find a better one, so a layer trained under them
#: never learns that part of its task and fails without them (the levers README's lever 7);
#: the arm guard scales pi_arm's command wherever the estimate shows a collision.
TRAIN_WITHOUT = ("final_servo", "base_lookahead", "arm_guard")


@dc.dataclass
class TrainConfig:
    """Budget and hyper-parameters of a training run (see the module docstring)."""

    steps_per_layer: list[int] = dc.field(default_factory=lambda: [60_000, 20_000, 100_000])
    seed: int = 0
    method: str = "ours"
    arm_joints: int = 6
    shaping: bool = True
    layer2_wait_penalty: bool = True
    layer1_reach: bool = True
    layer2_wait_robust: bool = True
    layer2_grasp_success: bool = True
    layer2_veto_penalty: bool = True
    layer2_veto_scale: float = 1.0
    layer3_pregrasp: bool = False
    select_best: bool = True
    learning_rate: float = 1e-4
    arm_learning_rate: float = 3e-4
    gamma: float = 0.95
    net_arch: list[int] = dc.field(default_factory=lambda: [128, 128, 128])
    batch_size: int = 256
    learning_starts: int = 1000
    train_freq: int = 1
    gradient_steps: int = 1
    buffer_size: int = 200_000
    eval_every: int = 2000
    eval_episodes: int = 50
    checkpoint_every: int = 5000
    bpnet_samples: int = 200_000
    bpnet_epochs: int = 3
    noise_scale: float = 1.0
    grasp_bias: float = -1.5
    layer2_learning_starts: int = 0
    alpha2_scale: float = 3.0
    alpha6_scale: float = 3.0
    ent_coef_init: float = 1.0
    layer1_shaping: float = 0.0
    layer1_hold: int = 3
    layer1_headroom: float = 0.15
    train_without: list[str] = dc.field(default_factory=lambda: list(TRAIN_WITHOUT))
    execution: str = ""  # "": the method's default (ours for the layered methods, none for hrl, cl)
    # Torch threads and BP-Net's data processes (``train --workers``). The data are the same
    # for any count; the networks are reproducible for a fixed count only (torch's CPU kernels
    # may round differently on other thread counts: layer 3's SAC updates do).
    workers: int = 1

    def __post_init__(self) -> None:
        if not self.execution:
            self.execution = "none" if self.method in ("hrl", "cl") else "ours"

    def validate(self) -> "TrainConfig":
        """Checks every value before any work (``train`` calls it first); returns self.

        Raises:
            ValueError: a value out of its range (:data:`RANGES`) or of another type; the
                message names the field, its ``train`` flag and the range.
        """
        bad = first_out_of_range(self, {name: r for name, (r, _) in RANGES.items()})
        if bad is not None:
            name, value = bad
            allowed, flag = RANGES[name]
            kind = "an integer" if allowed.integral else "a number"
            low, high = allowed.low, allowed.high
            span = f"from {low} to {high}" if math.isfinite(high) else f"of at least {low}"
            field = f"{name} ({flag})" if flag else name
            raise ValueError(f"train: {field} must be {kind} {span}, got {value!r}")
        steps = self.steps_per_layer
        if not (
            isinstance(steps, list | tuple)
            and len(steps) == 3
            and all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in steps)
        ):
            raise ValueError(
                "train: steps_per_layer (--steps-per-layer) must be three positive integers, "
                f"got {steps!r}"
            )
        if self.layer1_hold and not self.layer1_reach:
            raise ValueError(
                "train: layer1_hold (--layer1-hold) counts steps after layer 1's reach; "
                "it needs layer1_reach (drop --no-layer1-reach, or --layer1-hold)"
            )
        without = self.train_without
        if not isinstance(without, list | tuple) or any(r not in RULES for r in without):
            raise ValueError(
                f"train: train_without (--train-without) must name rules of {', '.join(RULES)}, "
                f"got {without!r}"
            )
        if self.execution not in EXECUTIONS:
            raise ValueError(
                f"train: execution (--execution) must be one of {', '.join(EXECUTIONS)}, got "
                f"{self.execution!r}"
            )
        if self.execution != "none" and self.method in ("hrl", "cl"):
            raise ValueError(
                f"train: --execution {self.execution} is for the layered methods; "
                f"{self.method} trains as the paper's baseline (--execution none)"
            )
        if self.arm_joints not in (3, 6):
            raise ValueError(
                f"train: arm_joints (--arm-joints) must be 3 or 6, got {self.arm_joints!r}"
            )
        arch = self.net_arch
        if not (
            isinstance(arch, list | tuple)
            and arch
            and all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in arch)
        ):
            raise ValueError(f"train: net_arch must be positive layer widths, got {arch!r}")
        return self

    def training_scenario(self, scenario: Scenario) -> Scenario:
        """The scenario the layers of ``ours`` train in: ``scenario`` with ``rewards.alpha2``
        times :attr:`alpha2_scale`, ``rewards.alpha6`` times :attr:`alpha6_scale` and, under
        ``execution = "ours"``, without the rules of :attr:`train_without` (a copy;
        ``scenario`` itself is what ``train.json`` records and what the policy is evaluated
        in, where ``ours`` adds the left-out rules on top, :func:`rl.execution.policy_rules`).

        Raises:
            ValueError: a rule left out that another rule of the scenario needs.
        """
        if self.alpha2_scale != 1.0 or self.alpha6_scale != 1.0:
            rw = scenario.rewards
            rewards = dc.replace(
                rw, alpha2=rw.alpha2 * self.alpha2_scale, alpha6=rw.alpha6 * self.alpha6_scale
            )
            scenario = dc.replace(scenario, rewards=rewards)
        kept = [r for r in scenario.execution.rules if r not in self.train_without]
        if self.execution == "ours" and len(kept) != len(scenario.execution.rules):
            try:
                check_rules(kept)
            except ValueError as e:
                raise ValueError(
                    f"train: --train-without {','.join(self.train_without)}: {e}"
                ) from None
            scenario = dc.replace(scenario, execution=dc.replace(scenario.execution, rules=kept))
        return scenario

    def layer_env_kwargs(self, scenario: Scenario) -> dict:
        """The keyword arguments of :func:`rl.registration.make_layer_env` for this run's
        layers, besides the layer and its frozen lower layers (``scenario``: the one they
        train in, :meth:`training_scenario`)."""
        sigmas = scenario.execution.sigmas
        return {
            "scenario": scenario,
            "noise_scale": self.noise_scale,
            "arm_joints": self.arm_joints,
            "execution": self.execution,
            "wait_penalty": self.layer2_wait_penalty,
            "shaping": self.shaping,
            "reach_sigmas": sigmas if self.layer1_reach else None,
            "wait_sigmas": sigmas if self.layer2_wait_robust else None,
            "grasp_success": self.layer2_grasp_success,
            "veto_penalty": self.layer2_veto_scale if self.layer2_veto_penalty else 0.0,
            "arm_pregrasp": self.layer3_pregrasp,
            "reach_shaping": self.layer1_shaping,
            "reach_hold": self.layer1_hold,
            "base_headroom": self.layer1_headroom,
            "gamma": self.gamma,
        }

    def sac_kwargs(self, *, learning_rate: float, learning_starts: int, seed: int, out) -> dict:
        """Keyword arguments of an SB3 SAC (or HybridSAC) of this run, besides the
        environment and ``policy_kwargs``: one place for every trained policy."""
        return {
            "policy": "MlpPolicy",
            "learning_rate": learning_rate,
            "gamma": self.gamma,
            "batch_size": self.batch_size,
            "learning_starts": learning_starts,
            # SB3's automatic entropy coefficient, starting from ent_coef_init
            "ent_coef": f"auto_{self.ent_coef_init!r}",
            "train_freq": self.train_freq,
            "gradient_steps": self.gradient_steps,
            "buffer_size": self.buffer_size,
            "tensorboard_log": str(out / "tb"),
            "seed": seed,
            "device": "cpu",
            "verbose": 0,
        }


__all__ = ["ADDED_FIELDS", "BPNET_MIN_SAMPLES", "EVAL_SEED", "RANGES", "TrainConfig"]
