"""The drake-mm command line: JSON contracts and one-line errors."""

import base64
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from drake_mm.cli import main
from drake_mm.ur_kinematics import dh_forward_kinematics, wrap_to_pi


def run(capsys, *argv):
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_ik_json_contract(capsys):
    rc, out, _ = run(
        capsys, "ik", "--base-pose", "-0.95", "0", "0", "--object-yaw", "0.3", "--json"
    )
    assert rc == 0
    data = json.loads(out)
    assert set(data) >= {"X_WA", "grasps", "ik_count"}
    X_WA = np.array(data["X_WA"])
    # Base at (-0.95, 0, 0): the DH base frame is 0.30 m ahead and 0.35 m up, same orientation.
    np.testing.assert_allclose(X_WA[:3, 3], [-0.65, 0.0, 0.35], atol=1e-12)
    assert [g["name"] for g in data["grasps"]] == ["side_minus_x", "side_plus_x", "top"]
    n = 0
    for g in data["grasps"]:
        X_WF = np.array(g["X_WF"])
        for q in g["solutions"]:
            q = np.array(q)
            assert np.all(q > -np.pi) and np.all(q <= np.pi)
            # The official DH chain from the JSON's own X_WA reaches the JSON's X_WF.
            np.testing.assert_allclose(X_WA @ dh_forward_kinematics(q), X_WF, atol=1e-9)
            n += 1
        for r in g["rejected"]:
            assert len(r["q"]) == 6 and r["reason"]
    assert data["ik_count"] == n > 0


def test_fk_json_matches_dh(capsys):
    q = [0.1, -1.2, 1.0, -0.4, 1.3, 0.2]
    rc, out, _ = run(capsys, "fk", "--base-pose", "1", "2", "0.5", "--q", *map(str, q), "--json")
    assert rc == 0
    d = json.loads(out)
    X_WA, X_WF, X_WT = (np.array(d[k]) for k in ("X_WA", "X_WF", "X_WT"))
    np.testing.assert_allclose(X_WF, X_WA @ dh_forward_kinematics(np.array(q)), atol=1e-12)
    # TCP is 0.15 m along the flange z axis.
    np.testing.assert_allclose(X_WT[:3, 3], X_WF[:3, 3] + 0.15 * X_WF[:3, 2], atol=1e-12)
    np.testing.assert_allclose(X_WA[:3, 3], [1 + 0.3 * np.cos(0.5), 2 + 0.3 * np.sin(0.5), 0.35])


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["ik", "--base-pose", "1", "abc", "0"], "not a number: 'abc'"),
        (["ik", "--base-pose", "0.3", "0", "0"], "inside the table"),
        (["ik", "--base-pose", "2", "0", "0", "--scenario-text", "bogus_key: 1"], "bogus_key"),
        (["ik", "--base-pose", "2", "0", "0", "--scenario-file", "/nonexistent.yaml"], "not found"),
        (["fk", "--base-pose", "0", "0", "0", "--q", "1", "2"], "--q"),
    ],
)
def test_errors_are_one_line(capsys, argv, needle):
    rc, _out, err = run(capsys, *argv)
    assert rc == 2
    assert needle in err
    assert len(err.strip().splitlines()) == 1
    assert "Traceback" not in err


def test_console_script_error_has_no_traceback():
    p = subprocess.run(
        [sys.executable, "-m", "drake_mm.cli", "ik", "--base-pose", "0", "0", "0"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2
    assert "Traceback" not in p.stderr and "inside the table" in p.stderr


def test_show_writes_a_self_contained_html(tmp_path, capsys):
    html = tmp_path / "scene.html"
    rc, out, _ = run(capsys, "show", "--base-pose", "-0.95", "0", "0", "--html", str(html))
    assert rc == 0 and html.is_file()
    text = html.read_text()
    # Self-contained: the viewer code is inline and the scene is embedded as base64 msgpack
    # commands (no server, no network fetch of the viewer).
    assert "<script src=" not in text
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", text)
    data = b"".join(base64.b64decode(b) for b in blobs)
    for name in (b"mobile_base", b"ur5e", b"gripper", b"table", b"object"):
        assert b"/drake/visualizer/" + name in data
    assert b"animation" in data.lower()
    assert "|IK| =" in out


def test_wrap_to_pi_range():
    w = wrap_to_pi(np.array([np.pi, -np.pi, 3 * np.pi, 0.0, -3 * np.pi + 1e-3]))
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    np.testing.assert_allclose(w[:2], [np.pi, np.pi])


@pytest.mark.parametrize(
    "argv, message",
    [
        (["evaluate", "--seed", "-1", "--out", "x"], "argument --seed: must be >= 0"),
        (["show-policy", "--seed", "-3"], "argument --seed: must be >= 0"),
        (
            [
                "ik",
                "--base-pose",
                "-0.95",
                "0",
                "0",
                "--scenario-text",
                "grasps: [{name: a, p_OG: [0, 0, 0.1], approach: [0, 0, 0], closing: [0, 1, 0]}]",
            ],
            "approach and closing must be non-zero",
        ),
        (
            [
                "ik",
                "--base-pose",
                "-0.95",
                "0",
                "0",
                "--scenario-text",
                "directives: package://nope/x.yaml",
            ],
            "unknown package 'nope'",
        ),
    ],
)
def test_more_bad_inputs_are_one_line_errors(argv, message, capsys):
    from drake_mm.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_the_packaged_default_yaml_works_as_a_scenario_file_alone(capsys):
    from drake_mm.cli import main
    from drake_mm.config import DEFAULT_SCENARIO_FILE, Scenario, load_scenario

    assert load_scenario(DEFAULT_SCENARIO_FILE) == Scenario()
    assert (
        main(
            ["ik", "--base-pose", "-0.95", "0", "0", "--scenario-file", str(DEFAULT_SCENARIO_FILE)]
        )
        == 0
    )


def test_layer_envs_refuse_a_wrong_action_shape():
    from rl.envs import PreGraspEnv
    from rl.layers import BaseLayerEnv

    env = BaseLayerEnv(PreGraspEnv())
    env.reset(seed=0)
    with pytest.raises(ValueError, match="BaseLayerEnv action must be 2 finite numbers"):
        env.step([0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="finite"):
        env.step([float("nan"), 0.0])
