"""The ``drake-mm`` command line.

Every subcommand takes the same scenario flags (file -> named child -> inline text):
``--scenario-file``, ``--scenario-name``, ``--scenario-text``. Errors print one line naming the
problem and exit with status 2.
"""

import argparse
import ipaddress
import json
import math
import os
import re
import socket
import sys
import tempfile
from collections.abc import Sequence
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np

from drake_mm.config import Scenario, ScenarioError, load_scenario
from drake_mm.errors import DrakeMmError

COMMAND_GROUP = "drake_mm.commands"  # entry points: callables adding subcommands


class CliError(Exception):
    """A user error reported as one line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        raise CliError(f"{self.prog}: {message}")


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def _bounded_float(lo: float, hi: float, unit: str = ""):
    """An argparse type: a finite number in [lo, hi] (the error names the range)."""
    suffix = f" {unit}" if unit else ""

    def parse(text: str) -> float:
        value = _finite_float(text)
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be in [{lo:g}, {hi:g}]{suffix}, got {value:g}")
        return value

    return parse


#: |x|, |y| (m) and |yaw| (rad) of a pose given on the command line: the scene is a table at
#: the origin with start poses a few metres away.
POSE_LIMIT = 100.0
_pose_value = _bounded_float(-POSE_LIMIT, POSE_LIMIT, "(m for x and y, rad for a yaw)")
#: UR5e joint range (rad), the one ``arm.tucked`` is held to.
_joint_angle = _bounded_float(-2 * math.pi, 2 * math.pi, "rad (the UR5e joint range)")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


#: Scenes of one evaluation (and of report's and fig6's): scenes are sampled up front.
MAX_EPISODES = 100_000


def episodes_int(text: str) -> int:
    """A number of episodes: an integer in 1..MAX_EPISODES."""
    value = _positive_int(text)
    if value > MAX_EPISODES:
        raise argparse.ArgumentTypeError(f"must be in 1-{MAX_EPISODES}, got {value}")
    return value


#: Largest ``--noise`` scale: 100 x the paper's 1 % of the distance is a standard deviation
#: equal to the distance itself (an estimate anywhere in the room).
MAX_NOISE_SCALE = 100.0


def noise_flag(text: str) -> str:
    """``--noise``: paper, none or a scale in [0, MAX_NOISE_SCALE]; returned as given."""
    from drake_mm.evaluation import noise_scale

    try:
        value = noise_scale(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    if value > MAX_NOISE_SCALE:
        raise argparse.ArgumentTypeError(
            f"the noise scale must be in [0, {MAX_NOISE_SCALE:g}] (x the paper's noise), got {text}"
        )
    return text


NOISE_HELP = f"paper (default), none, or a scale in [0, {MAX_NOISE_SCALE:g}] of the paper's noise"

_HOST_LABEL = re.compile(r"(?!-)[A-Za-z0-9-]{1,63}(?<!-)")


def _host(text: str) -> str:
    """``--host``: an IP address or a host name (letters, digits, '-' and '.')."""
    try:
        ipaddress.ip_address(text)
        return text
    except ValueError:
        pass
    name = text[:-1] if text.endswith(".") else text
    if not name or len(name) > 253 or not all(_HOST_LABEL.fullmatch(x) for x in name.split(".")):
        raise argparse.ArgumentTypeError(
            f"not a valid host name or IP address: {text!r} (e.g. localhost, 127.0.0.1, 0.0.0.0)"
        )
    return text


def seed_int(text: str) -> int:
    """A seed: a non-negative integer (numpy's generators take no negative seed)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _add_scenario_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("scenario")
    g.add_argument("--scenario-file", help="YAML scenario file")
    g.add_argument("--scenario-name", help="named child of the scenario file's root")
    g.add_argument("--scenario-text", help="inline YAML applied last")


def _scenario(args) -> Scenario:
    """The scenario of the three flags, with ``irm.workers`` capped at the usable CPUs (a
    note when the value given is capped)."""
    import dataclasses as dc

    from drake_mm.config import IrmConfig
    from drake_mm.distributed import cap_workers

    scenario = load_scenario(args.scenario_file, args.scenario_name, args.scenario_text)
    given = scenario.irm.workers
    quiet = given == IrmConfig().workers  # the default, not a request: no note
    workers = cap_workers(given, what="scenario irm.workers", quiet=quiet)
    if workers != given:
        scenario = dc.replace(scenario, irm=dc.replace(scenario.irm, workers=workers))
    return scenario


def add_ray_auth_flag(p: argparse.ArgumentParser) -> None:
    """``--allow-unauthenticated-ray``, of the subcommands that may start a local Ray cluster."""
    from drake_mm.distributed import ALLOW_UNAUTHENTICATED_ENV, ALLOW_UNAUTHENTICATED_FLAG

    p.add_argument(
        ALLOW_UNAUTHENTICATED_FLAG,
        action="store_true",
        help="start a local Ray cluster even when RAY_AUTH_MODE=disabled turns its token "
        f"authentication off (anyone who reaches its ports runs code; also "
        f"{ALLOW_UNAUTHENTICATED_ENV}=1)",
    )


def _base_pose_flag(p: argparse.ArgumentParser, default=None) -> None:
    p.add_argument(
        "--base-pose",
        nargs=3,
        type=_pose_value,
        metavar=("X", "Y", "THETA"),
        default=default,
        required=default is None,
        help=f"base frame pose in the world: x (m), y (m), yaw (rad), each within +-{POSE_LIMIT:g}",
    )
    p.add_argument(
        "--object-yaw",
        type=_pose_value,
        default=0.0,
        metavar="PSI",
        help="object yaw on the table (rad), default 0",
    )


def _check_base_clear(station, base_pose) -> None:
    """Raises CliError if the base footprint itself overlaps the table."""
    from drake_mm.collision import CollisionChecker

    checker = CollisionChecker(station)
    checker.set_positions(station.full_q(base_pose, station.scenario.arm.tucked))
    bad = [c for c in checker.contacts() if c.category in ("base-table", "base-object")]
    if bad:
        x, y, th = base_pose
        raise CliError(
            f"base pose ({x:g}, {y:g}, {th:g}) puts the base inside the table ({bad[0]})"
        )


def _fmt_matrix(X: np.ndarray) -> str:
    return "\n".join("    [" + ", ".join(f"{v: .6f}" for v in row) + "]" for row in X)


def _positive_float(text: str) -> float:
    value = _finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value:g}")
    return value


