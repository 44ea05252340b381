"""The planning baselines as registered methods of the evaluation (entry points in
``pyproject.toml``, group ``drake_mm.methods``) and the per-scene lower bound (group
``drake_mm.bounds``)."""

import dataclasses as dc

from drake_mm.config import Scenario
from drake_mm.methods import BoundSpec, MethodContext, MethodSpec
from drake_mm.scenes import Scene


@dc.dataclass
class _Planning:
    """Station, IRM and executor shared by every planner in one process."""

    executor: object
    ctx: object

    @classmethod
    def create(cls, mc: MethodContext) -> "_Planning":
        from drake_mm.noise import PoseNoiseModel
        from drake_mm.station import make_station
        from drake_mm.stepped import SteppedScene
        from optimization.executor import Executor
        from optimization.irm import load_or_build_irm
        from optimization.planners import PlanningContext

        station = make_station(mc.scenario)
        irm = load_or_build_irm(mc.scenario, progress=False)
        ctx = PlanningContext.create(station, irm)
        noise = PoseNoiseModel.from_config(mc.scenario.noise, mc.noise_scale)
        return cls(Executor(ctx, SteppedScene(station, noise), replan=mc.replan), ctx)


class PlannerMethod:
    """A planner run by the re-planning executor (see :mod:`optimization.executor`)."""

    def __init__(self, name: str, mc: MethodContext):
        from optimization.planners import make_planner

        self.planning = mc.shared("optimization.planning", lambda: _Planning.create(mc))
        self.planner = make_planner(name, self.planning.ctx)
        self.noise = _noise_words(mc.noise_scale)

    def run(self, scene: Scene) -> dict:
        return self.planning.executor.run(self.planner, scene).row()  # type: ignore[attr-defined]

    def trace(self, scene: Scene, seed: int | None = None):
        """The episode as a :class:`~drake_mm.recording.EpisodeTrace` (for recordings)."""
        from optimization.show import trace_episode

        p = self.planning
        return trace_episode(p.executor, p.ctx, self.planner, scene, seed, self.noise)[0]

    def irm_slice(self, object_pose):
        from optimization.show import irm_slice

        return irm_slice(self.planning.ctx, object_pose)


def _noise_words(scale: float) -> str:
    return (
        "none (ground truth)" if scale == 0 else ("paper" if scale == 1 else f"{scale:g} x paper")
    )


def _check(mc: MethodContext) -> None:
    """Builds (or loads) the IRM once in the calling process, so workers only read the cache."""
    from optimization.irm import load_or_build_irm

    load_or_build_irm(mc.scenario, progress=True)


def build_pbp(mc: MethodContext) -> PlannerMethod:
    return PlannerMethod("pbp", mc)


def build_mdi(mc: MethodContext) -> PlannerMethod:
    return PlannerMethod("mdi", mc)


def build_mni(mc: MethodContext) -> PlannerMethod:
    return PlannerMethod("mni", mc)


def build_mnmm(mc: MethodContext) -> PlannerMethod:
    return PlannerMethod("mnmm", mc)


PBP = MethodSpec(
    "pbp", "predefined base poses on a ring; ignores the object pose", build_pbp, _check, rank=10
)
MDI = MethodSpec(
    "mdi", "IRM base pose with a non-empty IK set closest to the start", build_mdi, _check, rank=11
)
MNI = MethodSpec(
    "mni",
    "IRM base pose trading navigation time against |IK| (weighted)",
    build_mni,
    _check,
    rank=12,
)
MNMM = MethodSpec(
    "mnmm",
    "Drake program: base pose + pre-grasp arm, min navigation time, max manipulability",
    build_mnmm,
    _check,
    rank=13,
)


def build_bound(scenario: Scenario):
    from optimization.bound import LowerBound
    from optimization.irm import load_or_build_irm

    return LowerBound(scenario, load_or_build_irm(scenario, progress=True))


BOUND = BoundSpec(
    "BOUND",
    "least whole-step navigation to any pose with IK for the true object + least grasp time left",
    build_bound,
)
