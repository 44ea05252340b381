"""Recordings of episodes a person understands at first sight: Meshcat animations in real
episode time with a framing camera, a legend and caption inside the page, and a top-view PNG.

An episode of any method is described by an :class:`EpisodeTrace` (what the method's runner
returns from ``trace(scene)``); :class:`Recording` turns one or several traces into one Meshcat
animation and writes the self-contained HTML page; :func:`plot_top_view` draws the still.

Meshcat interpolates every link's pose separately between keyframes (positions linearly,
orientations by slerp), so a coarse recording lets the links of a moving arm come apart.
:func:`densify` adds keyframes until no joint's two sides are more than ``SEPARATION_TOL``
apart at any instant of that interpolation.
"""

import dataclasses as dc
import html
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatAnimation, Role
from pydrake.math import RigidTransform
from pydrake.multibody.tree import BodyIndex, JointIndex

from drake_mm.static_meshcat import StaticMeshcat
from drake_mm.station import Station
from drake_mm.timing import joint_motion_time, motion_progress

# Okabe & Ito's colour-blind-safe palette (https://jfly.uni-koeln.de/color/).
PALETTE = {
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "green": "#009E73",
    "purple": "#CC79A7",
    "orange": "#E69F00",
    "sky": "#56B4E9",
    "yellow": "#F0E442",
    "black": "#000000",
}
TRACK_COLOURS = ("blue", "vermillion", "green", "purple", "orange", "sky")
SEPARATION_TOL = 0.004  # m; the limit is 5 mm
FPS = 64  # Meshcat animation frames per second (Drake's default)
CAMERA_FOV_DEG = 75.0  # Meshcat's default perspective camera (vertical field of view)


def rgba(name: str, alpha: float = 1.0) -> tuple[float, float, float, float]:
    """(r, g, b, a) in [0, 1] of a palette colour."""
    h = PALETTE[name].lstrip("#")
    return (int(h[0:2], 16) / 255, int(h[2:4], 16) / 255, int(h[4:6], 16) / 255, alpha)


