"""PBP — pre-defined base poses: a fixed ring of poses facing the table; pick the one that is
fastest to reach from the start. Ignores the object pose (paper, Section V-B)."""

import numpy as np

from optimization.planners.base import Plan, PlanningContext, Timer, best_by_exact_time, rtr_time


class PbpPlanner:
    name = "pbp"

    def __init__(self, ctx: PlanningContext):
        self.ctx = ctx
        cfg = ctx.station.scenario.planners
        angles = np.linspace(-np.pi, np.pi, cfg.pbp_count, endpoint=False)
        r = cfg.pbp_radius
        # Facing the table centre: heading = bearing + pi.
        self.poses = np.column_stack([r * np.cos(angles), r * np.sin(angles), angles + np.pi])

    def plan(self, start: np.ndarray, object_estimate: np.ndarray) -> Plan | None:
        del object_estimate  # PBP has no information about the object pose.
        sc = self.ctx.station.scenario
        with Timer() as t:
            screen = rtr_time(start, self.poses, sc.base.v_max, sc.base.omega_max)
            best = best_by_exact_time(
                self.ctx, start, self.poses, screen, np.zeros(len(self.poses)), k=len(self.poses)
            )
        if best is None:
            return None
        i, path, obj = best
        return Plan(self.name, self.poses[i].copy(), path, None, -1, obj, t.seconds)
