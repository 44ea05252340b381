"""The sim-to-sim table: the same methods on the same scenes in the stepped scene and in
Drake's simulator, side by side (issue 20, deliverable 4).

    .venv/bin/python results/sim2sim/compare.py STEPPED_DIR SIMULATOR_DIR [--out results/sim2sim]
        [--labels stepped,simulator]

Both folders are ``drake-mm evaluate`` outputs (``episodes.csv``), the first with the default
``--backend stepped``, the second with ``--backend simulator``, of the same seed, noise and
scenario. Only the (method, scene) pairs present in both are compared, so a stepped run over
more scenes (the 2000 of Table I) pairs with a simulator run over its first scenes (scene i of
a seed does not depend on how many are drawn). Per method and backend: success, mean
navigation / manipulation / total time over the episodes both backends solve (paired, so the
difference is the backends' and not the scenes'), the grasps whose motion collides or has no
collision-free motion, and the failure categories. Written: ``table.md`` and ``summary.json``
(with both folders and this command). Any two evaluations of the same scenes pair the same way
(``--labels`` names their columns: e.g. two grasp-motion paths in one backend); a folder
argument may join several with ``+`` (``results/comparison+results/comparison/servo``).
"""

import argparse
import csv
import json
import sys
from collections import Counter
from pathlib import Path


def _rows(folder: Path) -> dict[tuple[str, int], dict]:
    """(method, scene) -> row of a folder's ``episodes.csv`` (folders joined by ``+``: all of
    theirs, the later winning)."""
    out = {}
    for part in str(folder).split("+"):
        with open(Path(part) / "episodes.csv") as f:
            out.update({(r["method"], int(r["scene"])): r for r in csv.DictReader(f)})
    return out


def _category(row: dict, dt: float) -> str:
    """A failure's category. In the stepped scene every collision but a blocked grasp motion
    and the arm's braking before it (``control.arm_dynamics: accel_limited``) happens while
    driving; a simulated collision (a row with ``sim_time``) at or after the instant of the
    control step that decided the grasp (``steps`` x ``dt``; the row's ``nav_time`` is the
    collision instant when it came first) happened while stopping or in the grasp motion."""
    failure = row["failure"]
    if not failure:
        return ""
    if failure.startswith("collision: grasp motion"):
        return "no free grasp motion"
    if failure.startswith("collision: braking: "):  # control.arm_dynamics accel_limited
        return (
            f"collision after the grasp decision ({failure.removeprefix('collision: braking: ')})"
        )
    if failure.startswith("collision") and "sim_time" not in row:
        return f"collision while driving ({failure.removeprefix('collision: ')})"
    if failure.startswith("collision"):
        after = float(row["nav_time"]) >= int(row["steps"]) * dt - 1e-6
        where = "after the grasp decision" if after else "while driving"
        return f"collision {where} ({failure.removeprefix('collision: ')})"
    return failure


def _mean(values: list[float]) -> float | None:
    return round(sum(values) / len(values), 3) if values else None


def compare(
    stepped: Path, simulated: Path, dt: float = 1.5, labels=("stepped", "simulator")
) -> dict:
    a, b = _rows(stepped), _rows(simulated)
    keys = sorted(set(a) & set(b))
    if not keys:
        raise SystemExit(f"no (method, scene) pair is in both {stepped} and {simulated}")
    out: dict = {}
    for method in dict.fromkeys(k[0] for k in keys):
        mk = [k for k in keys if k[0] == method]
        both = [k for k in mk if a[k]["success"] == "1" and b[k]["success"] == "1"]
        entry: dict = {"scenes": len(mk), "solved_by_both": len(both)}
        for name, rows in zip(labels, (a, b)):
            success = [rows[k]["success"] == "1" for k in mk]
            entry[name] = {
                "success_pct": round(100.0 * sum(success) / len(mk), 2),
                **{
                    f"{t}_time": _mean([float(rows[k][f"{t}_time"]) for k in both])
                    for t in ("nav", "manip", "total")
                },
                "failures": dict(Counter(c for k in mk if (c := _category(rows[k], dt)))),
            }
        out[method] = entry
    return out


def table(result: dict, labels=("stepped", "simulator"), column: str = "backend") -> str:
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
        "Times: means over the scenes both backends solve (per method: "
        + ", ".join(
            f"{m.upper()} {e['solved_by_both']} of {e['scenes']}" for m, e in result.items()
        )
        + ")."
    )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("stepped", type=Path)
    ap.add_argument("simulator", type=Path)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent)
    ap.add_argument("--dt", type=float, default=1.5, help="control step of both runs (s)")
    ap.add_argument("--labels", default="stepped,simulator", help="the two columns' names")
    args = ap.parse_args(argv)
    labels = tuple(args.labels.split(","))
    if len(labels) != 2 or len(set(labels)) != 2:
        raise SystemExit(f"--labels: two different names, got {args.labels!r}")
    result = compare(args.stepped, args.simulator, args.dt, labels)
    column = "backend" if labels == ("stepped", "simulator") else "run"
    text = table(result, labels, column)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "table.md").write_text(text)
    record = {
        "command": " ".join(["python", "results/sim2sim/compare.py", *(argv or sys.argv[1:])]),
        labels[0]: str(args.stepped),
        labels[1]: str(args.simulator),
        "methods": result,
    }
    (args.out / "summary.json").write_text(json.dumps(record, indent=2) + "\n")
    print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
