"""Where the time above the per-scene bound goes: how many control steps a drive needs to reach
a base pose where the grasp is possible (the bound's pose), and one where it is *robust* (the
grasp check's margin), against the steps each evaluated method drove.

    .venv/bin/python results/learning/bound-gap/gap.py --seed 5772 --scenes 500 \\
        --evals DIR [DIR ...] --out results/learning/bound-gap/seed5772

For each of the first ``--scenes`` scenes of ``--seed`` (the paired scenes ``drake-mm evaluate
--seed`` runs), with the true object pose:

* ``k_bound``: the bound's navigation in whole steps (``optimization.bound.LowerBound``: any
  pose of the IRM's valid set, the base's non-holonomy and obstacles ignored);
* ``k_drive``: the fewest whole steps of a *two-arc drive* (full speed with a constant turn
  rate for n1 steps, then another constant (v, omega)), its path free of collisions in the
  stepped scene with the arm tucked, that ends at a base pose whose IK set (``IkSetSolver``,
  not the IRM) is non-empty — a drive any method could take, so ``k_drive`` is an upper bound
  on the fewest steps and ``k_bound`` a lower one;
* ``k_robust``: the same, to a pose whose IK set is non-empty for the true object and for it
  moved by +-``--sigmas`` noise standard deviations (at that pose's distance) along x, y and
  yaw of the base frame: where the grasp check of ``docs/execution.md`` would pass had the
  estimate been the truth. Not a bound (a method may grasp where the check fails and be
  lucky); it is where a method that grasps only with the check's margin can stop first.

Searched from ``k_bound`` to ``k_bound + 3`` (empty beyond). For each method of each
``--evals`` folder (an ``episodes.csv`` of ``drake-mm evaluate`` on the same seed), its
successful episodes' navigation steps minus ``k_robust`` and ``k_bound`` (named
``PARENT/FOLDER/METHOD`` by the folder's last two parts). ``--reuse`` takes the scenes'
steps from ``--out`` where an earlier run of the same seed, scenes and margin wrote them. Writes
``scenes.csv``, ``summary.json`` and ``table.md`` to ``--out``.
"""

import argparse
import csv
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np
from tqdm import tqdm

from drake_mm.config import Scenario
from drake_mm.ik_set import IkSetSolver
from drake_mm.noise import PoseNoiseModel
from drake_mm.scenes import sample_scenes
from drake_mm.se2 import compose, relative
from drake_mm.station import make_station
from drake_mm.stepped import SteppedScene, integrate_unicycle
from optimization.bound import LowerBound
from optimization.irm import load_or_build_irm

#: Steps above the bound searched; no scene seen needed more than two.
EXTRA_STEPS = 3
#: Turn rates of each arc (both ends included) and speeds of the second arc, as fractions.
TURNS, SPEEDS = 21, (0.0, 0.25, 0.5, 0.75, 1.0)


