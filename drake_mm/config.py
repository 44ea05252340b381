"""The typed scenario: every number drake-mm uses, with a default on every field.

Load with :func:`load_scenario`, which reads YAML through Drake's ``yaml_load_typed`` (unknown
keys are an error). Override order, as in Drake's ``hardware_sim``: file -> named child -> inline
YAML text. All values are SI (m, s, rad) unless the field name says otherwise.
"""

import dataclasses as dc
import math
import numbers
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load_typed


class ScenarioError(ValueError):
    """A scenario file, name or text that cannot be loaded (names the offending key or value)."""


@dc.dataclass
class GraspConfig:
    """One grasp pose of the TCP frame G, given in the object frame O.

    Attributes:
        name: Unique name, used in outputs.
        p_OG: TCP position in O (m); O is the centre of the object's bottom face, z up.
        approach: Unit direction (in O) along which the gripper approaches; becomes z_G.
        closing: Unit direction (in O) along which the fingers close; becomes y_G.
    """

    name: str = "grasp"
    p_OG: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.075])
    approach: list[float] = dc.field(default_factory=lambda: [-1.0, 0.0, 0.0])
    closing: list[float] = dc.field(default_factory=lambda: [0.0, 1.0, 0.0])


def _default_grasps() -> list[GraspConfig]:
    # Two side grasps at half object height approaching along -x_O and +x_O, and a top grasp
    # 3 cm into the object's top face (the paper's three pre-defined grasps).
    return [
        GraspConfig("side_minus_x", [0.0, 0.0, 0.075], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
        GraspConfig("side_plus_x", [0.0, 0.0, 0.075], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]),
        GraspConfig("top", [0.0, 0.0, 0.12], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]),
    ]


@dc.dataclass
class BaseConfig:
    """Differential-drive command limits (paper, Section VI-A).

    ``accel_max`` (m/s^2) and ``alpha_max`` (rad/s^2) bound how fast the simulated base
    (:mod:`drake_mm.sim`) reaches a commanded (v, omega); the paper states none, the defaults
    are those of a MiR-class base carrying an arm (0.5 m/s^2, 1 rad/s^2). The stepped scene
    changes velocities instantly and ignores both.
    """

    v_max: float = 0.1
    omega_max: float = 0.25
    accel_max: float = 0.5
    alpha_max: float = 1.0


@dc.dataclass
class ArmConfig:
    """UR5e manipulation limits (paper) and the tucked transport configuration (rad, DH).

    ``velocity_max`` (rad/s) and ``acceleration_max`` (rad/s^2) are one number for every joint
    or six numbers, shoulder pan first (the named scenario ``authors-limits`` doubles both for
    the three wrist joints). Read them as vectors with :meth:`velocity_limits` and
    :meth:`acceleration_limits`.

    The default tuck folds the arm back over the base: every link and the TCP stay inside the
    footprint, 4.9 cm from the nearest collision (found by a grid search over the model).
    """

    # A list first: Drake's YAML loader tries the alternatives of a union in order.
    velocity_max: list[float] | float | int = 0.5
    acceleration_max: list[float] | float | int = 0.25
    tucked: list[float] = dc.field(
        default_factory=lambda: [math.pi, -2.2, -2.6, 0.0, -math.pi / 2, 0.0]
    )

    def velocity_limits(self) -> "np.ndarray":
        """Joint speed limits (rad/s), shape (6,)."""
        return _per_joint(self.velocity_max)

    def acceleration_limits(self) -> "np.ndarray":
        """Joint acceleration limits (rad/s^2), shape (6,)."""
        return _per_joint(self.acceleration_max)


def _per_joint(value) -> "np.ndarray":
    v = np.asarray(value, dtype=float)
    return np.full(6, float(v)) if v.ndim == 0 else v.copy()


