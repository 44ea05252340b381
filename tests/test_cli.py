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


# -- ranges of the command-line numbers (each was accepted before) ---------------------------
@pytest.mark.parametrize(
    "argv, needle",
    [
        (["ik", "--base-pose", "1e300", "0", "0"], "must be in [-100, 100]"),
        (["ik", "--base-pose", "-0.95", "0", "0", "--object-yaw", "1e300"], "[-100, 100]"),
        (["fk", "--base-pose", "0", "0", "0", "--q", "1e300", *"00000"], "[-6.28319, 6.28319]"),
        (["evaluate", "--noise", "1e300", "--out", "x"], "noise scale must be in [0, 100]"),
        (["compare-episode", "--methods", "pbp", "--noise", "1e300"], "must be in [0, 100]"),
        (["show-plan", "--method", "pbp", "--noise", "1e300"], "must be in [0, 100]"),
        (["show-policy", "--noise", "1e300"], "must be in [0, 100]"),
        (["evaluate", "--episodes", "1000000000000", "--out", "x"], "must be in 1-100000"),
        (["fig6", "--episodes", "0", "--out", "x"], "must be >= 1"),
        (["show", "--speed", "1e300"], "<= 100"),
        (["show", "--seconds-per-solution", "1e300", "--no-wait"], "<= 60"),
    ],
)
def test_a_number_outside_its_range_is_a_one_line_error(argv, needle, capsys):
    rc, _out, err = run(capsys, *argv)
    assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, err


def test_an_empty_method_list_is_an_error_not_every_method(tmp_path, capsys):
    # It used to run all ten methods.
    out = tmp_path / "ev"
    for methods in ("", " , "):
        rc, _out, err = run(capsys, "evaluate", "--methods", methods, "--out", str(out))
        assert rc == 2 and "no method given" in err and "--methods" in err, err
    assert not out.exists()


@pytest.mark.parametrize("command", ["show", "show-plan --method pbp", "show-policy"])
def test_an_invalid_host_says_so(command, capsys):
    # It used to say "could not listen on any port (busy?)" after the episode.
    rc, _out, err = run(capsys, *command.split(), "--host", "not a host", "--no-wait")
    assert rc == 2 and "not a valid host name or IP address: 'not a host'" in err, err
    assert "busy" not in err
    rc, _out, err = run(capsys, *command.split(), "--host", "192.0.2.1", "--no-wait")
    assert rc == 2 and "--host 192.0.2.1 is not an address of this machine" in err, err


def test_the_hosts_a_meshcat_can_listen_on_pass_the_check():
    from drake_mm.cli import _check_host

    for host in ("localhost", "127.0.0.1", "0.0.0.0"):
        _check_host(host)


# -- outputs checked before any work, in every subcommand ------------------------------------
UNWRITABLE = "/proc/drake-mm-no-such-folder"  # nothing can create files in /proc, not even root

OUTPUTS = [
    ["show", "--no-wait", "--html", f"{UNWRITABLE}/scene.html"],
    ["show", "--no-wait", "--png", f"{UNWRITABLE}/scene.png"],
    ["show-plan", "--method", "pbp", "--html", f"{UNWRITABLE}/plan.html"],
    ["show-policy", "--html", f"{UNWRITABLE}/policy.html"],
    ["show-policy", "--no-wait", "--png", f"{UNWRITABLE}/policy.png"],
    ["compare-episode", "--methods", "ours,pbp", "--html", f"{UNWRITABLE}/cmp.html"],
    ["evaluate", "--methods", "pbp", "--episodes", "1", "--out", UNWRITABLE],
    ["train", "--out", UNWRITABLE],
    ["sweep", "--engine", "local", "--out", UNWRITABLE],
    ["report", "--quick", "--out", UNWRITABLE],
    ["fig6", "--episodes", "1", "--out", UNWRITABLE],
    ["export-policy", "--onnx", UNWRITABLE],
]


@pytest.mark.parametrize("argv", OUTPUTS, ids=[" ".join(a[:1] + a[-2:-1]) for a in OUTPUTS])
def test_an_unwritable_output_fails_before_any_work(argv, capsys, monkeypatch):
    # Every command reads its scenario before it starts working: an output error that comes
    # first comes before any work. (fig6 --out, show-policy --html and compare-episode --html
    # used to fail only after their episodes.)
    import drake_mm.cli
    import optimization.cli
    import rl.cli

    def no_work(args):
        raise AssertionError("the command started working before checking its output")

    for module in (drake_mm.cli, optimization.cli, rl.cli):
        monkeypatch.setattr(module, "_scenario", no_work)
    rc, _out, err = run(capsys, *argv)
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert UNWRITABLE in err and "cannot be written" in err, err


