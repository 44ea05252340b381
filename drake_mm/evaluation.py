"""The shared evaluation harness: every method on the same, paired scenes (paper Table I).

Scenes are sampled once from the seed; every method runs on every scene in the same stepped
scene with the same time model, limits, collisions and noise. Writes ``summary.json``,
``episodes.csv`` and ``table.md`` to the output folder (atomically).

Everything written is a function of the arguments, except ``plan_compute_s`` (wall-clock
planning time), which is reported as measured.
"""

import csv
import dataclasses as dc
import io
import json
import math
import multiprocessing as mp
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from drake_mm.config import Scenario
from drake_mm.scenes import Scene, sample_scenes

PLANNING_METHODS = ("pbp", "mdi", "mni", "mnmm")
LEARNED_METHODS = ("ours",)
NOISE_LEVELS = {"paper": 1.0, "none": 0.0}


@dc.dataclass
class EvaluationConfig:
    """Arguments of one evaluation run."""

    methods: list[str]
    episodes: int
    seed: int
    noise: str = "paper"
    replan: bool = True
    workers: int = 1
    policy: str | None = None  # folder of the layered policy ("ours"); None: the shipped one


def known_methods() -> list[str]:
    return list(PLANNING_METHODS) + list(LEARNED_METHODS)


def check_methods(methods: Sequence[str]) -> list[str]:
    """Normalised method names; raises ValueError naming unknown ones and the known ones."""
    names = [m.strip().lower() for m in methods if m.strip()]
    unknown = [m for m in names if m not in known_methods()]
    if unknown or not names:
        raise ValueError(
            f"unknown method(s) {unknown or methods}; known: {', '.join(known_methods())}"
        )
    return names


class _Runner:
    """Everything one process needs to run episodes of any method."""

    def __init__(
        self,
        scenario: Scenario,
        noise_scale: float,
        replan: bool,
        methods: Sequence[str] = PLANNING_METHODS,
        policy: str | None = None,
    ):
        from drake_mm.noise import PoseNoiseModel
        from drake_mm.station import make_station
        from drake_mm.stepped import SteppedScene
        from optimization.executor import Executor
        from optimization.irm import load_or_build_irm
        from optimization.planners import PlanningContext, make_planner

        station = make_station(scenario)
        irm = load_or_build_irm(scenario, progress=False)
        self.ctx = PlanningContext.create(station, irm)
        noise = PoseNoiseModel.from_config(scenario.noise, noise_scale)
        self.executor = Executor(self.ctx, SteppedScene(station, noise), replan=replan)
        self.planners = {m: make_planner(m, self.ctx) for m in PLANNING_METHODS}
        self.policy = None
        if "ours" in methods:
            from rl.envs import PreGraspEnv
            from rl.policy import DEFAULT_POLICY, LayeredPolicy

            self.policy = LayeredPolicy(policy or DEFAULT_POLICY)
            self.env = PreGraspEnv(scenario, noise_scale=noise_scale)

    def run(self, method: str, scene: Scene) -> dict:
        if method == "ours":
            from rl.policy import run_policy_episode

            assert self.policy is not None, "the runner was built without 'ours'"
            return run_policy_episode(self.env, self.policy, scene)
        return self.executor.run(self.planners[method], scene).row()


_RUNNER: _Runner | None = None


def _init(
    scenario: Scenario,
    noise_scale: float,
    replan: bool,
    methods: Sequence[str] = PLANNING_METHODS,
    policy: str | None = None,
) -> None:
    global _RUNNER
    _RUNNER = _Runner(scenario, noise_scale, replan, methods, policy)


def _work(item: tuple[str, Scene]) -> dict:
    assert _RUNNER is not None
    return _RUNNER.run(*item)


def _stats(values: list[float]) -> dict:
    v = np.array([x for x in values if math.isfinite(x)])
    if len(v) == 0:
        return {"mean": None, "std": None}
    return {"mean": round(float(v.mean()), 6), "std": round(float(v.std()), 6)}