@dc.dataclass
class EpisodeTrace:
    """What happened in one episode, enough to animate and draw it.

    Attributes:
        method: Method name.
        scene: Scene index in its seed's list.
        seed: Seed of the scene list (None for a hand-placed scene).
        success: Whether the grasp succeeded.
        failure: Why not ("" on success).
        nav_time: Navigation time (s), whole control steps.
        manip_time: Grasp motion time after the base stopped (s); NaN on failure.
        dt: Control step (s).
        object_pose: True object pose (x, y, yaw) in W.
        base_poses: Base pose at every control step, the start included, shape (N + 1, 3).
        arm: Arm configuration at every control step, shape (N + 1, 6).
        grasp_target: Arm configuration the grasp motion goes to (None on failure).
        plans: Planned base poses, in order (planners; empty for learned methods).
        predicted_pose: A predicted grasp base pose drawn as a ghost (BP-Net), or None.
        noise: The observation noise, in words.
        first_estimate: The object pose the first plan was made for (planners), or None.
        grasp_name: The grasp the grasp motion goes to ("" on failure).
    """

    method: str
    scene: int
    seed: int | None
    success: bool
    failure: str
    nav_time: float
    manip_time: float
    dt: float
    object_pose: np.ndarray
    base_poses: np.ndarray
    arm: np.ndarray
    grasp_target: np.ndarray | None = None
    plans: list = dc.field(default_factory=list)
    predicted_pose: np.ndarray | None = None
    noise: str = "paper"
    first_estimate: np.ndarray | None = None
    grasp_name: str = ""

    @property
    def total_time(self) -> float:
        return self.nav_time + self.manip_time if self.success else float("nan")

    def outcome(self) -> str:
        return "success" if self.success else f"failure ({self.failure})"

    def summary(self) -> str:
        """One line: outcome and times (what the CLI prints and the legend shows)."""
        if self.success:
            times = (
                f"navigation {self.nav_time:.1f} s, manipulation {self.manip_time:.1f} s, "
                f"total {self.total_time:.1f} s"
            )
            if self.grasp_name:
                times += f"; grasp {self.grasp_name}"
        else:
            times = f"navigation {self.nav_time:.1f} s, no grasp motion"
        return f"{self.method}: {self.outcome()}; {times}"

    def keyframes(self, v_max, a_max) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(times (K,), base poses (K, 3), arm configurations (K, 6)) in episode time: one
        keyframe per control step, then the grasp motion sampled on its time profile."""
        n = len(self.base_poses)
        times = list(np.arange(n) * self.dt)
        bases = list(self.base_poses)
        arms = list(self.arm)
        if self.success and self.grasp_target is not None:
            q0, q1 = self.arm[-1], np.asarray(self.grasp_target, float)
            T = float(joint_motion_time(q0, q1, v_max, a_max))
            if T > 0:
                t = np.linspace(0.0, T, max(2, math.ceil(T / 0.25) + 1))[1:]
                s = motion_progress(q0, q1, t, v_max, a_max)
                for tk, sk in zip(t, s):
                    times.append(times[n - 1] + tk)
                    bases.append(self.base_poses[-1])
                    arms.append(q0 + sk * (q1 - q0))
        return np.array(times), np.array(bases), np.array(arms)


# -- Meshcat-style interpolation and keyframe density ------------------------------------------
def _quat(R: np.ndarray) -> np.ndarray:
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.math import RotationMatrix

    q = RotationMatrix(R).ToQuaternion()
    assert isinstance(q, Quaternion)
    return np.array([q.w(), q.x(), q.y(), q.z()])


def slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> np.ndarray:
    """Spherical interpolation of unit quaternions (w, x, y, z), shortest arc (as three.js)."""
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + u * (q1 - q0)
        return q / np.linalg.norm(q)
    th = math.acos(min(1.0, d))
    return (math.sin((1 - u) * th) * q0 + math.sin(u * th) * q1) / math.sin(th)


def _rot(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


class _Kinematics:
    """Body poses of a station's plant and the joints whose two sides can come apart."""

    def __init__(self, station: Station):
        self.plant = plant = station.plant
        self.context = plant.CreateDefaultContext()
        self.bodies = [plant.get_body(BodyIndex(b)) for b in range(plant.num_bodies())]
        self.links = []  # (parent body index, p_P (3,), child body index, p_C (3,))
        for j in range(plant.num_joints()):
            joint = plant.get_joint(JointIndex(j))
            if joint.type_name() not in ("revolute", "weld"):
                continue
            X_PF = joint.frame_on_parent().GetFixedPoseInBodyFrame()
            X_CM = joint.frame_on_child().GetFixedPoseInBodyFrame()
            if joint.type_name() == "weld":
                X_PF = X_PF.multiply(joint.X_FM())
            self.links.append(
                (
                    int(joint.parent_body().index()),
                    X_PF.translation(),
                    int(joint.child_body().index()),
                    X_CM.translation(),
                )
            )

    def poses(self, q: np.ndarray) -> list[RigidTransform]:
        self.plant.SetPositions(self.context, q)
        return [self.plant.EvalBodyPoseInWorld(self.context, b) for b in self.bodies]

    def max_separation(self, A: list, B: list, us=(0.25, 0.5, 0.75)) -> float:
        """Largest gap between the two sides of any joint while Meshcat interpolates from the
        body poses A to B (lerp positions, slerp orientations)."""
        worst = 0.0
        qa = [_quat(X.rotation().matrix()) for X in A]
        qb = [_quat(X.rotation().matrix()) for X in B]
        for u in us:
            cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

            def at(i, u=u, cache=cache):
                if i not in cache:
                    p = (1 - u) * A[i].translation() + u * B[i].translation()
                    cache[i] = (p, _rot(slerp(qa[i], qb[i], u)))
                return cache[i]

            for ip, pp, ic, pc in self.links:
                Pp, Rp = at(ip)
                Pc, Rc = at(ic)
                worst = max(worst, float(np.linalg.norm(Pp + Rp @ pp - (Pc + Rc @ pc))))
        return worst