@dc.dataclass
class ControlConfig:
    """The stepped scene: control step, horizon and collision sampling inside one step.

    Attributes:
        dt: Control step (s).
        horizon: Steps per episode.
        collision_substeps: SceneGraph queries per step.
        arm_dynamics: ``instant`` (every committed table so far: each step's joint velocities
            apply at once and the arm stops the instant a step ends) or ``accel_limited`` (as
            in the simulator: the joint velocities ramp toward each command within
            ``arm.acceleration_max`` and carry over from step to step, and a grasp decision
            first brakes the arm to rest, its braking path collision-checked and its braking
            time counted in the manipulation time; :class:`drake_mm.stepped.SteppedScene`).
        base_dynamics: ``instant`` (every committed table so far: each step's (v, omega)
            applies at once and the base stops the instant it decides to grasp) or
            ``accel_limited`` (as in the simulator: (v, omega) ramp toward each command within
            ``base.accel_max`` / ``base.alpha_max`` and carry over from step to step, and a
            grasp decision brings the base to rest from its last twist, as the simulator's
            reference does, while the arm brakes; the grasp follows where the base stopped).
    """

    dt: float = 1.5
    horizon: int = 25
    collision_substeps: int = 3
    arm_dynamics: str = "instant"
    base_dynamics: str = "instant"


@dc.dataclass
class GraspMotionConfig:
    """The grasp motion after the grasp decision, for every method (:mod:`drake_mm.grasp_motion`).

    Attributes:
        path: ``straight`` (the synchronised straight joint motion to the fastest IK solution,
            not checked for collisions: every committed table so far) or ``pregrasp`` (through
            the pre-grasp configuration, then along the approach axis; collision-checked, the
            grasp fails when no motion is free).
        pregrasp_offset: How far back along the approach axis the pre-grasp TCP stands (m).
        resolution: Spacing of the collision checks along the motion (rad of the largest
            joint travel; 0.005 rad moves the TCP about 4 mm at full reach).
    """

    path: str = "straight"
    pregrasp_offset: float = 0.10
    resolution: float = 0.005


@dc.dataclass
class SimConfig:
    """The closed-loop simulation in Drake's Simulator (:mod:`drake_mm.sim`).

    Attributes:
        time_step: Time step of the discrete MultibodyPlant (s).
        tracking_bandwidth: Natural frequency (rad/s) of the critically damped
            inverse-dynamics tracking of the base and arm reference (kp = w^2, kd = 2 w).
        contact_period: Period of the contact check of the episode (s); 0 checks at every
            plant step.
    """

    time_step: float = 0.01
    tracking_bandwidth: float = 20.0
    contact_period: float = 0.0


@dc.dataclass
class NoiseConfig:
    """Distance-proportional Gaussian pose noise; zero factors give ground truth.

    sigma_xy = position_per_m * d (per planar axis, m) and sigma_yaw = yaw_per_m * d (rad), with
    d the object-to-robot distance in metres.
    """

    position_per_m: float = 0.01
    yaw_per_m: float = 0.01


@dc.dataclass
class SamplerConfig:
    """Start-pose and object-yaw distribution of the scene sampler."""

    start_distance: list[float] = dc.field(default_factory=lambda: [2.5, 3.0])
    heading_error_deg: float = 20.0
    random_heading: bool = False
    object_yaw: list[float] = dc.field(default_factory=lambda: [-math.pi, math.pi])


@dc.dataclass
class IkConfig:
    """Tolerances of the Drake ``InverseKinematics`` program that re-derives the IK set."""

    position_tolerance: float = 1e-5
    orientation_tolerance: float = 1e-4
    minimum_distance: float = 0.0
    influence_distance: float = 0.05
    duplicate_tolerance: float = 1e-2


@dc.dataclass
class IrmConfig:
    """Grid of the inverse reachability map, in the object frame (base poses around the table).

    Attributes:
        position_step: Grid spacing of the base position (m).
        yaw_step_deg: Grid spacing of the base yaw (deg).
        radius_min, radius_max: Annulus of base positions around the object (m).
        cache_dir: Where built maps are cached; empty means $DRAKE_MM_CACHE or
            ~/.cache/drake-mm.
        workers: Processes used to build a map.
    """

    position_step: float = 0.02
    yaw_step_deg: float = 5.0
    radius_min: float = 0.72
    radius_max: float = 1.5
    cache_dir: str = ""
    workers: int = 2


