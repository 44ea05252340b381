"""Speed of a simulated episode (issue 20 D6): ``ours`` and ``mnmm`` on the same scenes in
Drake's Simulator and in the stepped scene, one process on one core; printed as the real-time
factor (simulated s per wall-clock s; the target is >= 20x) and the ratio of wall times.

Run: ``.venv/bin/python benchmarks/sim_speed.py [EPISODES] [SEED]``
"""

import sys
import time

import numpy as np

from drake_mm.config import load_scenario
from drake_mm.methods import MethodContext, get_method
from drake_mm.scenes import sample_scenes
from drake_mm.sim.episode import SimulatedMethod

METHODS = ("ours", "mnmm")


def measure(episodes: int = 5, seed: int = 0) -> dict[str, dict[str, float]]:
    """Per method: the mean wall s of a stepped and a simulated episode, the simulator's
    real-time factor (min and mean over episodes) and the wall-time ratio."""
    scenario = load_scenario()
    scenes = sample_scenes(scenario.sampler, episodes, seed)
    out = {}
    for name in METHODS:
        mc = MethodContext(scenario=scenario, cache={})
        stepped, simulated = get_method(name).build(mc), SimulatedMethod(name, mc)
        stepped.run(scenes[0]), simulated.run(scenes[0])  # warm caches (IRM, policy, solvers)
        walls = {"stepped": [], "simulator": []}
        factors = []
        for scene in scenes:
            t0 = time.perf_counter()
            stepped.run(scene)
            walls["stepped"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            row = simulated.run(scene)
            wall = time.perf_counter() - t0
            walls["simulator"].append(wall)
            factors.append(row["sim_time"] / wall)
        out[name] = {
            "stepped_s": float(np.mean(walls["stepped"])),
            "simulator_s": float(np.mean(walls["simulator"])),
            "realtime_min": float(np.min(factors)),
            "realtime_mean": float(np.mean(factors)),
            "simulator_over_stepped": float(
                np.mean(walls["simulator"]) / np.mean(walls["stepped"])
            ),
        }
    return out


def main(episodes: int = 5, seed: int = 0) -> None:
    h = load_scenario().sim.time_step
    print(f"{episodes} scenes of seed {seed}, plant step h = {h} s, one process")
    for name, m in measure(episodes, seed).items():
        print(
            f"{name:5s} stepped {m['stepped_s']:.3f} s/episode, simulator "
            f"{m['simulator_s']:.3f} s/episode ({m['simulator_over_stepped']:.1f}x the stepped "
            f"wall time); real time x{m['realtime_mean']:.1f} mean, x{m['realtime_min']:.1f} min "
            "(target x20)"
        )


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
