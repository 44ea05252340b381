"""The shared evaluation harness: every method on the same, paired scenes (paper Table I).

Scenes are sampled once from the seed; every method runs on every scene in the same stepped
scene with the same time model, limits, collisions and noise. Writes ``summary.json``,
``episodes.csv`` and ``table.md`` to the output folder (atomically).

Everything written is a function of the arguments, except ``plan_compute_s`` (wall-clock
planning time) and, with ``--backend simulator``, ``realtime_factor``, which are reported as
measured.
"""

import csv
import dataclasses as dc
import io
import json
import math
import multiprocessing as mp
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from drake_mm.config import Scenario
from drake_mm.methods import (
    ROW_DEFAULTS,
    ROW_FIELDS,
    MethodContext,
    MethodSpec,
    get_bound,
    get_method,
    registered_methods,
)
from drake_mm.scenes import Scene, sample_scenes

NOISE_LEVELS = {"paper": 1.0, "none": 0.0}
BOUND_FIELDS = ("bound_nav_time", "bound_manip_time", "bound_total_time")


@dc.dataclass
class EvaluationConfig:
    """Arguments of one evaluation run.

    Attributes:
        methods: Registered method names (see :func:`drake_mm.methods.registered_methods`).
        episodes: Scenes, sampled once from ``seed`` and shared by every method.
        noise: ``paper``, ``none`` or a number: the scale of the paper's noise.
        policies: Policy folder per method name (methods that take one); others use their
            shipped policy.
        trust_pickle: Let learned methods load SB3 ``.zip`` policies (pickle) of those folders.
        workers: Processes (``local``) or Ray actors (``ray``), capped at the work items and
            at the CPUs (this process's usable ones; the Ray cluster's), with a note on
            stderr (:func:`drake_mm.distributed.cap_workers`).
        engine: ``local`` (this process, or ``workers`` processes) or ``ray`` (``workers``
            Ray actors on a local cluster, or the cluster at ``address``). Every engine gives
            the same rows: each episode depends on its method and scene only.
        allow_unauthenticated_ray: Start a local Ray cluster even when ``RAY_AUTH_MODE`` turns
            its token authentication off.
        backend: ``stepped`` (the stepped scene) or ``simulator`` (each method as a controller
            in Drake's Simulator, :mod:`drake_mm.sim`; the rows gain
            :data:`drake_mm.sim.episode.SIM_FIELDS`, the tracking errors).
    """

    methods: list[str]
    episodes: int
    seed: int
    noise: str = "paper"
    replan: bool = True
    workers: int = 1
    policies: dict[str, str] = dc.field(default_factory=dict)
    trust_pickle: bool = False
    engine: str = "local"
    address: str | None = None
    allow_unauthenticated_ray: bool = False
    backend: str = "stepped"


#: Values of ``EvaluationConfig.backend`` (``drake-mm evaluate --backend``).
BACKENDS = ("stepped", "simulator")


