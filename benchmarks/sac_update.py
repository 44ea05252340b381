"""Where a layer's training step goes: one environment step against one SAC gradient update,
and what the update costs with PyTorch's fused Adam and with ``torch.compile`` (issue 19 D6).

    python benchmarks/sac_update.py [--layer 3] [--updates 300] [--env-steps 1000] [--seed 41]

The learner is the one ``drake-mm train`` builds for the layer (``train_throughput.Learner``:
the project's ``layer_spec``, lower layers and BP-Net of the shipped ``results/policy``), on
one thread. After ``learning_starts`` steps of collection it times, in this process and one
after the other:

* the environment step: the layer environment stepped with the learner's own actions
  (``model.predict``, as SB3's collection does), per step;
* one gradient update of SB3's ``SAC.train`` (batch ``batch_size``), per update, with the
  default Adam, with ``fused=True`` set on the three optimisers (the same update, one kernel
  per parameter group), and with the actor's and critics' MLPs wrapped in ``torch.compile``.

From them it prints the most a layer's training can gain at one update per environment step
(``train_freq = gradient_steps = 1``) by making the update alone faster: (env + update) /
env, which is the bound on any such option (Amdahl's law). Written to
``benchmarks/sac_update_layer{N}.json`` with the command line.
"""

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))


def _per_update_ms(model, n: int) -> float:
    model.train(gradient_steps=10, batch_size=model.batch_size)  # warm (and compile)
    t0 = time.perf_counter()
    for _ in range(n):
        model.train(gradient_steps=1, batch_size=model.batch_size)
    return (time.perf_counter() - t0) / n * 1e3


def _per_env_step_ms(model, env, n: int) -> float:
    obs, _ = env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(n):
        action, _ = model.predict(obs, deterministic=False)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    return (time.perf_counter() - t0) / n * 1e3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--layer", type=int, choices=[1, 2, 3], default=3)
    ap.add_argument("--updates", type=int, default=300)
    ap.add_argument("--env-steps", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=41)
    ap.add_argument("--out", default=str(ROOT.parent / "out" / "bench" / "sac_update"))
    ap.add_argument("--record", default=None, help="default benchmarks/sac_update_layer{N}.json")
    args = ap.parse_args(argv)
    if args.updates < 1 or args.env_steps < 1:
        raise SystemExit("--updates and --env-steps must be positive")

    import torch
    from train_throughput import Learner, write_record

    from rl.learn.config import TrainConfig

    torch.set_num_threads(1)
    cfg = TrainConfig(seed=args.seed, steps_per_layer=[10_000] * 3, workers=1).validate()
    learner = Learner("today", args.layer, cfg, Path(args.out))
    model = learner.model
    model.learn(model.learning_starts + 100, progress_bar=False)
    env = learner.spec.make_env()
    rows = {"env_step_ms": _per_env_step_ms(model, env, args.env_steps)}
    rows["update_ms"] = _per_update_ms(model, args.updates)
    optimizers = [model.actor.optimizer, model.critic.optimizer, model.ent_coef_optimizer]
    for opt in optimizers:
        for group in opt.param_groups:
            group["fused"] = True
    rows["update_fused_adam_ms"] = _per_update_ms(model, args.updates)
    policy = model.policy
    policy.actor.latent_pi = torch.compile(policy.actor.latent_pi)
    for critic in (policy.critic, policy.critic_target):
        for i, q in enumerate(critic.q_networks):
            critic.q_networks[i] = torch.compile(q)
    rows["update_fused_compiled_ms"] = _per_update_ms(model, args.updates)
    env_ms, upd_ms = rows["env_step_ms"], rows["update_ms"]
    best = min(rows["update_fused_adam_ms"], rows["update_fused_compiled_ms"])
    result = {
        "command": "python benchmarks/sac_update.py " + " ".join(sys.argv[1:]),
        "layer": args.layer,
        "batch_size": model.batch_size,
        "net_arch": cfg.net_arch,
        **{k: round(v, 3) for k, v in rows.items()},
        # at one update per step, a faster update alone can gain at most this
        "amdahl_bound_utd1": round((env_ms + upd_ms) / env_ms, 3),
        "gain_best_update_utd1": round((env_ms + upd_ms) / (env_ms + best), 3),
    }
    for key, value in result.items():
        if key != "command":
            print(f"{key:>28}: {value}")
    write_record(Path(args.record or ROOT / f"sac_update_layer{args.layer}.json"), result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
