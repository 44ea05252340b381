"""A run folder's own files: ``train.json`` (command, configuration, records), the learning
curves, and the checks that keep ``--resume`` / ``--extend`` from mixing two runs."""

import csv
import dataclasses as dc
import json
from pathlib import Path

from rl.errors import CheckpointError
from rl.hrl_cl import stage_names
from rl.learn.config import TrainConfig

CURVE_FIELDS = ["steps", "success", "return", "manip_time", "wall_s"]

#: Configuration keys a resumed run may change (they do not change what is learned).
RESUMABLE_CHANGES = ("checkpoint_every",)


def read_curve(path: Path) -> list[dict]:
    """Rows of a learning-curve CSV, with their numeric types restored (damaged rows are
    dropped, saying how many)."""
    if not path.exists():
        return []
    try:
        with open(path) as f:
            raw = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        print(f"{path}: unreadable ({e}); the curve restarts from the checkpoint")
        return []
    rows, damaged = [], 0
    for r in raw:
        try:
            rows.append(
                {
                    "steps": int(r["steps"]),
                    "success": float(r["success"]),
                    "return": float(r["return"]),
                    "manip_time": float(r["manip_time"]) if r["manip_time"] else None,
                    "wall_s": float(r["wall_s"]),
                }
            )
        except (KeyError, TypeError, ValueError):
            damaged += 1
    if damaged:
        print(f"{path}: dropped {damaged} damaged row(s)")
    return rows


def write_curve(path: Path, rows: list[dict]) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CURVE_FIELDS)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def write_run_curve(out: Path, method: str) -> Path:
    """``out/curve.csv``: every stage's validation rows on one axis of environment steps
    (``global_steps``; the stages trained one after another), with the stage's name."""
    rows, offset = [], 0
    for name in stage_names(method):
        stage_rows = read_curve(out / name / "curve.csv")
        for r in stage_rows:
            rows.append({"stage": name, "global_steps": offset + r["steps"], **r})
        done = out / name / "done.json"
        if done.exists():
            offset += int(json.loads(done.read_text())["steps"])
        elif stage_rows:
            offset += stage_rows[-1]["steps"]
    path = out / "curve.csv"
    tmp = path.with_name(".curve.csv.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["stage", "global_steps", *CURVE_FIELDS])
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)
    return path


def write_manifest(out: Path, command: str, cfg: TrainConfig, src: Path, records: dict) -> dict:
    """``train.json``: the command, the configuration and every finished record (merged with
    the records of earlier invocations on the same folder), written atomically."""
    manifest = {
        "command": command,
        "config": dc.asdict(cfg),
        "lower_from": str(src) if src != out else None,
        "results": dict(records),
    }
    old = out / "train.json"
    if old.exists():
        try:
            prev = json.loads(old.read_text())
            merged = dict(prev.get("results", {}))
            merged.update(records)
            manifest["results"] = merged
        except (OSError, ValueError, AttributeError, TypeError):
            pass  # unreadable: replaced (a --resume refuses it earlier, in check_resume)
    tmp = out / "train.json.tmp"
    tmp.write_text(json.dumps(manifest, indent=2))
    tmp.replace(out / "train.json")
    return manifest


def check_resume(
    out: Path, cfg: TrainConfig, lower_from: Path | None, extend: bool = False
) -> None:
    """Refuses ``--resume`` with another configuration than the run's (``train.json``): a
    different budget, seed or reward would silently mix two runs.

    Raises:
        CheckpointError: naming the first differing key and both values.
    """
    path = out / "train.json"
    if not path.exists():
        return
    try:
        prev = json.loads(path.read_text())
        old = prev["config"]
        if not isinstance(old, dict):
            raise TypeError("its config is not a mapping")
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"corrupt {path}: {e}") from None
    new = dc.asdict(cfg)
    for key, value in new.items():
        if key in RESUMABLE_CHANGES or key not in old:
            continue
        a = list(old[key]) if isinstance(old[key], list | tuple) else old[key]
        b = list(value) if isinstance(value, list | tuple) else value
        if extend and key == "steps_per_layer" and all(y >= x for x, y in zip(a, b)):
            continue
        if a != b:
            raise CheckpointError(
                f"--resume with {key} = {b} but {out} was trained with {key} = {a}; use the "
                f"run's settings (--extend to give finished layers more steps), or a new --out"
            )
    old_lower = prev.get("lower_from")
    if (str(lower_from) if lower_from else None) != old_lower and old_lower is not None:
        raise CheckpointError(
            f"--resume with --lower-from {lower_from} but {out} was trained on {old_lower}"
        )


def check_extend(out: Path, cfg: TrainConfig, layers) -> None:
    """Refuses to extend a layer that a finished higher layer was trained on."""
    for k in sorted(set(layers)):
        done = out / f"layer{k}" / "done.json"
        if not done.exists() or json.loads(done.read_text())["steps"] >= cfg.steps_per_layer[k - 1]:
            continue
        above = [j for j in (1, 2, 3) if j > k and (out / f"layer{j}" / "done.json").exists()]
        if above:
            raise CheckpointError(
                f"--extend of layer {k}: layer {above[0]} was trained on it; extend only the top "
                "trained layer, or train into a new --out"
            )


__all__ = [
    "RESUMABLE_CHANGES",
    "check_extend",
    "check_resume",
    "read_curve",
    "write_curve",
    "write_manifest",
    "write_run_curve",
]
