"""The four planning baselines behind one interface, and their registry."""

from collections.abc import Callable

from optimization.planners.base import Plan, Planner, PlanningContext
from optimization.planners.mdi import MdiPlanner
from optimization.planners.mni import MniPlanner
from optimization.planners.mnmm import MnmmPlanner
from optimization.planners.pbp import PbpPlanner

PLANNERS: dict[str, Callable[[PlanningContext], Planner]] = {
    "pbp": PbpPlanner,
    "mdi": MdiPlanner,
    "mni": MniPlanner,
    "mnmm": MnmmPlanner,
}


def make_planner(name: str, ctx: PlanningContext) -> Planner:
    """The planner registered as ``name``.

    Raises:
        KeyError: unknown name; the message lists the known planners.
    """
    try:
        cls = PLANNERS[name.lower()]
    except KeyError:
        raise KeyError(f"unknown planner {name!r}; known: {', '.join(PLANNERS)}") from None
    return cls(ctx)


__all__ = ["PLANNERS", "Plan", "Planner", "PlanningContext", "make_planner"]
