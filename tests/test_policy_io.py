"""Policy files as tensors + a JSON spec: round trip, and every damage is a clear error that
runs no code."""

import json
import pickle

import numpy as np
import pytest
import torch

from rl.errors import CheckpointError
from rl.policy import DEFAULT_POLICY_3J, LayeredPolicy
from rl.policy_io import _sha256, load_layer_policy, load_policy, save_policy


@pytest.fixture(scope="module")
def source():
    return load_layer_policy(DEFAULT_POLICY_3J / "layer3")


def test_round_trip_acts_identically(source, tmp_path):
    save_policy(source, tmp_path / "p")
    loaded = load_policy(tmp_path / "p.json")
    obs = np.random.default_rng(0).normal(size=(32, 10)).astype(np.float32)
    a = source.predict(obs, deterministic=True)[0]
    b = loaded.predict(obs, deterministic=True)[0]
    np.testing.assert_array_equal(a, b)
    spec = json.loads((tmp_path / "p.json").read_text())
    assert spec["sha256"] == _sha256(tmp_path / "p.pt")
    assert spec["net_arch"] == {"pi": [128, 128, 128], "qf": [128, 128, 128]}


def test_flipped_bytes_are_detected(source, tmp_path):
    save_policy(source, tmp_path / "p")
    raw = bytearray((tmp_path / "p.pt").read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    (tmp_path / "p.pt").write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="damaged policy weights"):
        load_policy(tmp_path / "p")


def test_missing_and_foreign_files_are_clear_errors(source, tmp_path):
    with pytest.raises(CheckpointError, match="policy file missing"):
        load_policy(tmp_path / "nothing")
    save_policy(source, tmp_path / "p")
    (tmp_path / "p.json").write_text('{"format": "something else"}')
    with pytest.raises(CheckpointError, match="not a drake-mm-sac-policy"):
        load_policy(tmp_path / "p")
    (tmp_path / "p.json").write_text("{ not json")
    with pytest.raises(CheckpointError, match="corrupt policy spec"):
        load_policy(tmp_path / "p")


def test_non_finite_weights_are_rejected(source, tmp_path):
    save_policy(source, tmp_path / "p")
    state = torch.load(tmp_path / "p.pt", weights_only=True)
    key = next(iter(state))
    state[key] = torch.full_like(state[key], float("nan"))
    torch.save(state, tmp_path / "p.pt")
    spec = json.loads((tmp_path / "p.json").read_text())
    spec["sha256"] = _sha256(tmp_path / "p.pt")  # a consistent but poisoned pair
    (tmp_path / "p.json").write_text(json.dumps(spec))
    with pytest.raises(CheckpointError, match="not finite"):
        load_policy(tmp_path / "p")


class _Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_a_crafted_pickle_never_runs(source, tmp_path):
    save_policy(source, tmp_path / "p")
    marker = tmp_path / "pwned"
    with open(tmp_path / "p.pt", "wb") as f:
        pickle.dump({"x": _Payload(str(marker))}, f)
    spec = json.loads((tmp_path / "p.json").read_text())
    spec["sha256"] = _sha256(tmp_path / "p.pt")  # even with a matching hash
    (tmp_path / "p.json").write_text(json.dumps(spec))
    with pytest.raises(CheckpointError, match="does not load"):
        load_policy(tmp_path / "p")
    assert not marker.exists()


def test_shipped_policy_folders_hold_no_pickle_files():
    from rl.policy import DEFAULT_POLICY

    for folder in (DEFAULT_POLICY, DEFAULT_POLICY_3J):
        for k in (1, 2, 3):
            layer = folder / f"layer{k}"
            assert (layer / "policy.json").exists() and (layer / "policy.pt").exists()
        assert LayeredPolicy(folder).arm_joints in (3, 6)


def test_a_folder_of_sb3_zips_is_refused_without_trust(tmp_path):
    from rl.errors import CheckpointError as Err

    for k in (1, 2, 3):
        (tmp_path / f"layer{k}").mkdir()
        (tmp_path / f"layer{k}" / "policy.zip").write_bytes(b"PK\x03\x04 anything")
    with pytest.raises(Err, match=r"pickle.*export-policy"):
        LayeredPolicy(tmp_path)


def test_trust_pickle_loads_a_folder_of_sb3_zips_and_acts_the_same(tmp_path, capsys):
    """A folder of SB3 zips (the user's own) loads with --trust-pickle, never without."""
    from drake_mm.cli import main

    src = LayeredPolicy(DEFAULT_POLICY_3J)
    for k in (1, 2, 3):
        layer = load_layer_policy(DEFAULT_POLICY_3J / f"layer{k}")
        (tmp_path / f"layer{k}").mkdir()
        layer.save(str(tmp_path / f"layer{k}" / "policy.zip"))  # SB3's own (pickle) format
    with pytest.raises(Exception, match="--trust-pickle"):
        LayeredPolicy(tmp_path)
    trusted = LayeredPolicy(tmp_path, trust_pickle=True)
    obs = np.r_[1.0, 0.2, 1.0, 0.0, 0.1, -0.2, 0.3].astype(np.float32)
    np.testing.assert_allclose(trusted.act(obs), src.act(obs), atol=1e-6)
    out = tmp_path / "ev"
    argv = ["evaluate", "--methods", "ours-3j", "--episodes", "2", "--quiet", "--out", str(out)]
    assert main([*argv, "--policy", f"ours-3j={tmp_path}"]) == 2
    assert "--trust-pickle" in capsys.readouterr().err
    assert main([*argv, "--policy", f"ours-3j={tmp_path}", "--trust-pickle"]) == 0
