"""One episode in the simulator, as a row of the evaluation's schema
(:data:`drake_mm.methods.ROW_FIELDS`) plus the tracking errors (:data:`SIM_FIELDS`).

Times: ``nav_time`` is the instant of the control step that decided the grasp (the stepped
scene's steps x dt, or the collision instant); ``manip_time`` runs from there to the end of the
grasp motion (bringing the base and arm to rest within their acceleration limits, then the
time model's rest-to-rest path); ``total_time`` is their sum, the simulated time of the episode.
"""

import os
import time
from pathlib import Path

from pydrake.geometry import Meshcat

from drake_mm.methods import MethodContext
from drake_mm.scenes import Scene
from drake_mm.se2 import wrap_angle
from drake_mm.sim.diagram import Simulation, build_simulation, reset_episode
from drake_mm.sim.systems import (
    BLOCKED,
    DONE,
    ERR_ARM,
    ERR_BASE,
    GRASP,
    IK_COUNT,
    INTENT,
    MODE,
    bits_reasons,
)

NO_TRUE_IK = "no IK solution for the true object pose"
#: The columns the simulator adds to an episode row: the largest distance (m) of the base from
#: its reference position and the largest arm joint error (rad) over the episode, the real-time
#: factor (simulated s per wall-clock s) and the simulated time (s).
SIM_FIELDS = ("track_base_max", "track_arm_max", "realtime_factor", "sim_time")


def episode_time_limit(sim: Simulation) -> float:
    """Simulated seconds after which an episode is cut off: the longer of the policy horizon
    and the planners' step budget, plus room to stop and grasp."""
    sc = sim.station.scenario
    steps = max(sc.control.horizon, sc.planners.max_steps) + 1
    return steps * sc.control.dt + 120.0


def run_episode(sim: Simulation, scene: Scene, method: str) -> dict:
    """Simulates ``scene`` with the simulation's controller and returns the episode row.

    Args:
        sim: A simulation from :func:`~drake_mm.sim.diagram.build_simulation`.
        scene: The scene (start pose, object pose, noise seed).
        method: The name the row carries.
    """
    reset_episode(sim, scene)
    t0 = time.perf_counter()
    sim.simulator.AdvanceTo(episode_time_limit(sim))
    wall = time.perf_counter() - t0
    return episode_row(sim, scene, method, wall)


def episode_row(sim: Simulation, scene: Scene, method: str, wall_s: float = float("nan")) -> dict:
    """The row of the episode the simulation's context holds (after it ran)."""
    st = sim.station
    ref = sim.sub_context(sim.reference).get_discrete_state(0).get_value()
    memory = sim.controller.memory(sim.sub_context(sim.controller))
    outcome = sim.controller.decider.outcome(memory.method)
    monitor_context = sim.sub_context(sim.monitor)
    t_collision = sim.monitor.collision_time(monitor_context)
    t_end = sim.context.get_time()
    q = st.plant.GetPositions(sim.sub_context(st.plant))
    base = q[st.base_q]
    grasped = int(ref[MODE]) == DONE and ref[INTENT] == GRASP
    failure = ""
    if t_collision is not None:
        cats = sorted({c.category for c in sim.monitor.contacts(monitor_context)})
        failure = "collision: " + ", ".join(cats)
    elif grasped and ref[IK_COUNT] == 0:
        failure = NO_TRUE_IK
    elif grasped and ref[BLOCKED]:
        failure = "collision: grasp motion: " + bits_reasons(int(ref[BLOCKED]))
    elif not grasped:
        failure = outcome.get("failure") or "no grasp within the time limit"
    success = not failure
    decided = memory.decided_at
    if t_collision is not None and (decided is None or t_collision < decided):
        nav = t_collision
    else:
        nav = decided if decided is not None else t_end
    manip = t_end - nav if success else float("nan")
    return {
        "method": method,
        "scene": scene.index,
        "success": int(success),
        "failure": failure,
        "nav_time": nav,
        "manip_time": manip,
        "total_time": nav + manip,
        "replans": int(outcome.get("replans", 0)),
        "steps": memory.steps,
        "plan_compute_s": float(outcome.get("plan_compute_s", 0.0)),
        "ik_true": int(ref[IK_COUNT]),
        "final_x": float(base[0]),
        "final_y": float(base[1]),
        "final_theta": float(wrap_angle(base[2])),
        "grasp_by": outcome.get("grasp_by", "") if grasped else "",
        "track_base_max": float(ref[ERR_BASE]),
        "track_arm_max": float(ref[ERR_ARM]),
        "realtime_factor": t_end / wall_s if wall_s > 0 else float("nan"),
        "sim_time": t_end,
    }


class SimulatedMethod:
    """A registered method run in the simulator: its controller (:mod:`drake_mm.sim.controllers`)
    in one simulation Diagram, one episode per :meth:`run` (the evaluation's ``Method``).

    Args:
        name: The method name (its controller's).
        mc: Method context (scenario, noise scale, policy folder, ...).
        meshcat: Draw the simulation in this Meshcat.
    """

    def __init__(self, name: str, mc: MethodContext, meshcat: Meshcat | None = None):
        from drake_mm.sim.controllers import get_controller

        self.name = name
        decider = get_controller(name).build(mc)
        self.sim = build_simulation(
            mc.scenario, decider, noise_scale=mc.noise_scale, meshcat=meshcat
        )

    def run(self, scene: Scene) -> dict:
        return run_episode(self.sim, scene, self.name)


__all__ = [
    "NO_TRUE_IK",
    "SIM_FIELDS",
    "SimulatedMethod",
    "episode_row",
    "episode_time_limit",
    "record_episode",
    "run_episode",
]


def record_episode(method: "SimulatedMethod", scene: Scene, html: str | None) -> dict:
    """One episode drawn in the method's Meshcat: a recording (Meshcat's own
    ``StartRecording`` / ``PublishRecording``) written as a self-contained page to ``html``,
    or, without ``html``, played live at real time. Returns the row.

    Raises:
        ValueError: the simulation was built without a Meshcat.
    """
    sim = method.sim
    if sim.visualizer is None:
        raise ValueError("the simulation has no Meshcat (build the method with meshcat=...)")
    meshcat = sim.visualizer_meshcat
    if html:
        sim.visualizer.StartRecording(set_transforms_while_recording=False)
    else:
        sim.simulator.set_target_realtime_rate(1.0)
    row = method.run(scene)
    if html:
        sim.visualizer.StopRecording()
        sim.visualizer.PublishRecording()
        path = Path(html)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(meshcat.StaticHtml())
        os.replace(tmp, path)
    else:
        sim.simulator.set_target_realtime_rate(0.0)
    return row
