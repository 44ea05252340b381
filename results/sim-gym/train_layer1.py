"""Layer 1 (pi_base, eq. (2)) trained with SB3's SAC on ``drake_mm/PreGraspSim-v0`` (Drake's
Simulator, :class:`rl.sim_gym.BaseLayerSimEnv`) and, with the same hyper-parameters, seed and
budget, in the stepped scene (:class:`rl.layers.BaseLayerEnv`); each policy, and the shipped
layer 1, then evaluated in both environments on the same fresh scenes (issue 20, D5).

Per policy and environment: the share of episodes that reach a base pose where the true
object's IK set is non-empty without a collision first, the mean time of that first pose (the
first step whose eq. (2) |IK| term is positive, x dt), collisions, and the mean return.

Run (writes ``OUT/summary.json``, ``OUT/table.md``, ``OUT/curves.png``, the two policies):
    .venv/bin/python results/sim-gym/train_layer1.py --steps 10000 --out results/sim-gym
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

from drake_mm.config import load_scenario
from drake_mm.scenes import sample_scenes
from rl.envs import PreGraspEnv
from rl.layers import BaseLayerEnv, frozen
from rl.learn.config import TrainConfig
from rl.policy_io import load_layer_policy, save_policy
from rl.sim_gym import BaseLayerSimEnv, PreGraspSimEnv

SHIPPED = Path(__file__).resolve().parents[1] / "policy" / "layer1"


class Curve:
    """An SB3 callback: (environment step, episode return) of every finished episode, and a
    progress line every 10 % of the budget."""

    def __init__(self, label: str, total: int):
        from stable_baselines3.common.callbacks import BaseCallback

        outer = self
        self.points: list[tuple[int, float]] = []
        self._ret, self._next, self._t0 = 0.0, total // 10, time.perf_counter()

        class _Cb(BaseCallback):
            def _on_step(self) -> bool:
                outer._ret += float(self.locals["rewards"][0])
                if self.locals["dones"][0]:
                    outer.points.append((self.num_timesteps, outer._ret))
                    outer._ret = 0.0
                if self.num_timesteps >= outer._next:
                    rate = self.num_timesteps / (time.perf_counter() - outer._t0)
                    print(f"{label}: {self.num_timesteps}/{total} steps, {rate:.1f} steps/s")
                    outer._next += max(1, total // 10)
                return True

        self.callback = _Cb()


def train(label: str, env, steps: int, seed: int, out: Path) -> tuple[object, Curve, float]:
    from stable_baselines3 import SAC

    cfg = TrainConfig(seed=seed)
    kwargs = cfg.sac_kwargs(
        learning_rate=cfg.learning_rate, learning_starts=cfg.learning_starts, seed=seed, out=out
    )
    kwargs.pop("tensorboard_log")
    model = SAC(env=env, policy_kwargs={"net_arch": list(cfg.net_arch)}, **kwargs)
    curve = Curve(label, steps)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, callback=curve.callback)
    return model, curve, time.perf_counter() - t0


def evaluate(policy, env, scenes, dt: float) -> dict:
    """Reach share, mean first-reach time, collisions and mean return of ``policy``."""
    reached, times, collisions, returns = 0, [], 0, []
    for scene in scenes:
        obs, _ = env.reset(options={"scene": scene})
        total, first = 0.0, None
        for k in range(1, 10_000):
            obs, reward, term, trunc, info = env.step(policy(obs))
            total += reward
            if first is None and info["terms"]["ik"] > 0 and not term:
                first = k * dt
            if term or trunc:
                collisions += bool(term and info["terms"]["collision"] != 0)
                break
        reached += first is not None
        times += [first] if first is not None else []
        returns.append(total)
    n = len(scenes)
    return {
        "reach_pct": 100.0 * reached / n,
        "reach_time_s": float(np.mean(times)) if times else None,
        "collision_pct": 100.0 * collisions / n,
        "mean_return": float(np.mean(returns)),
    }


def plot(curves: dict[str, Curve], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for label, curve in curves.items():
        if not curve.points:
            continue
        x, y = np.array(curve.points).T
        k = max(1, len(y) // 20)
        smooth = np.convolve(y, np.ones(k) / k, mode="valid")
        ax.plot(x[k - 1 :], smooth, label=f"trained in the {label}")
    ax.set_xlabel("environment steps")
    ax.set_ylabel(f"episode return (moving mean of {k})")
    ax.set_title("Layer 1 (pi_base, eq. 2) with SAC")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=10_000, help="SAC steps per environment")
    p.add_argument("--seed", type=int, default=1, help="training seed (default 1)")
    p.add_argument("--eval-episodes", type=int, default=50)
    p.add_argument(
        "--eval-seed", type=int, default=4242, help="scene seed (not an evaluation seed)"
    )
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    sc = load_scenario()
    envs = {
        "simulator": BaseLayerSimEnv(PreGraspSimEnv(sc)),
        "stepped scene": BaseLayerEnv(PreGraspEnv(sc)),
    }
    policies, curves, seconds = {}, {}, {}
    for label, env in envs.items():
        model, curve, wall = train(label, env, args.steps, args.seed, args.out)
        folder = args.out / f"layer1-{label.split()[0]}"
        folder.mkdir(exist_ok=True)
        save_policy(model.policy, folder / "policy")
        policies[f"trained in the {label}"] = frozen(model)
        curves[label], seconds[label] = curve, wall
    policies["shipped (stepped, 20k steps)"] = frozen(load_layer_policy(SHIPPED))
    scenes = sample_scenes(sc.sampler, args.eval_episodes, args.eval_seed)
    results = {
        name: {label: evaluate(pol, env, scenes, sc.control.dt) for label, env in envs.items()}
        for name, pol in policies.items()
    }
    summary = {
        "command": "python results/sim-gym/train_layer1.py "
        f"--steps {args.steps} --seed {args.seed} --eval-episodes {args.eval_episodes} "
        f"--eval-seed {args.eval_seed} --out {args.out}",
        "train_seconds": seconds,
        "env_steps_per_s": {k: args.steps / v for k, v in seconds.items()},
        "results": results,
    }
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    lines = [
        "| policy | evaluated in | reaches the IK set | first reached (s) | collisions | return |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for name, per_env in results.items():
        for label, r in per_env.items():
            t = "–" if r["reach_time_s"] is None else f"{r['reach_time_s']:.2f}"
            lines.append(
                f"| {name} | {label} | {r['reach_pct']:.0f} % | {t} | "
                f"{r['collision_pct']:.0f} % | {r['mean_return']:.1f} |"
            )
    (args.out / "table.md").write_text("\n".join(lines) + "\n")
    plot(curves, args.out / "curves.png")
    print("\n".join(lines))
    print(f"wrote {args.out}/summary.json, table.md, curves.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