def check_backend(backend: str, methods: Sequence[str]) -> None:
    """Raises ValueError for an unknown backend, or a method the simulator has no controller
    for (naming those it has)."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; use {' or '.join(BACKENDS)}")
    if backend == "simulator":
        from drake_mm.sim.controllers import get_controller

        for m in methods:
            get_controller(m)


def known_methods() -> list[str]:
    return list(registered_methods())


def check_methods(methods: Sequence[str]) -> list[str]:
    """Normalised method names; raises ValueError naming unknown or repeated ones."""
    names = [m.strip().lower() for m in methods if m.strip()]
    if not names:
        raise ValueError(f"no method given; registered: {', '.join(known_methods())}")
    for n in names:
        get_method(n)  # raises, listing the registered methods
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"method(s) given more than once: {', '.join(dup)}")
    return names


def noise_scale(noise: str | float) -> float:
    """The noise scale of ``paper`` (1), ``none`` (0) or a non-negative number."""
    if isinstance(noise, str) and noise in NOISE_LEVELS:
        return NOISE_LEVELS[noise]
    try:
        value = float(noise)
    except (TypeError, ValueError):
        raise ValueError(
            f"unknown noise level {noise!r}; use paper, none or a scale >= 0 of the paper's"
        ) from None
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"noise scale must be a finite number >= 0, got {noise!r}")
    return value


class _Runner:
    """The methods of one process, built from their specs."""

    def __init__(
        self,
        scenario: Scenario,
        scale: float,
        replan: bool,
        specs: Sequence[MethodSpec],
        policies: dict[str, str],
        trust_pickle: bool = False,
        cache: dict | None = None,
        backend: str = "stepped",
    ):
        cache = {} if cache is None else cache
        self.methods: dict[str, Any] = {}
        self.fields: tuple[str, ...] = ROW_FIELDS
        if backend == "simulator":
            from drake_mm.sim.episode import SIM_FIELDS

            self.fields = ROW_FIELDS + SIM_FIELDS
        for spec in specs:
            mc = MethodContext(
                scenario=scenario,
                noise_scale=scale,
                replan=replan,
                policy=policies.get(spec.name),
                cache=cache,
                trust_pickle=trust_pickle,
            )
            if backend == "simulator":
                from drake_mm.sim.episode import SimulatedMethod

                self.methods[spec.name] = SimulatedMethod(spec.name, mc)
            else:
                self.methods[spec.name] = spec.build(mc)

    def run(self, method: str, scene: Scene) -> dict:
        row = {**ROW_DEFAULTS, **self.methods[method].run(scene)}
        missing = [k for k in self.fields if k not in row]
        if missing:
            raise RuntimeError(f"method {method!r} returned a row without {missing}")
        return {k: row[k] for k in self.fields}


_RUNNER: _Runner | None = None


def _init(
    scenario, scale, replan, specs, policies, trust_pickle=False, backend="stepped", cache=None
) -> None:
    global _RUNNER
    _RUNNER = _Runner(scenario, scale, replan, specs, policies, trust_pickle, cache, backend)


def _work(item: tuple[str, Scene]) -> dict:
    assert _RUNNER is not None
    return _RUNNER.run(*item)


class _RayEpisodes:
    """A Ray actor holding one runner (built once, like a pool worker)."""

    def __init__(self, *init):
        import torch

        torch.set_num_threads(1)
        _init(*init)

    def run(self, items: list) -> list[dict]:
        return [_work(item) for item in items]


def _ray_rows(cfg: EvaluationConfig, init: tuple, items: list):
    """Rows of ``items`` from ``cfg.workers`` Ray actors (of one CPU each, no more than the
    cluster's CPUs and the chunks of work: more could never all be scheduled), yielded in the
    order of ``items``."""
    from drake_mm.distributed import cap_workers, cluster_cpus, start_ray

    ray = start_ray(cfg.address, allow_unauthenticated=cfg.allow_unauthenticated_ray)
    chunks = [items[i : i + 8] for i in range(0, len(items), 8)]
    n = cap_workers(
        cfg.workers, items=len(chunks), cpus=cluster_cpus(ray), cpus_are="CPUs of the Ray cluster"
    )
    actor = ray.remote(num_cpus=1)(_RayEpisodes)
    actors = [actor.remote(*init) for _ in range(n)]
    pending: dict = {}
    free = list(actors)
    done: dict[int, list[dict]] = {}
    nxt = 0
    try:
        for k, chunk in enumerate(chunks):
            if not free:
                ready, _ = ray.wait(list(pending), num_returns=1)
                j, a = pending.pop(ready[0])
                done[j] = ray.get(ready[0])
                free.append(a)
            a = free.pop()
            pending[a.run.remote(chunk)] = (k, a)
            while nxt in done:
                yield from done.pop(nxt)
                nxt += 1
        for ref, (j, _) in pending.items():
            done[j] = ray.get(ref)
        while nxt in done:
            yield from done.pop(nxt)
            nxt += 1
    finally:
        for a in actors:
            ray.kill(a)


def _stats(values: list[float]) -> dict:
    v = np.array([x for x in values if math.isfinite(x)])
    if len(v) == 0:
        return {"mean": None, "std": None}
    return {"mean": round(float(v.mean()), 6), "std": round(float(v.std()), 6)}


def policy_grasp_share(rows: list[dict]) -> float | None:
    """The share of a learned method's grasps that its policy decided (the others were fired
    by an execution rule); None for methods whose grasps no policy decides (planners)."""
    by = [r.get("grasp_by", "") for r in rows]
    policy, rule = by.count("policy"), by.count("rule")
    return round(policy / (policy + rule), 6) if policy + rule else None


def summarise(rows: list[dict], methods: list[str]) -> dict:
    """Per-method statistics; times over successful episodes, success rate over all.

    When the rows carry ``bound_total_time``, ``ratio_to_bound`` is the mean over successful
    episodes of total_time / bound_total_time.
    """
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
        out[m]["policy_grasp_share"] = policy_grasp_share(rs)
        if rs and "bound_total_time" in rs[0]:
            ratios = [r["total_time"] / r["bound_total_time"] for r in ok]
            out[m]["ratio_to_bound"] = _stats(ratios)
    return out


def tracking_summary(rows: list[dict], methods: list[str]) -> dict:
    """Per method, the mean and largest per-episode tracking errors of a simulator run (base
    in m, arm in rad) and the mean real-time factor."""
    out = {}
    for m in methods:
        rs = [r for r in rows if r["method"] == m]
        base = [r["track_base_max"] for r in rs]
        arm = [r["track_arm_max"] for r in rs]
        out[m] = {
            "track_base_mean": float(np.mean(base)),
            "track_base_max": float(np.max(base)),
            "track_arm_mean": float(np.mean(arm)),
            "track_arm_max": float(np.max(arm)),
            "realtime_factor_mean": float(np.nanmean([r["realtime_factor"] for r in rs])),
        }
    return out


def summarise_bound(bounds: list[dict]) -> dict:
    """The bound's statistics over every scene, in a method's layout (success is 1 by
    definition: every scene sampled has a valid base pose)."""
    return {
        "episodes": len(bounds),
        "nav_time": _stats([b["bound_nav_time"] for b in bounds]),
        "manip_time": _stats([b["bound_manip_time"] for b in bounds]),
        "total_time": _stats([b["bound_total_time"] for b in bounds]),
        "ratio_to_bound": {"mean": 1.0, "std": 0.0},
    }


def table_markdown(summary: dict) -> str:
    """Table I layout: navigation, manipulation, total time (s), success rate (%) and, with a
    bound, the mean ratio of each method's total time to its scene's bound."""
    has_bound = summary.get("bound") is not None
    head = (
        "| Method | Navigation time (s) | Manipulation time (s) | Total time (s) | "
        "Success rate (%) |"
    )
    rule = "|---|---|---|---|---|"
    if has_bound:
        head += " Total / bound |"
        rule += "---|"
    lines = [head, rule]

    def pm(d):
        return "–" if d["mean"] is None else f"{d['mean']:.2f} ± {d['std']:.2f}"

    def row(name: str, s: dict, success: str) -> str:
        total = "–" if s["total_time"]["mean"] is None else f"{s['total_time']['mean']:.2f}"
        line = f"| {name} | {pm(s['nav_time'])} | {pm(s['manip_time'])} | {total} | {success} |"
        if has_bound:
            r = s.get("ratio_to_bound", {}).get("mean")
            line += " – |" if r is None else f" {r:.3f} |"
        return line

    for m, s in summary["methods"].items():
        lines.append(row(m.upper(), s, f"{100 * s['success_rate']:.2f}"))
    if has_bound:
        lines.append(row("BOUND", summary["bound"], "–"))
    c = summary["config"]
    lines.append("")
    lines.append(
        f"{c['episodes']} paired scenes (seed {c['seed']}), noise: {c['noise']}, "
        f"re-planning: {'on' if c['replan'] else 'off'}. Times are means ± std over "
        "successful episodes"
        + (
            "; BOUND is the per-scene lower bound (over all scenes) and Total / bound the "
            "mean ratio of a method's total time to its scene's bound."
            if has_bound
            else "."
        )
    )
    return "\n".join(lines) + "\n"


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def check_out_dir(out: Path) -> Path:
    """Checks, before any episode runs, that ``out`` is (or can be created as) a writable
    folder; leaves nothing behind. Writability is tried, not asked: an unnamed temporary
    file is created in the nearest existing folder (``os.access`` says yes to root even where
    nothing can be created, e.g. in ``/proc``).

    Raises:
        OSError: naming the path, when it or its nearest existing parent is a file or cannot
            be written.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"--out {out} exists and is not a folder")
    parent = out
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise NotADirectoryError(f"--out {out}: {parent} is not a folder")
    try:
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as e:
        why = e.strerror or type(e).__name__
        raise PermissionError(
            f"--out {out} cannot be written ({parent} is not writable: {why})"
        ) from None
    return out


