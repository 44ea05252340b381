"""Policy files that cannot run code when loaded: tensors plus a JSON spec, one hash over both.

A layer policy is stored as ``NAME.pt`` — the SB3 ``SACPolicy`` state dict, tensors only, read
with ``torch.load(weights_only=True)`` — and ``NAME.json``: the format tag, the observation and
action spaces (bounds), the network architecture and a SHA-256 over the spec (every other field
of the JSON, canonically serialised) and the bytes of ``NAME.pt``. Loading checks the hash (a
damaged, edited or swapped file is an error, never a silently different policy), rebuilds the
policy from the spec, loads the tensors strictly and checks they are finite. Identical policies
give identical bytes. Format 1 (the hash covered the tensors only) loads only to be converted
(``drake-mm export-policy FOLDER``). SB3's own ``.zip`` files go through pickle and are only a
fallback for a training run's own folders.
"""

import hashlib
import io
import json
import os
from pathlib import Path

import numpy as np

from rl.errors import CheckpointError

FORMAT = "drake-mm-sac-policy/2"
LEGACY_FORMAT = "drake-mm-sac-policy/1"  # the spec was not covered by the hash


def _spec_hash(spec: dict, pt_bytes: bytes) -> str:
    """SHA-256 over a spec (without its own hash field, keys sorted) and the tensors' bytes."""
    body = {k: v for k, v in spec.items() if k != "sha256"}
    h = hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode())
    h.update(b"\0")
    h.update(pt_bytes)
    return h.hexdigest()


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _box(space) -> dict:
    return {
        "low": np.asarray(space.low, float).tolist(),
        "high": np.asarray(space.high, float).tolist(),
    }


def save_policy(policy, path: str | Path) -> Path:
    """Writes ``path.pt`` and ``path.json`` (``path`` without suffix) atomically; the JSON is
    written last, so its presence marks a complete pair. Returns the JSON's path.

    Args:
        policy: An SB3 ``SACPolicy`` (e.g. ``model.policy``) with Box spaces and an MLP, or
            a :class:`rl.hybrid.HybridSACPolicy` (its ``hybrid`` settings go into the spec).
    """
    import torch

    stem = Path(path)
    stem.parent.mkdir(parents=True, exist_ok=True)
    pt, js = stem.with_suffix(".pt"), stem.with_suffix(".json")
    actor = policy.actor
    arch = policy.net_arch
    if not isinstance(arch, dict):
        arch = {"pi": arch, "qf": arch}
    spec = {
        "format": FORMAT,
        "observation_space": _box(policy.observation_space),
        "action_space": _box(policy.action_space),
        "net_arch": {"pi": [int(n) for n in arch["pi"]], "qf": [int(n) for n in arch["qf"]]},
        "activation": policy.activation_fn.__name__,
        "n_critics": int(policy.critic.n_critics),
        "log_std_init": float(getattr(policy, "log_std_init", -3.0)),
        "use_sde": bool(actor.use_sde),
    }
    if hasattr(policy, "hybrid"):  # rl.hybrid.HybridSACPolicy (HRL, CL)
        spec["hybrid"] = {"hybrid": bool(policy.hybrid), "grasp_bias": float(policy.grasp_bias)}
    state = {k: v.detach().cpu().contiguous() for k, v in policy.state_dict().items()}
    buffer = io.BytesIO()  # a file name would enter the archive (and a temporary one, the pid)
    torch.save(state, buffer)
    pt_bytes = buffer.getvalue()
    spec["sha256"] = _spec_hash(spec, pt_bytes)
    tmp_pt = pt.with_name(f".{pt.name}.{os.getpid()}.tmp")
    tmp_pt.write_bytes(pt_bytes)
    tmp_pt.replace(pt)
    tmp_js = js.with_name(f".{js.name}.{os.getpid()}.tmp")
    tmp_js.write_text(json.dumps(spec, indent=2) + "\n")
    tmp_js.replace(js)
    return js


