"""Layer training throughput: environment steps per second and validation success of today's
SAC settings against a candidate, trained side by side in this process.

    python benchmarks/train_throughput.py [--layer 1] [--steps 20000] [--chunk 2000]
        [--seed 41] [--execution ours|none] [--candidate train_freq=4,gradient_steps=2]

One SAC gradient update per environment step is most of a layer's training time; the candidate
changes only the fields it names (TrainConfig fields: train_freq, gradient_steps, batch_size,
net_arch, ...). Both learners are built by the project's own ``rl.learn.pipeline.layer_spec``
(the layer environment of ``drake-mm train``, its SAC arguments, layer 2's grasp-averse start;
lower layers from the shipped ``results/policy`` for layers 2 and 3) from the same seed, and
trained *interleaved*: ``--chunk`` steps of one, then of the other, until both have the
budget, so that a load that changes during the run (another process on the machine) slows
both alike. After every chunk each is validated on the fixed validation scenes training uses
(seed 12345, never an evaluation seed); validation is not counted in the step rates.

Printed and written to ``benchmarks/train_throughput.json`` (with the command line): per
learner the environment steps per second of wall time and of this process's CPU time (the
second does not see other processes), their ratios, and the final and best validation
success with the validation curve (return and, for layers 2-3, the mean grasp time).
"""

import argparse
import dataclasses as dc
import json
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _parse_candidate(text: str) -> dict:
    from rl.learn.config import TrainConfig

    fields = {f.name: f for f in dc.fields(TrainConfig)}
    out = {}
    # Commas inside brackets belong to a list value (net_arch=[64,64,64]).
    for item in filter(None, (t.strip() for t in re.split(r",(?![^\[]*\])", text))):
        key, sep, value = item.partition("=")
        if not sep or key not in fields:
            raise SystemExit(f"--candidate: {item!r} is not FIELD=VALUE of a TrainConfig field")
        default = getattr(TrainConfig(), key)
        out[key] = type(default)(value) if not isinstance(default, list) else json.loads(value)
    return out


class Learner:
    """One SAC learner of a layer as ``drake-mm train`` builds it, trained chunk by chunk."""

    def __init__(self, name: str, layer: int, cfg, out: Path):
        from drake_mm.config import Scenario
        from rl.learn.pipeline import _load_lower_from, layer_spec
        from rl.learn.validation import eval_scenes

        scenario = cfg.training_scenario(Scenario())  # as train_pipeline trains
        lower: dict = {}
        shipped = ROOT / "results" / "policy"
        for k in range(1, layer):
            lower[k] = _load_lower_from(shipped, k)
        if layer == 3 and cfg.shaping:
            from rl.bpnet import BpNet

            lower["bpnet"] = BpNet.load(shipped / "bpnet")
        spec = layer_spec(layer, out, scenario, cfg, lower)
        kwargs = dict(spec.model_kwargs, tensorboard_log=None)
        self.name, self.layer, self.spec = name, layer, spec
        self.model = spec.algo(env=spec.make_env(), **kwargs)
        if spec.init is not None:
            spec.init(self.model)
        self.val_env, self.scenes = spec.make_env(), eval_scenes(scenario, cfg.eval_episodes)
        self.steps, self.wall, self.cpu = 0, 0.0, 0.0
        self.curve: list[dict] = []

    def train(self, n: int) -> None:
        w0, c0 = time.perf_counter(), time.process_time()
        self.model.learn(n, reset_num_timesteps=self.steps == 0, progress_bar=False)
        self.wall += time.perf_counter() - w0
        self.cpu += time.process_time() - c0
        self.steps += n

    def validate(self) -> dict:
        from rl.layers import frozen
        from rl.learn.validation import evaluate_layer

        row = evaluate_layer(self.val_env, frozen(self.model), self.scenes, self.layer)
        manip = row["manip_time"]
        row = {
            "step": self.steps,
            "success": row["success"],
            "return": round(row["return"], 3),
            "manip_time": None if manip is None else round(manip, 3),
        }
        self.curve.append(row)
        return row

    def result(self) -> dict:
        return {
            "steps": self.steps,
            "wall_s": round(self.wall, 1),
            "cpu_s": round(self.cpu, 1),
            "steps_per_s": round(self.steps / self.wall, 2),
            "steps_per_cpu_s": round(self.steps / self.cpu, 2),
            "final_success": self.curve[-1]["success"],
            "best_success": max(r["success"] for r in self.curve),
            "curve": self.curve,
        }


def write_record(path: Path, record: dict) -> None:
    """A benchmark's JSON record, written through a temporary file (its folder made)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(path)
    print(f"wrote {path}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--layer", type=int, choices=[1, 2, 3], default=1)
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--chunk", type=int, default=2_000)
    ap.add_argument("--seed", type=int, default=41)
    ap.add_argument("--execution", choices=["ours", "none"], default="ours")
    ap.add_argument("--candidate", default="train_freq=4,gradient_steps=2")
    ap.add_argument("--out", default=str(ROOT / "out" / "bench" / "train_throughput"))
    ap.add_argument("--record", default=str(ROOT / "benchmarks" / "train_throughput.json"))
    args = ap.parse_args(argv)
    if args.steps < 1 or args.chunk < 1:
        raise SystemExit("--steps and --chunk must be positive")

    import torch

    from rl.learn.config import TrainConfig

    torch.set_num_threads(1)
    candidate = _parse_candidate(args.candidate)
    budget = [args.steps] * 3
    base = TrainConfig(
        seed=args.seed, steps_per_layer=budget, workers=1, execution=args.execution
    ).validate()
    configs = {"today": base, "candidate": dc.replace(base, **candidate).validate()}
    learners = [Learner(n, args.layer, c, Path(args.out) / n) for n, c in configs.items()]
    print(f"layer {args.layer}, {args.steps} steps in chunks of {args.chunk}, seed {args.seed}, "
          f"execution {args.execution}; candidate {candidate}", flush=True)  # fmt: skip
    done = 0
    while done < args.steps:
        n = min(args.chunk, args.steps - done)
        for learner in learners:
            learner.train(n)
            row = learner.validate()
            rate = learner.steps / learner.wall
            grasp = "" if row["manip_time"] is None else f", grasp time {row['manip_time']:.2f} s"
            print(f"  {learner.name:>9}: step {learner.steps}, validation success "
                  f"{row['success']:.2f}, return {row['return']:.2f}{grasp}, {rate:.1f} steps/s",
                  flush=True)  # fmt: skip
        done += n
    results = {learner.name: learner.result() for learner in learners}
    today, cand = results["today"], results["candidate"]
    ratio = cand["steps_per_s"] / today["steps_per_s"]
    cpu_ratio = cand["steps_per_cpu_s"] / today["steps_per_cpu_s"]
    print(f"\nenvironment steps/s: candidate {ratio:.2f} x today's (CPU time: {cpu_ratio:.2f} x)")
    for name, r in results.items():
        print(f"  {name:>9}: {r['steps_per_s']:.1f} steps/s ({r['steps_per_cpu_s']:.1f} per CPU "
              f"s), final validation success {r['final_success']:.2f} (best "
              f"{r['best_success']:.2f})")  # fmt: skip
    record = {
        "command": "python benchmarks/train_throughput.py " + " ".join(sys.argv[1:]),
        "layer": args.layer,
        "execution": args.execution,
        "candidate": candidate,
        "results": results,
        "steps_per_s_ratio": round(ratio, 3),
        "steps_per_cpu_s_ratio": round(cpu_ratio, 3),
    }
    write_record(Path(args.record), record)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