class LogProgress:
    """Progress for a log (stderr not a terminal, where tqdm's bars would be cursor codes):
    one plain line each time another tenth of the episodes is done, with the elapsed time and
    an ETA for the whole evaluation."""

    def __init__(self, total: int, label: str, stream=None, parts: int = 10):
        self.total, self.label, self.parts = total, label, parts
        self.stream = sys.stderr if stream is None else stream
        self.done, self.part, self.t0 = 0, 0, time.perf_counter()

    def update(self, n: int = 1) -> None:
        self.done += n
        part = self.done * self.parts // self.total
        if part <= self.part:
            return
        self.part = part
        elapsed = time.perf_counter() - self.t0
        eta = elapsed * (self.total - self.done) / self.done
        print(
            f"{self.label}: {self.done}/{self.total} episodes ({100 * self.done // self.total} %),"
            f" {_clock(elapsed)} elapsed, ETA {_clock(eta)}",
            file=self.stream,
            flush=True,
        )


def _clock(seconds: float) -> str:
    m, s = divmod(round(seconds), 60)
    return f"{m // 60}:{m % 60:02d}:{s:02d}" if m >= 60 else f"{m}:{s:02d}"


def evaluate(
    cfg: EvaluationConfig, scenario: Scenario, out: Path | None = None, progress: bool = True
) -> dict:
    """Runs every method on the same scenes and (optionally) writes the three outputs.

    Returns:
        The summary dictionary (also written as ``summary.json``).
    """
    from tqdm import tqdm

    methods = check_methods(cfg.methods)
    specs = [get_method(m) for m in methods]
    scale = noise_scale(cfg.noise)
    if cfg.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {cfg.episodes}")
    if cfg.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {cfg.workers}")
    from drake_mm.distributed import cap_workers, check_engine

    check_engine(cfg.engine)
    check_backend(cfg.backend, methods)
    if cfg.address and cfg.engine != "ray":
        raise ValueError("--address joins a Ray cluster; add --engine ray")
    if cfg.engine == "ray" and not cfg.address:
        from drake_mm.distributed import check_local_auth

        check_local_auth(cfg.allow_unauthenticated_ray)  # before any work
    for name in cfg.policies:
        spec = get_method(name)
        if name not in methods:
            raise ValueError(f"--policy given for {name!r}, which is not among --methods")
        if not spec.takes_policy:
            raise ValueError(f"method {name!r} takes no policy folder")
    if out is not None:
        out = check_out_dir(out)
    # Fail early (a missing policy, ...) and build shared caches (the IRM) in this process; the
    # policies the checks load are the ones this process's methods then run (loaded once).
    cache: dict = {}
    for spec in specs:
        if spec.check is not None:
            policy = cfg.policies.get(spec.name)
            mc = MethodContext(
                scenario=scenario,
                noise_scale=scale,
                replan=cfg.replan,
                policy=policy,
                cache=cache,
                trust_pickle=cfg.trust_pickle,
            )
            spec.check(mc)
    scenes = sample_scenes(scenario.sampler, cfg.episodes, cfg.seed)
    bound_spec = get_bound()
    bounds = None
    bars_on = progress and sys.stderr.isatty()
    if bound_spec is not None:
        bound_of = bound_spec.build(scenario)
        bounds = [bound_of(sc) for sc in tqdm(scenes, desc="bound", disable=not bars_on)]
    items = [(m, s) for s in scenes for m in methods]
    bars = {
        m: tqdm(
            total=len(scenes),
            desc=f"{m:>8}",
            unit="episode",
            disable=not bars_on,
            position=i,
            leave=True,
            mininterval=0.5,  # one bar per method: each refresh redraws them all
        )
        for i, m in enumerate(methods)
    }
    log = LogProgress(len(items), f"evaluate {','.join(methods)}") if progress else None

    def count(row: dict) -> None:
        bars[row["method"]].update()
        if log is not None and not bars_on:
            log.update()

    rows: list[dict] = []
    init = (scenario, scale, cfg.replan, specs, dict(cfg.policies), cfg.trust_pickle, cfg.backend)
    try:
        if cfg.engine == "ray":
            for row in _ray_rows(cfg, init, items):
                rows.append(row)
                count(row)
        elif (workers := cap_workers(cfg.workers, items=len(items))) == 1:
            _init(*init, cache=cache)
            results = map(_work, items)
            for row in results:
                rows.append(row)
                count(row)
        else:
            ctx = mp.get_context("spawn")
            with ctx.Pool(workers, initializer=_init, initargs=init) as pool:
                for row in pool.imap(_work, items, chunksize=4):
                    rows.append(row)
                    count(row)
    finally:
        for b in bars.values():
            b.close()
    if bounds is not None:
        by_scene = {sc.index: b for sc, b in zip(scenes, bounds)}
        for r in rows:
            r.update(by_scene[r["scene"]])
    summary = {
        "methods": summarise(rows, methods),
        "bound": summarise_bound(bounds) if bounds is not None else None,
        "config": {
            "methods": methods,
            "episodes": cfg.episodes,
            "seed": cfg.seed,
            "noise": cfg.noise,
            "noise_scale": scale,
            "replan": cfg.replan,
            "max_replans": scenario.planners.max_replans,
            "dt": scenario.control.dt,
            "horizon": scenario.control.horizon,
            "arm_velocity_max": scenario.arm.velocity_limits().tolist(),
            "arm_acceleration_max": scenario.arm.acceleration_limits().tolist(),
            "policies": dict(cfg.policies),
            "backend": cfg.backend,
        },
    }
    if cfg.backend == "simulator":
        summary["tracking"] = tracking_summary(rows, methods)
    if out is not None:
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