MAX_SPEED = 100.0  # playback speed of a recording
MAX_HOLD = 60.0  # s, show's hold at each IK solution


def _speed(text: str) -> float:
    value = _positive_float(text)
    if value > MAX_SPEED:
        raise argparse.ArgumentTypeError(f"must be > 0 and <= {MAX_SPEED:g}, got {value:g}")
    return value


def _scene_index(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 0 <= value < MAX_SCENE_INDEX:
        raise argparse.ArgumentTypeError(f"must be in 0-{MAX_SCENE_INDEX - 1}, got {value}")
    return value


MAX_SCENE_INDEX = 100_000  # scenes are sampled in order up to the index asked for


TRUST_PICKLE_HELP = (
    "also load policy layers stored only as SB3 .zip files (pickle: they can run code when "
    "loaded; only for folders you made yourself)"
)


def _add_policy_flags(p: argparse.ArgumentParser) -> None:
    """--policy [NAME=]DIR (repeatable) and --trust-pickle of the commands that run methods."""
    p.add_argument(
        "--policy",
        action="append",
        default=[],
        metavar="[NAME=]DIR",
        help="policy folder of a learned method (repeatable); a bare DIR is for 'ours'",
    )
    p.add_argument("--trust-pickle", action="store_true", help=TRUST_PICKLE_HELP)


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 1024 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"a port in 1024-65535, got {port}")
    return port