@dc.dataclass
class NavigationConfig:
    """Navigation of the base around the table.

    Attributes:
        table_margin: Clearance kept between the footprint and the table (m).
        nlp_intervals: Shooting intervals of the casadi minimum-time NLP.
        final_approach: Minimum length of the straight final approach along the goal
            heading in planned paths (m).
        barrier_rate: Gain gamma of the discrete control-barrier condition
            h(x+) >= (1 - gamma) h(x) of the safety filter; 1 only forbids entering the
            (grown) table, smaller values also slow the approach to it.
    """

    table_margin: float = 0.02
    nlp_intervals: int = 40
    final_approach: float = 0.3
    barrier_rate: float = 1.0


@dc.dataclass
class PlannerConfig:
    """The four planning baselines and their re-planning executor (paper Section V-B).

    Attributes:
        pbp_radius: Distance of PBP's predefined base poses from the table centre (m).
        pbp_count: Number of predefined base poses on PBP's ring.
        mni_ik_weight: MNI's reward per IK solution, in seconds of navigation time.
        mnmm_manipulability_weight: MNMM's reward per unit of manipulability (s).
        mnmm_pregrasp_offset: Pre-grasp TCP pose = grasp pose moved back along the approach (m).
        mnmm_seeds: IRM cells used as seeds of the MNMM program.
        mnmm_min_distance: Clearance the pre-grasp configuration keeps from everything (m).
        mnmm_solver: How MNMM solves its program: ``fast`` (vectorised scoring of the IRM
            cells and a polish, ~30 ms a plan) or ``snopt`` (the reference SNOPT programs,
            ~10x slower; same success, total time within ~2 %, see ``make bench``).
        max_replans: Re-plans allowed after arrival checks fail (paper: 3).
        replan: Whether the executor re-checks and re-plans on arrival at all.
        max_steps: Step budget of one executed episode.
    """

    pbp_radius: float = 0.9
    pbp_count: int = 16
    mni_ik_weight: float = 2.0
    mnmm_manipulability_weight: float = 100.0
    mnmm_pregrasp_offset: float = 0.10
    mnmm_seeds: int = 3
    mnmm_min_distance: float = 0.03
    mnmm_solver: str = "fast"
    max_replans: int = 3
    replan: bool = True
    max_steps: int = 80


@dc.dataclass
class RewardConfig:
    """Reward weights of the paper's eqs. (2), (4), (6), (7) (Section V-A) and the authors'
    no-grasp penalty. ``scale`` multiplies every term for the learner (ratios unchanged)."""

    alpha1: float = 5e3
    alpha2: float = -1e5
    alpha3: float = 1e5
    alpha4: float = 1e5
    alpha5: float = 5e5
    alpha6: float = -5e4
    alpha7: float = 5e4
    tau_time: float = 1e4
    tau_grasp: float = 0.8
    no_grasp_penalty: float = -5e4
    scale: float = 1e-4


#: The execution rules, in the order they act in one step (see :mod:`drake_mm.execution`).
RULES = (
    "grasp_check",
    "veto_guard",
    "stall_grasp",
    "eager_grasp",
    "final_servo",
    "base_lookahead",
    "arm_guard",
)
#: The rules a rule builds on.
RULE_NEEDS = {
    "veto_guard": "grasp_check",
    "stall_grasp": "grasp_check",
    "eager_grasp": "grasp_check",
    "base_lookahead": "final_servo",
}
#: The rules that apply to a planner's executor: check before committing the grasp, servo the
#: arm during the last approach step, guard the arm's braking (a planner chooses its own base
#: motion and grasp instant).
PLANNER_RULES = ("grasp_check", "final_servo", "arm_guard")
#: The executions a layered policy trains under (``drake-mm train --execution``): ``ours``
#: (rules, see :func:`rl.execution.training_rules`) or ``none`` (the paper's).
EXECUTIONS = ("ours", "none")


