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


def _copy_policy_folder(src, dst):
    for k in (1, 2, 3):
        save_policy(load_layer_policy(src / f"layer{k}"), dst / f"layer{k}" / "policy")


def _policy_with_spaces(observation, action):
    """A fresh SB3 policy with the given spaces (what another run or an edit would give)."""
    from stable_baselines3.sac.policies import SACPolicy

    return SACPolicy(observation, action, lambda _: 1e-3, net_arch=[8, 8])


@pytest.mark.parametrize("arm_joints", [3, 6])
def test_layer_spaces_are_those_of_the_environments_built(arm_joints):
    """:func:`rl.layers.layer_spaces` (no environment built) against the spaces of the layer
    environments and HRL / CL's stage environments actually built, and the observations they
    return."""
    from rl.envs import PreGraspEnv
    from rl.hrl_cl import StageEnv
    from rl.layers import ArmLayerEnv, BaseLayerEnv, GraspLayerEnv, layer_spaces

    env = PreGraspEnv(arm_joints=arm_joints)
    stay = lambda obs: np.zeros(2)  # noqa: E731
    no_grasp = lambda obs: np.array([-1.0])  # noqa: E731
    built = {
        "layer1": BaseLayerEnv(env),
        "layer2": GraspLayerEnv(env, stay),
        "layer3": ArmLayerEnv(env, stay, no_grasp),
        "stage1": StageEnv(env, 1),
        "stage2": StageEnv(env, 2),
        "stage3": StageEnv(env, 3),
        "hrl": StageEnv(env, 3),
    }
    for name, layer_env in built.items():
        observation, action = layer_spaces(name, arm_joints)
        assert observation == layer_env.observation_space, name
        assert action == layer_env.action_space, name
        obs, _ = layer_env.reset(seed=0)
        assert observation.contains(obs), name
    with pytest.raises(ValueError, match="unknown policy layer 'layer4'"):
        layer_spaces("layer4", arm_joints)


def _narrow_action(folder):
    """Layer 3 with its action bounds halved: an actor that commands half the joint speed."""
    from gymnasium import spaces

    policy = load_layer_policy(folder / "layer3")
    policy.action_space = spaces.Box(-0.5, 0.5, shape=policy.action_space.shape)
    return "layer3", policy, r"action space has low\[0\] = -0.5, the layer3 environment's has -1"


def _wider_observation(folder):
    """Layer 2 that observes seven numbers (another layer's network) instead of six."""
    from gymnasium import spaces

    obs = spaces.Box(-10.0, 10.0, shape=(7,), dtype=np.float32)
    policy = _policy_with_spaces(obs, spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32))
    return "layer2", policy, r"observation space has shape \(7,\), the layer2 environment's has"


@pytest.mark.parametrize("edit", [_narrow_action, _wider_observation])
def test_a_policy_whose_spaces_do_not_fit_its_layer_is_refused(tmp_path, edit):
    """Spaces that differ from the layer environment's, written by the project's own writer
    (a valid hash: the file loads), loaded silently into ``ours`` before; now a one-line
    CheckpointError names the layer and the mismatch."""
    _copy_policy_folder(DEFAULT_POLICY_3J, tmp_path)
    layer, policy, message = edit(tmp_path)
    save_policy(policy, tmp_path / layer / "policy")
    load_policy(tmp_path / layer / "policy")  # the file itself is intact
    with pytest.raises(CheckpointError, match=rf"{tmp_path / layer} does not fit.*{message}"):
        LayeredPolicy(tmp_path)


def test_an_hrl_policy_whose_observation_bounds_differ_is_refused(tmp_path):
    from gymnasium import spaces

    from rl.hrl_cl import SinglePolicy

    obs = spaces.Box(-20.0, 20.0, shape=(10,), dtype=np.float32)  # the env's are +-10 / +-1
    act = spaces.Box(-1.0, 1.0, shape=(9,), dtype=np.float32)
    save_policy(_policy_with_spaces(obs, act), tmp_path / "hrl" / "policy")
    with pytest.raises(CheckpointError, match=r"hrl does not fit.*observation space has low\[0\]"):
        SinglePolicy(tmp_path, "hrl")