def add_recording_flags(p: argparse.ArgumentParser) -> None:
    """--html, --png, --speed, --port, --no-wait of every recording command."""
    p.add_argument(
        "--html", help="write a self-contained Meshcat recording here (and a top-view PNG)"
    )
    p.add_argument("--png", help="top-view PNG (default: beside --html, same name, .png)")
    p.add_argument(
        "--speed",
        type=_speed,
        default=1.0,
        help=f"playback speed of the recording (1 = real episode time, the default; at most "
        f"{MAX_SPEED:g})",
    )
    p.add_argument(
        "--port",
        type=_port,
        help="live Meshcat port, 1024-65535 (default: first free from 7000; --html starts "
        "no server)",
    )
    p.add_argument(
        "--host",
        type=_host,
        default="localhost",
        help="address Meshcat listens on (default localhost: only this machine can connect; "
        "0.0.0.0 opens it to the network, with a warning)",
    )
    p.add_argument("--no-wait", action="store_true", help="exit without waiting for Enter")


def open_meshcat(args):
    """The Meshcat of a recording command. With ``--html`` no server at all: the scene is
    kept in memory and written to the page (:class:`~drake_mm.viz.static_meshcat.StaticMeshcat`).
    Otherwise a live Meshcat on localhost unless ``--host`` says otherwise (then a warning:
    anyone who reaches that address can watch and drive the page)."""
    from drake_mm.viz.server import start_meshcat

    if getattr(args, "html", None):
        from drake_mm.viz.static_meshcat import StaticMeshcat

        return StaticMeshcat()

    host = getattr(args, "host", "localhost") or "localhost"
    if host not in ("localhost", "127.0.0.1", "::1"):
        print(
            f"drake-mm: warning: Meshcat listens on {host}: other machines that reach this "
            "address can open it",
            file=sys.stderr,
        )
    return start_meshcat(args.port, host=host)


def check_output(flag: str, value: str | os.PathLike, *, folder: bool = False) -> Path:
    """Checks, before any work, that an output (``--out``, ``--html``, ``--png``, ...) can be
    written: a file path must not be a folder, a folder path not a file, and the nearest
    existing folder above it must accept new files. Creates nothing.

    Raises:
        CliError: one line naming the flag and the path.
    """
    path = Path(value)
    if folder and path.exists() and not path.is_dir():
        raise CliError(f"drake-mm: {flag} {value} exists and is not a folder")
    if not folder and path.is_dir():
        raise CliError(f"drake-mm: {flag} {value} is a directory; give a file name")
    nearest = (path if folder else path.parent).absolute()
    while not nearest.exists():
        nearest = nearest.parent
    if not nearest.is_dir():
        raise CliError(f"drake-mm: {flag} {value}: {nearest} is not a directory")
    try:  # an unnamed temporary file: root, read-only mounts and ACLs all answer truthfully
        with tempfile.TemporaryFile(dir=nearest):
            pass
    except OSError:
        raise CliError(
            f"drake-mm: {flag} {value} cannot be written ({nearest} is not writable)"
        ) from None
    return path


def check_recording_outputs(args) -> None:
    """The outputs and the Meshcat address of a recording command, checked before any work:
    ``--html`` / ``--png`` writable (a folder, or an unwritable place, is an error now rather
    than after the episode), ``--host`` an address of this machine when a live Meshcat will
    be started."""
    for flag in ("html", "png"):
        value = getattr(args, flag, None)
        if value:
            check_output(f"--{flag}", value)
    host = getattr(args, "host", None)
    if host and not getattr(args, "html", None):
        _check_host(host)


def _check_host(host: str) -> None:
    """Raises CliError unless ``host`` resolves to an address this machine can listen on
    (tried with a socket bound to a free port, then closed)."""
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except (OSError, UnicodeError) as e:
        raise CliError(f"drake-mm: --host {host} is not a valid host: {e}") from None
    for family, kind, proto, _, address in infos:
        try:
            with socket.socket(family, kind, proto) as probe:
                probe.bind((address[0], 0, *address[2:]))
            return
        except OSError:
            continue
    raise CliError(
        f"drake-mm: --host {host} is not an address of this machine (Meshcat cannot listen on "
        f"{infos[0][4][0] if infos else host})"
    )