def check_rules(names) -> tuple[str, ...]:
    """The rule names ``names`` in :data:`RULES` order.

    Raises:
        ValueError: an unknown or repeated name, or a rule without the rule it builds on.
    """
    names = [str(n).strip() for n in names]
    unknown = [n for n in names if n not in RULES]
    if unknown:
        raise ValueError(f"unknown rule {unknown[0]!r}; the rules are {', '.join(RULES)}")
    if len(set(names)) != len(names):
        raise ValueError(f"a rule is named twice in {names}")
    for n in names:
        if n in RULE_NEEDS and RULE_NEEDS[n] not in names:
            raise ValueError(f"{n} needs {RULE_NEEDS[n]}")
    return tuple(r for r in RULES if r in names)


@dc.dataclass
class ExecutionConfig:
    """The execution rules (:mod:`drake_mm.execution`): what a method may do with its commands
    between deciding and acting. Written once, offered to every method where it applies.

    Attributes:
        rules: The rules of the hybrid methods (``ours``, the planners' ``-servo`` variants,
            which take those of :data:`PLANNER_RULES`) and of ``drake-mm train --execution
            ours``; names of :data:`RULES`, each with the rules it needs (:data:`RULE_NEEDS`).
        sigmas: Margin of the grasp check, in noise standard deviations of the estimate.
        stall_distance: A base that moved less than this in one control step has stopped (m).
        servo_fractions: Fractions of the full one-step arm servo toward the fastest IK
            solution: the servo's candidate steps straight toward the grasp.
        servo_standoffs: Distances (m) back along a grasp's approach axis of the servo's
            other candidate targets: for every IK solution, the configuration with the TCP
            that far back, orientation kept (empty: the straight candidates alone). Of all
            candidates the servo takes the free one that leaves the least grasp time.
        servo_sigmas: Margin of the servo's path check, in noise standard deviations of the
            estimate: the path keeps a clearance from the object at the estimate that every
            object pose within this many sigma in position and in yaw misses (the servo moves
            the arm to the grasp, next to the object: a planar error past ``sigmas`` in any
            direction is what made its contacts).
        lookahead_grid: Normalised (a_v, a_omega) grid sizes the base lookahead tries.
    """

    rules: list[str] = dc.field(default_factory=lambda: list(RULES))  # every rule
    sigmas: float = 2.0
    stall_distance: float = 0.01
    servo_fractions: list[float] = dc.field(default_factory=lambda: [1.0, 0.75, 0.5, 0.25])
    servo_standoffs: list[float] = dc.field(
        default_factory=lambda: [0.04, 0.06, 0.08, 0.10, 0.12, 0.14]
    )
    servo_sigmas: float = 3.0
    lookahead_grid: list[int] = dc.field(default_factory=lambda: [3, 5])


@dc.dataclass
class Scenario:
    """Everything that defines a drake-mm world. See ``drake_mm/scenarios/default.yaml``."""

    directives: str = "package://drake_mm_models/scene.dmd.yaml"
    grasps: list[GraspConfig] = dc.field(default_factory=_default_grasps)
    base: BaseConfig = dc.field(default_factory=BaseConfig)
    arm: ArmConfig = dc.field(default_factory=ArmConfig)
    control: ControlConfig = dc.field(default_factory=ControlConfig)
    noise: NoiseConfig = dc.field(default_factory=NoiseConfig)
    sampler: SamplerConfig = dc.field(default_factory=SamplerConfig)
    ik: IkConfig = dc.field(default_factory=IkConfig)
    irm: IrmConfig = dc.field(default_factory=IrmConfig)
    navigation: NavigationConfig = dc.field(default_factory=NavigationConfig)
    planners: PlannerConfig = dc.field(default_factory=PlannerConfig)
    rewards: RewardConfig = dc.field(default_factory=RewardConfig)
    execution: ExecutionConfig = dc.field(default_factory=ExecutionConfig)
    sim: SimConfig = dc.field(default_factory=SimConfig)
    grasp_motion: GraspMotionConfig = dc.field(default_factory=GraspMotionConfig)


