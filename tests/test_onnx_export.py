"""The ONNX export (the real-robot path): onnxruntime's actions equal torch's."""

import json

import numpy as np
import pytest

from drake_mm.cli import main
from rl.onnx_export import OnnxLayeredPolicy
from rl.policy import DEFAULT_POLICY, DEFAULT_POLICY_3J, LayeredPolicy
from rl.policy_io import load_layer_policy


@pytest.fixture(scope="module", params=[DEFAULT_POLICY, DEFAULT_POLICY_3J], ids=["6j", "3j"])
def exported(request, tmp_path_factory):
    out = tmp_path_factory.mktemp("onnx")
    assert main(["export-policy", "--policy", str(request.param), "--onnx", str(out)]) == 0
    return request.param, out


def test_each_layer_equals_torch_on_10k_observations(exported):
    import onnxruntime as ort

    folder, out = exported
    rng = np.random.default_rng(0)
    for k in (1, 2, 3):
        policy = load_layer_policy(folder / f"layer{k}")
        space = policy.observation_space
        lo = np.maximum(space.low, -3.0)
        hi = np.minimum(space.high, 3.0)
        obs = rng.uniform(lo, hi, size=(10_000, space.shape[0])).astype(np.float32)
        torch_actions, _ = policy.predict(obs, deterministic=True)
        sess = ort.InferenceSession(str(out / f"layer{k}.onnx"))
        onnx_actions = sess.run(None, {"obs": obs})[0]
        np.testing.assert_allclose(onnx_actions, torch_actions, atol=1e-5, rtol=0)


def test_composite_glue_equals_the_layered_policy(exported):
    folder, out = exported
    spec = json.loads((out / "composite.json").read_text())
    n = len(spec["arm_joints"])
    torch_policy, onnx_policy = LayeredPolicy(folder), OnnxLayeredPolicy(out)
    assert torch_policy.arm_joints == n
    rng = np.random.default_rng(1)
    obs = np.c_[
        rng.uniform(-3, 3, (2000, 2)),
        np.cos(a := rng.uniform(-np.pi, np.pi, 2000)),
        np.sin(a),
        rng.uniform(-np.pi, np.pi, (2000, n)),
    ].astype(np.float32)
    batch = onnx_policy.act_batch(obs)
    for i in range(0, 2000, 97):  # the torch composite acts one observation at a time
        np.testing.assert_allclose(batch[i], torch_policy.act(obs[i]), atol=1e-5)
    assert "grasp_check" in spec and spec["decode"]["grasp"].endswith("> 0.8")


def test_export_of_a_missing_policy_is_a_clean_error(tmp_path, capsys):
    assert main(["export-policy", "--policy", str(tmp_path / "nope"), "--onnx", str(tmp_path)]) == 2
    assert "policy" in capsys.readouterr().err