def finish_recording(
    meshcat, args, page: dict, traces, station, irm=None, irm_label="the first object estimate"
) -> None:
    """Writes the page (``--html``) and the top view (``--png``, default beside the page), or
    keeps the live Meshcat up with the same camera until Enter (unless ``--no-wait``)."""
    from pathlib import Path

    from drake_mm.viz.recording import plot_top_view, write_recording_html

    png = args.png or (str(Path(args.html).with_suffix(".png")) if args.html else None)
    if args.html:
        path = write_recording_html(meshcat, args.html, **page)
        print(f"wrote Meshcat recording {path} (open it in a browser; no server needed)")
    if png:
        path = plot_top_view(png, traces, station, page["title"], irm=irm, irm_label=irm_label)
        print(f"wrote top view {path}")
    if not args.html:
        meshcat.SetCameraPose(page["eye"], page["target"])
        if not args.no_wait:
            print(f"Meshcat at {meshcat.web_url()} - press Enter (or Ctrl-C) to quit")
            try:
                input()
            except (EOFError, KeyboardInterrupt):
                pass  # Enter, end of input or Ctrl-C all mean: done


def cmd_ik(args) -> int:
    from drake_mm.ik_set import IkSetSolver
    from drake_mm.station import make_station

    station = make_station(_scenario(args))
    base_pose = np.array(args.base_pose)
    _check_base_clear(station, base_pose)
    ik = IkSetSolver(station).compute(base_pose, (0.0, 0.0, args.object_yaw))
    if args.json:
        print(json.dumps(ik.to_json()))
        return 0
    print(
        f"IK set at base pose {base_pose.tolist()} (object yaw {args.object_yaw}): "
        f"|IK| = {ik.count}"
    )
    print("X_WA (UR5e DH base frame in world):")
    print(_fmt_matrix(ik.X_WA))
    for g in ik.grasps:
        print(f"grasp {g.name}: {len(g.solutions)} solution(s), {len(g.rejected)} rejected")
        for q in g.solutions:
            print("    q = [" + ", ".join(f"{v: .4f}" for v in q) + "]")
        for r in g.rejected:
            print("    rejected [" + ", ".join(f"{v: .3f}" for v in r.q) + f"]: {r.reason}")
    return 0


def cmd_fk(args) -> int:
    from drake_mm.kinematics import Kinematics
    from drake_mm.station import make_station

    station = make_station(_scenario(args))
    fk = Kinematics(station).fk(np.array(args.base_pose), np.array(args.q))
    if args.json:
        print(
            json.dumps(
                {"X_WA": fk.X_WA.tolist(), "X_WF": fk.X_WF.tolist(), "X_WT": fk.X_WT.tolist()}
            )
        )
        return 0
    for name, X in (
        ("X_WA (arm DH base)", fk.X_WA),
        ("X_WF (flange)", fk.X_WF),
        ("X_WT (TCP)", fk.X_WT),
    ):
        print(f"{name}:")
        print(_fmt_matrix(X))
    return 0