def densify(
    station: Station, times: np.ndarray, qs: np.ndarray, tol: float = SEPARATION_TOL
) -> tuple[np.ndarray, np.ndarray]:
    """Keyframes (times, full configurations) with segments subdivided (linearly in the
    configuration) until Meshcat's per-link interpolation keeps every joint within ``tol``."""
    kin = _Kinematics(station)
    out_t, out_q = [float(times[0])], [np.asarray(qs[0], float)]
    for k in range(len(times) - 1):
        t0, t1, q0, q1 = float(times[k]), float(times[k + 1]), qs[k], qs[k + 1]
        n = 1
        while True:
            us = np.linspace(0.0, 1.0, n + 1)
            sub = [q0 + u * (q1 - q0) for u in us]
            poses = [kin.poses(q) for q in sub]
            worst = max(kin.max_separation(poses[i], poses[i + 1]) for i in range(n))
            # One keyframe per animation frame at most.
            if worst <= tol or (t1 - t0) / (2 * n) < 1.0 / FPS:
                break
            n *= 2
        for u, q in zip(us[1:], sub[1:]):
            out_t.append(t0 + u * (t1 - t0))
            out_q.append(q)
    return np.array(out_t), np.array(out_q)


# -- the Meshcat recording ---------------------------------------------------------------------
def dynamic_paths(station: Station) -> dict[str, int]:
    """{Meshcat path: body index} of every body the station's visualizer draws."""
    if station.meshcat is None:
        raise ValueError("the station was built without a Meshcat")
    plant, sg = station.plant, station.scene_graph
    inspector = sg.model_inspector()
    prefix = station.meshcat_prefix
    out = {}
    for b in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(b))
        fid = plant.GetBodyFrameIdIfExists(body.index())
        if fid is None or not inspector.GetGeometries(fid, Role.kIllustration):
            continue
        out[f"/drake/{prefix}/{inspector.GetName(fid).replace('::', '/')}"] = b
    return out


def geometry_paths(station: Station, model: str, body: str) -> list[str]:
    """Meshcat paths of the illustration geometries of one body."""
    plant, inspector = station.plant, station.scene_graph.model_inspector()
    b = plant.GetBodyByName(body, plant.GetModelInstanceByName(model))
    fid = plant.GetBodyFrameIdOrThrow(b.index())
    frame = inspector.GetName(fid).replace("::", "/")
    return [
        f"/drake/{station.meshcat_prefix}/{frame}/{inspector.GetName(g).replace('::', '/')}"
        for g in inspector.GetGeometries(fid, Role.kIllustration)
    ]


@dc.dataclass
class Track:
    """One robot's keyframes in a recording (for tests and the camera)."""

    name: str
    station: Station
    times: np.ndarray  # (K,)
    q: np.ndarray  # (K, n_q) full configurations
    paths: dict  # Meshcat path -> body index


class Recording:
    """One Meshcat animation of one or several robots, each from its own station (built with
    :func:`drake_mm.station.make_station` on the same Meshcat, distinct ``prefix``)."""

    def __init__(self, meshcat: Meshcat):
        self.meshcat = meshcat
        self.tracks: list[Track] = []

    def add(self, name: str, station: Station, times, base_poses, arms, object_pose) -> Track:
        """Adds a robot moving through (time, base pose, arm) keyframes, densified."""
        qs = np.array([station.full_q(b, a, object_pose) for b, a in zip(base_poses, arms)])
        t, q = densify(station, np.asarray(times, float), qs)
        # Every body at its start pose before the animation starts.
        ctx = station.diagram.CreateDefaultContext()
        plant_context = station.plant.GetMyMutableContextFromRoot(ctx)
        station.plant.SetPositions(plant_context, q[0])
        if isinstance(self.meshcat, StaticMeshcat):
            self.meshcat.publish_station(station, plant_context, station.meshcat_prefix)
        else:
            station.diagram.ForcedPublish(ctx)
        track = Track(name, station, t, q, dynamic_paths(station))
        self.tracks.append(track)
        return track

    @property
    def duration(self) -> float:
        return max((float(t.times[-1]) for t in self.tracks), default=0.0)

    def publish(self) -> None:
        """Sends the animation (every track's keyframes) to the Meshcat."""
        if isinstance(self.meshcat, StaticMeshcat):
            frames: dict[str, list] = {}
            for tr in self.tracks:
                kin = _Kinematics(tr.station)
                for tk, qk in zip(tr.times, tr.q):
                    poses = kin.poses(qk)
                    for path, b in tr.paths.items():
                        frames.setdefault(path, []).append((round(tk * FPS), poses[b]))
            self.meshcat.SetTransformAnimation(frames, FPS)
            return
        anim = MeshcatAnimation(FPS)
        anim.set_autoplay(True)
        anim.set_loop_mode(MeshcatAnimation.LoopMode.kLoopRepeat)
        anim.set_repetitions(1_000_000)
        for tr in self.tracks:
            kin = _Kinematics(tr.station)
            for tk, qk in zip(tr.times, tr.q):
                poses = kin.poses(qk)
                frame = round(tk * FPS)
                for path, b in tr.paths.items():
                    anim.SetTransform(frame, path, poses[b])
        self.meshcat.SetAnimation(anim)

    def keyframe_poses(self, track: Track) -> dict[str, list[tuple[float, RigidTransform]]]:
        """{path: [(time as Meshcat plays it, pose)]}: what the animation holds."""
        kin = _Kinematics(track.station)
        out: dict[str, list] = {p: [] for p in track.paths}
        for tk, qk in zip(track.times, track.q):
            poses = kin.poses(qk)
            for path, b in track.paths.items():
                out[path].append((round(tk * FPS) / FPS, poses[b]))
        return out


