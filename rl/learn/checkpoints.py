"""The files a stage resumes from and selects with, each written atomically: checkpoints
(model + replay buffer), ``final.zip``, the best validated model.

SB3's zips and replay buffers go through pickle, which can run code: every one a run writes has
its SHA-256 recorded beside it (``sha256.json`` in its folder), and a run unpickles only files
whose hash is the recorded one (:func:`rl.policy_io.check_recorded`): a file planted in the
folder, or changed after the run wrote it, is refused."""

import json
from pathlib import Path

from rl.learn.validation import selection_key
from rl.policy_io import RECORD, check_recorded, record_hash

#: The newest complete checkpoints kept (a damaged newest falls back to an older one).
KEEP_CHECKPOINTS = 3


def save_atomic(obj, path: Path) -> None:
    """``obj.save`` (an SB3 model or policy) to a temporary file, then renamed onto ``path``."""
    tmp = path.with_name(f".{path.stem}.tmp.zip")
    obj.save(str(tmp))
    tmp.replace(path)
    record_hash(path)


def list_checkpoints(folder: Path) -> list[tuple[Path, Path, int]]:
    """Complete (model, replay buffer, steps) pairs in a checkpoint folder, newest first."""
    found = []
    for zip_path in folder.glob("sac_*_steps.zip"):
        try:
            steps = int(zip_path.stem.split("_")[-2])
        except ValueError:
            continue
        buf = folder / f"sac_replay_buffer_{steps}_steps.pkl"
        if buf.exists():
            found.append((zip_path, buf, steps))
    return sorted(found, key=lambda c: -c[2])


def save_checkpoint(model, d: Path) -> Path:
    """Model + replay buffer at the model's step count, each through a temporary file; the
    model is written last, so its presence marks a complete pair."""
    d.mkdir(parents=True, exist_ok=True)
    n = model.num_timesteps
    buf = d / f"sac_replay_buffer_{n}_steps.pkl"
    tmp = d / f".sac_replay_buffer_{n}_steps.tmp.pkl"
    model.save_replay_buffer(tmp)
    tmp.replace(buf)
    record_hash(buf)
    path = d / f"sac_{n}_steps.zip"
    save_atomic(model, path)
    prune_checkpoints(d)
    return path


def prune_checkpoints(d: Path, keep: int = KEEP_CHECKPOINTS) -> None:
    """Deletes all but the newest ``keep`` complete checkpoints (each replay buffer is ~25 MB
    at the default budget)."""
    for zip_path, buf, _ in list_checkpoints(d)[keep:]:
        zip_path.unlink(missing_ok=True)
        buf.unlink(missing_ok=True)


def load_checkpoint(folder: Path, env, label: str, algo=None, attach=None):
    """The newest checkpoint of a stage that loads (model and replay buffer), saying which; a
    damaged one is reported and skipped. None when there is none.

    Args:
        algo: The SB3 algorithm class (default SAC).
        attach: Called with the loaded model before use (e.g. to re-attach a frozen prior).
    """
    from stable_baselines3 import SAC

    algo = algo or SAC
    for zip_path, buf, steps in list_checkpoints(folder):
        try:
            check_recorded(zip_path)
            check_recorded(buf)
            model = algo.load(zip_path, env=env, device="cpu")
            model.load_replay_buffer(buf)
        except Exception as e:  # truncated or damaged files of an older, non-atomic writer
            msg = " ".join(str(e).split())[:120] or type(e).__name__
            print(f"{label}: checkpoint {zip_path.name} is damaged ({msg}); trying older")
            continue
        if attach is not None:
            attach(model)
        print(f"{label}: resuming from its checkpoint at step {steps} ({zip_path})")
        return model, steps
    return None


class BestModel:
    """The best validated model of a stage so far (``best_model.zip`` + ``best.json``).

    Args:
        folder: The stage's folder.
        layer: Validation semantics (selects the ranking, :func:`selection_key`).
        resume_step: When resuming from a checkpoint at this step, a best model recorded
            after it is discarded (its run was lost); None starts afresh.
    """

    def __init__(self, folder: Path, layer: int, resume_step: int | None):
        self.path = folder / "best_model.zip"
        self.meta = folder / "best.json"
        self.layer = layer
        self.row: dict | None = None
        if resume_step is not None and self.meta.exists() and self.path.exists():
            try:
                row = json.loads(self.meta.read_text())
            except (OSError, ValueError):
                row = None
            if isinstance(row, dict) and row.get("steps", resume_step + 1) <= resume_step:
                self.row = row
        if self.row is None:
            self.meta.unlink(missing_ok=True)

    def offer(self, model, row: dict) -> None:
        if self.row is not None and selection_key(self.layer, row) <= selection_key(
            self.layer, self.row
        ):
            return
        save_atomic(model, self.path)
        tmp = self.meta.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(row, indent=2))
        tmp.replace(self.meta)
        self.row = dict(row)


__all__ = [
    "KEEP_CHECKPOINTS",
    "RECORD",
    "BestModel",
    "check_recorded",
    "list_checkpoints",
    "load_checkpoint",
    "prune_checkpoints",
    "record_hash",
    "save_atomic",
    "save_checkpoint",
]