def cmd_show(args) -> int:
    from drake_mm.ik_set import IkSetSolver
    from drake_mm.station import make_station
    from drake_mm.timing import joint_motion_time, motion_progress
    from drake_mm.viz.palette import method_style
    from drake_mm.viz.recording import (
        EpisodeTrace,
        LegendEntry,
        Recording,
        legend_html,
        paint_robot,
        playback_line,
        scene_entries,
        story_camera,
    )

    if not 0 <= args.seconds_per_solution <= MAX_HOLD:
        raise CliError(
            f"drake-mm show: --seconds-per-solution must be >= 0 and <= {MAX_HOLD:g}, got "
            f"{args.seconds_per_solution:g}"
        )
    check_recording_outputs(args)
    scenario = _scenario(args)
    probe = make_station(scenario)
    base_pose = np.array(args.base_pose)
    _check_base_clear(probe, base_pose)
    object_pose = np.array([0.0, 0.0, args.object_yaw])
    ik = IkSetSolver(probe).compute(base_pose, object_pose)
    tucked = np.asarray(scenario.arm.tucked, float)
    v, a = scenario.arm.velocity_limits(), scenario.arm.acceleration_limits()
    # Tucked, then every solution in turn: the real straight-line motion between consecutive
    # configurations, then a hold of --seconds-per-solution.
    times, arms, events = [0.0], [tucked], [(0.0, "tucked arm")]
    hold = args.seconds_per_solution
    t = hold
    times.append(t)
    arms.append(tucked)
    labels = [(g.name, i, len(g.solutions)) for g in ik.grasps for i in range(len(g.solutions))]
    for q, (grasp, i, n) in zip(ik.all_solutions(), labels):
        q0 = arms[-1]
        T = float(joint_motion_time(q0, q, v, a))
        steps = np.linspace(0.0, T, max(2, int(np.ceil(T / 0.25)) + 1))[1:]
        for tk, sk in zip(steps, motion_progress(q0, q, steps, v, a)):
            times.append(t + tk)
            arms.append(q0 + sk * (q - q0))
        events.append((t, f"moving to grasp {grasp}, solution {i + 1} of {n}"))
        t += T
        events.append((t, f"grasp {grasp}, solution {i + 1} of {n}"))
        if hold > 0:
            t += hold
            times.append(t)
            arms.append(q)
    meshcat = open_meshcat(args)
    station = make_station(scenario, meshcat)
    rec = Recording(meshcat)
    rec.add("ik", station, times, [base_pose] * len(times), arms, object_pose)
    rec.publish()
    base_colour, arm_colour = paint_robot(meshcat, station, method_style("ik"))
    print(f"|IK| = {ik.count} at base pose {base_pose.tolist()}; tucked, then each IK solution")
    for g in ik.grasps:
        print(f"  {g.name}: {len(g.solutions)} solution(s)")
    title = (
        f"drake-mm show: IK set at base pose ({base_pose[0]:g}, {base_pose[1]:g}, {base_pose[2]:g})"
    )
    grasps = ", ".join(f"{g.name}: {len(g.solutions)}" for g in ik.grasps)
    lines = [
        f"|IK| = {ik.count} for the object (yaw {args.object_yaw:g} rad) at the table centre.",
        f"Solutions per grasp: {grasps}.",
        "The arm starts tucked and moves to every solution in turn, each motion in its real "
        f"duration at the scenario's joint limits, holding {hold:g} s at each.",
        playback_line(args.speed),
    ]
    entries = [
        LegendEntry(base_colour, "mobile base"),
        LegendEntry(arm_colour, "UR5e arm"),
        *scene_entries(station),
        LegendEntry("", "RGB triads (x red, y green, z blue): grasp frames, TCP, arm base"),
    ]
    trace = EpisodeTrace(
        "ik",
        0,
        None,
        ik.count > 0,
        "" if ik.count else "empty IK set",
        0.0,
        float("nan"),
        scenario.control.dt,
        object_pose,
        np.array([base_pose]),
        np.array([tucked]),
    )
    camera = story_camera(rec, [trace])
    page = {
        "title": title,
        "legend": legend_html(title, lines, entries),
        "eye": camera[0][1],
        "target": camera[0][2],
        "camera": camera,
        "duration": rec.duration,
        "speed": args.speed,
        "events": events,
    }
    finish_recording(meshcat, args, page, [trace], station)
    return 0


def cmd_compare_episode(args) -> int:
    from drake_mm.evaluation import check_methods, noise_scale
    from drake_mm.methods import MethodContext, Recordable, ShowsIrm, get_method
    from drake_mm.scenes import sample_scenes
    from drake_mm.station import make_station
    from drake_mm.viz.recording import Extras, record_episodes

    check_recording_outputs(args)
    scenario = _scenario(args)
    methods = check_methods(args.methods.split(","))
    policies = _policy_flags(args.policy)
    for name in policies:
        if name not in methods:
            raise CliError(f"drake-mm compare-episode: --policy given for {name!r}, not compared")
    scale = noise_scale(args.noise)
    scene = sample_scenes(scenario.sampler, args.scene + 1, args.seed)[args.scene]
    traces, irm = [], None
    for name in methods:
        spec = get_method(name)
        mc = MethodContext(
            scenario=scenario,
            noise_scale=scale,
            replan=not args.no_replan,
            policy=policies.get(name),
            trust_pickle=args.trust_pickle,
        )
        if spec.check is not None:
            spec.check(mc)
        runner = spec.build(mc)
        if not isinstance(runner, Recordable):
            raise CliError(f"drake-mm compare-episode: method {name!r} cannot be recorded")
        traces.append(runner.trace(scene, args.seed))
        if irm is None and isinstance(runner, ShowsIrm):
            irm = runner.irm_slice(scene.object_pose)
    for tr in traces:
        print(tr.summary())
    meshcat = open_meshcat(args)
    title = (
        f"drake-mm compare-episode: {' vs '.join(methods)} on scene {args.scene} "
        f"of seed {args.seed}"
    )
    extras = Extras(irm=irm, irm_label="the true object pose")
    _, page = record_episodes(
        scenario, traces, meshcat, title=title, extras=extras, speed=args.speed
    )
    finish_recording(
        meshcat, args, page, traces, make_station(scenario), irm=irm, irm_label=extras.irm_label
    )
    return 0