# -- camera and page ---------------------------------------------------------------------------
def framing_camera(points_xy: np.ndarray, look_from: np.ndarray, aspect: float = 16 / 9):
    """(eye, target) in W of an elevated camera that sees every point (planar, (N, 2)) and the
    scene up to 1 m high, looking from the direction ``look_from`` (planar unit vector)."""
    P = np.asarray(points_xy, float)
    lo, hi = P.min(axis=0) - 1.0, P.max(axis=0) + 1.0  # the arm reaches ~1 m around a pose
    centre = np.r_[(lo + hi) / 2, 0.3]
    radius = 0.5 * float(np.linalg.norm(hi - lo))
    half = math.radians(CAMERA_FOV_DEG / 2)
    fit = min(half, math.atan(math.tan(half) * aspect))
    dist = radius / math.sin(fit) * 0.9
    u = np.asarray(look_from, float)
    u = u / (np.linalg.norm(u) or 1.0)
    # From behind and to the side, so a path toward the table runs across the view.
    c, s = math.cos(0.6), math.sin(0.6)
    u = np.array([c * u[0] - s * u[1], s * u[0] + c * u[1]])
    elevation = math.radians(55.0)
    eye = centre + dist * np.r_[u * math.cos(elevation), math.sin(elevation)]
    # Shift the view so the scene sits right of the legend (top left of the page).
    forward = centre - eye
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right) or 1.0
    shift = -0.25 * dist * math.tan(half) * aspect * right
    return eye + shift, centre + shift


def project(eye, target, points, width: int, height: int, fov_deg: float = CAMERA_FOV_DEG):
    """Pixel coordinates (N, 2) of world points (N, 3) in Meshcat's perspective camera at
    ``eye`` looking at ``target`` (z up), for a page of width x height pixels."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    f = target - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = np.atleast_2d(points) - eye
    x, y, z = d @ r, d @ u, d @ f
    t = math.tan(math.radians(fov_deg) / 2)
    ndc_x = x / (z * t * width / height)
    ndc_y = y / (z * t)
    return np.column_stack([(ndc_x + 1) / 2 * width, (1 - ndc_y) / 2 * height])


_HEAD_SCRIPT = """<script>
window.__drake_mm_errors = [];
window.addEventListener('error', function (e) {
  window.__drake_mm_errors.push(String(e.message));
});
(function () {
  var original = console.error;
  console.error = function () {
    window.__drake_mm_errors.push(Array.prototype.join.call(arguments, ' '));
    original.apply(console, arguments);
  };
})();
</script>"""

_TAIL_SCRIPT = """<script>
(function () {
  var cfg = %(cfg)s;
  viewer.set_property(['Cameras', 'default', 'rotated', '<object>'], 'position',
                      [cfg.eye[0], cfg.eye[2], -cfg.eye[1]]);
  viewer.set_camera_target([cfg.target[0], cfg.target[2], -cfg.target[1]]);
  var seek = location.hash.match(/t=([0-9.]+)/);
  var clock = document.getElementById('drake-mm-clock');
  var timer = setInterval(function () {
    var an = viewer.animator;
    if (!an || an.actions.length === 0) { return; }
    an.mixer.timeScale = cfg.speed;
    if (seek) { an.pause(); an.seek(parseFloat(seek[1])); seek = null; }
    var t = an.actions[0].time;
    var now = '';
    for (var i = 0; i < cfg.events.length; i++) {
      if (cfg.events[i][0] <= t + 1e-6) { now = cfg.events[i][1]; }
    }
    clock.textContent = 't = ' + t.toFixed(1) + ' s of ' + cfg.duration.toFixed(1) + ' s' +
      (now ? ': ' + now : '');
    document.getElementById('drake-mm-status').textContent =
      'ready; errors: ' + window.__drake_mm_errors.length;
  }, 100);
  document.getElementById('drake-mm-errors').textContent = '';
  setInterval(function () {
    document.getElementById('drake-mm-errors').textContent =
      window.__drake_mm_errors.join('\\n');
  }, 250);
})();
</script>"""

_STYLE = """<style>
#drake-mm-legend { position: fixed; left: 12px; top: 12px; max-width: 430px; z-index: 10;
  background: rgba(255, 255, 255, 0.93); color: #111; border-radius: 6px; padding: 10px 12px;
  font: 13px/1.35 system-ui, sans-serif; box-shadow: 0 1px 4px rgba(0, 0, 0, 0.3); }
