"""The paper's Fig. 6: end-effector poses at T_M, T_M - 1, ..., T_M - 5 with and without the
BP-Net shaped reward r_arm^s.

T_M is the step at which pi_grasp attempts the grasp. The end-effector pose "at T_M - x" is the
TCP pose the robot would have at T_M had the arm stopped moving x steps earlier: forward
kinematics of the arm configuration of step T_M - x at the base pose of step T_M (paper,
Section VI-C). Poses are drawn in the object frame O (top view), next to the targeted grasp
poses (the TCP position of the IK solution the grasp motion goes to) and the poses without any
pre-grasp motion (the tucked arm at T_M). Besides the picture, the figure's numbers: the mean
distance of the TCP to the targeted grasp position and the grasp time that would remain, for
every x and both policies.
"""

import json
from pathlib import Path

import numpy as np

from drake_mm.config import Scenario
from drake_mm.kinematics import Kinematics
from drake_mm.scenes import sample_scenes
from drake_mm.se2 import planar_to_matrix
from drake_mm.timing import grasp_time
from drake_mm.viz.palette import OKABE_ITO, figure_styles
from rl.envs import PreGraspEnv
from rl.policy import LayeredPolicy

#: The method whose palette style each Fig. 6 policy is drawn in.
FIG6_METHODS = {"with r_arm^s": "ours", "without r_arm^s": "ours-noshaping"}

BACK = 5  # steps before T_M drawn (the paper's T_M - 5)


def collect(
    policy: LayeredPolicy,
    scenario: Scenario,
    episodes: int,
    seed: int,
    noise_scale: float = 1.0,
    progress: bool = True,
) -> dict:
    """Episodes of ``policy``; per successful episode with at least BACK steps, the TCP
    position in O for the arm of every step T_M - x (x = 0..BACK), the tucked arm and the
    targeted grasp, and the grasp time that each would leave.

    Returns:
        {"p_OT": (E, BACK + 1, 3), "p_OT_tucked": (E, 3), "p_OT_target": (E, 3),
         "grasp_time": (E, BACK + 1), "episodes": int, "used": E}
    """
    import sys

    from tqdm import tqdm

    from drake_mm.evaluation import LogProgress

    bars = progress and sys.stderr.isatty()  # a log gets plain lines with an ETA instead
    log = LogProgress(episodes, "fig6") if progress and not bars else None
    env = PreGraspEnv(scenario, noise_scale=noise_scale, arm_joints=policy.arm_joints)
    kin = Kinematics(env.station)
    st = env.station
    arm = scenario.arm
    v, a = arm.velocity_limits(), arm.acceleration_limits()
    tucked = np.asarray(arm.tucked, float)
    out: dict[str, list] = {"p_OT": [], "p_OT_tucked": [], "p_OT_target": [], "grasp_time": []}
    for scene in tqdm(
        sample_scenes(scenario.sampler, episodes, seed), desc="fig6", disable=not bars
    ):
        obs, _ = env.reset(options={"scene": scene})
        arms = [env.scene.q_arm.copy()]
        info: dict = {}
        while True:
            obs, _, term, trunc, info = env.step(policy.act(obs))
            arms.append(env.scene.q_arm.copy())
            if term or trunc:
                break
        if log is not None:
            log.update()
        if not info["success"]:
            continue
        arms = arms[:-1]  # the grasp step moves nothing: arms[-1] is the arm at T_M
        if len(arms) < BACK + 1:
            continue
        base = env.scene.base_pose.copy()
        obj = env.scene.object_pose
        X_OW = np.linalg.inv(st.X_WTop.GetAsMatrix4() @ planar_to_matrix(obj))
        sols = env.ik_solutions(base, obj)

        def p_O(q, X_OW=X_OW, base=base):
            return (X_OW @ kin.fk(base, q).X_WT)[:3, 3]

        # arms[-1 - x] is the configuration x control steps before the grasp decision T_M.
        qs = [arms[-1 - x] for x in range(BACK + 1)]
        choice = grasp_time(qs[0], sols, v, a, st.arm_lower, st.arm_upper)
        out["p_OT"].append([p_O(q) for q in qs])
        out["p_OT_tucked"].append(p_O(tucked))
        out["p_OT_target"].append(p_O(choice.target))
        out["grasp_time"].append(
            [grasp_time(q, sols, v, a, st.arm_lower, st.arm_upper).time for q in qs]
        )
    res: dict = {k: np.array(vals) for k, vals in out.items()}
    res["episodes"] = episodes
    res["used"] = len(out["p_OT"])
    return res


def summarise(data: dict) -> dict:
    """Mean TCP distance to the targeted grasp (m) and mean remaining grasp time (s) per x."""
    d = np.linalg.norm(data["p_OT"] - data["p_OT_target"][:, None, :], axis=-1)  # (E, BACK+1)
    d0 = np.linalg.norm(data["p_OT_tucked"] - data["p_OT_target"], axis=-1)
    return {
        "episodes": int(data["episodes"]),
        "used": int(data["used"]),
        "x": list(range(BACK + 1)),
        "tcp_to_target_m": [round(float(v), 4) for v in d.mean(axis=0)],
        "grasp_time_s": [round(float(v), 4) for v in data["grasp_time"].mean(axis=0)],
        "tucked_tcp_to_target_m": round(float(d0.mean()), 4),
    }


