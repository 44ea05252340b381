"""Scene sampling: the robot's start pose and the object's yaw, from an explicit seed."""

import dataclasses as dc

import numpy as np

from drake_mm.config import SamplerConfig
from drake_mm.se2 import wrap_angle


@dc.dataclass(frozen=True)
class Scene:
    """One episode's initial condition.

    Attributes:
        index: Position in the sampled list.
        base_pose: Start pose (x, y, theta) of the base frame B in W (m, rad).
        object_pose: (x, y, yaw) of the object on the table top (m, rad).
        seed: Seed of this scene's own generator (noise draws in the episode use it).
    """

    index: int
    base_pose: tuple[float, float, float]
    object_pose: tuple[float, float, float]
    seed: int

    def rng(self) -> np.random.Generator:
        """A fresh generator for the episode's noise draws (same scene -> same draws)."""
        return np.random.default_rng(self.seed)


def sample_scene(config: SamplerConfig, rng: np.random.Generator, index: int = 0) -> Scene:
    """Draws one scene: start at distance U[start_distance] from the object at a uniform
    bearing, heading toward the object +- heading_error_deg (or uniform when random_heading),
    object yaw U[object_yaw]. The object stands at the table centre."""
    lo, hi = config.start_distance
    dist = rng.uniform(lo, hi)
    bearing = rng.uniform(-np.pi, np.pi)  # where the robot stands, seen from the object
    x, y = dist * np.cos(bearing), dist * np.sin(bearing)
    if config.random_heading:
        theta = float(rng.uniform(-np.pi, np.pi))
    else:
        err = float(np.deg2rad(config.heading_error_deg))
        theta = float(wrap_angle(bearing + np.pi + rng.uniform(-err, err)))
    yaw_lo, yaw_hi = config.object_yaw
    yaw = rng.uniform(yaw_lo, yaw_hi)
    seed = int(rng.integers(0, 2**63 - 1))
    return Scene(index, (float(x), float(y), float(theta)), (0.0, 0.0, float(yaw)), seed)


def sample_scenes(config: SamplerConfig, n: int, seed: int) -> list[Scene]:
    """``n`` scenes from ``seed``. Scene i depends only on (seed, i), not on n."""
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    children = np.random.SeedSequence(seed).spawn(n)
    return [sample_scene(config, np.random.default_rng(c), i) for i, c in enumerate(children)]