#drake-mm-legend h1 { font-size: 15px; margin: 0 0 4px 0; }
#drake-mm-legend .caption { margin: 0 0 6px 0; }
#drake-mm-legend table { border-collapse: collapse; margin: 4px 0; }
#drake-mm-legend td { padding: 1px 6px 1px 0; vertical-align: middle; }
#drake-mm-legend .sw { display: inline-block; width: 14px; height: 14px; border-radius: 3px;
  border: 1px solid #333; }
#drake-mm-legend .bar { display: inline-block; width: 120px; height: 10px; vertical-align: middle;
  border: 1px solid #333; }
#drake-mm-clock { font-weight: bold; }
#drake-mm-status, #drake-mm-errors { display: none; }
</style>"""


@dc.dataclass
class LegendEntry:
    """One colour key: a swatch (palette name or CSS colour) and what it means."""

    colour: str
    text: str
    gradient: str | None = None  # a CSS linear-gradient for a colour scale instead of a swatch


def legend_html(title: str, lines: Sequence[str], entries: Sequence[LegendEntry]) -> str:
    """The legend box: a heading, caption lines (outcome, times, playback) and colour keys."""
    rows, scales = [], []
    for e in entries:
        if e.gradient:
            scales.append(
                f'<p class="caption"><span class="bar" style="background: {e.gradient}"></span>'
                f" {html.escape(e.text)}</p>"
            )
            continue
        key = ""
        if e.colour:
            colour = PALETTE.get(e.colour, e.colour)
            key = f'<span class="sw" style="background: {colour}"></span>'
        rows.append(f"<tr><td>{key}</td><td>{html.escape(e.text)}</td></tr>")
    caption = "".join(f'<p class="caption">{html.escape(s)}</p>' for s in lines)
    return (
        f'<div id="drake-mm-legend"><h1>{html.escape(title)}</h1>{caption}'
        f"<table>{''.join(rows)}</table>{''.join(scales)}"
        '<p class="caption"><span id="drake-mm-clock"></span> '
        "(Open Controls &rarr; Animations to pause, scrub or change the speed)</p></div>"
        '<div id="drake-mm-status">loading</div><pre id="drake-mm-errors"></pre>'
    )


def write_recording_html(
    meshcat: Meshcat,
    path: str | Path,
    *,
    title: str,
    legend: str,
    eye: np.ndarray,
    target: np.ndarray,
    duration: float,
    speed: float = 1.0,
    events: Sequence[tuple[float, str]] = (),
) -> Path:
    """Writes the self-contained page of the Meshcat scene with its title, legend, camera and
    playback speed; ``page.html#t=3.5`` opens paused at 3.5 s (used by the browser test)."""
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"--speed must be a positive number, got {speed}")
    page = meshcat.StaticHtml()
    page = page.replace("<title>Drake MeshCat</title>", f"<title>{html.escape(title)}</title>", 1)
    page = page.replace("<head>", "<head>\n" + _HEAD_SCRIPT, 1)
    cfg = json.dumps(
        {
            "eye": [float(x) for x in eye],
            "target": [float(x) for x in target],
            "speed": float(speed),
            "duration": float(duration),
            "events": [[float(t), str(label)] for t, label in events],
        }
    )
    tail = _STYLE + legend + (_TAIL_SCRIPT % {"cfg": cfg})
    idx = page.rfind("</body>")
    page = page[:idx] + tail + page[idx:]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(page)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def playback_line(speed: float, dt: float) -> str:
    if speed == 1.0:
        rate = "real episode time"
    else:
        rate = f"{speed:g}x real episode time"
    return f"Plays in {rate}; one control step = {dt:g} s; loops."


