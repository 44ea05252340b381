"""Layer training throughput: environment steps per second and final validation success of
today's SAC settings against a candidate, trained side by side in this process.

    python benchmarks/train_throughput.py [--layer 1] [--steps 20000] [--seed 41]
        [--candidate train_freq=4,gradient_steps=2] [--out out/bench/train_throughput]

One SAC gradient update per environment step is most of a layer's training time; the candidate
changes only the fields it names (TrainConfig fields: train_freq, gradient_steps, batch_size,
net_arch, ...). Both runs train the same layer from the same seed on the same budget with the
project's own ``train_pipeline`` (lower layers from the shipped ``results/policy`` for layers 2
and 3), and are judged on the fixed validation scenes the training itself uses (never an
evaluation seed). Printed: steps/s of each (wall time of training, validation included), their
ratio, and the final and best validation success of each. Results go to
``benchmarks/train_throughput.json`` with the command line.
"""

import argparse
import dataclasses as dc
import json
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _parse_candidate(text: str) -> dict:
    from rl.learn.config import TrainConfig

    fields = {f.name: f for f in dc.fields(TrainConfig)}
    out = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        key, sep, value = item.partition("=")
        if not sep or key not in fields:
            raise SystemExit(f"--candidate: {item!r} is not FIELD=VALUE of a TrainConfig field")
        default = getattr(TrainConfig(), key)
        out[key] = type(default)(value) if not isinstance(default, list) else json.loads(value)
    return out


def _train(out: Path, layer: int, cfg) -> dict:
    from drake_mm.config import Scenario
    from rl.learn.pipeline import train_pipeline
    from rl.learn.runfiles import read_curve

    shutil.rmtree(out, ignore_errors=True)
    lower = ROOT / "results" / "policy" if layer > 1 else None
    t0 = time.perf_counter()
    train_pipeline(out, Scenario(), cfg, layers=(layer,), lower_from=lower, progress=False)
    wall = time.perf_counter() - t0
    curve = read_curve(out / f"layer{layer}" / "curve.csv")
    steps = cfg.steps_per_layer[layer - 1]
    return {
        "steps": steps,
        "wall_s": round(wall, 1),
        "steps_per_s": round(steps / wall, 2),
        "final_success": curve[-1]["success"],
        "best_success": max(r["success"] for r in curve),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--layer", type=int, choices=[1, 2, 3], default=1)
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--seed", type=int, default=41)
    ap.add_argument("--candidate", default="train_freq=4,gradient_steps=2")
    ap.add_argument("--out", default=str(ROOT / "out" / "bench" / "train_throughput"))
    args = ap.parse_args(argv)

    import torch

    from rl.learn.config import TrainConfig

    torch.set_num_threads(1)
    candidate = _parse_candidate(args.candidate)
    budget = [args.steps] * 3
    base = TrainConfig(seed=args.seed, steps_per_layer=budget, workers=1)
    runs = {"today": base, "candidate": dc.replace(base, **candidate)}
    results = {}
    for name, cfg in runs.items():
        print(f"training layer {args.layer} ({name}: train_freq {cfg.train_freq}, "
              f"gradient_steps {cfg.gradient_steps}) ...", flush=True)  # fmt: skip
        results[name] = _train(Path(args.out) / name, args.layer, cfg)
        print(f"  {results[name]}", flush=True)
    ratio = results["candidate"]["steps_per_s"] / results["today"]["steps_per_s"]
    print(f"\nlayer {args.layer}, {args.steps} steps, seed {args.seed}: candidate {candidate}")
    print(f"  environment steps/s: {ratio:.2f} x today's")
    for name, r in results.items():
        print(f"  {name:>9}: {r['steps_per_s']:.1f} steps/s, final validation success "
              f"{r['final_success']:.2f} (best {r['best_success']:.2f})")  # fmt: skip
    record = {
        "command": "python benchmarks/train_throughput.py " + " ".join(sys.argv[1:]),
        "candidate": candidate,
        "results": results,
        "steps_per_s_ratio": round(ratio, 3),
    }
    path = ROOT / "benchmarks" / "train_throughput.json"
    path.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