def cmd_simulate(args) -> int:
    """One scene of one method closed loop in Drake's Simulator (:mod:`drake_mm.sim`)."""
    from drake_mm.evaluation import check_backend, check_methods, noise_scale
    from drake_mm.methods import MethodContext, get_method
    from drake_mm.scenes import sample_scenes
    from drake_mm.sim.episode import SimulatedMethod, record_episode
    from drake_mm.viz.server import start_meshcat

    if args.html:
        check_output("--html", args.html)
    elif args.host:
        _check_host(args.host)
    scenario = _scenario(args)
    (name,) = check_methods([args.method])
    check_backend("simulator", [name])
    policies = _policy_flags(args.policy)
    if set(policies) - {name}:
        raise CliError(f"drake-mm simulate: --policy given for a method other than {name!r}")
    mc = MethodContext(
        scenario=scenario,
        noise_scale=noise_scale(args.noise),
        replan=not args.no_replan,
        policy=policies.get(name),
        trust_pickle=args.trust_pickle,
    )
    spec = get_method(name)
    if spec.check is not None:
        spec.check(mc)
    scene = sample_scenes(scenario.sampler, args.scene + 1, args.seed)[args.scene]
    meshcat = None if args.no_meshcat else start_meshcat(args.port, host=args.host)
    method = SimulatedMethod(name, mc, meshcat=meshcat)
    row = method.run(scene) if meshcat is None else record_episode(method, scene, args.html)
    print(json.dumps(row) if args.json else _simulate_summary(row))
    if args.html:
        print(f"wrote Meshcat recording {args.html} (open it in a browser; no server needed)")
    elif meshcat is not None and not args.no_wait:
        print(f"Meshcat at {meshcat.web_url()} - press Enter (or Ctrl-C) to quit")
        try:
            input()
        except (EOFError, KeyboardInterrupt):
            pass
    return 0


def _simulate_summary(row: dict) -> str:
    outcome = "success" if row["success"] else f"failure ({row['failure']})"
    return (
        f"{row['method']} on scene {row['scene']} in the simulator: {outcome}; navigation "
        f"{row['nav_time']:.2f} s, manipulation {row['manip_time']:.2f} s, total "
        f"{row['total_time']:.2f} s; tracking error base {row['track_base_max'] * 1000:.1f} mm, "
        f"arm {row['track_arm_max']:.4f} rad; {row['realtime_factor']:.1f}x real time"
    )


def _policy_flags(values: list[str]) -> dict[str, str]:
    """``--policy [NAME=]DIR`` flags as {method: folder}; a bare DIR is for the method whose
    spec claims it (``bare_policy``: ``ours``)."""
    from drake_mm.methods import bare_policy_method

    out: dict[str, str] = {}
    for v in values:
        name, sep, folder = v.partition("=")
        if not sep:
            owner = bare_policy_method()
            if owner is None:
                raise CliError(f"drake-mm: --policy {v!r}: name its method (--policy NAME=DIR)")
            name, folder = owner, v
        name = name.strip().lower()
        if not folder:
            raise CliError(f"drake-mm evaluate: --policy {v!r} names no folder")
        if name in out:
            raise CliError(f"drake-mm evaluate: --policy given twice for {name!r}")
        out[name] = folder
    return out