@pytest.mark.parametrize(
    "argv",
    [
        ["fig6", "--episodes", "1", "--out", "{file}"],
        ["evaluate", "--methods", "pbp", "--out", "{file}"],
        ["show-policy", "--html", "{file}/policy.html", "--no-wait"],
        ["compare-episode", "--methods", "pbp", "--html", "{file}/cmp.html", "--no-wait"],
    ],
)
def test_an_output_under_or_onto_a_file_fails_before_any_work(argv, tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    argv = [a.replace("{file}", str(blocker)) for a in argv]
    rc, _out, err = run(capsys, *argv)
    assert rc == 2 and str(blocker) in err and len(err.strip().splitlines()) == 1, err
    assert "not a folder" in err or "not a directory" in err, err


# -- report --learning: a malformed sweep file is named, before any evaluation ---------------
GOOD_CURVE = "steps,success,return,manip_time,wall_s\n0,0.0,-0.7,,0.0\n2000,0.5,187.3,3.1,45.2\n"


@pytest.mark.parametrize(
    "name, text, needle",
    [
        ("layer1/curve.csv", "steps,succes\n0,0.5\n", "no column success"),
        ("layer1/curve.csv", GOOD_CURVE + "4000,half,1,,2\n", "line 4 is not numbers"),
        ("layer1/curve.csv", GOOD_CURVE + "4000,1.5,1,,2\n", "not in [0, 1]"),
        ("layer1/curve.csv", b"\xff\xfe\x00steps", "can't decode"),
        ("layer1/done.json", "[]", "not a JSON object"),
        ("layer1/done.json", '{"steps": 10}', "'final_success' missing"),
        ("layer1/done.json", "{", "malformed"),
        ("train.json", '{"command": "x"}', "'config' missing"),
    ],
    ids=[
        "curve-no-column",
        "curve-text",
        "curve-success-above-1",
        "curve-binary",
        "done-list",
        "done-no-final",
        "done-truncated",
        "train-no-config",
    ],
)
def test_a_malformed_learning_folder_is_one_line_naming_the_file_before_any_run(
    name, text, needle, tmp_path, capsys, monkeypatch
):
    # A malformed curve.csv used to be a KeyError, and only after every evaluation had run.
    import rl.repro.report

    trial = tmp_path / "learning" / "ours" / "seed0"
    for k in (1, 2, 3):
        (trial / f"layer{k}").mkdir(parents=True)
        (trial / f"layer{k}" / "curve.csv").write_text(GOOD_CURVE)
    if isinstance(text, bytes):
        (trial / name).write_bytes(text)
    else:
        (trial / name).write_text(text)

    def no_run(*args, **kwargs):
        raise AssertionError("an evaluation ran before the learning folder was read")

    monkeypatch.setattr(rl.repro.report, "_evaluate", no_run)
    out = tmp_path / "report"
    argv = ["report", "--quick", "--quiet", "--learning", str(tmp_path / "learning")]
    rc, _out, err = run(capsys, *argv, "--out", str(out))
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert str(trial / name) in err and needle in err, err
    with pytest.raises(rl.repro.report.LearningFolderError, match=re.escape(str(trial / name))):
        rl.repro.report.report(
            out, None, learning=tmp_path / "learning", quick=True, progress=False
        )
    assert not out.exists() or not any(out.iterdir())


def test_a_well_formed_learning_folder_gives_its_numbers(tmp_path):
    from rl.repro.report import learning_numbers

    trial = tmp_path / "ours" / "seed0"
    for k in (1, 2, 3):
        (trial / f"layer{k}").mkdir(parents=True)
        (trial / f"layer{k}" / "curve.csv").write_text(GOOD_CURVE)
        (trial / f"layer{k}" / "done.json").write_text('{"steps": 2000, "final_success": 0.5}')
    (trial / "train.json").write_text('{"config": {}}')
    (tmp_path / "ours" / "not-a-trial").mkdir()  # ignored, as the sweep ignores it
    assert learning_numbers(tmp_path) == {
        "ours": {"seeds_finished": 1, "final_success_mean": 0.5, "max_success": 0.5}
    }


def test_fig6_loads_both_policies_before_any_episode(tmp_path, capsys, monkeypatch):
    # The second policy used to be loaded only after the first one's episodes had run.
    import rl.repro.fig6

    def no_episodes(*args, **kwargs):
        raise AssertionError("episodes ran before both policies were loaded")

    monkeypatch.setattr(rl.repro.fig6, "collect", no_episodes)
    missing = tmp_path / "missing-policy"
    argv = ["fig6", "--policy", str(missing), "--episodes", "1", "--out", str(tmp_path / "f6")]
    rc, _out, err = run(capsys, *argv)
    assert rc == 2 and str(missing) in err and len(err.strip().splitlines()) == 1, err