#: Values of ``grasp_motion.path``.
GRASP_PATHS = ("straight", "pregrasp")
#: How the stepped scene moves the arm and the base between commands
#: (``control.arm_dynamics``, ``control.base_dynamics``).
ARM_DYNAMICS = ("instant", "accel_limited")
BASE_DYNAMICS = ARM_DYNAMICS
#: Values of ``planners.mnmm_solver``.
MNMM_SOLVERS = ("fast", "snopt")


def _non_finite(obj, path: str = "") -> tuple[str, object] | None:
    """The first number (or number in a list) anywhere in the scenario that is NaN or
    infinite, as (dotted key, value)."""
    if dc.is_dataclass(obj):
        for f in dc.fields(obj):
            hit = _non_finite(getattr(obj, f.name), f"{path}.{f.name}" if path else f.name)
            if hit:
                return hit
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            label = f"{path}[{getattr(v, 'name', i)}]" if dc.is_dataclass(v) else path
            hit = _non_finite(v, label)
            if hit:
                return hit
    elif isinstance(obj, float) and not math.isfinite(obj):
        return path, obj
    return None


IRM_MAX_CELLS = 50_000_000  # grid cells of one map (the default grid has about 1 million)


@dc.dataclass(frozen=True)
class Range:
    """An interval of allowed values, closed unless ``open_low`` / ``open_high`` say
    otherwise; ``str`` writes it as ``[lo, hi]``, ``(lo, hi]``, ... A value is in it when it
    is a finite real number (an integer where ``integral``) within the bounds; a bool or a
    string never is."""

    low: float
    high: float
    open_low: bool = False
    open_high: bool = False
    integral: bool = False

    def __contains__(self, value: object) -> bool:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return False
        v = float(value)
        if not math.isfinite(v) or (self.integral and not isinstance(value, numbers.Integral)):
            return False
        above = v > self.low if self.open_low else v >= self.low
        below = v < self.high if self.open_high else v <= self.high
        return above and below

    def __str__(self) -> str:
        return (
            f"{'(' if self.open_low else '['}{self.low:g}, {self.high:g}"
            f"{')' if self.open_high else ']'}"
        )


def first_out_of_range(obj: object, ranges: Mapping[str, Range]) -> tuple[str, object] | None:
    """The first key of ``ranges`` whose value in ``obj`` is outside its range, and that value
    (None if every one is inside): the one range check of the scenario (:data:`RANGES`) and of
    a training run's configuration (``rl.learn.config.RANGES``).

    Args:
        obj: A dataclass (e.g. :class:`Scenario`).
        ranges: Attribute paths of ``obj`` (``"control.horizon"``, ``"seed"``) -> their range;
            every number of a list value must be in it.
    """
    for key, allowed in ranges.items():
        value = obj
        for name in key.split("."):
            value = getattr(value, name)
        values = value if isinstance(value, list) else [value]
        if not all(v in allowed for v in values):
            return key, value
    return None


def _positive(high: float) -> Range:
    return Range(0.0, high, open_low=True)


_TWO_PI = 2 * math.pi

