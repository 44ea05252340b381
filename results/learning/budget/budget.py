"""Issue 19 D5, the training budget study: success and total time on fresh scenes against the
training budget, as a table (``table.md``) and a plot (``budget.png``).

    .venv/bin/python results/learning/budget/budget.py --planners EVAL_DIR \
        LABEL=TRAIN_DIR:EVAL_DIR [LABEL=TRAIN_DIR:EVAL_DIR ...] [--out results/learning/budget]

Each ``LABEL=TRAIN_DIR:EVAL_DIR`` is one budget: the training folder of ``drake-mm train``
(its ``train.json``: the steps per layer, the step each layer kept, the training time; or that
``train.json`` itself, as committed here beside the evaluations) and the
folder of ``drake-mm evaluate --methods ours,ours-nocheck`` of that policy. ``--planners`` is
the ``drake-mm evaluate --methods mnmm,mnmm-servo`` folder of the same scenes (same ``--seed``
and ``--episodes``, checked), which gives the ratio to MNMM. Nothing here trains or evaluates:
it reads what the project's commands wrote. A training folder that is gone (``out/`` is not
kept between machines) is read from the row of the same label in the ``budget.json`` this
script wrote before, and said so.
"""

import argparse
import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
METHODS = ("ours", "ours-nocheck")


def _summary(folder: Path) -> dict:
    path = folder / "summary.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise SystemExit(f"{path}: {e}") from None


def _scenes(summary: dict) -> tuple:
    c = summary.get("config", {})
    return c.get("seed"), c.get("episodes")


def _training(label: str, train_dir: Path, recorded: dict) -> dict:
    """The steps per layer, the steps kept and the hours of one budget's training run."""
    path = train_dir if train_dir.suffix == ".json" else train_dir / "train.json"
    if not path.exists() and label in recorded:
        print(f"{label}: {path} is gone; its training as budget.json recorded it")
        keys = ("train_dir", "steps_per_layer", "selected_steps", "train_hours")
        return {k: recorded[label][k] for k in keys}
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise SystemExit(f"{path}: {e}") from None
    results = record["results"]
    layers = [results[f"layer{k}"] for k in (1, 2, 3)]
    return {
        "train_dir": str(train_dir),
        "steps_per_layer": [r["steps"] for r in layers],
        "selected_steps": [r["selected_step"] for r in layers],
        # the layers' SAC training and BP-Net's data and fit (validation runs included)
        "train_hours": (
            sum(r["train_seconds"] for r in layers)
            + sum(results.get("bpnet", {}).get(k, 0.0) for k in ("collect_seconds", "fit_seconds"))
        )
        / 3600.0,
    }


def budget_row(
    label: str, train_dir: Path, eval_dir: Path, mnmm: float, scenes, recorded: dict
) -> dict:
    """One budget: what it trained and how its policy did on the evaluation scenes."""
    summary = _summary(eval_dir)
    if _scenes(summary) != scenes:
        raise SystemExit(
            f"{eval_dir}: scenes {_scenes(summary)} differ from the planners' {scenes}"
        )
    training = _training(label, train_dir, recorded)
    row = {"label": label, "train_dir": training.pop("train_dir"), "eval_dir": str(eval_dir)}
    row.update(training)
    for m in METHODS:
        s = summary["methods"][m]
        row[m] = {
            "success": s["success_rate"],
            "total_time": s["total_time"]["mean"],
            "to_mnmm": s["total_time"]["mean"] / mnmm,
            "to_bound": s["ratio_to_bound"]["mean"],
            "grasp_share": s.get("policy_grasp_share"),
        }
    return row


def table(rows: list[dict], planners: dict) -> str:
    mnmm = planners["methods"]["mnmm"]
    seed, episodes = _scenes(planners)
    lines = [
        f"{episodes} scenes of seed {seed}; MNMM {mnmm['total_time']['mean']:.2f} s at "
        f"{100 * mnmm['success_rate']:.1f} %.",
        "",
        "| budget | steps per layer (kept) | training | `ours` | × MNMM | × bound | "
        "`ours-nocheck` | × MNMM |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        o, n = r["ours"], r["ours-nocheck"]
        steps = ", ".join(
            f"{s // 1000}k ({k // 1000}k)"
            for s, k in zip(r["steps_per_layer"], r["selected_steps"])
        )
        lines.append(
            f"| {r['label']} | {steps} | {r['train_hours']:.1f} h | {o['total_time']:.2f} s, "
            f"{100 * o['success']:.1f} % | {o['to_mnmm']:.3f} | {o['to_bound']:.3f} | "
            f"{n['total_time']:.2f} s, {100 * n['success']:.1f} % | {n['to_mnmm']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], planners: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [sum(r["steps_per_layer"]) / 1000 for r in rows]
    fig, (ax_t, ax_s) = plt.subplots(1, 2, figsize=(10, 4))
    for m, style in zip(METHODS, ("o-", "s--")):
        ax_t.plot(steps, [r[m]["total_time"] for r in rows], style, label=m)
        ax_s.plot(steps, [100 * r[m]["success"] for r in rows], style, label=m)
    for name, color in (("mnmm", "k"), ("mnmm-servo", "grey")):
        if name in planners["methods"]:
            s = planners["methods"][name]
            ax_t.axhline(s["total_time"]["mean"], color=color, ls=":", label=name)
            ax_s.axhline(100 * s["success_rate"], color=color, ls=":", label=name)
    for r, x in zip(rows, steps):
        ax_t.annotate(
            r["label"], (x, r["ours"]["total_time"]), textcoords="offset points", xytext=(-6, -16)
        )
    for ax, ylabel in ((ax_t, "mean total time (s)"), (ax_s, "success (%)")):
        ax.set_xscale("log")
        ax.margins(x=0.12, y=0.12)  # the labels of the end points inside the axes
        ax.set_xlabel("training budget: env steps, three layers (thousands)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    ax_s.axhline(98.0, color="tab:red", lw=0.8, label="98 % target")
    ax_t.legend(fontsize=8)
    ax_s.legend(fontsize=8)
    seed, episodes = _scenes(planners)
    fig.suptitle(f"Training budget against the result ({episodes} fresh scenes of seed {seed})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("budgets", nargs="+", help="LABEL=TRAIN_DIR:EVAL_DIR, smallest budget first")
    p.add_argument(
        "--planners", type=Path, required=True, help="evaluate folder of mnmm(,mnmm-servo)"
    )
    p.add_argument("--out", type=Path, default=HERE)
    a = p.parse_args(argv)
    planners = _summary(a.planners)
    mnmm = planners["methods"]["mnmm"]["total_time"]["mean"]
    try:
        recorded = {r["label"]: r for r in json.loads((a.out / "budget.json").read_text())}
    except (OSError, ValueError):
        recorded = {}
    rows = []
    for item in a.budgets:
        label, sep, dirs = item.partition("=")
        train_dir, sep2, eval_dir = dirs.partition(":")
        if not (sep and sep2):
            raise SystemExit(f"{item!r} is not LABEL=TRAIN_DIR:EVAL_DIR")
        rows.append(
            budget_row(
                label, Path(train_dir), Path(eval_dir), mnmm, _scenes(planners), recorded
            )
        )
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "budget.json").write_text(json.dumps(rows, indent=1) + "\n")
    text = table(rows, planners)
    (a.out / "table.md").write_text(text)
    plot(rows, planners, a.out / "budget.png")
    print(text, end="")


if __name__ == "__main__":
    main()
