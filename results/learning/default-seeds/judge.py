"""The five-seed table of this folder, judged against issue 19's target, from what
``drake-mm evaluate`` and ``drake-mm train`` wrote.

    .venv/bin/python results/learning/default-seeds/judge.py [--runs out/sweep-default/ours]
        [--seeds 60-64] [--fresh 3141] [--until guard] [--evals DIR] [--out table.md]

For each training seed K it reads ``seedK-FRESH/summary.json`` (``ours`` and ``ours-nocheck``;
the methods of ``seedK-FRESH-undo/`` and then ``seedK-FRESH-guard/summary.json`` in their place
where they are there: ``ours`` evaluated again after the servo's undo, after the arm guard
began to guard an arm that stops at once, then ``-stall`` after ``ours`` was deployed with
``stall_grasp``, ``-guardbase`` after the arm guard's fallback began to guard the base and
``-servo`` after the servo's path got its own margin (``execution.servo_sigmas``) — rules
``ours-nocheck`` does not run under; a seed whose rows the guard left identical has no
``-guard`` folder; ``--until undo|guard|stall|guardbase|servo`` stops after that one, the
table of before) and, where the training folder ``RUNS/seedK/train.json`` is there, the kept
checkpoints' validation (layer-2 and layer-3 success, layer-3 grasp time: what
``results/policy`` is chosen by); MNMM's mean total time comes from
``planners-FRESH/summary.json`` (always this folder's; ``--evals DIR`` reads the
``seedK-FRESH`` folders from DIR instead, as the budget study's five-seed check does). The
target: every seed's ``ours`` at >= 98 % success and <= 0.92 x MNMM; ``ours-nocheck`` is
reported beside it and counted against deliverable 4's <= 0.90 x at >= 98 %. A seed not yet
evaluated is listed as such.
"""

import argparse
import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
TARGET_SUCCESS, TARGET_RATIO = 0.98, 0.92
#: Deliverable 4's target for the policy with no rule (``ours-nocheck``), judged here on 500
#: fresh scenes as well (the issue states it for Table I's 2000).
NOCHECK_RATIO = 0.90


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def _methods(folder: Path) -> dict | None:
    path = folder / "summary.json"
    return json.loads(path.read_text())["methods"] if path.exists() else None


SUFFIXES = ("undo", "guard", "stall", "guardbase", "servo")


def _newest(folder: Path, until: str = SUFFIXES[-1]) -> dict | None:
    """The methods of ``folder``, those evaluated again in ``folder-undo``, ``folder-guard``
    and then ``folder-stall`` (up to ``until``) replacing them."""
    methods = _methods(folder)
    if methods is None:
        return None
    for suffix in SUFFIXES[: SUFFIXES.index(until) + 1]:
        methods.update(_methods(folder.with_name(f"{folder.name}-{suffix}")) or {})
    return methods


def _validation(run: Path) -> str:
    path = run / "train.json"
    if not path.exists():
        return "–"
    results = json.loads(path.read_text())["results"]
    if "layer3" not in results:
        return "training"
    l2, l3 = results["layer2"], results["layer3"]
    return (
        f"{l2['selected_success']:.2f} / {l3['selected_success']:.2f}, "
        f"{l3['selected_manip_time']:.2f} s"
    )


def _cell(m: dict, mnmm: float, ratio: float = TARGET_RATIO) -> tuple[str, bool]:
    t, ok = m["total_time"]["mean"], m["success_rate"]
    meets = ok >= TARGET_SUCCESS and t <= ratio * mnmm
    return f"{t:.2f} s, {100 * ok:.1f} % ({t / mnmm:.3f} ×)", meets


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", default="out/sweep-default/ours")
    ap.add_argument("--seeds", default="60-64")
    ap.add_argument("--fresh", type=int, default=3141)
    ap.add_argument("--until", choices=SUFFIXES, default=SUFFIXES[-1])
    ap.add_argument("--evals", type=Path, default=HERE, help="folder of the seedK-FRESH folders")
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    planners = _methods(HERE / f"planners-{args.fresh}")
    if planners is None:
        raise SystemExit(f"no planners-{args.fresh}/summary.json: evaluate MNMM there first")
    mnmm = planners["mnmm"]["total_time"]["mean"]
    lines = [
        f"Seed {args.fresh}, 500 scenes: MNMM {mnmm:.2f} s; target `ours` ≥ "
        f"{100 * TARGET_SUCCESS:.0f} % and ≤ {TARGET_RATIO * mnmm:.2f} s.",
        "",
        "| training seed | validation (L2 / L3 success, L3 grasp time) | `ours` | meets | "
        "`ours-nocheck` | grasp share |",
        "|---|---|---|---|---|---|",
    ]
    met = evaluated = nocheck_met = 0
    for k in _seeds(args.seeds):
        val = _validation(Path(args.runs) / f"seed{k}")
        methods = _newest(args.evals / f"seed{k}-{args.fresh}", args.until)
        if methods is None:
            lines.append(f"| {k} | {val} | not evaluated | | | |")
            continue
        evaluated += 1
        ours, meets = _cell(methods["ours"], mnmm)
        nocheck, nocheck_meets = _cell(methods["ours-nocheck"], mnmm, NOCHECK_RATIO)
        met += meets
        nocheck_met += nocheck_meets
        share = methods["ours"].get("policy_grasp_share")
        lines.append(
            f"| {k} | {val} | {ours} | {'✓' if meets else '✗'} | {nocheck} | "
            f"{'–' if share is None else f'{share:.2f}'} |"
        )
    lines += [
        "",
        f"{met} of {evaluated} evaluated seeds meet the target; `ours-nocheck` is at >= "
        f"{100 * TARGET_SUCCESS:.0f} % and <= {NOCHECK_RATIO:.2f} x MNMM in {nocheck_met}.",
    ]
    text = "\n".join(lines)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
