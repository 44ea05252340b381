"""BP-Net: the robot base pose prediction network (paper Section IV-C).

Trained offline with MSE on pairs (s_obj, s_obj^grasp) collected by the frozen layer-1 and
layer-2 policies: for every step of an episode that ended in a successful grasp, the object pose
in the base frame then, and the object pose in the base frame at the grasp. Hidden layers
128-512-4096-512-128, ReLU after the first four (paper). Inputs and outputs are s_obj features
(x, y, cos psi, sin psi), standardised.
"""

import dataclasses as dc
import functools
import itertools
import json
import math
import os
import sys
import time
from collections import deque
from collections.abc import Callable, Generator, Iterator
from pathlib import Path
from typing import Protocol, cast

import numpy as np
import torch
from torch import nn

from drake_mm.se2 import compose, wrap_angle
from rl.envs import obs_from_pose, pose_from_obs
from rl.errors import CheckpointError
from rl.layers import clip_base_action

HIDDEN = (128, 512, 4096, 512, 128)
#: Fewest pairs :meth:`BpNet.fit` trains on (a held-out tenth, at least one pair, and the rest).
MIN_SAMPLES = 10
#: A callable the long loops call between steps (episodes, batches): it raises to stop them
#: (training raises :class:`rl.learn.stop.TrainingInterrupted` on SIGINT / SIGTERM).
Check = Callable[[], None]


def _bar_rate() -> dict:
    """tqdm refresh options: live in a terminal, a line a minute in a log file."""
    return {} if sys.stderr.isatty() else {"mininterval": 60.0, "maxinterval": 120.0}


def _mlp() -> nn.Sequential:
    layers: list[nn.Module] = []
    width = 4
    for i, h in enumerate(HIDDEN):
        layers.append(nn.Linear(width, h))
        if i < 4:
            layers.append(nn.ReLU())
        width = h
    layers.append(nn.Linear(width, 4))
    return nn.Sequential(*layers)


@functools.lru_cache(maxsize=8)
def _batch_seconds(batch: int, threads: int) -> float:
    """Seconds of one training step of BP-Net on ``batch`` samples here (the fastest of three,
    after a warm-up), on a throwaway network; the global torch RNG is left as it was."""
    with torch.random.fork_rng(devices=[]):
        net = _mlp()
        opt = torch.optim.Adam(net.parameters(), lr=1e-3)
        x, y = torch.zeros(batch, 4), torch.zeros(batch, 4)
        times = []
        for _ in range(4):
            t0 = time.perf_counter()
            opt.zero_grad()
            nn.functional.mse_loss(net(x), y).backward()
            opt.step()
            times.append(time.perf_counter() - t0)
    return min(times[1:])


