"""MDI — minimum distance & IK: the IRM base pose with a non-empty IK set closest to the start
(for the current object estimate)."""

import numpy as np

from optimization.navigation import plan_path
from optimization.planners.base import Plan, PlanningContext, Timer


class MdiPlanner:
    name = "mdi"

    def __init__(self, ctx: PlanningContext):
        self.ctx = ctx

    def plan(self, start: np.ndarray, object_estimate: np.ndarray) -> Plan | None:
        irm = self.ctx.irm
        with Timer() as t:
            cand = irm.to_world(object_estimate)
            dist = np.hypot(cand[:, 0] - start[0], cand[:, 1] - start[1])
            for i in np.argsort(dist)[:64]:
                path = plan_path(self.ctx.station, start, cand[i])
                if np.isfinite(path.time):
                    break
            else:
                return None
        return Plan(
            self.name,
            cand[i].copy(),
            path,
            None,
            int(irm.total_counts[i]),
            float(dist[i]),
            t.seconds,
        )