def cmd_evaluate(args) -> int:
    from drake_mm.evaluation import EvaluationConfig, evaluate
    from drake_mm.methods import get_bound, registered_methods

    if args.list_methods:
        registry = registered_methods()
        bound = get_bound()
        width = max(len(n) for n in [*registry, bound.name if bound else ""]) + 1
        for name, spec in registry.items():
            print(f"{name:<{width}} {spec.summary}")
        if bound is not None:
            print(f"{bound.name:<{width}} (always written) {bound.summary}")
        return 0
    if not args.out:
        raise CliError("drake-mm evaluate: the following arguments are required: --out")
    check_output("--out", args.out, folder=True)
    scenario = _scenario(args)
    if args.methods is not None:  # given, even empty: "" is an error, not every method
        from drake_mm.evaluation import check_methods

        try:
            methods = check_methods(args.methods.split(","))
        except ValueError as e:
            raise CliError(f"drake-mm evaluate: --methods {args.methods!r}: {e}") from None
    else:  # every registered method that can run here (a learned one needs its policy)
        from drake_mm.evaluation import noise_scale
        from drake_mm.methods import available_methods

        methods, skipped = available_methods(scenario, noise_scale(args.noise))
        for name, why in skipped.items():
            print(f"drake-mm evaluate: leaving out {name}: {why}", file=sys.stderr)
    cfg = EvaluationConfig(
        methods=methods,
        episodes=args.episodes,
        seed=args.seed,
        noise=args.noise,
        replan=not args.no_replan,
        workers=args.workers,
        policies=_policy_flags(args.policy),
        trust_pickle=args.trust_pickle,
        engine=args.engine,
        address=args.address,
        allow_unauthenticated_ray=args.allow_unauthenticated_ray,
        backend=args.backend,
    )
    summary = evaluate(cfg, scenario, args.out, progress=not args.quiet)
    from drake_mm.evaluation import table_markdown

    print(table_markdown(summary), end="")
    print(f"wrote {args.out}/summary.json, episodes.csv, table.md")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="drake-mm", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    ik = sub.add_parser("ik", help="IK set of a base pose (every grasp, every branch)")
    _base_pose_flag(ik)
    ik.add_argument("--json", action="store_true", help="print one JSON object")
    _add_scenario_flags(ik)
    ik.set_defaults(func=cmd_ik)

    fk = sub.add_parser("fk", help="forward kinematics: arm base, flange and TCP in the world")
    fk.add_argument(
        "--base-pose", nargs=3, type=_pose_value, required=True, metavar=("X", "Y", "THETA")
    )
    fk.add_argument(
        "--q",
        nargs=6,
        type=_joint_angle,
        required=True,
        metavar=("Q1", "Q2", "Q3", "Q4", "Q5", "Q6"),
        help="UR5e joint angles (rad, official DH convention, each within +-2 pi)",
    )
    fk.add_argument("--json", action="store_true")
    _add_scenario_flags(fk)
    fk.set_defaults(func=cmd_fk)

    show = sub.add_parser("show", help="the scene and an IK set in Meshcat")
    _base_pose_flag(show, default=[-0.95, 0.0, 0.0])
    add_recording_flags(show)
    show.add_argument(
        "--seconds-per-solution",
        type=_finite_float,
        default=1.0,
        help=f"hold at each IK solution (s, 0-{MAX_HOLD:g})",
    )
    _add_scenario_flags(show)
    show.set_defaults(func=cmd_show)

    ev = sub.add_parser("evaluate", help="paired evaluation of methods on the same scenes")
    ev.add_argument(
        "--methods",
        help="comma-separated registered method names (default: every registered method "
        "whose policy is available; see --list-methods)",
    )
    ev.add_argument(
        "--list-methods", action="store_true", help="print the registered methods and exit"
    )
    ev.add_argument("--episodes", type=episodes_int, default=2000, help=f"scenes, 1-{MAX_EPISODES}")
    ev.add_argument("--seed", type=seed_int, default=0)
    ev.add_argument(
        "--noise",
        type=noise_flag,
        default="paper",
        help=f"paper (default), none, or a number in [0, {MAX_NOISE_SCALE:g}]: the scale of "
        "the paper's noise",
    )
    ev.add_argument("--no-replan", action="store_true", help="switch re-planning off")
    ev.add_argument(
        "--workers",
        type=_positive_int,
        default=1,
        help="processes (use the cores), or Ray actors with --engine ray; capped at the "
        "episodes and at the usable CPUs (the Ray cluster's), with a note",
    )
    ev.add_argument(
        "--engine",
        default="local",
        choices=["local", "ray"],
        help="local (default: this process or --workers processes) or ray (--workers actors "
        "on a local Ray cluster, or on --address); the rows are the same",
    )
    ev.add_argument(
        "--address",
        help="with --engine ray: join this Ray cluster (auto, HOST:PORT, ray://HOST:PORT) "
        "instead of starting a local one",
    )
    add_ray_auth_flag(ev)
    ev.add_argument(
        "--backend",
        default="stepped",
        choices=["stepped", "simulator"],
        help="stepped (default: the stepped scene) or simulator (each method as a controller "
        "in Drake's Simulator; the rows gain the tracking errors)",
    )
    ev.add_argument("--out", help="output folder (required unless --list-methods)")
    ev.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_policy_flags(ev)
    _add_scenario_flags(ev)
    ev.set_defaults(func=cmd_evaluate)

    simulate = sub.add_parser(
        "simulate",
        help="one scene of one method closed loop in Drake's Simulator (dynamics, limits, "
        "noisy sensor, contacts), drawn in Meshcat",
    )
    simulate.add_argument("--method", required=True, help="a registered method with a controller")
    simulate.add_argument("--seed", type=seed_int, default=0)
    simulate.add_argument(
        "--scene", type=_scene_index, default=0, help="scene index in the seed's list"
    )
    simulate.add_argument("--noise", type=noise_flag, default="paper", help=NOISE_HELP)
    simulate.add_argument("--no-replan", action="store_true", help="switch re-planning off")
    simulate.add_argument(
        "--html", help="write the episode as a self-contained Meshcat recording here"
    )
    simulate.add_argument("--port", type=_port, help="Meshcat port (default: first free from 7000)")
    simulate.add_argument(
        "--host", type=_host, default="localhost", help="address Meshcat listens on"
    )
    simulate.add_argument("--no-meshcat", action="store_true", help="simulate without drawing")
    simulate.add_argument("--no-wait", action="store_true", help="exit without waiting for Enter")
    simulate.add_argument("--json", action="store_true", help="print the episode row as JSON")
    _add_policy_flags(simulate)
    _add_scenario_flags(simulate)
    simulate.set_defaults(func=cmd_simulate)

    cmp = sub.add_parser(
        "compare-episode",
        help="several methods on the same scene in one Meshcat recording and one top-view PNG",
    )
    cmp.add_argument("--methods", required=True, help="comma-separated registered method names")
    cmp.add_argument("--seed", type=seed_int, default=0)
    cmp.add_argument("--scene", type=_scene_index, default=0, help="scene index in the seed's list")
    cmp.add_argument("--noise", type=noise_flag, default="paper", help=NOISE_HELP)
    cmp.add_argument("--no-replan", action="store_true", help="switch re-planning off")
    _add_policy_flags(cmp)
    add_recording_flags(cmp)
    _add_scenario_flags(cmp)
    cmp.set_defaults(func=cmd_compare_episode)

    for ep in entry_points(group=COMMAND_GROUP):
        ep.load()(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    from drake_mm.viz.server import MeshcatPortError

    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("drake-mm: interrupted", file=sys.stderr)
        return 130
    except (CliError, ScenarioError, MeshcatPortError, ValueError, OSError, DrakeMmError) as e:
        msg = " ".join(str(e).split())
        print(msg if msg.startswith("drake-mm") else f"drake-mm: error: {msg}", file=sys.stderr)
        return 2
    except Exception as e:
        if getattr(e, "exit_status", None) != 130:  # a clean stop (training): one line, 130
            raise
        print(f"drake-mm {e}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
