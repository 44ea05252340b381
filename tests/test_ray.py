"""The Ray clusters drake-mm starts (token authentication, loopback only) and the one rule
for every ``--workers``: no more workers than work items and CPUs."""

import argparse
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from drake_mm import distributed
from drake_mm.cli import main
from drake_mm.distributed import RayError, cap_workers, check_local_auth, usable_cpus

EVALUATE_RAY = ["evaluate", "--engine", "ray", "--methods", "pbp", "--quiet"]
LOOPBACK = {"127.0.0.1", "::1", "::ffff:127.0.0.1"}


# -- the helper ------------------------------------------------------------------------------
def test_cap_workers_is_the_least_of_request_items_and_cpus_with_one_note(capsys):
    assert cap_workers(10000, items=4, cpus=2) == 2
    assert capsys.readouterr().err == "drake-mm: --workers 10000 capped to 2 (2 usable CPUs)\n"
    assert cap_workers(3, items=1, cpus=8) == 1
    assert capsys.readouterr().err == "drake-mm: --workers 3 capped to 1 (1 work item)\n"
    assert cap_workers(4, items=2, cpus=2, cpus_are="CPUs of the Ray cluster") == 2
    assert "(2 CPUs of the Ray cluster and 2 work items)" in capsys.readouterr().err
    # Not capped: no note; never below one worker.
    assert cap_workers(2, items=5, cpus=2) == 2
    assert cap_workers(1, items=0, cpus=0) == 1
    assert capsys.readouterr().err == ""
    assert cap_workers(10000, quiet=True) == usable_cpus()
    assert capsys.readouterr().err == ""
    assert usable_cpus() == len(os.sched_getaffinity(0))


