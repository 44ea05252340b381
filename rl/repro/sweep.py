"""Multi-seed training sweeps: every (method, seed) one trial, on Ray or one after another.

A trial is one ``drake-mm train --method M --seed K --out DIR/M/seedK --resume`` process, so
it writes the usual training outputs, resumes from its own checkpoints when run again, and
stops cleanly (checkpoint first) on SIGINT / SIGTERM. With ``engine="ray"`` each trial is a
Ray task of ``cpus_per_trial`` CPUs on the cluster of ``address`` (a local one on this machine
by default); every node must see ``DIR`` (a shared file system) — the trial writes there.
With ``engine="local"`` the same trials run one after another in this machine's processes.

A finished trial (every stage's ``done.json`` present) is skipped; an interrupted one resumes;
a failed one is reported with its error and the others go on. Afterwards
``DIR/curves.csv`` (per method, stage and environment step: mean, min, max of validation
success and return over the seeds) and ``DIR/fig5.png`` (the paper's Fig. 5) are written from
whatever curves exist, and ``DIR/sweep.json`` records every trial.
"""

from __future__ import annotations

import csv
import dataclasses as dc
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from drake_mm.viz.palette import figure_styles
from rl.hrl_cl import STAGE_ACTIONS, stage_budgets, stage_names
from rl.learn.runfiles import write_run_curve

SWEEP_METHODS = ("ours", "ours-3j", "hrl", "cl")


def parse_seeds(text: str) -> list[int]:
    """``0-4`` or ``0,2,7`` (or a mix: ``0-2,9``) as a sorted list of distinct seeds."""
    import re

    seeds: set[int] = set()
    for part in str(text).split(","):
        part = part.strip()
        if m := re.fullmatch(r"(\d+)-(\d+)", part):
            a, b = int(m[1]), int(m[2])
            if b < a:
                raise ValueError(f"--seeds range {part!r} runs backwards")
            seeds.update(range(a, b + 1))
        elif re.fullmatch(r"\d+", part):
            seeds.add(int(part))
        else:
            raise ValueError(f"--seeds must look like 0-4 or 0,2,7; got {text!r}")
    if not seeds or max(seeds) >= 2**31:
        raise ValueError(f"--seeds must be non-negative integers below 2^31; got {text!r}")
    return sorted(seeds)


@dc.dataclass
class Trial:
    method: str
    seed: int
    folder: Path

    @property
    def name(self) -> str:
        return f"{self.method}/seed{self.seed}"


def trial_done(folder: Path, method: str) -> bool:
    """Whether every stage of the trial finished (the train command would skip them all)."""
    return (folder / "train.json").exists() and all(
        (folder / s / "done.json").exists() for s in stage_names(method)
    )


def _die_with_parent() -> None:  # pragma: no cover (runs in the child before exec)
    """The trial gets SIGTERM when the process that started it dies (a killed Ray worker):
    it writes its checkpoint and stops instead of training on unseen."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:  # no glibc (not Linux): the trial then outlives a killed worker
        return


def run_trial(command: list[str], folder: str) -> dict:
    """Runs one trial's ``train`` command, its output appended to ``folder/train.log``."""
    folder_p = Path(folder)
    log = folder_p / "train.log"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    try:
        folder_p.mkdir(parents=True, exist_ok=True)
        with open(log, "a") as f:
            f.write(f"$ {' '.join(command)}\n")
            f.flush()
            rc = subprocess.call(
                command, stdout=f, stderr=subprocess.STDOUT, env=env, preexec_fn=_die_with_parent
            )
    except OSError as e:  # the trial's folder cannot be written: this trial fails, not all
        return {"returncode": -1, "wall_s": time.perf_counter() - t0, "error": str(e)}
    wall = time.perf_counter() - t0
    error = ""
    if rc != 0:
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
        error = lines[-1] if lines else f"exit status {rc}"
    return {"returncode": rc, "wall_s": wall, "error": error}


def trial_command(trial: Trial, train_flags: list[str]) -> list[str]:
    return [
        sys.executable,
        "-m",
        "drake_mm.cli",
        "train",
        "--method",
        trial.method,
        "--seed",
        str(trial.seed),
        "--out",
        str(trial.folder),
        "--resume",
        "--workers",
        "1",  # a trial has one CPU
        *train_flags,
    ]