class DriveSearch:
    """The two-arc drives of one scene and the checks their ends must pass."""

    def __init__(self, scenario: Scenario, sigmas: float):
        self.station = make_station(scenario)
        self.solver = IkSetSolver(self.station)
        self.noise = PoseNoiseModel.from_config(scenario.noise)
        self.scene = SteppedScene(self.station)
        self.sigmas = sigmas
        b = scenario.base
        self.v_max, self.dt = b.v_max, scenario.control.dt
        self.turns = np.linspace(-b.omega_max, b.omega_max, TURNS)
        self.speeds = b.v_max * np.asarray(SPEEDS)

    def drives(self, start: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Every two-arc drive of k steps: its commands (n1, w1, v2, w2) and end poses."""
        cmds, ends = [], []
        for n1 in range(k + 1):
            for w1 in self.turns:
                mid = integrate_unicycle(start, self.v_max, w1, n1 * self.dt)
                for w2 in self.turns:
                    for v2 in self.speeds:
                        cmds.append((n1, w1, v2, w2))
                        ends.append(integrate_unicycle(mid, v2, w2, (k - n1) * self.dt))
        return np.array(cmds), np.array(ends)

    def shifted(self, end: np.ndarray, obj: np.ndarray) -> list[np.ndarray]:
        """The object and its +-sigmas shifts along the base frame's axes at ``end``."""
        rel = relative(end, obj)
        return [compose(end, rel + d) for d in self.noise.shifts(rel, self.sigmas)]

    def path_free(self, scene, k: int, cmd) -> bool:
        n1, w1, v2, w2 = cmd
        self.scene.reset(scene)
        for i in range(k):
            v, w = (self.v_max, w1) if i < n1 else (v2, w2)
            if self.scene.step(v, w).collided:
                return False
        return True

    def fewest_steps(self, scene, k_from: int, robust: bool) -> int | None:
        obj = np.asarray(scene.object_pose, float)
        start = np.asarray(scene.base_pose, float)
        for k in range(max(k_from, 1), k_from + EXTRA_STEPS + 1):
            cmds, ends = self.drives(start, k)
            for i in np.flatnonzero(self.solver.reachable(ends, obj)):
                targets = self.shifted(ends[i], obj) if robust else [obj]
                if all(self.solver.any_solution(ends[i], o) for o in targets):
                    if self.path_free(scene, k, cmds[i]):
                        return k
        return None


def _episodes(folder: Path, scenes: int) -> list[dict]:
    path = folder / "episodes.csv"
    if not path.exists():
        sys.exit(f"gap.py: {path} does not exist (an evaluation folder of drake-mm evaluate)")
    with path.open() as f:
        return [r for r in csv.DictReader(f) if int(r["scene"]) < scenes]


def _searched(out: Path, seed: int, scenes: int, sigmas: float) -> list[dict] | None:
    """The scenes' steps an earlier run wrote to ``out`` for the same seed, scenes and margin."""
    try:
        before = json.loads((out / "summary.json").read_text())
        with (out / "scenes.csv").open() as f:
            rows = list(csv.DictReader(f))
    except (OSError, ValueError):
        return None
    if (before.get("seed"), before.get("scenes"), before.get("sigmas")) != (seed, scenes, sigmas):
        return None
    steps = ("k_bound", "k_drive", "k_robust")
    return [
        {"scene": int(r["scene"]), **{k: int(r[k]) if r[k] else None for k in steps}} for r in rows
    ]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, required=True, help="scene seed of the evaluations")
    p.add_argument("--scenes", type=int, default=500)
    p.add_argument("--sigmas", type=float, default=None, help="default: execution.sigmas")
    p.add_argument("--evals", nargs="*", default=[], type=Path, help="evaluation folders")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--reuse", action="store_true", help="the scenes' steps of an earlier run")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args()
    scenario = Scenario()
    sigmas = scenario.execution.sigmas if args.sigmas is None else args.sigmas
    dt = scenario.control.dt
    rows = _searched(args.out, args.seed, args.scenes, sigmas) if args.reuse else None
    if rows is None:
        search = DriveSearch(scenario, sigmas)
        bound = LowerBound(scenario, load_or_build_irm(scenario, progress=not args.quiet))
        rows = []
        scenes = sample_scenes(scenario.sampler, args.scenes, args.seed)
        for i, sc in enumerate(tqdm(scenes, disable=args.quiet)):
            start, obj = np.asarray(sc.base_pose), np.asarray(sc.object_pose)
            kb = round(bound.scene_bound(start, obj).nav_time / dt)
            kd = search.fewest_steps(sc, kb, robust=False)
            kr = search.fewest_steps(sc, kd if kd is not None else kb, robust=True)
            rows.append({"scene": i, "k_bound": kb, "k_drive": kd, "k_robust": kr})

    def hist(values) -> dict[str, int]:
        c = Counter("none" if v is None else int(v) for v in values)
        return {str(k): c[k] for k in sorted(c, key=lambda k: (k == "none", k))}

    summary = {
        "seed": args.seed,
        "scenes": args.scenes,
        "sigmas": sigmas,
        "k_drive_minus_bound": hist(
            r["k_drive"] - r["k_bound"] if r["k_drive"] is not None else None for r in rows
        ),
        "k_robust_minus_bound": hist(
            r["k_robust"] - r["k_bound"] if r["k_robust"] is not None else None for r in rows
        ),
        "methods": {},
    }
    by_scene = {r["scene"]: r for r in rows}
    for folder in args.evals:
        for r in _episodes(folder, args.scenes):
            if r["success"] != "1":
                continue
            m = summary["methods"].setdefault(
                f"{folder.parent.name}/{folder.name}/{r['method']}",
                {"episodes": 0, "_robust": [], "_bound": []},
            )
            s = by_scene[int(r["scene"])]
            k = round(float(r["nav_time"]) / dt)
            m["episodes"] += 1
            m["_bound"].append(k - s["k_bound"])
            m["_robust"].append(None if s["k_robust"] is None else k - s["k_robust"])
    for m in summary["methods"].values():
        above = [v for v in m.pop("_robust") if v is not None]
        bounds = m.pop("_bound")
        m["steps_minus_robust"] = hist(above)
        m["seconds_above_robust"] = round(dt * float(np.mean(above)), 3) if above else None
        m["seconds_above_bound"] = round(dt * float(np.mean(bounds)), 3) if bounds else None
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "scenes.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    lines = [
        f"{args.scenes} scenes of seed {args.seed}, the grasp check's margin {sigmas:g} sigma.",
        "",
        "| | 0 | +1 | +2 | +3 | none |",
        "|---|---:|---:|---:|---:|---:|",
    ]

    def cells(h: dict[str, int]) -> str:
        return " | ".join(str(h.get(k, 0)) for k in ("0", "1", "2", "3", "none"))

    lines.append(f"| `k_drive` − `k_bound` (scenes) | {cells(summary['k_drive_minus_bound'])} |")
    lines.append(f"| `k_robust` − `k_bound` (scenes) | {cells(summary['k_robust_minus_bound'])} |")
    lines += [
        "",
        "| method | episodes | steps − `k_robust`: ≤ 0 / +1 / +2 / ≥ +3 | s above `k_robust` "
        "| s above `k_bound` |",
        "|---|---:|---|---:|---:|",
    ]
    for name, m in summary["methods"].items():
        h = {int(k): v for k, v in m["steps_minus_robust"].items()}
        parts = [
            sum(v for k, v in h.items() if k <= 0),
            h.get(1, 0),
            h.get(2, 0),
            sum(v for k, v in h.items() if k >= 3),
        ]
        lines.append(
            f"| `{name}` | {m['episodes']} | {' / '.join(map(str, parts))} "
            f"| {m['seconds_above_robust']} | {m['seconds_above_bound']} |"
        )
    (args.out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
