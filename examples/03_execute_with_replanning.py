"""Execute every baseline on the same few scenes with noisy estimates and re-planning, and
write a Meshcat recording (with its top view) of one MNMM episode.

Run: ``.venv/bin/python examples/03_execute_with_replanning.py``
"""

from drake_mm.config import load_scenario
from drake_mm.scenes import sample_scenes
from drake_mm.station import make_station
from drake_mm.stepped import SteppedScene
from drake_mm.viz.recording import Extras, plot_top_view, record_episodes, write_recording_html
from drake_mm.viz.server import start_meshcat
from optimization.executor import Executor
from optimization.irm import load_or_build_irm
from optimization.planners import PLANNERS, PlanningContext, make_planner
from optimization.show import irm_slice, trace_episode


def main() -> None:
    scenario = load_scenario()
    station = make_station(scenario)
    ctx = PlanningContext.create(station, load_or_build_irm(scenario))
    executor = Executor(ctx, SteppedScene(station))
    scenes = sample_scenes(scenario.sampler, 5, seed=1)
    for name in PLANNERS:
        planner = make_planner(name, ctx)
        for scene in scenes:
            ep = executor.run(planner, scene)
            status = "ok " if ep.success else f"FAIL ({ep.failure})"
            print(
                f"{name:4s} scene {scene.index}: nav {ep.nav_time:5.1f} s, manip "
                f"{ep.manip_time:5.2f} s, re-plans {ep.replans} {status}"
            )
    trace, _ = trace_episode(executor, ctx, make_planner("mnmm", ctx), scenes[0], seed=1)
    irm = irm_slice(ctx, trace.first_estimate)
    meshcat = start_meshcat()
    title = "MNMM on scene 0 of seed 1"
    _, page = record_episodes(scenario, [trace], meshcat, title=title, extras=Extras(irm=irm))
    print(f"wrote {write_recording_html(meshcat, 'out/examples/mnmm_episode.html', **page)}")
    print(f"wrote {plot_top_view('out/examples/mnmm_episode.png', [trace], station, title, irm)}")


if __name__ == "__main__":
    main()
