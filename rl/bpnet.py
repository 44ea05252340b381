"""BP-Net: the robot base pose prediction network (paper Section IV-C).

Trained offline with MSE on pairs (s_obj, s_obj^grasp) collected by the frozen layer-1 and
layer-2 policies: for every step of an episode that ended in a successful grasp, the object pose
in the base frame then, and the object pose in the base frame at the grasp. Hidden layers
128-512-4096-512-128, ReLU after the first four (paper). Inputs and outputs are s_obj features
(x, y, cos psi, sin psi), standardised.
"""

import dataclasses as dc
import json
import sys
from pathlib import Path

import numpy as np
import torch
from torch import nn

from drake_mm.se2 import compose, wrap_angle
from rl.envs import obs_from_pose, pose_from_obs
from rl.errors import CheckpointError

HIDDEN = (128, 512, 4096, 512, 128)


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
    ) -> BpNetHistory:
        """Trains on (X, Y) feature pairs (N, 4) with a held-out split; returns the history."""
        from tqdm import tqdm

        rng = np.random.default_rng(seed)
        n = len(X)
        if n < 10:
            raise ValueError(f"BP-Net needs at least 10 samples, got {n}")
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
        if meta.get("hidden") != list(HIDDEN):
            raise CheckpointError(f"BP-Net checkpoint in {path} has layers {meta.get('hidden')}")
        out = cls()
        try:
            out.net.load_state_dict(state)
        except Exception as e:
            raise CheckpointError(f"corrupt BP-Net checkpoint in {path}: {e}") from None
        out.x_mean, out.x_std = np.array(meta["x_mean"]), np.array(meta["x_std"])
        out.y_mean, out.y_std = np.array(meta["y_mean"]), np.array(meta["y_std"])
        return out


def collect_pairs(
    env,
    pi_base,
    pi_grasp,
    n_samples: int,
    seed: int,
    progress: bool = True,
    max_episodes: int | None = None,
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

    Returns:
        (X, Y, stats) with X, Y of shape (n_samples, 4).
    """
    from tqdm import tqdm

    X: list[np.ndarray] = []
    Y: list[np.ndarray] = []
    episodes = successes = 0
    bar = tqdm(
        total=n_samples, desc="BP-Net data", unit="pair", disable=not progress, **_bar_rate()
    )
    limit = max_episodes if max_episodes is not None else 10 * n_samples
    while len(X) < n_samples:
        if episodes >= limit:
            bar.close()
            raise ValueError(
                f"BP-Net data: only {len(X)} of {n_samples} pairs after {episodes} "
                f"episodes ({successes} successful grasps); train layers 1-2 "
                "further first"
            )
        obs, _ = env.reset(seed=seed + episodes)
        episodes += 1
        traj = []
        while True:
            s_obj = obs[:4]
            a_base = np.clip(pi_base(s_obj), -1, 1)
            a_grasp = float(np.clip(pi_grasp(np.r_[s_obj, a_base]), -1, 1)[0])
            traj.append(s_obj.astype(float))
            arm_still = np.zeros(len(env.arm_joints))
            obs, _, term, trunc, info = env.step(np.r_[a_base, arm_still, a_grasp])
            if term or trunc:
                break
        if info["success"]:
            successes += 1
            # Label: the true object pose in the base frame at the grasp (privileged in sim).
            grasp_feat = obs_from_pose(env.object_in_base())
            take = traj[: n_samples - len(X)]
            X.extend(take)
            Y.extend([grasp_feat] * len(take))
            bar.update(len(take))
    bar.close()
    return np.array(X), np.array(Y), {"episodes": episodes, "successful": successes}
