"""Policy files as tensors + a JSON spec: round trip, and every damage is a clear error that
runs no code."""

import json
import pickle

import numpy as np
import pytest
import torch

from rl.errors import CheckpointError
from rl.policy import DEFAULT_POLICY_3J, LayeredPolicy
from rl.policy_io import _spec_hash, load_layer_policy, load_policy, save_policy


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
    assert spec["sha256"] == _spec_hash(spec, (tmp_path / "p.pt").read_bytes())
    assert spec["net_arch"] == {"pi": [128, 128, 128], "qf": [128, 128, 128]}


def test_flipped_bytes_are_detected(source, tmp_path):
    save_policy(source, tmp_path / "p")
    raw = bytearray((tmp_path / "p.pt").read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    (tmp_path / "p.pt").write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="damaged or edited policy"):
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
    spec["sha256"] = _spec_hash(spec, (tmp_path / "p.pt").read_bytes())  # consistent, poisoned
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
    spec["sha256"] = _spec_hash(spec, (tmp_path / "p.pt").read_bytes())  # even a matching hash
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


@pytest.mark.parametrize(
    "edit",
    [
        lambda spec: spec["action_space"]["high"].__setitem__(0, 0.5),
        lambda spec: spec.__setitem__("log_std_init", 0.0),
        lambda spec: spec["observation_space"]["low"].__setitem__(0, -1.0),
    ],
    ids=["action-bound", "log-std-init", "observation-bound"],
)
def test_an_edited_spec_is_detected(source, tmp_path, edit):
    """The hash covers policy.json's spec with the tensors: an edited action bound or
    ``log_std_init`` loaded silently before and changed the results (100 % -> 66.7 %)."""
    save_policy(source, tmp_path / "p")
    spec = json.loads((tmp_path / "p.json").read_text())
    edit(spec)
    (tmp_path / "p.json").write_text(json.dumps(spec, indent=2))
    with pytest.raises(CheckpointError, match="damaged or edited policy"):
        load_policy(tmp_path / "p")


def test_identical_policies_give_identical_bytes(source, tmp_path):
    """policy.pt held the temporary file's name (with the process id) before: two identical
    saves differed in their SHA-256; now every byte is the same, across processes too."""
    import subprocess
    import sys

    save_policy(source, tmp_path / "a")
    code = (
        "from rl.policy import DEFAULT_POLICY_3J; "
        "from rl.policy_io import load_layer_policy, save_policy; "
        f"save_policy(load_layer_policy(DEFAULT_POLICY_3J / 'layer3'), {str(tmp_path / 'b')!r})"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    for suffix in (".pt", ".json"):
        a, b = (tmp_path / f"a{suffix}").read_bytes(), (tmp_path / f"b{suffix}").read_bytes()
        assert a == b, suffix


def test_a_format_1_file_is_refused_until_converted(source, tmp_path, capsys):
    """Format 1 (hash over the tensors only) does not load as a policy; ``export-policy``
    converts it (the same tensors) and the result loads."""
    from drake_mm.cli import main
    from rl.policy_io import LEGACY_FORMAT, _sha256

    for k in (1, 2, 3):
        layer = tmp_path / f"layer{k}"
        save_policy(load_layer_policy(DEFAULT_POLICY_3J / f"layer{k}"), layer / "policy")
        spec = json.loads((layer / "policy.json").read_text())
        spec.update(format=LEGACY_FORMAT, sha256=_sha256(layer / "policy.pt"))
        (layer / "policy.json").write_text(json.dumps(spec))
    with pytest.raises(CheckpointError, match=r"older policy file.*export-policy"):
        LayeredPolicy(tmp_path)
    assert main(["export-policy", str(tmp_path)]) == 0
    capsys.readouterr()
    converted = LayeredPolicy(tmp_path)
    obs = np.r_[1.0, 0.2, 1.0, 0.0, 0.1, -0.2, 0.3].astype(np.float32)
    np.testing.assert_array_equal(converted.act(obs), LayeredPolicy(DEFAULT_POLICY_3J).act(obs))


def test_a_zip_the_run_did_not_write_is_never_unpickled(tmp_path, capsys):
    """``train --layers 3 --out DIR`` unpickled a planted ``DIR/layer1/model.zip`` before (a
    payload ran); a run's own folder now loads only zips whose recorded SHA-256 matches, and
    ``export-policy`` asks for ``--trust-pickle`` for any other."""
    from drake_mm.cli import main
    from drake_mm.config import Scenario
    from rl.learn.config import TrainConfig
    from rl.learn.pipeline import train_pipeline
    from rl.policy_io import record_hash

    marker = tmp_path / "pwned"
    for k in (1, 2, 3):
        (tmp_path / "run" / f"layer{k}").mkdir(parents=True)
        with open(tmp_path / "run" / f"layer{k}" / "model.zip", "wb") as f:
            pickle.dump(_Payload(str(marker)), f)
    cfg = TrainConfig(steps_per_layer=[100, 100, 100], shaping=False)
    with pytest.raises(CheckpointError, match="no recorded SHA-256"):
        train_pipeline(tmp_path / "run", Scenario(), cfg, layers=(3,), progress=False)
    assert main(["export-policy", str(tmp_path / "run")]) == 2
    assert "no recorded SHA-256" in capsys.readouterr().err
    record_hash(tmp_path / "run" / "layer1" / "model.zip")
    (tmp_path / "run" / "layer1" / "model.zip").write_bytes(b"changed after the run")
    with pytest.raises(CheckpointError, match="changed since the run wrote it"):
        load_layer_policy(tmp_path / "run" / "layer1", run_files=True)
    assert not marker.exists()