#: The allowed range of every numeric scenario key (each number of a list key). Upper bounds
#: on the keys that set loop counts, sample counts or allocations (steps, substeps, seeds,
#: poses, intervals, distances, noise) keep one ``evaluate`` episode of every method within
#: seconds; the others are generous physical limits (a bound a user cannot reach is no bound).
#: Lower bounds on speeds and the step keep motions from lasting days.
RANGES: dict[str, Range] = {
    "base.v_max": Range(0.01, 10.0),
    "base.omega_max": Range(0.01, 10.0),
    "base.accel_max": Range(0.01, 100.0),
    "base.alpha_max": Range(0.01, 100.0),
    "arm.velocity_max": Range(0.01, 10.0),
    "arm.acceleration_max": Range(0.01, 100.0),
    "arm.tucked": Range(-_TWO_PI, _TWO_PI),
    "control.dt": Range(0.1, 10.0),
    "control.horizon": Range(1, 200),
    "control.collision_substeps": Range(1, 50),
    "noise.position_per_m": Range(0.0, 0.1),
    "noise.yaw_per_m": Range(0.0, 0.1),
    "sampler.start_distance": _positive(20.0),
    "sampler.heading_error_deg": Range(0.0, 180.0),
    "sampler.object_yaw": Range(-_TWO_PI, _TWO_PI),
    "ik.position_tolerance": _positive(0.1),
    "ik.orientation_tolerance": _positive(1.0),
    "ik.minimum_distance": Range(0.0, 0.5),
    "ik.influence_distance": Range(0.0, 1.0),
    "ik.duplicate_tolerance": _positive(math.pi),
    "irm.position_step": _positive(1.0),
    "irm.yaw_step_deg": _positive(360.0),
    # The TCP reaches ~1.3 m from the base centre: beyond 3 m a map cell is always empty.
    "irm.radius_min": _positive(3.0),
    "irm.radius_max": _positive(3.0),
    "irm.workers": Range(1, 16),  # processes of ~0.5 GB each
    "navigation.table_margin": Range(0.0, 1.0),
    "navigation.nlp_intervals": Range(2, 200),
    "navigation.final_approach": Range(0.0, 2.0),
    "navigation.barrier_rate": _positive(1.0),
    "planners.pbp_radius": _positive(10.0),
    "planners.pbp_count": Range(1, 360),
    "planners.mni_ik_weight": Range(0.0, 1e4),
    "planners.mnmm_manipulability_weight": Range(0.0, 1e6),
    "planners.mnmm_pregrasp_offset": Range(0.0, 1.0),
    "planners.mnmm_seeds": Range(1, 20),
    "planners.mnmm_min_distance": Range(0.0, 0.5),
    "planners.max_replans": Range(0, 20),
    "planners.max_steps": Range(1, 400),
    **{f"rewards.alpha{k}": Range(-1e9, 1e9) for k in range(1, 8)},
    "rewards.tau_time": Range(0.0, 1e9),
    # A threshold on a score in [0, 1]: 1 would never grasp.
    "rewards.tau_grasp": Range(0.0, 1.0, open_high=True),
    "rewards.no_grasp_penalty": Range(-1e9, 1e9),
    "rewards.scale": _positive(1.0),
    "execution.sigmas": Range(0.0, 10.0),
    "grasp_motion.pregrasp_offset": Range(0.0, 0.5),
    "grasp_motion.resolution": _positive(0.5),
    "execution.stall_distance": Range(0.0, 1.0),
    "execution.servo_fractions": _positive(1.0),
    "execution.servo_standoffs": _positive(0.5),
    "execution.servo_sigmas": Range(0.0, 10.0),
    # Each grid size is a count of commands tried per step (their product, up to 441).
    "execution.lookahead_grid": Range(1, 21),
    # A plant step below 0.5 ms makes one simulated episode minutes long.
    "sim.time_step": Range(5e-4, 0.05),
    "sim.tracking_bandwidth": _positive(200.0),
    "sim.contact_period": Range(0.0, 1.0),
}


def _out_of_range(s: Scenario) -> str:
    """The error of the first numeric key outside its :data:`RANGES` entry ('' if none)."""
    bad = first_out_of_range(s, RANGES)
    return f"scenario: {bad[0]} must be in {RANGES[bad[0]]}, got {bad[1]}" if bad else ""


