"""The sim-to-sim section of ``drake-mm report``: Table I's first scenes in the stepped scene
under Table I's model, under the corrected model (:data:`SIM2SIM_CORRECTION`) and closed loop
in Drake's simulator, side by side (:mod:`drake_mm.sim.compare`)."""

from __future__ import annotations

import dataclasses as dc
import math

from drake_mm.config import Scenario

#: The stepped scene's time model made as the simulator's (issue 20): the grasp motion
#: collision-checked along its pre-grasp path, the arm and the base accelerating within their
#: limits (and coming to rest before the grasp).
SIM2SIM_CORRECTION = (
    "{grasp_motion: {path: pregrasp}, "
    "control: {arm_dynamics: accel_limited, base_dynamics: accel_limited}}"
)
#: The runs of the sim-to-sim section, as labelled there.
SIM2SIM_RUNS = ("Table I model", "corrected stepped", "simulator")


def _fmt(v, digits=2) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:.{digits}f}"


def corrected_scenario(scenario: Scenario) -> Scenario:
    """``scenario`` with :data:`SIM2SIM_CORRECTION` applied (the scenario text of the
    correction, for the commands a reader reruns)."""
    return dc.replace(
        scenario,
        grasp_motion=dc.replace(scenario.grasp_motion, path="pregrasp"),
        control=dc.replace(
            scenario.control, arm_dynamics="accel_limited", base_dynamics="accel_limited"
        ),
    )


def run_sim2sim(methods, episodes, seed, workers, scenario, out, progress) -> dict:
    """The methods with a controller on the first ``episodes`` scenes of Table I's run
    (``out/table1``): in the stepped scene under :data:`SIM2SIM_CORRECTION`
    (``out/sim2sim/stepped``) and in Drake's simulator under the same scenario
    (``out/sim2sim/simulator``), compared with Table I's rows of those scenes."""
    from drake_mm.evaluation import EvaluationConfig, evaluate
    from drake_mm.sim.compare import compare, order_agreement, time_order, write
    from drake_mm.sim.controllers import controllers

    simulated = [m for m in methods if m in controllers()]
    corrected = corrected_scenario(scenario)
    folder = out / "sim2sim"
    for backend in ("stepped", "simulator"):
        cfg = EvaluationConfig(
            methods=simulated, episodes=episodes, seed=seed, workers=workers, backend=backend
        )
        evaluate(cfg, corrected, folder / backend, progress=progress)
    runs = list(zip(SIM2SIM_RUNS, (out / "table1", folder / "stepped", folder / "simulator")))
    result = compare(runs, dt=scenario.control.dt)
    write(result, SIM2SIM_RUNS, folder, {"runs": {k: str(v) for k, v in runs}})
    orders = {label: time_order(result, label) for label in SIM2SIM_RUNS}
    agreement = {
        label: order_agreement(result, SIM2SIM_RUNS[0], label) for label in SIM2SIM_RUNS[1:]
    }
    agreement["corrected vs simulator"] = order_agreement(result, *SIM2SIM_RUNS[1:])
    return {
        "episodes": episodes,
        "methods": result,
        "time_order": orders,
        "order_agreement": agreement,
    }


def sim2sim_markdown(sim: dict) -> list[str]:
    if not sim:
        return []
    table_i, corrected, simulator = SIM2SIM_RUNS
    lines = [
        f"## Sim-to-sim: the stepped scene against Drake's simulator ({sim['episodes']} scenes)",
        "",
        "The first scenes of Table I, each method closed loop in Drake's `Simulator` (the base "
        "and arm tracking their commands within the velocity *and* acceleration limits, "
        "contacts at every plant step, the noisy sensor as a system) beside its Table I rows "
        "and beside the stepped scene with the simulator's arm and base dynamics and a "
        "collision-checked grasp "
        f'motion (`--scenario-text "{SIM2SIM_CORRECTION}"`, the *corrected* model). Total '
        "time: the mean over the scenes all three runs solve. Folders: `sim2sim/` "
        "(`table.md` has every failure category).",
        "",
        f"| method | success, {table_i} (%) | {corrected} | {simulator} | total (s), "
        f"{table_i} | {corrected} | {simulator} | paired scenes | most frequent failure in "
        "the simulator |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for m, e in sim["methods"].items():
        fails = e[simulator]["failures"]
        top = max(fails.items(), key=lambda kv: (kv[1], kv[0])) if fails else None
        lines.append(
            f"| {m} | "
            + " | ".join(_fmt(e[r]["success_pct"], 1) for r in SIM2SIM_RUNS)
            + " | "
            + " | ".join(_fmt(e[r]["total_time"]) for r in SIM2SIM_RUNS)
            + f" | {e['solved_by_all']} of {e['scenes']} | "
            + (f"{top[0]} ({top[1]})" if top else "–")
            + " |"
        )
    order = sim["time_order"]
    lines += [""]
    for label in SIM2SIM_RUNS:
        lines.append(f"* by total time, {label}: " + " < ".join(order[label]))
    lines += [""]
    for key, label in (
        (simulator, f"{table_i} → {simulator}"),
        (corrected, f"{table_i} → {corrected}"),
        ("corrected vs simulator", f"{corrected} → {simulator}"),
    ):
        a = sim["order_agreement"][key]
        swaps = ", ".join(f"{m} < {n}" for m, n in a["swapped"]) or "none"
        lines.append(
            f"* pairs of methods in the same order by time, {label}: {a['kept']} of "
            f"{a['pairs']} (Kendall τ {_fmt(a['kendall_tau'])}); swapped (faster first before): "
            f"{swaps}"
        )
    return [*lines, ""]
