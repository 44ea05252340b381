"""The sim-to-sim table: the same methods on the same scenes in several evaluations — the
stepped scene under one or more time models and Drake's simulator — side by side.

Each run is a ``drake-mm evaluate`` output folder (its ``episodes.csv``) of the same seed and
noise. Only the (method, scene) pairs present in every run are compared, so a stepped run over
more scenes (the 2000 of Table I) pairs with a simulator run over its first scenes (scene i of
a seed does not depend on how many are drawn). Per method and run: the success rate, the mean
navigation / manipulation / total time over the scenes *every* run solves (paired, so a
difference is the runs' and not the scenes'), and the failures by category — where in the
episode a collision happened (while driving, after the grasp decision: braking or in the grasp
motion) and what touched what. ``drake-mm sim2sim`` writes ``table.md`` and ``summary.json``;
``drake-mm report`` puts the table in its report.
"""

from __future__ import annotations

import csv
import json
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from drake_mm.errors import DrakeMmError


class Sim2SimError(DrakeMmError, ValueError):
    """Runs that cannot be compared: a folder without ``episodes.csv``, no shared scene."""


def read_rows(folder: str | Path) -> dict[tuple[str, int], dict]:
    """(method, scene) -> row of a run's ``episodes.csv``; ``A+B`` joins several folders (all
    of their rows, the later winning).

    Raises:
        Sim2SimError: a folder without a readable ``episodes.csv``.
    """
    out: dict[tuple[str, int], dict] = {}
    for part in str(folder).split("+"):
        path = Path(part) / "episodes.csv"
        try:
            with open(path) as f:
                out.update({(r["method"], int(r["scene"])): r for r in csv.DictReader(f)})
        except (OSError, KeyError, ValueError) as e:
            raise Sim2SimError(f"{path}: not an evaluation's episodes.csv ({e})") from None
    return out


def failure_category(row: dict, dt: float) -> str:
    """A failure's category ('' for a success). In the stepped scene every collision but a
    blocked grasp motion and the arm's braking before it (``control.arm_dynamics:
    accel_limited``) happens while driving; a simulated collision (a row with ``sim_time``) at
    or after the instant of the control step that decided the grasp (``steps`` x ``dt``; the
    row's ``nav_time`` is the collision instant when it came first) happened while stopping or
    in the grasp motion."""
    failure = row["failure"]
    if not failure:
        return ""
    if failure.startswith("collision: grasp motion"):
        return "no free grasp motion"
    if failure.startswith("collision: braking: "):
        braked = failure.removeprefix("collision: braking: ")
        return f"collision after the grasp decision ({braked})"
    if failure.startswith("collision") and "sim_time" not in row:
        return f"collision while driving ({failure.removeprefix('collision: ')})"
    if failure.startswith("collision"):
        after = float(row["nav_time"]) >= int(row["steps"]) * dt - 1e-6
        where = "after the grasp decision" if after else "while driving"
        return f"collision {where} ({failure.removeprefix('collision: ')})"
    return failure


def _mean(values: list[float]) -> float | None:
    return round(sum(values) / len(values), 3) if values else None


def compare(runs: Sequence[tuple[str, str | Path]], dt: float = 1.5) -> dict:
    """The runs ``[(label, folder), ...]`` (two or more) side by side, per method in the order
    the first run lists them: ``{method: {"scenes", "solved_by_all", label: {"success_pct",
    "nav_time", "manip_time", "total_time", "failures"}}}``.

    Raises:
        Sim2SimError: fewer than two runs, a repeated label, or no (method, scene) in all.
    """
    labels = [label for label, _ in runs]
    if len(runs) < 2 or len(set(labels)) != len(labels):
        raise Sim2SimError(f"two or more runs with different labels are compared, got {labels}")
    rows = [read_rows(folder) for _, folder in runs]
    keys = [k for k in rows[0] if all(k in r for r in rows[1:])]
    if not keys:
        folders = ", ".join(str(f) for _, f in runs)
        raise Sim2SimError(f"no (method, scene) pair is in every one of {folders}")
    out: dict = {}
    for method in dict.fromkeys(k[0] for k in keys):
        mk = sorted(k for k in keys if k[0] == method)
        solved = [k for k in mk if all(r[k]["success"] == "1" for r in rows)]
        entry: dict = {"scenes": len(mk), "solved_by_all": len(solved)}
        for label, r in zip(labels, rows):
            entry[label] = {
                "success_pct": round(100.0 * sum(r[k]["success"] == "1" for k in mk) / len(mk), 2),
                **{
                    f"{t}_time": _mean([float(r[k][f"{t}_time"]) for k in solved])
                    for t in ("nav", "manip", "total")
                },
                "failures": dict(Counter(c for k in mk if (c := failure_category(r[k], dt)))),
            }
        out[method] = entry
    return out


def table_markdown(result: dict, labels: Sequence[str], column: str = "run") -> str:
    """``result`` of :func:`compare` as a markdown table, a row per method and run."""
    lines = [
        f"| Method | {column} | success (%) | nav (s) | manip (s) | total (s) | failures |",
        "|---|---|---:|---:|---:|---:|---|",
    ]
    for method, e in result.items():
        for name in labels:
            r = e[name]
            fails = "; ".join(f"{c} {n}" for c, n in sorted(r["failures"].items())) or "–"
            lines.append(
                f"| {method.upper()} | {name} | {r['success_pct']:.2f} | {r['nav_time']} | "
                f"{r['manip_time']} | {r['total_time']} | {fails} |"
            )
    lines.append("")
    lines.append(
        "Times: means over the scenes every run solves (per method: "
        + ", ".join(f"{m.upper()} {e['solved_by_all']} of {e['scenes']}" for m, e in result.items())
        + ")."
    )
    return "\n".join(lines) + "\n"


def time_order(result: dict, label: str) -> list[str]:
    """The methods by mean paired total time in run ``label``, fastest first (methods no run
    solves a scene of last, by name)."""

    def key(m: str):
        t = result[m][label]["total_time"]
        return (t is None, t if t is not None else 0.0, m)

    return sorted(result, key=key)


def order_agreement(result: dict, a: str, b: str) -> dict:
    """How far runs ``a`` and ``b`` order the methods the same by mean paired total time: of
    the pairs of methods with a time in both, how many keep their order (``kept`` of
    ``pairs``; Kendall's tau = (kept - swapped) / pairs, ties counted as neither) and the
    pairs that swap (faster in ``a`` first)."""
    timed = [m for m in result if result[m][a]["total_time"] is not None]
    timed = [m for m in timed if result[m][b]["total_time"] is not None]
    kept, swapped = 0, []
    pairs = 0
    for i, m in enumerate(timed):
        for n in timed[i + 1 :]:
            da = result[m][a]["total_time"] - result[n][a]["total_time"]
            db = result[m][b]["total_time"] - result[n][b]["total_time"]
            pairs += 1
            if da * db > 0:
                kept += 1
            elif da * db < 0:
                swapped.append((m, n) if da < 0 else (n, m))
    tau = (kept - len(swapped)) / pairs if pairs else None
    return {"pairs": pairs, "kept": kept, "swapped": swapped, "kendall_tau": tau}


def write(result: dict, labels: Sequence[str], out: Path, record: dict) -> str:
    """Writes ``out/table.md`` and ``out/summary.json`` (``record`` plus the methods); returns
    the table."""
    column = "backend" if list(labels) == ["stepped", "simulator"] else "run"
    text = table_markdown(result, labels, column)
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(text)
    summary = {**record, "methods": result}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return text
