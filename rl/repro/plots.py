"""Learning-curve plots of a training run (evaluation success and return vs steps, per layer,
with the layer boundaries as in the paper's Fig. 5)."""

import csv
from pathlib import Path

from drake_mm.viz.palette import OKABE_ITO


def plot_curves(run: str | Path, out: str | Path | None = None) -> Path:
    """Writes ``curves.png`` of a training output folder and returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import json

    import matplotlib.pyplot as plt

    from rl.hrl_cl import STAGE_ACTIONS, stage_names

    run = Path(run)
    method = "ours"
    if (run / "train.json").exists():
        try:
            method = json.loads((run / "train.json").read_text())["config"].get("method", "ours")
        except (OSError, ValueError, KeyError) as e:
            print(f"{run / 'train.json'}: unreadable ({e}); plotting its curves as layers of ours")
    fig, (ax_s, ax_r, ax_m) = plt.subplots(3, 1, figsize=(8, 8.5), sharex=True)
    offset = 0
    colours = {1: OKABE_ITO["blue"], 2: OKABE_ITO["orange"], 3: OKABE_ITO["green"]}  # layers
    names = {1: "L1 π_base", 2: "L2 π_grasp", 3: "L3 π_arm"}
    if method == "cl":
        names = {k: f"CL stage {k}: {a}" for k, a in STAGE_ACTIONS.items()}
    folders = stage_names(method)
    if method == "hrl":
        names = {1: "HRL: all actions"}
    for layer, folder in enumerate(folders, start=1):
        path = run / folder / "curve.csv"
        if not path.exists():
            continue
        with open(path) as f:
            rows = list(csv.DictReader(f))
        steps = [offset + int(r["steps"]) for r in rows]
        ax_s.plot(
            steps,
            [float(r["success"]) for r in rows],
            "o-",
            color=colours[layer],
            label=names[layer],
        )
        ax_r.plot(
            steps,
            [float(r["return"]) for r in rows],
            "o-",
            color=colours[layer],
            label=names[layer],
        )
        manip = [(s, float(r["manip_time"])) for s, r in zip(steps, rows) if r["manip_time"]]
        if manip:
            ax_m.plot(*zip(*manip), "o-", color=colours[layer], label=names[layer])
        done = run / folder / "done.json"
        if done.exists():  # the checkpoint the layer kept (best on validation)
            import json

            rec = json.loads(done.read_text())
            if rec.get("selected_step") is not None:
                x = offset + int(rec["selected_step"])
                ax_s.plot(x, rec["selected_success"], "*", ms=16, mfc="none", color="k")
        offset = steps[-1]
        for ax in (ax_s, ax_r, ax_m):
            ax.axvline(offset, color="grey", lw=0.8, ls="--")
    ax_s.set_ylabel("validation success")
    ax_s.set_ylim(-0.02, 1.02)
    ax_r.set_ylabel("validation return (scaled)")
    ax_m.set_ylabel("grasp time of successes (s)")
    ax_m.set_xlabel(
        "environment steps (one policy)"
        if method == "hrl"
        else "environment steps (layers / stages trained one after another)"
    )
    ax_s.plot([], [], "*", ms=12, mfc="none", color="k", label="kept checkpoint")
    ax_s.legend(loc="lower right")
    what = {"hrl": "HRL", "cl": "Curriculum learning (CL)"}.get(method, "Layered learning")
    ax_s.set_title(f"{what} on fixed validation scenes (seed 12345, paper noise)")
    fig.tight_layout()
    target = Path(out) if out else run / "curves.png"
    fig.savefig(target, dpi=110)
    plt.close(fig)
    return target