def test_lower_from_a_layer_whose_spaces_do_not_fit_is_refused_before_training(tmp_path):
    """``train --layers 2 --lower-from SRC``: SRC's layer 1 observing five numbers was taken
    as pi_base before (and failed inside training); now refused before any step."""
    from gymnasium import spaces

    from drake_mm.config import Scenario
    from rl.learn.config import TrainConfig
    from rl.learn.pipeline import train_pipeline

    obs = spaces.Box(-10.0, 10.0, shape=(5,), dtype=np.float32)
    act = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    save_policy(_policy_with_spaces(obs, act), tmp_path / "src" / "layer1" / "policy")
    cfg = TrainConfig(steps_per_layer=[100, 100, 100], shaping=False)
    with pytest.raises(CheckpointError, match=r"layer1 does not fit the layer1 environment"):
        train_pipeline(
            tmp_path / "run",
            Scenario(),
            cfg,
            layers=(2,),
            progress=False,
            lower_from=tmp_path / "src",
        )
    assert not (tmp_path / "run" / "layer2").exists()


def _headroom_layer1(folder, headroom: float, high=None):
    """The shipped layer 1 with its action space widened to +-(1 + headroom) (a policy that
    ``train --layer1-headroom`` would write: the same network, its tanh scaled further)."""
    from gymnasium import spaces

    policy = load_layer_policy(folder / "layer1")
    bound = np.float32(1.0 + headroom)
    hi = np.full(2, bound, np.float32) if high is None else np.asarray(high, np.float32)
    policy.action_space = spaces.Box(-hi, hi, dtype=np.float32)
    save_policy(policy, folder / "layer1" / "policy")
    return policy


def test_a_layer1_with_headroom_loads_and_its_action_is_clipped_before_it_is_fed_on(tmp_path):
    """A layer-1 policy whose action space is +-(1 + h) (``train --layer1-headroom``) fits its
    layer; the composite feeds pi_grasp and pi_arm, and decodes, the action clipped to
    [-1, 1]: by hand, clip((1 + h) tanh(mu)) from the shipped layer's own deterministic
    action tanh(mu)."""
    from rl.layers import frozen, layer_spaces, policy_headroom

    h = 0.15
    _copy_policy_folder(DEFAULT_POLICY_3J, tmp_path)
    shipped = frozen(load_layer_policy(DEFAULT_POLICY_3J / "layer1"))
    wide = _headroom_layer1(tmp_path, h)
    assert policy_headroom(wide) == pytest.approx(h, abs=1e-6)  # float32 of 1.15, less 1
    assert layer_spaces("layer1", 3, policy_headroom(wide))[1] == wide.action_space
    composite, reference = LayeredPolicy(tmp_path), LayeredPolicy(DEFAULT_POLICY_3J)
    rng = np.random.default_rng(3)
    clipped = 0
    for _ in range(20):
        obs = np.r_[rng.uniform(-2, 2, 2), np.cos(t := rng.uniform(-3, 3)), np.sin(t), np.zeros(3)]
        a_ship = shipped(obs[:4])
        by_hand = np.clip((1.0 + h) * a_ship, -1.0, 1.0)  # unscale of [-b, b] is b * tanh
        act = composite.act(obs)
        # float32 tanh times float32 1.15: a few ulps of 1 apart at most
        np.testing.assert_allclose(act[:2], by_hand, atol=1e-6)
        clipped += int(np.any(np.abs((1.0 + h) * a_ship) > 1.0))
        if np.array_equal(by_hand, a_ship):  # nothing clipped or scaled differs: same act
            np.testing.assert_array_equal(act, reference.act(obs))
    assert clipped  # some of the 20 observations command past the limits


@pytest.mark.parametrize(
    "high, why",
    [
        ([1.15, 1.0], r"action space has low\[0\] = -1.15, the layer1 environment's has -1 "),
        ([2.5, 2.5], r"action space has low\[0\] = -2.5, the layer1 environment's has -1 "),
    ],
)
def test_a_layer1_with_uneven_or_too_wide_action_bounds_is_refused(tmp_path, high, why):
    """Headroom is one number for both components and at most MAX_HEADROOM: any other widened
    space (another scaling of the network's output) is refused with the mismatch named."""
    _copy_policy_folder(DEFAULT_POLICY_3J, tmp_path)
    _headroom_layer1(tmp_path, 0.0, high=high)
    with pytest.raises(CheckpointError, match=rf"{tmp_path / 'layer1'} does not fit.*{why}"):
        LayeredPolicy(tmp_path)
    with pytest.raises(CheckpointError, match=r"\+-\(1 \+ h\) for one headroom h of 0 to 1\)"):
        LayeredPolicy(tmp_path)
