"""A run folder's own files: ``train.json`` (command, configuration, records), the learning
curves, and the checks that keep ``--resume`` / ``--extend`` from mixing two runs."""

import csv
import dataclasses as dc
import hashlib
import json
from pathlib import Path

from drake_mm.config import Scenario
from rl.errors import CheckpointError
from rl.hrl_cl import stage_names
from rl.learn.config import ADDED_FIELDS, TrainConfig

CURVE_FIELDS = ["steps", "success", "return", "manip_time", "wall_s"]

#: Configuration keys a resumed run may change (they do not change what is learned).
RESUMABLE_CHANGES = ("checkpoint_every",)

#: Scenario keys a resumed run may change: where the IRM is cached and how many processes
#: build it (capped at each machine's cores) change no world the layers learn in.
RESUMABLE_SCENARIO_KEYS = ("irm.workers", "irm.cache_dir")


def scenario_record(scenario: Scenario) -> dict:
    """The scenario of a run as ``train.json`` keeps it: its YAML text and that text's SHA-256."""
    from pydrake.common.yaml import yaml_dump_typed

    text = yaml_dump_typed(scenario)
    return {"sha256": hashlib.sha256(text.encode()).hexdigest(), "text": text}


def _flat(tree, prefix: str = "") -> dict:
    """Dotted keys of a YAML tree (lists as tuples, so that they compare by value)."""
    if isinstance(tree, dict):
        out = {}
        for k, v in tree.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    if isinstance(tree, list):
        if all(not isinstance(x, dict | list) for x in tree):
            return {prefix[:-1]: tuple(tree)}
        out = {}
        for i, v in enumerate(tree):
            out.update(_flat(v, f"{prefix}{i}."))
        return out
    return {prefix[:-1]: tree}


def scenario_difference(old_text: str, scenario: Scenario) -> tuple[str, object, object] | None:
    """The first scenario key whose value differs between a run's recorded text and
    ``scenario``: (key, old, new), or None when they describe the same world. A key the record
    lacks (one drake-mm gained after the run was recorded) counts as unchanged while
    ``scenario`` keeps it at its default."""
    import yaml
    from pydrake.common.yaml import yaml_dump_typed

    old = _flat(yaml.safe_load(old_text) or {})
    new = _flat(yaml.safe_load(yaml_dump_typed(scenario)) or {})
    default = _flat(yaml.safe_load(yaml_dump_typed(Scenario())) or {})
    for key in sorted(set(old) | set(new)):
        if key in RESUMABLE_SCENARIO_KEYS:
            continue
        if key not in old and key in default and new.get(key) == default[key]:
            continue
        if old.get(key, "(absent)") != new.get(key, "(absent)"):
            return key, old.get(key, "(absent)"), new.get(key, "(absent)")
    return None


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


def write_manifest(
    out: Path, command: str, cfg: TrainConfig, src: Path, records: dict, scenario: Scenario
) -> dict:
    """``train.json``: the command, the configuration, the scenario and every finished record
    (merged with the records of earlier invocations on the same folder), written atomically."""
    manifest = {
        "command": command,
        "config": dc.asdict(cfg),
        "scenario": scenario_record(scenario),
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
    out: Path,
    cfg: TrainConfig,
    lower_from: Path | None,
    extend: bool = False,
    scenario: Scenario | None = None,
) -> None:
    """Refuses ``--resume`` with another configuration or scenario than the run's
    (``train.json``): a different budget, seed, reward or world would silently mix two runs.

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
        if key in RESUMABLE_CHANGES or (key not in old and key not in ADDED_FIELDS):
            continue
        was = old.get(key, ADDED_FIELDS.get(key))
        a = list(was) if isinstance(was, list | tuple) else was
        b = list(value) if isinstance(value, list | tuple) else value
        if extend and key == "steps_per_layer" and all(y >= x for x, y in zip(a, b)):
            continue
        if key == "train_without" and _guard_was_idle(a, b, scenario):
            continue
        if a != b:
            raise CheckpointError(
                f"--resume with {key} = {b} but {out} was trained with {key} = {a}; use the "
                f"run's settings (--extend to give finished layers more steps), or a new --out"
            )
    recorded = prev.get("scenario")
    if scenario is not None and isinstance(recorded, dict) and "text" in recorded:
        try:
            changed = scenario_difference(str(recorded["text"]), scenario)
        except Exception as e:  # yaml errors of a damaged record
            raise CheckpointError(f"corrupt scenario in {path}: {e}") from None
        if changed is not None:
            key, a, b = changed
            raise CheckpointError(
                f"--resume with scenario {key} = {b} but {out} was trained with {key} = {a}; "
                "use the run's scenario (train.json has its text), or a new --out"
            )
    elif scenario is not None:
        print(f"{path} records no scenario (an older run): the scenario is not checked")
    old_lower = prev.get("lower_from")
    if (str(lower_from) if lower_from else None) != old_lower and old_lower is not None:
        raise CheckpointError(
            f"--resume with --lower-from {lower_from} but {out} was trained on {old_lower}"
        )


def _guard_was_idle(old: list, new: list, scenario: Scenario | None) -> bool:
    """Whether ``train_without`` ``old`` (recorded) and ``new`` differ only by ``arm_guard``
    for an arm that stops at once: the guard did nothing to such an arm before it joined
    :data:`~rl.learn.config.TRAIN_WITHOUT`, so the run trained as one without it does."""
    instant = scenario is not None and scenario.control.arm_dynamics == "instant"
    return instant and sorted({*old, "arm_guard"}) == sorted(new) and "arm_guard" not in old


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
    "RESUMABLE_SCENARIO_KEYS",
    "check_extend",
    "check_resume",
    "read_curve",
    "scenario_difference",
    "scenario_record",
    "write_curve",
    "write_manifest",
    "write_run_curve",
]