def fit_seconds(n_samples: int, epochs: int, batch: int = 512, val_fraction: float = 0.1) -> float:
    """About how long :meth:`BpNet.fit` takes on this machine (for ETAs)."""
    batches = -(-int(n_samples * (1 - val_fraction)) // batch)
    return epochs * batches * _batch_seconds(batch, torch.get_num_threads())


@dc.dataclass
class BpNetHistory:
    """Per-epoch mean-squared errors (standardised units) and the constant-predictor baseline."""

    train_mse: list[float]
    val_mse: list[float]
    constant_val_mse: float


class BpNet:
    """The trained network plus its input/output standardisation."""

    def __init__(self, seed: int = 0):
        torch.manual_seed(seed)
        self.net = _mlp()
        self.x_mean, self.x_std = np.zeros(4), np.ones(4)
        self.y_mean, self.y_std = np.zeros(4), np.ones(4)

    # -- inference ---------------------------------------------------------------------------
    def predict(self, s_obj: np.ndarray) -> np.ndarray:
        """Predicted s_obj^grasp features for s_obj features, (..., 4) -> (..., 4)."""
        x = (np.atleast_2d(s_obj) - self.x_mean) / self.x_std
        with torch.no_grad():
            y = self.net(torch.as_tensor(x, dtype=torch.float32)).numpy()
        out = y * self.y_std + self.y_mean
        return out[0] if np.ndim(s_obj) == 1 else out

    def grasp_base_pose(self, base_pose: np.ndarray, s_obj: np.ndarray) -> np.ndarray:
        """Predicted base pose for grasping in W, from the current base pose and s_obj: the pose
        B* with X_WB* = X_WO X_B*O^-1, where X_WO = X_WB s_obj and X_B*O = prediction."""
        obj_W = compose(np.asarray(base_pose, float), pose_from_obs(s_obj))
        pred = pose_from_obs(self.predict(s_obj))
        c, s = np.cos(pred[2]), np.sin(pred[2])
        inv = np.array(
            [
                -(c * pred[0] + s * pred[1]),
                -(-s * pred[0] + c * pred[1]),
                float(wrap_angle(-pred[2])),
            ]
        )
        return compose(obj_W, inv)

    # -- training ----------------------------------------------------------------------------
    def fit(
        self,
        X: np.ndarray,
        Y: np.ndarray,
        *,
        epochs: int = 8,
        batch: int = 512,
        lr: float = 1e-3,
        val_fraction: float = 0.1,
        seed: int = 0,
        progress: bool = True,
        check: Check | None = None,
    ) -> BpNetHistory:
        """Trains on (X, Y) feature pairs (N, 4) with a held-out split; returns the history.
        ``check`` is called before every batch (it raises to stop the fit)."""
        from tqdm import tqdm

        rng = np.random.default_rng(seed)
        n = len(X)
        if n < MIN_SAMPLES:
            raise ValueError(f"BP-Net needs at least {MIN_SAMPLES} samples, got {n}")
        idx = rng.permutation(n)
        n_val = max(1, int(val_fraction * n))
        val, tr = idx[:n_val], idx[n_val:]
        self.x_mean, self.x_std = X[tr].mean(0), X[tr].std(0) + 1e-8
        self.y_mean, self.y_std = Y[tr].mean(0), Y[tr].std(0) + 1e-8
        Xs = torch.as_tensor((X - self.x_mean) / self.x_std, dtype=torch.float32)
        Ys = torch.as_tensor((Y - self.y_mean) / self.y_std, dtype=torch.float32)
        torch.manual_seed(seed)
        opt = torch.optim.Adam(self.net.parameters(), lr=lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs)
        loss_fn = nn.MSELoss()
        # A constant predictor (the training mean) on the held-out split.
        const = float(((Ys[val] - Ys[tr].mean(0)) ** 2).mean())
        hist = BpNetHistory([], [], const)
        gen = torch.Generator().manual_seed(seed)
        bar = tqdm(range(epochs), desc="BP-Net", unit="epoch", disable=not progress, **_bar_rate())
        for _ in bar:
            self.net.train()
            perm = torch.as_tensor(tr)[torch.randperm(len(tr), generator=gen)]
            total = 0.0
            for i in range(0, len(perm), batch):
                if check is not None:
                    check()
                b = perm[i : i + batch]
                opt.zero_grad()
                loss = loss_fn(self.net(Xs[b]), Ys[b])
                loss.backward()
                opt.step()
                total += loss.item() * len(b)
            sched.step()
            self.net.eval()
            with torch.no_grad():
                hist.val_mse.append(float(loss_fn(self.net(Xs[val]), Ys[val])))
            hist.train_mse.append(total / len(tr))
        return hist

    # -- files -------------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        tmp = path / "bpnet.pt.tmp"
        torch.save(self.net.state_dict(), tmp)
        tmp.replace(path / "bpnet.pt")
        meta = {
            "hidden": list(HIDDEN),
            "x_mean": self.x_mean.tolist(),
            "x_std": self.x_std.tolist(),
            "y_mean": self.y_mean.tolist(),
            "y_std": self.y_std.tolist(),
        }
        (path / "bpnet.json.tmp").write_text(json.dumps(meta))
        (path / "bpnet.json.tmp").replace(path / "bpnet.json")

    def save_compact(self, path: str | Path) -> Path:
        """Writes ``bpnet_compact.pt``: the two 512x4096 weight matrices as int8 with one
        scale per output row, everything else float32 (4.5 MB instead of 17 MB; predictions
        change by well under the network's own error, see the tests). Used for shipping."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        packed = {}
        for name, t in self.net.state_dict().items():
            if t.ndim == 2 and t.numel() > 100_000:
                scale = t.abs().amax(dim=1, keepdim=True).clamp_min(1e-12) / 127.0
                packed[name + ".int8"] = torch.round(t / scale).to(torch.int8)
                packed[name + ".scale"] = scale
            else:
                packed[name] = t
        tmp = path / "bpnet_compact.pt.tmp"
        torch.save(packed, tmp)
        tmp.replace(path / "bpnet_compact.pt")
        return path / "bpnet_compact.pt"

    @staticmethod
    def _unpack(packed: dict) -> dict:
        state = {}
        for name, t in packed.items():
            if name.endswith(".int8"):
                base = name[: -len(".int8")]
                state[base] = t.to(torch.float32) * packed[base + ".scale"]
            elif not name.endswith(".scale"):
                state[name] = t
        return state

    @classmethod
    def load(cls, path: str | Path) -> "BpNet":
        """Loads ``bpnet.pt`` (or, when only that is present, ``bpnet_compact.pt``)."""
        path = Path(path)
        try:
            meta = json.loads((path / "bpnet.json").read_text())
            if not (path / "bpnet.pt").exists() and (path / "bpnet_compact.pt").exists():
                state = cls._unpack(
                    torch.load(path / "bpnet_compact.pt", map_location="cpu", weights_only=True)
                )
            else:
                state = torch.load(path / "bpnet.pt", map_location="cpu", weights_only=True)
        except FileNotFoundError as e:
            raise CheckpointError(f"BP-Net checkpoint missing in {path}: {e.filename}") from None
        except Exception as e:
            raise CheckpointError(f"corrupt BP-Net checkpoint in {path}: {e}") from None
        scales = _check_meta(meta, path / "bpnet.json")
        out = cls()
        try:
            out.net.load_state_dict(state)
        except Exception as e:
            raise CheckpointError(f"corrupt BP-Net checkpoint in {path}: {e}") from None
        out.x_mean, out.x_std, out.y_mean, out.y_std = scales
        return out


def _check_meta(meta, path: Path) -> list[np.ndarray]:
    """The standardisation of ``bpnet.json`` (``path``): x_mean, x_std, y_mean, y_std (each 4
    finite numbers, the deviations positive), after checking its layers.

    Raises:
        CheckpointError: not an object, a key missing, or a value of the wrong type or size.
    """
    if not isinstance(meta, dict):
        raise CheckpointError(f"corrupt BP-Net metadata {path}: not a JSON object")
    if meta.get("hidden") != list(HIDDEN):
        raise CheckpointError(
            f"BP-Net metadata {path} has layers {meta.get('hidden')}, expected {list(HIDDEN)}"
        )
    scales = []
    for key in ("x_mean", "x_std", "y_mean", "y_std"):
        value = meta.get(key)
        ok = (
            isinstance(value, list)
            and len(value) == 4
            and all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                for v in value
            )
        )
        if ok and key.endswith("_std"):
            ok = min(cast(list, value)) > 0
        if not ok:
            positive = " positive" if key.endswith("_std") else ""
            what = (
                "is missing"
                if key not in meta
                else f"must be 4{positive} finite numbers, got {value!r:.60}"
            )
            raise CheckpointError(f"corrupt BP-Net metadata {path}: {key} {what}")
        scales.append(np.array(value, dtype=float))
    return scales


def _episode(env, pi_base, pi_grasp, seed: int) -> tuple[list[np.ndarray], np.ndarray | None]:
    """One episode of the frozen layers 1-2 from ``env.reset(seed=seed)``: the s_obj of every
    step and, when it ended in a successful grasp, the label (the true object pose in the base
    frame at the grasp, privileged in simulation), else None."""
    obs, _ = env.reset(seed=seed)
    traj = []
    while True:
        s_obj = obs[:4]
        a_base = clip_base_action(pi_base(s_obj))
        a_grasp = float(np.clip(pi_grasp(np.r_[s_obj, a_base]), -1, 1)[0])
        traj.append(s_obj.astype(float))
        arm_still = np.zeros(len(env.arm_joints))
        obs, _, term, trunc, info = env.step(np.r_[a_base, arm_still, a_grasp])
        if term or trunc:
            break
    return traj, (obs_from_pose(env.object_in_base()) if info["success"] else None)


def _gather(outcomes: Iterator, n_samples: int, limit: int, progress: bool, check: Check | None):
    """Takes the pairs of episode outcomes (in episode order) until ``n_samples``; calls
    ``check`` before every episode."""
    from tqdm import tqdm

    X: list[np.ndarray] = []
    Y: list[np.ndarray] = []
    episodes = successes = 0
    bar = tqdm(
        total=n_samples, desc="BP-Net data", unit="pair", disable=not progress, **_bar_rate()
    )
    try:
        while len(X) < n_samples:
            if episodes >= limit:
                raise ValueError(
                    f"BP-Net data: only {len(X)} of {n_samples} pairs after {episodes} "
                    f"episodes ({successes} successful grasps); train layers 1-2 "
                    "further first"
                )
            if check is not None:
                check()
            traj, label = next(outcomes)
            episodes += 1
            if label is not None:
                successes += 1
                take = traj[: n_samples - len(X)]
                X.extend(take)
                Y.extend([label] * len(take))
                bar.update(len(take))
    finally:
        bar.close()
    return np.array(X), np.array(Y), {"episodes": episodes, "successful": successes}


def collect_pairs(
    env,
    pi_base,
    pi_grasp,
    n_samples: int,
    seed: int,
    progress: bool = True,
    max_episodes: int | None = None,
    check: Check | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """(s_obj, s_obj^grasp) pairs from episodes of the frozen layer-1 + layer-2 policies that
    ended in a successful grasp.

    Args:
        env: A :class:`~rl.envs.PreGraspEnv`.
        pi_base, pi_grasp: Frozen policies (layer observations -> actions).
        n_samples: Pairs to collect.
        seed: Seed of the first episode (episode k uses seed + k).
        max_episodes: Give up after this many episodes (default 10 * n_samples); raises
            ValueError when the policies grasp too rarely to collect the pairs.
        check: Called before every episode; raises to stop the collection.

    Returns:
        (X, Y, stats) with X, Y of shape (n_samples, 4).
    """
    outcomes = (_episode(env, pi_base, pi_grasp, seed + k) for k in itertools.count())
    limit = max_episodes if max_episodes is not None else 10 * n_samples
    return _gather(outcomes, n_samples, limit, progress, check)


class RolloutSource(Protocol):
    """What a data worker process rebuilds its episodes from (picklable): ``build()`` returns
    ``(env, pi_base, pi_grasp)`` as :func:`collect_pairs` takes them."""

    def build(self) -> tuple: ...


_WORKER: dict = {}  # per worker process: the source it was built from and what it built


def _worker_init(parent: int) -> None:
    """A data worker's start: dies with ``parent``; Ctrl-C (sent to the whole process group)
    is left to the parent, which stops the pool."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from drake_mm.distributed import die_with_parent

    die_with_parent(parent)


def _rollout_block(source: RolloutSource, first_seed: int, n: int) -> list:
    """Episodes ``first_seed`` .. ``first_seed + n - 1`` in a worker (built on first use)."""
    if _WORKER.get("source") != source:
        torch.set_num_threads(1)  # the pool has one process per core
        _WORKER.update(source=source, built=source.build())
    env, pi_base, pi_grasp = _WORKER["built"]
    return [_episode(env, pi_base, pi_grasp, first_seed + k) for k in range(n)]


def _parallel_outcomes(
    source: RolloutSource, seed: int, workers: int, block: int, check: Check | None = None
) -> Generator[tuple, None, None]:
    """Episode outcomes in episode order, computed in blocks by ``workers`` processes (a few
    blocks ahead of the consumer); ``check`` is called while a block is awaited (at least
    every 0.2 s); the workers are stopped when the consumer stops (blocks under way are
    not needed then)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures import wait as wait_for
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(
        workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_worker_init,
        initargs=(os.getpid(),),
    )
    pending: deque = deque()
    blocks = itertools.count()

    def submit() -> None:
        pending.append(pool.submit(_rollout_block, source, seed + next(blocks) * block, block))

    try:
        for _ in range(2 * workers):
            submit()
        while True:
            future = pending.popleft()
            while check is not None and not future.done():
                check()
                wait_for([future], timeout=0.2)
            try:
                outcomes = future.result()
            except BrokenProcessPool:
                if check is not None:  # workers killed by the signal that stops the run
                    check()
                raise
            submit()
            yield from outcomes
    finally:
        _stop_pool(pool)


def _stop_pool(pool) -> None:
    """Shuts a ProcessPoolExecutor down without waiting for the tasks under way: its workers
    are terminated (SIGTERM) and joined."""
    processes = list((getattr(pool, "_processes", None) or {}).values())  # no public API
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        if p.is_alive():
            p.terminate()
    for p in processes:
        p.join(timeout=10)
    pool.shutdown(wait=True)


def collect_pairs_parallel(
    source: RolloutSource,
    n_samples: int,
    seed: int,
    workers: int,
    progress: bool = True,
    max_episodes: int | None = None,
    block: int = 50,
    check: Check | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """:func:`collect_pairs` with the episodes run by ``workers`` processes: the same pairs
    (episode k still uses seed + k, and the pairs are taken in episode order), in about
    1 / ``workers`` of the time. ``block`` episodes go to a worker at a time. The workers
    end with this process, also when it is killed
    (:func:`drake_mm.distributed.die_with_parent`); ``check`` is called at least every 0.2 s
    and may raise to stop the collection."""
    if workers < 1 or block < 1:
        raise ValueError(f"workers and block must be positive, got {workers} and {block}")
    outcomes = _parallel_outcomes(source, seed, workers, block, check)
    limit = max_episodes if max_episodes is not None else 10 * n_samples
    try:
        return _gather(outcomes, n_samples, limit, progress, check)
    finally:
        outcomes.close()
