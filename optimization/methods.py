"""The planning baselines as registered methods of the evaluation (entry points in
``pyproject.toml``, group ``drake_mm.methods``) and the per-scene lower bound (group
``drake_mm.bounds``)."""

import dataclasses as dc

from drake_mm.config import Scenario
from drake_mm.execution import NO_RULES, Rules
from drake_mm.methods import BoundSpec, MethodContext, MethodSpec
from drake_mm.scenes import Scene


@dc.dataclass
class _Planning:
    """Station, IRM and stepped scene shared by every planner in one process, and one executor
    per set of execution rules."""

    ctx: object
    scene: object
    replan: bool
    executors: dict = dc.field(default_factory=dict)

    @classmethod
    def create(cls, mc: MethodContext) -> "_Planning":
        from drake_mm.noise import PoseNoiseModel
        from drake_mm.station import make_station
        from drake_mm.stepped import SteppedScene
        from optimization.irm import load_or_build_irm
        from optimization.planners import PlanningContext

        station = make_station(mc.scenario)
        irm = load_or_build_irm(mc.scenario, progress=False)
        ctx = PlanningContext.create(station, irm)
        noise = PoseNoiseModel.from_config(mc.scenario.noise, mc.noise_scale)
        return cls(ctx, SteppedScene(station, noise), mc.replan)

    def executor(self, rules: Rules = NO_RULES):
        """The executor under ``rules`` (made once)."""
        from optimization.executor import Executor

        if rules not in self.executors:
            self.executors[rules] = Executor(self.ctx, self.scene, self.replan, rules)  # type: ignore[arg-type]
        return self.executors[rules]


class PlannerMethod:
    """A planner run by the re-planning executor (see :mod:`optimization.executor`).

    Args:
        name: The planner (``pbp``, ``mdi``, ``mni``, ``mnmm``).
        mc: Method context.
        servo: Executed with the scenario's execution rules that apply to a planner (the
            method ``NAME-servo``): the robust grasp check on arrival, the last-step servo.
    """

    def __init__(self, name: str, mc: MethodContext, servo: bool = False):
        from optimization.planners import make_planner

        self.planning = mc.shared("optimization.planning", lambda: _Planning.create(mc))
        self.planner = make_planner(name, self.planning.ctx)
        rules = Rules.of(mc.scenario.execution.rules).for_planner() if servo else NO_RULES
        self.executor = self.planning.executor(rules)
        self.name = f"{name}-servo" if servo else name
        self.noise = _noise_words(mc.noise_scale)

    def run(self, scene: Scene) -> dict:
        return self.executor.run(self.planner, scene, self.name).row()

    def trace(self, scene: Scene, seed: int | None = None):
        """The episode as a :class:`~drake_mm.viz.recording.EpisodeTrace` (for recordings)."""
        from optimization.show import trace_episode

        p = self.planning
        return trace_episode(self.executor, p.ctx, self.planner, scene, seed, self.noise)[0]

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


def build_mnmm_servo(mc: MethodContext) -> PlannerMethod:
    return PlannerMethod("mnmm", mc, servo=True)


def build_pbp_servo(mc: MethodContext) -> PlannerMethod:
    return PlannerMethod("pbp", mc, servo=True)


def build_mni_servo(mc: MethodContext) -> PlannerMethod:
    return PlannerMethod("mni", mc, servo=True)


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

_SERVO = (
    "; executed with the execution rules that apply to a plan: the grasp is committed only "
    "where IK for the estimate and its +-2 sigma shifts is non-empty (else re-plan), the "
    "arm servos toward the grasp on the last approach step"
)
MNMM_SERVO = MethodSpec("mnmm-servo", "MNMM" + _SERVO, build_mnmm_servo, _check, rank=14)
PBP_SERVO = MethodSpec("pbp-servo", "PBP" + _SERVO, build_pbp_servo, _check, rank=15)
MNI_SERVO = MethodSpec("mni-servo", "MNI" + _SERVO, build_mni_servo, _check, rank=16)


def build_bound(scenario: Scenario):
    from optimization.bound import LowerBound
    from optimization.irm import load_or_build_irm

    return LowerBound(scenario, load_or_build_irm(scenario, progress=True))


BOUND = BoundSpec(
    "BOUND",
    "least whole-step navigation to any pose with IK for the true object + least grasp time left",
    build_bound,
)