def plot(results: dict[str, dict], path: Path) -> Path:
    """Two rows (without / with the shaped reward) x (BACK + 1) top views, plus the figure's
    numbers; written to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(results)
    fig = plt.figure(figsize=(3.0 * (BACK + 1), 3.0 * len(rows) + 3.2))
    gs = fig.add_gridspec(len(rows) + 1, BACK + 1, height_ratios=[1] * len(rows) + [1.05])
    colours = {
        "target": OKABE_ITO["vermillion"],
        "tucked": OKABE_ITO["grey"],
        "pose": OKABE_ITO["blue"],
    }
    for r, label in enumerate(rows):
        data = results[label]["data"]
        for c in range(BACK + 1):
            ax = fig.add_subplot(gs[r, c])
            x = BACK - c  # columns from T_M - BACK (left) to T_M (right)
            ax.add_patch(plt.Rectangle((-0.025, -0.025), 0.05, 0.05, color="k", alpha=0.25))
            for pts, key, alpha in (
                (data["p_OT_tucked"], "tucked", 0.4),
                (data["p_OT_target"], "target", 0.5),
                (data["p_OT"][:, x], "pose", 0.5),
            ):
                ax.scatter(pts[:, 0], pts[:, 1], s=4, c=colours[key], alpha=alpha)
            ax.set_xlim(-1.3, 1.3)
            ax.set_ylim(-1.3, 1.3)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=7)
            if r == 0:
                ax.set_title("t = T_M" if x == 0 else f"t = T_M − {x}", fontsize=10)
            if c == 0:
                ax.set_ylabel(f"{label}\ny in object frame (m)", fontsize=9)
            if r == len(rows) - 1:
                ax.set_xlabel("x in object frame (m)", fontsize=8)
    handles = [
        plt.Line2D([], [], ls="", marker="o", c=colours["target"], label="targeted grasp pose"),
        plt.Line2D(
            [], [], ls="", marker="o", c=colours["tucked"], label="without pre-grasp motion"
        ),
        plt.Line2D(
            [], [], ls="", marker="o", c=colours["pose"], label="end effector (arm stopped at t)"
        ),
    ]
    fig.legend(handles=handles, loc="upper center", ncol=3, fontsize=10, frameon=False)
    ax_d = fig.add_subplot(gs[len(rows), : (BACK + 1) // 2])
    ax_t = fig.add_subplot(gs[len(rows), (BACK + 1) // 2 :])
    styles = figure_styles(FIG6_METHODS.get(label, label) for label in rows)
    for label in rows:
        s = results[label]["summary"]
        xs = [-x for x in s["x"]]
        st = styles[FIG6_METHODS.get(label, label)]
        for ax, key in ((ax_d, "tcp_to_target_m"), (ax_t, "grasp_time_s")):
            ax.plot(xs, s[key], st.linestyle, marker=st.marker, color=st.colour, label=label)
    ax_d.set_xlabel("arm stopped at T_M − x (steps)")
    ax_d.set_ylabel("mean TCP distance to target (m)")
    ax_t.set_xlabel("arm stopped at T_M − x (steps)")
    ax_t.set_ylabel("mean grasp time left (s)")
    for ax in (ax_d, ax_t):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_xticks(range(-BACK, 1))
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path


def fig6(
    policies: dict[str, Path],
    scenario: Scenario,
    out: Path,
    episodes: int = 500,
    seed: int = 1,
    progress: bool = True,
) -> dict:
    """Collects, summarises and plots every policy; writes ``fig6.png`` and ``fig6.json``.

    Raises:
        OSError: ``out`` cannot be written (checked before any episode runs).
        CheckpointError: a policy folder is missing or damaged (every policy is loaded
            before the first episode).
    """
    from drake_mm.evaluation import check_out_dir
    from drake_mm.viz.recording import display_path

    out = check_out_dir(Path(out))
    loaded = {label: LayeredPolicy(folder) for label, folder in policies.items()}
    results: dict[str, dict] = {}
    for label, folder in policies.items():
        data = collect(loaded[label], scenario, episodes, seed, progress=progress)
        if data["used"] == 0:
            raise ValueError(
                f"fig6: policy {folder} had no successful episode of >= {BACK + 1} steps"
            )
        results[label] = {"data": data, "summary": summarise(data), "policy": display_path(folder)}
    out.mkdir(parents=True, exist_ok=True)
    plot(results, out / "fig6.png")
    record = {
        "episodes": episodes,
        "seed": seed,
        "policies": {k: dict(folder=v["policy"], **v["summary"]) for k, v in results.items()},
    }
    tmp = out / ".fig6.json.tmp"
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(out / "fig6.json")
    return record