def sweep(
    methods: list[str],
    seeds: list[int],
    out: Path,
    *,
    engine: str = "local",
    address: str | None = None,
    cpus_per_trial: int = 1,
    train_flags: dict[str, list[str]] | None = None,
    steps_per_layer: list[int] | None = None,
    progress: bool = True,
    collect_only: bool = False,
    allow_unauthenticated_ray: bool = False,
) -> dict:
    """Runs (or resumes, or skips) every trial, then aggregates; returns ``sweep.json``'s
    content.

    Args:
        train_flags: Extra ``train`` flags per method (budget, validation, scenario).
        steps_per_layer: The budget the trials use (for Fig. 5's stage transitions).
        collect_only: Run no trial; only write curves.csv, fig5.png and sweep.json from what
            the trials have written so far (unfinished ones marked ``not finished``).
        cpus_per_trial: CPUs of a trial's Ray task, capped at the cluster's CPUs (a larger
            task could never be scheduled), with a note.
        allow_unauthenticated_ray: Start a local Ray cluster even when ``RAY_AUTH_MODE`` turns
            its token authentication off.
    """
    from tqdm import tqdm

    for m in methods:
        if m not in SWEEP_METHODS:
            raise ValueError(f"unknown sweep method {m!r}; choose from {', '.join(SWEEP_METHODS)}")
    if cpus_per_trial < 1:
        raise ValueError(f"--cpus-per-trial must be >= 1, got {cpus_per_trial}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    flags = train_flags or {}
    # Seed by seed (every method of seed 0 first): partial results cover every method.
    trials = [Trial(m, s, out / m / f"seed{s}") for s in seeds for m in methods]
    status: dict[str, dict] = {}
    todo = []
    for t in trials:
        if trial_done(t.folder, t.method):
            status[t.name] = {"status": "done before", "returncode": 0, "wall_s": 0.0}
            print(f"{t.name}: finished before; skipped")
        elif collect_only:
            status[t.name] = {"status": "not finished", "returncode": None, "wall_s": 0.0}
        else:
            todo.append(t)
    if engine == "ray" and not address and todo:
        from drake_mm.distributed import check_local_auth

        check_local_auth(allow_unauthenticated_ray)  # before any trial and any progress bar
    t0 = time.perf_counter()
    bar = tqdm(
        total=len(todo), desc="sweep", unit="trial", disable=not progress or not todo, leave=True
    )

    def finished(t: Trial, res: dict) -> None:
        ok = res["returncode"] == 0
        state = "ok" if ok else ("interrupted" if res["returncode"] == 130 else "failed")
        status[t.name] = {"status": state, **res}
        line = f"{t.name}: {state} in {res['wall_s'] / 60:.1f} min"
        if not ok:
            line += f" ({res['error']}; log: {t.folder / 'train.log'})"
        bar.write(line)
        bar.update()

    try:
        if engine == "ray" and todo:
            from drake_mm.distributed import cap_workers, cluster_cpus, start_ray

            ray = start_ray(address, allow_unauthenticated=allow_unauthenticated_ray)
            cpus_per_trial = cap_workers(
                cpus_per_trial,
                cpus=cluster_cpus(ray),
                cpus_are="CPUs of the Ray cluster",
                what="--cpus-per-trial",
            )
            remote = ray.remote(num_cpus=cpus_per_trial, max_retries=0)(run_trial)
            pending = {
                remote.remote(trial_command(t, flags.get(t.method, [])), str(t.folder)): t
                for t in todo
            }
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                t = pending.pop(ready[0])
                try:
                    res = ray.get(ready[0])
                except Exception as e:  # the task itself died (worker lost, ...)
                    res = {"returncode": -1, "wall_s": 0.0, "error": f"Ray task failed: {e}"}
                finished(t, res)
        else:
            for t in todo:
                finished(t, run_trial(trial_command(t, flags.get(t.method, [])), str(t.folder)))
    except KeyboardInterrupt:
        bar.write("sweep: interrupted; running trials wrote their checkpoints (run it again)")
        raise
    finally:
        bar.close()
    record = {
        "methods": methods,
        "seeds": seeds,
        "engine": engine,
        "address": address,
        "cpus_per_trial": cpus_per_trial,
        "wall_s": time.perf_counter() - t0,
        "trials": status,
        "final_success": final_successes(out, methods, seeds),
    }
    rows = aggregate(out, methods, seeds)
    if rows:
        plot_fig5(out, rows, methods, steps_per_layer)
    tmp = out / ".sweep.json.tmp"
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(out / "sweep.json")
    return record


def final_successes(out: Path, methods: list[str], seeds: list[int]) -> dict:
    """{method: {seed: the last stage's final and selected validation success}} of finished
    trials."""
    res: dict = {}
    for m in methods:
        for s in seeds:
            folder = out / m / f"seed{s}"
            if not trial_done(folder, m):
                continue
            rec = json.loads((folder / stage_names(m)[-1] / "done.json").read_text())
            res.setdefault(m, {})[str(s)] = {
                "final_success": rec["final_success"],
                "selected_success": rec.get("selected_success"),
            }
    return res


def aggregate(out: Path, methods: list[str], seeds: list[int]) -> list[dict]:
    """``out/curves.csv``: per method, stage and environment step, the mean, min and max of
    validation success and return over the seeds that reached that step."""
    rows: list[dict] = []
    for m in methods:
        per: dict[tuple[str, int], list[dict]] = {}
        for s in seeds:
            folder = out / m / f"seed{s}"
            if not folder.is_dir():
                continue
            path = write_run_curve(folder, m)
            with open(path) as f:
                for r in csv.DictReader(f):
                    per.setdefault((r["stage"], int(r["global_steps"])), []).append(r)
        order = {name: i for i, name in enumerate(stage_names(m))}
        for (stage, step), rs in sorted(per.items(), key=lambda kv: (order[kv[0][0]], kv[0][1])):
            succ = np.array([float(r["success"]) for r in rs])
            ret = np.array([float(r["return"]) for r in rs])
            rows.append(
                {
                    "method": m,
                    "stage": stage,
                    "global_steps": step,
                    "seeds": len(rs),
                    "success_mean": succ.mean(),
                    "success_min": succ.min(),
                    "success_max": succ.max(),
                    "return_mean": ret.mean(),
                    "return_min": ret.min(),
                    "return_max": ret.max(),
                }
            )
    if rows:
        tmp = out / ".curves.csv.tmp"
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        tmp.replace(out / "curves.csv")
    return rows


def plot_fig5(
    out: Path, rows: list[dict], methods: list[str], steps_per_layer: list[int] | None
) -> Path:
    """The paper's Fig. 5: validation success (and return) vs environment steps, mean over
    seeds with the min/max band, vertical lines at the layer / stage transitions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_s, ax_r) = plt.subplots(2, 1, figsize=(9, 7.5), sharex=True)
    # Colour, marker and line style per method (drake_mm.viz.palette: the same on every page and
    # figure), so that curves lying on each other (HRL's and CL's success at 0) stay apart.
    styles = figure_styles(methods)
    for m in methods:
        rs = [r for r in rows if r["method"] == m]
        if not rs:
            continue
        n = max(r["seeds"] for r in rs)
        label: str | None = f"{m} ({n} seed{'s' if n > 1 else ''})"
        for stage in dict.fromkeys(r["stage"] for r in rs):  # one segment per stage
            seg = [r for r in rs if r["stage"] == stage]
            x = np.array([r["global_steps"] for r in seg]) / 1000
            for ax, key in ((ax_s, "success"), (ax_r, "return")):
                lo = [r[f"{key}_min"] for r in seg]
                hi = [r[f"{key}_max"] for r in seg]
                st = styles[m]
                ax.fill_between(x, lo, hi, color=st.colour, alpha=0.2, lw=0)
                ax.plot(
                    x,
                    [r[f"{key}_mean"] for r in seg],
                    ls=st.linestyle,
                    marker=st.marker,
                    ms=3.5,
                    lw=1.6,
                    color=st.colour,
                    label=label,
                )
            label = None
    if steps_per_layer:
        edges = np.cumsum(steps_per_layer)[:-1] / 1000
        for i, e in enumerate(edges):
            for ax in (ax_s, ax_r):
                ax.axvline(e, color="grey", lw=0.8, ls="--")
            ax_s.text(
                e,
                1.03,
                f"ours: layer {i + 2}\nCL: {STAGE_ACTIONS[i + 2]}",
                fontsize=7,
                ha="center",
                va="bottom",
                color="grey",
            )
    ax_s.set_ylabel("validation success\n(stage 1: reach IK; then: grasp)")
    ax_s.set_ylim(-0.02, 1.0)
    ax_r.set_ylabel("validation return (scaled)")
    ax_r.set_xlabel(
        "environment steps (thousands; HRL learns all actions at once: the lines do not apply)"
    )
    ax_s.legend(loc="upper left", fontsize=8)
    fig.suptitle("Learning curves over seeds: mean, min-max band (paper Fig. 5)", y=0.995)
    fig.tight_layout()
    path = out / "fig5.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


__all__ = [
    "SWEEP_METHODS",
    "Trial",
    "aggregate",
    "final_successes",
    "parse_seeds",
    "plot_fig5",
    "run_trial",
    "stage_budgets",
    "sweep",
    "trial_done",
]