# -- the top-view still ------------------------------------------------------------------------
def footprint_corners(pose, size) -> np.ndarray:
    """Corners (5, 2) of the base's footprint rectangle (closed) at a planar pose."""
    a, b = size[0] / 2, size[1] / 2
    c, s = math.cos(pose[2]), math.sin(pose[2])
    local = np.array([[a, b], [-a, b], [-a, -b], [a, -b], [a, b]])
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(pose[:2])


def plot_top_view(
    path: str | Path,
    traces: Sequence[EpisodeTrace],
    station: Station,
    title: str,
    irm: tuple[np.ndarray, np.ndarray] | None = None,
) -> Path:
    """Top view PNG: table, object, IRM slice (points (M, 2) and |IK| (M,)), planned poses,
    executed paths, start and final footprints, a legend; one colour per trace."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 6.5), dpi=110)
    table_r = station.table_radius
    ax.add_patch(
        plt.Circle((0, 0), table_r, fc="#E8D9B5", ec="#8C6D3F", lw=1.2, label="table", zorder=1)
    )
    if irm is not None and len(irm[0]):
        pts, counts = irm
        sc = ax.scatter(
            pts[:, 0],
            pts[:, 1],
            c=counts,
            cmap="cividis",
            s=3,
            alpha=0.5,
            lw=0,
            zorder=2,
            label="IRM cells",
        )
        cb = fig.colorbar(sc, ax=ax, fraction=0.04, pad=0.02)
        cb.set_label("|IK| at the cell (best yaw), first estimate")
    size = station.footprint[:2]
    everything = [np.zeros((1, 2))]
    if irm is not None and len(irm[0]):
        everything.append(np.asarray(irm[0]))
    for k, tr in enumerate(traces):
        col = PALETTE[TRACK_COLOURS[k % len(TRACK_COLOURS)]]
        name = tr.method
        P = np.asarray(tr.base_poses)
        everything.append(P[:, :2])
        ax.plot(P[:, 0], P[:, 1], "-", color=col, lw=2, zorder=4, label=f"{name}: path")
        ax.plot(P[:, 0], P[:, 1], ".", color=col, ms=5, zorder=4)
        s = footprint_corners(P[0], size)
        ax.plot(s[:, 0], s[:, 1], ":", color=col, lw=1.5, zorder=4)
        f = footprint_corners(P[-1], size)
        ax.fill(f[:, 0], f[:, 1], color=col, alpha=0.35, zorder=3)
        ax.plot(f[:, 0], f[:, 1], "-", color=col, lw=1.5, zorder=4, label=f"{name}: final base")
        for i, g in enumerate(tr.plans):
            c = footprint_corners(g, size)
            pc = PALETTE[plan_colour(i, TRACK_COLOURS[k % len(TRACK_COLOURS)], len(traces) == 1)]
            ax.plot(
                c[:, 0], c[:, 1], "--", color=pc, lw=1.5, zorder=4, label=f"{name}: plan {i + 1}"
            )
            ax.annotate(
                f"plan {i + 1}",
                (g[0], g[1]),
                color=pc,
                fontsize=8,
                ha="center",
                va="center",
                zorder=5,
            )
            everything.append(np.asarray(g[:2])[None])
        if tr.predicted_pose is not None:
            c = footprint_corners(tr.predicted_pose, size)
            ax.plot(c[:, 0], c[:, 1], "-.", color=col, lw=1.2, zorder=4, label=f"{name}: BP-Net")
        ax.annotate(
            "start", (P[0, 0], P[0, 1]), textcoords="offset points", xytext=(0, 8), fontsize=8
        )
    obj = traces[0].object_pose
    ax.annotate(
        "",
        xy=(obj[0] + 0.2 * math.cos(obj[2]), obj[1] + 0.2 * math.sin(obj[2])),
        xytext=(obj[0], obj[1]),
        arrowprops={"arrowstyle": "->", "color": "black", "lw": 2},
        zorder=6,
    )
    ax.plot([obj[0]], [obj[1]], "ks", ms=6, zorder=6, label="object (true pose)")
    allp = np.vstack(everything)
    lo, hi = allp.min(axis=0) - 0.8, allp.max(axis=0) + 0.8
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=7, framealpha=0.9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)
    return path


# -- one call for a whole recording ------------------------------------------------------------
@dc.dataclass
class Extras:
    """What a recording draws besides the robots: the IRM slice (W positions (M, 2) and
    |IK| (M,)) and extra caption lines and colour keys."""

    irm: tuple[np.ndarray, np.ndarray] | None = None
    irm_label: str = "the first object estimate"
    lines: list = dc.field(default_factory=list)
    entries: list = dc.field(default_factory=list)


def _irm_cloud(points: np.ndarray, counts: np.ndarray):
    import matplotlib
    from pydrake.perception import BaseField, Fields, PointCloud

    cmap = matplotlib.colormaps["cividis"]
    top = max(int(counts.max()), 1)
    rgb = (np.asarray(cmap(counts / top))[:, :3] * 255).astype(np.uint8)
    cloud = PointCloud(len(points), Fields(BaseField.kXYZs | BaseField.kRGBs))
    cloud.mutable_xyzs()[:] = np.column_stack([points, np.full(len(points), 0.01)]).T
    cloud.mutable_rgbs()[:] = rgb.T
    return cloud


def cividis_gradient() -> str:
    import matplotlib

    cmap = matplotlib.colormaps["cividis"]
    stops = []
    for x in np.linspace(0, 1, 6):
        r, g, b, _ = cmap(x)
        stops.append(f"rgb({int(255 * r)}, {int(255 * g)}, {int(255 * b)}) {int(100 * x)}%")
    return "linear-gradient(to right, " + ", ".join(stops) + ")"


PLAN_COLOURS = ("orange", "sky", "purple", "yellow")


def plan_colour(i: int, track_colour: str, single: bool) -> str:
    """Colour of plan i: its own palette colour in a one-method recording, the method's colour
    when several methods share the page."""
    return PLAN_COLOURS[i % len(PLAN_COLOURS)] if single else track_colour


def _merge_events(events, methods):
    """Events of several tracks as one line per instant: every method's latest state."""
    state = dict.fromkeys(methods, "")
    out = []
    for t, label in events:
        m, _, what = label.partition(": ")
        state[m] = what
        out.append((t, "; ".join(f"{k}: {v}" for k, v in state.items() if v)))
    return out


