"""MNI — minimum navigation cost & maximum IK: the IRM base pose minimising
navigation time - w * |IK| (w = planners.mni_ik_weight seconds per solution)."""

import numpy as np

from optimization.planners.base import Plan, PlanningContext, Timer, best_by_exact_time, rtr_time


class MniPlanner:
    name = "mni"

    def __init__(self, ctx: PlanningContext):
        self.ctx = ctx

    def plan(self, start: np.ndarray, object_estimate: np.ndarray) -> Plan | None:
        sc, irm = self.ctx.station.scenario, self.ctx.irm
        w = sc.planners.mni_ik_weight
        with Timer() as t:
            cand = irm.to_world(object_estimate)
            bonus = w * irm.total_counts
            screen = rtr_time(start, cand, sc.base.v_max, sc.base.omega_max) - bonus
            best = best_by_exact_time(self.ctx, start, cand, screen, bonus)
        if best is None:
            return None
        i, path, obj = best
        return Plan(self.name, cand[i].copy(), path, None, int(irm.total_counts[i]), obj, t.seconds)