def load_policy(path: str | Path, *, legacy: bool = False):
    """The ``SACPolicy`` of ``path.json`` / ``path.pt`` (``path`` with or without suffix).

    Args:
        legacy: Also load format 1, whose spec no hash covers (only to convert it).

    Raises:
        CheckpointError: a missing file, an unknown format, a hash mismatch (damaged or edited
            spec or weights), a state dict that does not fit the spec, or non-finite weights.
    """
    import torch
    from gymnasium import spaces
    from stable_baselines3.sac.policies import SACPolicy

    stem = Path(path)
    if stem.suffix in (".json", ".pt"):
        stem = stem.with_suffix("")
    pt, js = stem.with_suffix(".pt"), stem.with_suffix(".json")
    for f in (js, pt):
        if not f.exists():
            raise CheckpointError(f"policy file missing: {f}")
    try:
        spec = json.loads(js.read_text())
    except (OSError, ValueError) as e:
        raise CheckpointError(f"corrupt policy spec {js}: {e}") from None
    if isinstance(spec, dict) and spec.get("format") == LEGACY_FORMAT:
        if not legacy:
            raise CheckpointError(
                f"{js} is an older policy file whose spec no hash covers; if you trust it, "
                f"convert it with `drake-mm export-policy {stem.parent.parent}`"
            )
        if _sha256(pt) != spec.get("sha256"):
            raise CheckpointError(f"damaged policy weights {pt}: SHA-256 differs from {js.name}")
    elif not isinstance(spec, dict) or spec.get("format") != FORMAT:
        raise CheckpointError(f"{js}: not a {FORMAT} file")
    elif _spec_hash(spec, pt.read_bytes()) != spec.get("sha256"):
        raise CheckpointError(
            f"damaged or edited policy {js}: the SHA-256 of its spec and {pt.name} differs "
            "from the one recorded"
        )
    try:
        activation = {"ReLU": torch.nn.ReLU, "Tanh": torch.nn.Tanh}[spec["activation"]]

        def box(d):
            return spaces.Box(
                np.asarray(d["low"], np.float32),
                np.asarray(d["high"], np.float32),
                dtype=np.float32,
            )

        kind: type = SACPolicy
        extra = {}
        if "hybrid" in spec:
            from rl.hybrid import HybridSACPolicy

            kind = HybridSACPolicy
            extra = {
                "hybrid": bool(spec["hybrid"]["hybrid"]),
                "grasp_bias": float(spec["hybrid"]["grasp_bias"]),
            }
        policy = kind(
            box(spec["observation_space"]),
            box(spec["action_space"]),
            lambda _: 0.0,
            net_arch=dict(spec["net_arch"]),
            activation_fn=activation,
            n_critics=int(spec["n_critics"]),
            log_std_init=float(spec["log_std_init"]),
            use_sde=bool(spec["use_sde"]),
            **extra,
        )
        state = torch.load(pt, map_location="cpu", weights_only=True)
        policy.load_state_dict(state, strict=True)
    except CheckpointError:
        raise
    except Exception as e:
        msg = " ".join(str(e).split())[:300]
        raise CheckpointError(f"policy {js} does not load: {msg}") from None
    if not all(torch.isfinite(t).all() for t in policy.state_dict().values()):
        raise CheckpointError(f"policy weights in {pt} are not finite")
    policy.set_training_mode(False)
    return policy


#: The file beside a run's pickle files that records their SHA-256 (name -> hex digest).
RECORD = "sha256.json"


def _records(folder: Path) -> dict:
    try:
        data = json.loads((folder / RECORD).read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def record_hash(path: Path) -> None:
    """Records the SHA-256 of a file the run just wrote (``sha256.json`` beside it)."""
    data = _records(path.parent)
    data[path.name] = _sha256(path)
    tmp = path.parent / f".{RECORD}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True))
    tmp.replace(path.parent / RECORD)


def check_recorded(path: Path) -> None:
    """Raises unless ``path`` is a file the run wrote: its SHA-256 is the one recorded.

    Raises:
        CheckpointError: missing, not recorded, or changed since the run wrote it.
    """
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"policy checkpoint missing: {path}")
    expected = _records(path.parent).get(path.name)
    if expected is None or expected != _sha256(path):
        why = "has no recorded SHA-256" if expected is None else "changed since the run wrote it"
        raise CheckpointError(
            f"{path} {why} ({path.parent / RECORD}): it was not written by this training run, "
            "and SB3 files go through pickle, which can run code; refusing to load it"
        )


def params_hash(model) -> str:
    """SHA-256 of a model's (or a bare policy's) parameters: verifies that frozen layers do
    not change and that a policy is the one a run recorded."""
    policy = model.policy if hasattr(model, "policy") else model
    h = hashlib.sha256()
    for name, t in sorted(policy.state_dict().items()):
        h.update(name.encode())
        h.update(t.detach().cpu().numpy().tobytes())
    return h.hexdigest()


def load_layer_policy(folder: Path, trust_pickle: bool = False, run_files: bool = False):
    """A layer folder's policy for acting: ``policy.json`` + ``policy.pt`` (no code runs on
    load). SB3's ``model.zip`` / ``policy.zip`` load through pickle and are only read with
    ``trust_pickle`` (the user vouches for them) or ``run_files`` (a training run reading its
    own folder: only a zip whose SHA-256 is the one the run recorded, :func:`check_recorded`).

    Raises:
        CheckpointError: missing or damaged files, only pickle files without trust, or a zip
            the run did not write.
    """
    folder = Path(folder)
    if (folder / "policy.json").exists():
        return load_policy(folder / "policy.json")
    zips = [z for z in ("model.zip", "policy.zip") if (folder / z).exists()]
    if zips and run_files and not trust_pickle:
        check_recorded(folder / zips[0])
    elif zips and not trust_pickle:
        raise CheckpointError(
            f"{folder} has only SB3 {zips[0]} (pickle, which can run code when loaded); if you "
            f"trust it, pass --trust-pickle or convert it with "
            f"`drake-mm export-policy {folder.parent}`"
        )
    return load_layer(folder / "model.zip")


def load_layer(path: Path):
    """A trained layer (SB3 SAC model, or its bare policy) through pickle, with a clear error
    when missing or corrupt: only for a training run's own files. ``layerK/model.zip`` is the
    full model (resumable); when only the small ``layerK/policy.zip`` is present, the policy is
    loaded instead."""
    from stable_baselines3 import SAC
    from stable_baselines3.sac.policies import SACPolicy

    path = Path(path)
    policy_path = path.with_name("policy.zip")
    if not path.exists() and policy_path.exists():
        try:
            return SACPolicy.load(str(policy_path), device="cpu")
        except Exception as e:
            raise CheckpointError(f"corrupt policy checkpoint {policy_path}: {e}") from None
    if not path.exists():
        raise CheckpointError(f"policy checkpoint missing: {path}")
    try:
        return SAC.load(path, device="cpu")
    except Exception as e:
        raise CheckpointError(f"corrupt policy checkpoint {path}: {e}") from None