def record_episodes(
    scenario,
    traces: Sequence[EpisodeTrace],
    meshcat: Meshcat,
    *,
    title: str,
    extras: Extras | None = None,
    speed: float = 1.0,
) -> tuple[Recording, dict]:
    """Animates one or several episodes of the same scene in ``meshcat`` (one robot each, in
    the palette's colours), with paths, plans, ghosts and the IRM slice; returns the recording
    and the page parameters for :func:`write_recording_html` (title, legend, camera, duration)."""
    from pydrake.geometry import Box, Rgba, Sphere
    from pydrake.math import RotationMatrix

    from drake_mm.station import make_station

    if not traces:
        raise ValueError("no episode to record")
    extras = extras or Extras()
    meshcat.Delete("/drake_mm")
    rec = Recording(meshcat)
    entries: list[LegendEntry] = []
    lines = [
        f"Scene {traces[0].scene}"
        + (f" of seed {traces[0].seed}" if traces[0].seed is not None else "")
        + f", observation noise: {traces[0].noise}.",
    ]
    stations = []
    for k, tr in enumerate(traces):
        colour = TRACK_COLOURS[k % len(TRACK_COLOURS)]
        prefix = f"robot{k}_{tr.method}".replace("-", "_")
        st = make_station(scenario, meshcat, illustrate_frames=(k == 0), prefix=prefix)
        stations.append(st)
        arm = scenario.arm
        times, bases, arms = tr.keyframes(arm.velocity_limits(), arm.acceleration_limits())
        rec.add(tr.method, st, times, bases, arms, tr.object_pose)
        if k > 0:  # the scene (table, object) is drawn once
            for model in ("table", "object"):
                meshcat.SetProperty(f"/drake/{prefix}/{model}", "visible", False)
        for path in geometry_paths(st, "mobile_base", "base_link"):
            meshcat.SetProperty(path, "color", list(rgba(colour)))
        P = np.asarray(tr.base_poses)
        line = np.column_stack([P[:, 0], P[:, 1], np.full(len(P), 0.02 + 0.005 * k)]).T
        meshcat.SetLine(f"/drake_mm/{prefix}/path", line, 4.0, Rgba(*rgba(colour)))
        for i, p in enumerate(P):  # a dot per control step: the path reads at any line width
            meshcat.SetObject(f"/drake_mm/{prefix}/steps/{i}", Sphere(0.03), Rgba(*rgba(colour)))
            meshcat.SetTransform(
                f"/drake_mm/{prefix}/steps/{i}", RigidTransform([p[0], p[1], 0.03])
            )
        a, b, _ = st.footprint
        for i, g in enumerate(tr.plans):
            path = f"/drake_mm/{prefix}/plan_{i + 1}"
            pc = plan_colour(i, colour, single=len(traces) == 1)
            h = 0.02 * (i + 1)  # later plans stand taller
            meshcat.SetObject(path, Box(a, b, h), Rgba(*rgba(pc, 0.45)))
            meshcat.SetTransform(
                path, RigidTransform(RotationMatrix.MakeZRotation(g[2]), [g[0], g[1], h / 2])
            )
        if tr.predicted_pose is not None:
            g = tr.predicted_pose
            path = f"/drake_mm/{prefix}/bpnet_ghost"
            meshcat.SetObject(path, Box(a, b, 0.35), Rgba(*rgba("green", 0.25)))
            meshcat.SetTransform(
                path, RigidTransform(RotationMatrix.MakeZRotation(g[2]), [g[0], g[1], 0.175])
            )
        lines.append(tr.summary() + ".")
        entries.append(
            LegendEntry(colour, f"{tr.method}: base colour, executed path (a dot per step)")
        )
        for i, g in enumerate(tr.plans):
            kind = "first plan" if i == 0 else f"re-plan {i}"
            entries.append(
                LegendEntry(
                    plan_colour(i, colour, single=len(traces) == 1),
                    f"{tr.method}: plan {i + 1} ({kind}), flat box {2 * (i + 1)} cm high: "
                    f"base goal ({g[0]:.2f}, {g[1]:.2f}, {g[2]:.2f})",
                )
            )
        if tr.predicted_pose is not None:
            entries.append(
                LegendEntry(
                    "green", f"{tr.method}: tall ghost box = BP-Net's predicted grasp base pose"
                )
            )
    if extras.irm is not None and len(extras.irm[0]):
        pts, counts = extras.irm
        meshcat.SetObject("/drake_mm/irm", _irm_cloud(pts, counts), point_size=0.012)
        entries.append(
            LegendEntry(
                "",
                f"IRM cells for {extras.irm_label}: |IK| from 0 to {int(counts.max())} "
                "(best base yaw per cell)",
                gradient=cividis_gradient(),
            )
        )
    lines += list(extras.lines)
    entries += list(extras.entries)
    lines.append(playback_line(speed, traces[0].dt))
    rec.publish()
    seen: list[np.ndarray] = [np.zeros((1, 2))]
    seen += [np.asarray(t.base_poses)[:, :2] for t in traces]
    seen += [np.asarray(g)[None, :2] for t in traces for g in t.plans]
    start = np.asarray(traces[0].base_poses[0])
    look = start[:2] - np.asarray(traces[0].object_pose[:2])
    eye, target = framing_camera(np.vstack(seen), look)
    events = []
    for tr in traces:
        n = len(tr.base_poses) - 1
        tag = f"{tr.method}: " if len(traces) > 1 else ""
        events.append((0.0, f"{tag}driving"))
        to = f" to {tr.grasp_name}" if tr.grasp_name else ""
        stopped = f"grasp motion{to}" if tr.success else tr.outcome()
        events.append((n * tr.dt, f"{tag}base stopped, {stopped}"))
        if tr.success:
            events.append((tr.nav_time + tr.manip_time, f"{tag}grasp reached"))
    events.sort(key=lambda e: e[0])
    if len(traces) > 1:  # keep the latest line per method only
        events = _merge_events(events, [t.method for t in traces])
    page = {
        "events": events,
        "title": title,
        "legend": legend_html(title, lines, entries),
        "eye": eye,
        "target": target,
        "duration": rec.duration,
        "speed": speed,
    }
    return rec, page
