"""Throughput of ``drake-mm sweep``: environment steps per second per CPU, and trials per hour,
with 1 and 2 concurrent Ray trials, against one plain ``drake-mm train`` run of the same
trial, all in this run on this machine (nothing else should be running).

Target (issue "Learning baselines ..."): two trials on two cores deliver >= 1.7x the step rate
of one.

Run: ``.venv/bin/python benchmarks/sweep_throughput.py [--steps-per-layer N]``; writes
``benchmarks/sweep_throughput.json``.
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _train_flags(steps: int) -> list[str]:
    return [
        "--steps-per-layer",
        str(steps),
        "--learning-starts",
        "200",
        "--eval-every",
        str(steps),
        "--eval-episodes",
        "5",
        "--checkpoint-every",
        str(3 * steps),
    ]


def _rates(folder: Path, trials: list[str]) -> list[float]:
    return [
        json.loads((folder / t / "hrl" / "done.json").read_text())["env_steps_per_s"]
        for t in trials
    ]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps-per-layer", type=int, default=600)
    args = p.parse_args()
    cli = [sys.executable, "-m", "drake_mm.cli"]
    flags = _train_flags(args.steps_per_layer)
    steps = 3 * args.steps_per_layer  # HRL trains all layers' steps at once
    out: dict = {"trial": f"hrl, {steps} environment steps", "steps": steps}
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        t0 = time.perf_counter()
        cmd = [*cli, "train", "--method", "hrl", "--seed", "0", "--out", str(d / "plain"), *flags]
        subprocess.run(cmd, check=True, capture_output=True)
        wall = time.perf_counter() - t0
        rate = json.loads((d / "plain" / "hrl" / "done.json").read_text())["env_steps_per_s"]
        out["plain_train"] = {"wall_s": wall, "steps_per_s": rate}
        for n in (1, 2):
            sweep_dir = d / f"sweep{n}"
            seeds = "0" if n == 1 else "0-1"
            t0 = time.perf_counter()
            cmd = [*cli, "sweep", "--methods", "hrl", "--seeds", seeds, "--engine", "ray",
                   "--cpus-per-trial", "1", "--out", str(sweep_dir), *flags]  # fmt: skip
            subprocess.run(cmd, check=True, capture_output=True)
            wall = time.perf_counter() - t0
            rates = _rates(sweep_dir / "hrl", [f"seed{s}" for s in range(n)])
            out[f"ray_{n}_trials"] = {
                "wall_s": wall,
                "trials_per_hour": 3600 * n / wall,
                "steps_per_s_per_trial": rates,
                "steps_per_s_total": sum(rates),
                "steps_per_s_per_cpu": sum(rates) / n,
            }
    single = out["ray_1_trials"]["steps_per_s_total"]
    out["speedup_2_vs_1"] = out["ray_2_trials"]["steps_per_s_total"] / single
    out["ray_1_vs_plain"] = single / out["plain_train"]["steps_per_s"]
    print(
        f"plain train: {out['plain_train']['steps_per_s']:.1f} steps/s; "
        f"Ray 1 trial: {single:.1f} steps/s ({out['ray_1_vs_plain']:.2f}x plain), "
        f"{out['ray_1_trials']['trials_per_hour']:.0f} trials/h; "
        f"Ray 2 trials: {out['ray_2_trials']['steps_per_s_total']:.1f} steps/s in all, "
        f"{out['ray_2_trials']['steps_per_s_per_cpu']:.1f} per CPU, "
        f"{out['ray_2_trials']['trials_per_hour']:.0f} trials/h -> "
        f"{out['speedup_2_vs_1']:.2f}x one trial (target >= 1.7x)"
    )
    (ROOT / "benchmarks" / "sweep_throughput.json").write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