def _validate(s: Scenario) -> Scenario:
    def need(ok: bool, msg: str) -> None:
        if not ok:
            raise ScenarioError(msg)

    bad = _non_finite(s)
    need(bad is None, f"scenario: {bad[0]} must be a finite number, got {bad[1]}" if bad else "")

    need(len(s.grasps) > 0, "scenario: grasps must not be empty")
    names = [g.name for g in s.grasps]
    need(len(set(names)) == len(names), f"scenario: duplicate grasp names {names}")
    for g in s.grasps:
        for key in ("p_OG", "approach", "closing"):
            v = getattr(g, key)
            need(
                len(v) == 3 and all(math.isfinite(x) for x in v),
                f"scenario: grasps[{g.name}].{key} must be 3 finite numbers, got {v}",
            )
        a, c = g.approach, g.closing
        need(
            math.hypot(*a) > 1e-9 and math.hypot(*c) > 1e-9,
            f"scenario: grasps[{g.name}] approach and closing must be non-zero vectors",
        )
        dot = sum(x * y for x, y in zip(a, c))
        need(
            abs(dot) < 1e-9 * max(1.0, math.hypot(*a) * math.hypot(*c)),
            f"scenario: grasps[{g.name}] approach and closing must be orthogonal",
        )
    for key in ("velocity_max", "acceleration_max"):
        value = getattr(s.arm, key)
        vals = value if isinstance(value, list) else [value]
        if any(isinstance(v, str) for v in vals):  # a text the loader split into characters
            value = "".join(str(v) for v in vals)
        need(
            len(vals) in (1, 6) and not isinstance(value, str),
            f"scenario: arm.{key} must be one number or six, each in {RANGES['arm.' + key]}, "
            f"got {value!r}",
        )
        if isinstance(value, list) and len(value) == 1:
            setattr(s.arm, key, float(value[0]))
    need(len(s.arm.tucked) == 6, "scenario: arm.tucked must have 6 joint angles")
    # Every number within its range (RANGES), then the relations between numbers.
    bad_range = _out_of_range(s)
    need(not bad_range, bad_range)
    lo, hi = [*s.sampler.start_distance, math.nan, math.nan][:2]
    need(
        len(s.sampler.start_distance) == 2 and lo <= hi,
        f"scenario: sampler.start_distance must be [min, max] with 0 < min <= max, "
        f"got {s.sampler.start_distance}",
    )
    need(
        len(s.sampler.object_yaw) == 2 and s.sampler.object_yaw[0] <= s.sampler.object_yaw[1],
        "scenario: sampler.object_yaw must be [min, max]",
    )
    need(s.irm.radius_min < s.irm.radius_max, "scenario: irm needs 0 < radius_min < radius_max")
    need(
        s.planners.mnmm_solver in MNMM_SOLVERS,
        f"scenario: planners.mnmm_solver must be one of {', '.join(MNMM_SOLVERS)}, got "
        f"{s.planners.mnmm_solver!r}",
    )
    need(
        s.control.arm_dynamics in ARM_DYNAMICS,
        f"scenario: control.arm_dynamics must be one of {', '.join(ARM_DYNAMICS)}, got "
        f"{s.control.arm_dynamics!r}",
    )
    need(
        s.control.base_dynamics in BASE_DYNAMICS,
        f"scenario: control.base_dynamics must be one of {', '.join(BASE_DYNAMICS)}, got "
        f"{s.control.base_dynamics!r}",
    )
    need(
        s.grasp_motion.path in GRASP_PATHS,
        f"scenario: grasp_motion.path must be one of {', '.join(GRASP_PATHS)}, got "
        f"{s.grasp_motion.path!r}",
    )
    try:
        check_rules(s.execution.rules)
    except ValueError as e:
        raise ScenarioError(f"scenario: execution.rules: {e}") from None
    need(
        len(s.execution.servo_fractions) > 0 and len(s.execution.lookahead_grid) == 2,
        "scenario: execution needs at least one servo fraction and lookahead_grid [n_v, n_omega]",
    )
    ring = math.pi * (s.irm.radius_max**2 - s.irm.radius_min**2)
    cells = ring / s.irm.position_step**2 * (360.0 / s.irm.yaw_step_deg)
    need(
        cells <= IRM_MAX_CELLS,
        f"scenario: the irm grid (position_step {s.irm.position_step}, yaw_step_deg "
        f"{s.irm.yaw_step_deg}) has {cells:.3g} cells, more than the {IRM_MAX_CELLS:.0e} "
        "that fit in memory; use coarser steps",
    )
    return s