def summarise(rows: list[dict], methods: list[str]) -> dict:
    """Per-method statistics; times over successful episodes, success rate over all."""
    out = {}
    for m in methods:
        rs = [r for r in rows if r["method"] == m]
        ok = [r for r in rs if r["success"]]
        out[m] = {
            "episodes": len(rs),
            "success_rate": round(len(ok) / len(rs), 6) if rs else None,
            "nav_time": _stats([r["nav_time"] for r in ok]),
            "manip_time": _stats([r["manip_time"] for r in ok]),
            "total_time": _stats([r["total_time"] for r in ok]),
            "replans": {
                "mean": round(float(np.mean([r["replans"] for r in rs])), 6) if rs else None
            },
            "plan_compute_s": {
                "mean": round(float(np.mean([r["plan_compute_s"] for r in rs])), 6) if rs else None
            },
            "failures": {
                f: sum(1 for r in rs if r["failure"] == f)
                for f in sorted({r["failure"] for r in rs if r["failure"]})
            },
        }
    return out


def table_markdown(summary: dict) -> str:
    """Table I layout: navigation, manipulation, total time (s) and success rate (%)."""
    lines = [
        "| Method | Navigation time (s) | Manipulation time (s) | Total time (s) | "
        "Success rate (%) |",
        "|---|---|---|---|---|",
    ]
    for m, s in summary["methods"].items():

        def pm(d):
            return "–" if d["mean"] is None else f"{d['mean']:.2f} ± {d['std']:.2f}"

        total = "–" if s["total_time"]["mean"] is None else f"{s['total_time']['mean']:.2f}"
        lines.append(
            f"| {m.upper()} | {pm(s['nav_time'])} | {pm(s['manip_time'])} | {total} | "
            f"{100 * s['success_rate']:.2f} |"
        )
    c = summary["config"]
    lines.append("")
    lines.append(
        f"{c['episodes']} paired scenes (seed {c['seed']}), noise: {c['noise']}, "
        f"re-planning: {'on' if c['replan'] else 'off'}. Times are means ± std over "
        "successful episodes."
    )
    return "\n".join(lines) + "\n"


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    tmp.replace(path)


def evaluate(
    cfg: EvaluationConfig, scenario: Scenario, out: Path | None = None, progress: bool = True
) -> dict:
    """Runs every method on the same scenes and (optionally) writes the three outputs.

    Returns:
        The summary dictionary (also written as ``summary.json``).
    """
    from tqdm import tqdm

    methods = check_methods(cfg.methods)
    if cfg.noise not in NOISE_LEVELS:
        raise ValueError(f"unknown noise level {cfg.noise!r}; known: {', '.join(NOISE_LEVELS)}")
    if cfg.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {cfg.episodes}")
    scale = NOISE_LEVELS[cfg.noise]
    # Build (or load) the IRM once here so the workers only read the cache.
    from optimization.irm import load_or_build_irm

    load_or_build_irm(scenario, progress=progress)
    if "ours" in methods:  # fail early, with the checkpoint's name, before any work
        from rl.policy import DEFAULT_POLICY, LayeredPolicy

        LayeredPolicy(cfg.policy or DEFAULT_POLICY)
    scenes = sample_scenes(scenario.sampler, cfg.episodes, cfg.seed)
    items = [(m, s) for s in scenes for m in methods]
    bar = tqdm(total=len(items), desc="evaluate", unit="episode", disable=not progress)
    rows: list[dict] = []
    if cfg.workers <= 1:
        _init(scenario, scale, cfg.replan, methods, cfg.policy)
        for it in items:
            rows.append(_work(it))
            bar.update()
    else:
        ctx = mp.get_context("spawn")
        with ctx.Pool(
            cfg.workers,
            initializer=_init,
            initargs=(scenario, scale, cfg.replan, methods, cfg.policy),
        ) as pool:
            for row in pool.imap(_work, items, chunksize=4):
                rows.append(row)
                bar.update()
    bar.close()
    summary = {
        "methods": summarise(rows, methods),
        "config": {
            "methods": methods,
            "episodes": cfg.episodes,
            "seed": cfg.seed,
            "noise": cfg.noise,
            "replan": cfg.replan,
            "max_replans": scenario.planners.max_replans,
            "dt": scenario.control.dt,
            "horizon": scenario.control.horizon,
        },
    }
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        _write_atomic(out / "summary.json", json.dumps(summary, indent=2) + "\n")
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
        writer.writeheader()
        for r in rows:
            writer.writerow({k: (f"{v:.6f}" if isinstance(v, float) else v) for k, v in r.items()})
        _write_atomic(out / "episodes.csv", buf.getvalue())
        _write_atomic(out / "table.md", table_markdown(summary))
    return summary