def test_evaluate_workers_capped_at_the_work_items(tmp_path, capsys):
    """Before: three worker processes for one episode, and nothing said."""
    argv = ["evaluate", "--methods", "pbp", "--episodes", "1", "--workers", "3", "--quiet"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "drake-mm: --workers 3 capped to 1 (1 work item)" in err.splitlines()
    assert len((tmp_path / "episodes.csv").read_text().splitlines()) == 2


def test_train_workers_capped_before_the_training_configuration(tmp_path, capsys, monkeypatch):
    """Before: ``train --workers 10000`` asked for 10,000 torch threads and BP-Net processes."""
    import rl.cli

    seen = {}

    def stop(args):  # the configuration is built from the capped count; nothing trains
        seen["workers"] = args.workers
        raise rl.cli.CliError("stopped by the test")

    monkeypatch.setattr(rl.cli, "train_config", stop)
    monkeypatch.setattr(distributed, "usable_cpus", lambda: 2)
    assert main(["train", "--workers", "10000", "--out", str(tmp_path / "run")]) == 2
    assert seen["workers"] == 2
    assert "drake-mm: --workers 10000 capped to 2 (2 usable CPUs)" in capsys.readouterr().err


def test_scenario_irm_workers_capped_at_the_usable_cpus(monkeypatch, capsys):
    """Before: ``irm: {workers: 16}`` built the map on 16 processes on any machine."""
    from drake_mm.cli import _scenario

    monkeypatch.setattr(distributed, "usable_cpus", lambda: 3)
    args = argparse.Namespace(
        scenario_file=None, scenario_name=None, scenario_text="irm: {workers: 16}"
    )
    assert _scenario(args).irm.workers == 3
    assert "scenario irm.workers 16 capped to 3 (3 usable CPUs)" in capsys.readouterr().err
    args.scenario_text = None  # the default (2) on one core: capped without a note
    monkeypatch.setattr(distributed, "usable_cpus", lambda: 1)
    assert _scenario(args).irm.workers == 1
    assert capsys.readouterr().err == ""


# -- token authentication ----------------------------------------------------------------------
def test_local_cluster_refused_without_token_authentication(monkeypatch):
    monkeypatch.delenv(distributed.ALLOW_UNAUTHENTICATED_ENV, raising=False)
    monkeypatch.delenv("RAY_AUTH_MODE", raising=False)
    check_local_auth(ray_version="2.59.0")
    check_local_auth(ray_version="2.61.0")
    with pytest.raises(RayError, match=r"Ray 2\.58\.1 starts local clusters without token"):
        check_local_auth(ray_version="2.58.1")
    monkeypatch.setenv("RAY_AUTH_MODE", "token")
    check_local_auth()
    monkeypatch.setenv("RAY_AUTH_MODE", "disabled")
    with pytest.raises(RayError, match="RAY_AUTH_MODE=disabled would start a local Ray cluster"):
        check_local_auth()
    check_local_auth(allow_unauthenticated=True)  # asked for explicitly: the flag
    monkeypatch.setenv(distributed.ALLOW_UNAUTHENTICATED_ENV, "1")  # or the variable
    check_local_auth()


@pytest.mark.parametrize(
    "argv",
    [
        [*EVALUATE_RAY, "--episodes", "1"],
        ["sweep", "--engine", "ray", "--methods", "hrl", "--seeds", "0", "--steps-per-layer", "1"],
    ],
    ids=["evaluate", "sweep"],
)
def test_ray_auth_mode_disabled_is_one_line_and_starts_nothing(tmp_path, capsys, monkeypatch, argv):
    """Before: a local cluster without authentication, on every interface."""
    monkeypatch.delenv(distributed.ALLOW_UNAUTHENTICATED_ENV, raising=False)
    monkeypatch.setenv("RAY_AUTH_MODE", "disabled")
    assert main([*argv, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "RAY_AUTH_MODE=disabled" in err and "--allow-unauthenticated-ray" in err
    ray = sys.modules.get("ray")
    assert ray is None or not ray.is_initialized()


# -- a cluster drake-mm started ------------------------------------------------------------------
def _children(pid: int) -> set[int]:
    """``pid`` and every process below it (from /proc)."""
    parent = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue  # gone meanwhile
    found, todo = {pid}, [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parent.items() if pp == p and c not in found]
        found.update(kids)
        todo += kids
    return found


def _listening(pids: set[int]) -> dict[int, tuple[str, int]]:
    """{socket inode: (address, port)} of the TCP sockets in LISTEN state that ``pids`` hold."""
    inodes = set()
    for p in pids:
        try:
            for fd in Path(f"/proc/{p}/fd").iterdir():
                link = os.readlink(fd)
                if link.startswith("socket:["):
                    inodes.add(int(link[8:-1]))
        except OSError:
            continue
    found = {}
    for table, family in (("tcp", socket.AF_INET), ("tcp6", socket.AF_INET6)):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            f = line.split()
            if f[3] != "0A" or int(f[9]) not in inodes:  # 0A: LISTEN
                continue
            hexaddr, port = f[1].split(":")
            raw = bytes.fromhex(hexaddr)  # 32-bit words in host (little-endian) order
            raw = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
            found[int(f[9])] = (socket.inet_ntop(family, raw), int(port, 16))
    return found


PROBE = textwrap.dedent(
    """
    import sys, ray
    try:
        ray.init(address=sys.argv[1], log_to_driver=False)
    except Exception as e:
        print("REFUSED", type(e).__name__, " ".join(str(e).split()))
        sys.exit(3)
    print("CONNECTED", ray.cluster_resources().get("CPU"))
    """
)


def _probe(gcs: str, home: Path, **env: str) -> subprocess.CompletedProcess:
    """A second process joining the cluster at ``gcs`` as a driver, with no token of its own
    (another home, no RAY_AUTH_* variable) unless ``env`` gives one."""
    base = {k: v for k, v in os.environ.items() if not k.startswith("RAY_AUTH")}
    base.pop("RAY_ADDRESS", None)
    # Ray's single-machine mode here too: 127.0.0.1 stays 127.0.0.1 (else the client turns it
    # into this machine's outside address, where nothing of this cluster listens).
    base.update(HOME=str(home), RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0", **env)
    return subprocess.run(
        [sys.executable, "-c", PROBE, gcs], env=base, capture_output=True, text=True, timeout=60
    )


def test_ray_evaluation_cluster_listens_on_loopback_and_refuses_clients_without_the_token(
    tmp_path, monkeypatch, capsys
):
    """Before: the GCS, raylet, workers and driver listened on every interface (``*:PORT``)."""
    monkeypatch.delenv("RAY_AUTH_MODE", raising=False)
    monkeypatch.delenv(distributed.ALLOW_UNAUTHENTICATED_ENV, raising=False)
    import ray

    if ray.is_initialized():  # another module's session: this test starts its own
        ray.shutdown()
    before = set(_listening({os.getpid()}))
    try:
        argv = [*EVALUATE_RAY, "--episodes", "2", "--workers", "1"]
        assert main([*argv, "--out", str(tmp_path / "ev")]) == 0
        assert len((tmp_path / "ev" / "episodes.csv").read_text().splitlines()) == 3
        gcs = ray.get_runtime_context().gcs_address
        host, port = gcs.rsplit(":", 1)
        assert host == "127.0.0.1"
        ports = {k: v for k, v in _listening(_children(os.getpid())).items() if k not in before}
        assert ("::ffff:127.0.0.1", int(port)) in ports.values() or (
            "127.0.0.1",
            int(port),
        ) in ports.values(), ports
        assert len(ports) >= 4, ports  # gcs_server, raylet (2), the driver, a worker
        assert {a for a, _ in ports.values()} <= LOOPBACK, ports

        home = tmp_path / "home"
        home.mkdir()
        no_token = _probe(gcs, home, RAY_AUTH_MODE="disabled")  # sends no token at all
        wrong = _probe(gcs, home, RAY_AUTH_TOKEN="0" * 32)
        for r in (no_token, wrong):
            assert r.returncode == 3, r.stdout + r.stderr
            assert "REFUSED AuthenticationError" in r.stdout
            assert "token is missing or incorrect" in r.stdout
        token = (
            {"RAY_AUTH_TOKEN": os.environ["RAY_AUTH_TOKEN"]}
            if "RAY_AUTH_TOKEN" in os.environ
            else {
                "RAY_AUTH_TOKEN_PATH": os.environ.get(
                    "RAY_AUTH_TOKEN_PATH", str(Path.home() / ".ray" / "auth_token")
                )
            }
        )
        ok = _probe(gcs, home, **token)  # the control: the same client with the token joins
        assert ok.returncode == 0 and "CONNECTED" in ok.stdout, ok.stdout + ok.stderr
    finally:
        ray.shutdown()


def test_no_more_ray_actors_or_trial_cpus_than_the_cluster_has(tmp_path):
    """On a one-CPU cluster: ``--workers 2`` gets one actor, ``--cpus-per-trial 4`` one CPU.
    Before: work waiting for actors (or a task waiting for CPUs) that could never be scheduled,
    with no output (the subprocess's timeout turns that into a failure)."""
    script = textwrap.dedent(
        """
        import sys
        from pathlib import Path

        import rl.repro.sweep
        from drake_mm.cli import main

        out = Path(sys.argv[1])
        ev = ["evaluate", "--engine", "ray", "--methods", "pbp", "--episodes", "9", "--quiet"]
        rc = main([*ev, "--workers", "2", "--out", str(out / "ev")])
        rl.repro.sweep.trial_command = lambda trial, flags: [sys.executable, "-c", "pass"]
        sw = ["sweep", "--engine", "ray", "--methods", "hrl", "--seeds", "0"]
        rc2 = main([*sw, "--cpus-per-trial", "4", "--out", str(out / "sw")])
        print("RC", rc, rc2)
        """
    )
    one_cpu = min(os.sched_getaffinity(0))
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_AUTH_MODE", "RAY_ADDRESS")}
    r = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path)],
        env=env,
        capture_output=True,
        text=True,
        # A hang detector, not a speed check: two Ray clusters started on one pinned CPU take
        # ~20 s beside one training run and passed 120 s beside four processes; a hang never ends.
        timeout=600,
        preexec_fn=lambda: os.sched_setaffinity(0, {one_cpu}),
    )
    assert "RC 0 0" in r.stdout, r.stdout + r.stderr
    assert "drake-mm: --workers 2 capped to 1 (1 CPU of the Ray cluster)" in r.stderr
    assert "drake-mm: --cpus-per-trial 4 capped to 1 (1 CPU of the Ray cluster)" in r.stderr
    assert len((tmp_path / "ev" / "episodes.csv").read_text().splitlines()) == 10
    import json

    rec = json.loads((tmp_path / "sw" / "sweep.json").read_text())
    assert rec["cpus_per_trial"] == 1 and rec["trials"]["hrl/seed0"]["status"] == "ok"
