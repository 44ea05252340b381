"""The shipped policy as a controller in a Drake Diagram, closed loop in Drake's Simulator:
build the Diagram, add the policy, simulate one scene, print the outcome (and the same scene in
the stepped scene, for comparison). The code a Drake user copies into their own project.

Run: ``.venv/bin/python examples/05_simulate_in_drake.py``
"""

from drake_mm.config import load_scenario
from drake_mm.methods import MethodContext, get_method
from drake_mm.scenes import sample_scenes
from drake_mm.sim.diagram import build_simulation, reset_episode
from drake_mm.sim.episode import episode_row, episode_time_limit
from rl.policy import DEFAULT_POLICY
from rl.sim_control import build_policy_decider


def main() -> None:
    scenario = load_scenario()
    mc = MethodContext(scenario=scenario, policy=str(DEFAULT_POLICY))
    # The policy with its execution rules as a Decider; ControlStep makes it a LeafSystem.
    decider = build_policy_decider("ours", mc)
    sim = build_simulation(scenario, decider)  # plant, reference, tracking, sensor, monitor
    print("Diagram systems:", ", ".join(s.get_name() for s in sim.diagram.GetSystems()))
    scene = sample_scenes(scenario.sampler, 1, seed=0)[0]
    reset_episode(sim, scene)
    sim.simulator.AdvanceTo(episode_time_limit(sim))  # the monitor stops it at the end
    row = episode_row(sim, scene, "ours")
    print(
        f"simulator: success={row['success']} failure={row['failure']!r} "
        f"nav={row['nav_time']:.2f} s manip={row['manip_time']:.2f} s "
        f"tracking base {row['track_base_max'] * 1e3:.1f} mm, arm {row['track_arm_max']:.4f} rad"
    )
    stepped = get_method("ours").build(mc).run(scene)
    print(
        f"stepped:   success={stepped['success']} failure={stepped['failure']!r} "
        f"nav={stepped['nav_time']:.2f} s manip={stepped['manip_time']:.2f} s"
    )


if __name__ == "__main__":
    main()
