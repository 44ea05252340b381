"""The typed scenario: every number drake-mm uses, with a default on every field.

Load with :func:`load_scenario`, which reads YAML through Drake's ``yaml_load_typed`` (unknown
keys are an error). Override order, as in Drake's ``hardware_sim``: file -> named child -> inline
YAML text. All values are SI (m, s, rad) unless the field name says otherwise.
"""

import dataclasses as dc
import math
from pathlib import Path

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
    """Differential-drive command limits (paper, Section VI-A)."""

    v_max: float = 0.1
    omega_max: float = 0.25


@dc.dataclass
class ArmConfig:
    """UR5e manipulation limits (paper) and the tucked transport configuration (rad, DH).

    The default tuck folds the arm back over the base: every link and the TCP stay inside the
    footprint, 4.9 cm from the nearest collision (found by a grid search over the model).
    """

    velocity_max: float = 0.5
    acceleration_max: float = 0.25
    tucked: list[float] = dc.field(
        default_factory=lambda: [math.pi, -2.2, -2.6, 0.0, -math.pi / 2, 0.0]
    )


@dc.dataclass
class ControlConfig:
    """The stepped scene: control step, horizon and collision sampling inside one step."""

    dt: float = 1.5
    horizon: int = 25
    collision_substeps: int = 3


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

    position_tolerance: float = 1e-6
    orientation_tolerance: float = 1e-6
    minimum_distance: float = 0.0
    influence_distance: float = 0.05
    duplicate_tolerance: float = 1e-2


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


def _validate(s: Scenario) -> Scenario:
    def need(ok: bool, msg: str) -> None:
        if not ok:
            raise ScenarioError(msg)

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
        dot = sum(x * y for x, y in zip(a, c))
        need(
            abs(dot) < 1e-9 * max(1.0, math.hypot(*a) * math.hypot(*c)),
            f"scenario: grasps[{g.name}] approach and closing must be orthogonal",
        )
    need(
        s.base.v_max > 0 and s.base.omega_max > 0,
        f"scenario: base.v_max and base.omega_max must be positive, got {s.base.v_max}, "
        f"{s.base.omega_max}",
    )
    need(
        s.arm.velocity_max > 0 and s.arm.acceleration_max > 0,
        f"scenario: arm.velocity_max and arm.acceleration_max must be positive, got "
        f"{s.arm.velocity_max}, {s.arm.acceleration_max}",
    )
    need(len(s.arm.tucked) == 6, "scenario: arm.tucked must have 6 joint angles")
    need(s.control.dt > 0, "scenario: control.dt must be positive")
    need(s.control.horizon >= 1, "scenario: control.horizon must be >= 1")
    need(s.control.collision_substeps >= 1, "scenario: control.collision_substeps must be >= 1")
    need(
        s.noise.position_per_m >= 0 and s.noise.yaw_per_m >= 0,
        f"scenario: noise.position_per_m and noise.yaw_per_m must be >= 0, got "
        f"{s.noise.position_per_m}, {s.noise.yaw_per_m}",
    )
    lo, hi = [*s.sampler.start_distance, math.nan, math.nan][:2]
    need(
        len(s.sampler.start_distance) == 2 and 0 < lo <= hi,
        f"scenario: sampler.start_distance must be [min, max] with 0 < min <= max, "
        f"got {s.sampler.start_distance}",
    )
    need(
        len(s.sampler.object_yaw) == 2 and s.sampler.object_yaw[0] <= s.sampler.object_yaw[1],
        "scenario: sampler.object_yaw must be [min, max]",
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
        raise ScenarioError("--scenario-name needs --scenario-file")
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
        raise ScenarioError(f"invalid scenario: {msg}") from None
    return _validate(scenario)