def load_scenario(
    scenario_file: str | Path | None = None,
    scenario_name: str | None = None,
    scenario_text: str | None = None,
) -> Scenario:
    """Loads a :class:`Scenario`: defaults <- file (optionally a named child) <- inline text.

    Args:
        scenario_file: YAML file; with ``scenario_name`` the named child of its root is read.
        scenario_name: Name of a child of the file's root (requires ``scenario_file``).
        scenario_text: Inline YAML applied last, on top of whatever was loaded before.

    Returns:
        The validated scenario.

    Raises:
        ScenarioError: unknown key, wrong type, missing file or an inconsistent value.
    """
    scenario = Scenario()
    if scenario_name is not None and scenario_file is None:
        scenario_file = DEFAULT_SCENARIO_FILE  # the packaged variants (default.yaml)
    if scenario_file is not None and scenario_name is None:
        scenario_name = _default_child(Path(scenario_file))
    if scenario_file is not None and scenario_name is not None:
        _check_child(Path(scenario_file), scenario_name)
    try:
        if scenario_file is not None:
            path = Path(scenario_file)
            if not path.is_file():
                raise ScenarioError(f"scenario file not found: {path}")
            scenario = yaml_load_typed(
                filename=str(path), child_name=scenario_name, defaults=scenario
            )
        if scenario_text:
            scenario = yaml_load_typed(data=scenario_text, defaults=scenario)
    except ScenarioError:
        raise
    except Exception as e:  # yaml_load_typed raises RuntimeError/KeyError/TypeError/yaml errors.
        msg = " ".join(str(e).split())
        where = _locate_bad_key(scenario_file, scenario_name, scenario_text)
        prefix = f"invalid scenario value at '{where}'" if where else "invalid scenario"
        allowed = f" ({where} must be in {RANGES[where]})" if where in RANGES else ""
        raise ScenarioError(f"{prefix}: {msg}{allowed}") from None
    return _validate(scenario)


DEFAULT_SCENARIO_FILE = Path(__file__).resolve().parent / "scenarios" / "default.yaml"


def _default_child(path: Path) -> str | None:
    """``default`` for a file of named scenarios (like the packaged ``default.yaml``) passed
    without ``--scenario-name``; None for a plain scenario file."""
    import yaml

    try:
        tree = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        return None  # reported by the loader
    fields = {f.name for f in dc.fields(Scenario)}
    if isinstance(tree, dict) and tree and not (set(tree) & fields) and "default" in tree:
        return "default"
    return None


def _check_child(path: Path, name: str) -> None:
    """Raises ScenarioError naming the known children when ``name`` is not one of them."""
    import yaml

    if not path.is_file():
        raise ScenarioError(f"scenario file not found: {path}")
    try:
        doc = yaml.safe_load(path.read_text())
    except Exception as e:
        raise ScenarioError(f"scenario file {path} is not valid YAML: {e}") from None
    if not isinstance(doc, dict) or name not in doc:
        known = ", ".join(doc) if isinstance(doc, dict) else "none"
        raise ScenarioError(f"unknown scenario name {name!r} in {path}; known: {known}")


def _locate_bad_key(scenario_file, scenario_name, scenario_text) -> str:
    """The dotted key whose value fails to load, found by loading subtrees one at a time
    ('' when it cannot be isolated, e.g. a YAML syntax error)."""
    import yaml

    docs = []
    try:
        if scenario_file is not None:
            doc = yaml.safe_load(Path(scenario_file).read_text())
            docs.append(doc.get(scenario_name, {}) if scenario_name else doc)
        if scenario_text:
            docs.append(yaml.safe_load(scenario_text))
    except Exception:
        return ""

    def loads(tree: dict) -> bool:
        try:
            yaml_load_typed(data=yaml.safe_dump(tree), defaults=Scenario())
            return True
        except Exception:
            return False

    def search(tree, path: list[str]) -> str:
        if not isinstance(tree, dict):
            return ".".join(path)
        for key, value in tree.items():
            sub = value
            for k in reversed([*path, str(key)]):
                sub = {k: sub}
            if not loads(sub):
                deeper = search(value, [*path, str(key)])
                return deeper or ".".join([*path, str(key)])
        return ""

    for doc in docs:
        if isinstance(doc, dict):
            found = search(doc, [])
            if found:
                return found
    return ""
