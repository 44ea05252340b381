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
import itertools
import json
import math
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatAnimation, Role
from pydrake.math import RigidTransform
from pydrake.multibody.tree import BodyIndex, JointIndex

from drake_mm.station import Station
from drake_mm.timing import joint_motion_time, motion_progress
from drake_mm.viz import palette
from drake_mm.viz.static_meshcat import StaticMeshcat, material_hex

SEPARATION_TOL = 0.004  # m; the limit is 5 mm
FPS = 64  # Meshcat animation frames per second (Drake's default)
CAMERA_FOV_DEG = 75.0  # Meshcat's default perspective camera (vertical field of view)
HOLD_S = 2.0  # s every robot holds its final pose at the end of a recording, before the loop
VIEW = (1280, 720)  # px: the page size the camera is framed for (16:9)
#: Fraction of the page's width the legend may cover (left); the close view frames the robot
#: in the rest.
LEGEND_FRACTION = 0.33
ROBOT_MODELS = ("mobile_base", "ur5e", "gripper")  # the model instances of one robot
ARM_MODELS = ("ur5e",)  # what a method's arm tint colours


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
        plan_times: Episode time (s) at which each plan of ``plans`` was made.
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
    plan_times: list = dc.field(default_factory=list)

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
    def episode_end(self) -> float:
        """When the last robot's episode ends (s)."""
        return max((float(t.times[-1]) for t in self.tracks), default=0.0)

    @property
    def duration(self) -> float:
        """Length of the one timeline every robot's animation runs to (s): the longest
        episode, then :data:`HOLD_S` on every robot's final pose."""
        return self.episode_end + HOLD_S if self.tracks else 0.0

    def keyframe_poses(self, track: Track) -> dict[str, list[tuple[float, RigidTransform]]]:
        """{path: [(time as Meshcat plays it, pose)]}: what the animation holds, the final
        pose repeated at the end of the common timeline."""
        kin = _Kinematics(track.station)
        out: dict[str, list] = {p: [] for p in track.paths}
        for tk, qk in zip(track.times, track.q):
            poses = kin.poses(qk)
            for path, b in track.paths.items():
                out[path].append((round(tk * FPS) / FPS, poses[b]))
        end = round(self.duration * FPS) / FPS
        for seq in out.values():
            if seq and seq[-1][0] < end:
                seq.append((end, seq[-1][1]))
        return out

    def publish(self) -> None:
        """Sends the animation to the Meshcat: every track's keyframes, each path held on
        its final pose to the common end, so that all robots loop together."""
        frames: dict[str, list] = {}
        for tr in self.tracks:
            for path, seq in self.keyframe_poses(tr).items():
                frames.setdefault(path, []).extend((round(t * FPS), X) for t, X in seq)
        if isinstance(self.meshcat, StaticMeshcat):
            self.meshcat.SetTransformAnimation(frames, FPS)
            return
        anim = MeshcatAnimation(FPS)
        anim.set_autoplay(True)
        anim.set_loop_mode(MeshcatAnimation.LoopMode.kLoopRepeat)
        anim.set_repetitions(1_000_000)
        for path, seq in frames.items():
            for frame, X in seq:
                anim.SetTransform(frame, path, X)
        self.meshcat.SetAnimation(anim)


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


def close_camera(
    points: np.ndarray,
    look_from: np.ndarray,
    size: tuple[int, int] = VIEW,
    elevation_deg: float = 40.0,
    room: float = 1.4,
) -> tuple[np.ndarray, np.ndarray]:
    """(eye, target) in W of a camera looking from the planar direction ``look_from`` at
    ``elevation_deg``, ``room`` times as far as the closest one in which every point (N, 3)
    of W projects into the part of a ``size`` page right of the legend: the final approach
    seen large, with room around it."""
    P = np.atleast_2d(np.asarray(points, float))
    W, H = size
    x_lo, x_hi, y_lo, y_hi = LEGEND_FRACTION * W + 10, W - 10.0, 0.04 * H, 0.96 * H
    u = np.asarray(look_from, float)[:2]
    u = u / (np.linalg.norm(u) or 1.0)
    e = math.radians(elevation_deg)
    back = np.r_[u * math.cos(e), math.sin(e)]  # from the target towards the eye
    centre = 0.5 * (P.min(axis=0) + P.max(axis=0))

    def view(d: float):
        eye, target = centre + d * back, centre.copy()
        # Translate eye and target together so the points' box is centred in the region.
        for _ in range(20):
            px = project(eye, target, P, W, H)
            du = (x_lo + x_hi) / 2 - (px[:, 0].min() + px[:, 0].max()) / 2
            dv = (y_lo + y_hi) / 2 - (px[:, 1].min() + px[:, 1].max()) / 2
            if abs(du) < 0.5 and abs(dv) < 0.5:
                break
            f = (target - eye) / d
            r = np.cross(f, [0.0, 0.0, 1.0])
            r /= np.linalg.norm(r)
            up = np.cross(r, f)
            scale = 2 * d * math.tan(math.radians(CAMERA_FOV_DEG) / 2) / H  # m per pixel
            delta = -du * scale * r + dv * scale * up
            eye, target = eye + delta, target + delta
        return eye, target

    def fits(d: float) -> bool:
        eye, target = view(d)
        f = target - eye
        if np.min((P - eye) @ f) <= 0.3 * np.linalg.norm(f):  # everything well in front
            return False
        px = project(eye, target, P, W, H)
        return bool(
            px[:, 0].min() >= x_lo
            and px[:, 0].max() <= x_hi
            and px[:, 1].min() >= y_lo
            and px[:, 1].max() <= y_hi
        )

    lo, hi = 0.5, 40.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    return view(room * hi)


def camera_at(keys: Sequence[tuple[float, np.ndarray, np.ndarray]], t: float):
    """(eye, target) of a keyframed camera at time ``t`` (s), as the page moves it: smooth
    steps between consecutive keys, held outside them."""
    if t <= keys[0][0]:
        return np.asarray(keys[0][1], float), np.asarray(keys[0][2], float)
    for (t0, e0, g0), (t1, e1, g1) in itertools.pairwise(keys):
        if t <= t1:
            u = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
            u = u * u * (3 - 2 * u)
            e0, e1, g0, g1 = (np.asarray(v, float) for v in (e0, e1, g0, g1))
            return e0 + u * (e1 - e0), g0 + u * (g1 - g0)
    return np.asarray(keys[-1][1], float), np.asarray(keys[-1][2], float)


def robot_points(track: Track, t0: float = 0.0) -> np.ndarray:
    """Points (N, 3) in W that bound the robot of ``track`` from time ``t0`` on: every body
    origin and the corners of the base's box at every keyframe from ``t0``."""
    kin = _Kinematics(track.station)
    st = track.station
    a, b, h = st.footprint
    corners = np.array(
        [[x, y, z] for x in (-a / 2, a / 2) for y in (-b / 2, b / 2) for z in (0, h)]
    )
    base = st.plant.GetBodyByName("base_link", st.plant.GetModelInstanceByName("mobile_base"))
    robot = [
        b
        for b, body in enumerate(kin.bodies)
        if st.plant.GetModelInstanceName(body.model_instance()) in ROBOT_MODELS
    ]
    keep = [k for k, tk in enumerate(track.times) if tk >= t0 - 1e-9] or [len(track.times) - 1]
    out: list[np.ndarray] = []
    for k in [*keep[:: max(1, len(keep) // 40)], keep[-1]]:
        poses = kin.poses(track.q[k])
        out.extend(poses[b].translation() for b in robot)
        out.extend(poses[int(base.index())].multiply(c) for c in corners)
    return np.array(out)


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
  var THREE = MeshCat.THREE;
  function toViewer(p) { return [p[0], p[2], -p[1]]; }  // W (z up) to the viewer's y up
  function cameraAt(t) {  // as drake_mm.viz.recording.camera_at
    var keys = cfg.camera;
    if (t <= keys[0][0]) { return [keys[0][1], keys[0][2]]; }
    for (var i = 1; i < keys.length; i++) {
      if (t <= keys[i][0]) {
        var a = keys[i - 1], b = keys[i];
        var u = b[0] <= a[0] ? 0 : (t - a[0]) / (b[0] - a[0]);
        u = u * u * (3 - 2 * u);
        var mix = function (p, q) {
          return [0, 1, 2].map(function (k) { return p[k] + u * (q[k] - p[k]); });
        };
        return [mix(a[1], b[1]), mix(a[2], b[2])];
      }
    }
    var last = keys[keys.length - 1];
    return [last[1], last[2]];
  }
  var follow = true;  // the camera follows the story until the viewer moves it
  ['pointerdown', 'wheel', 'touchstart'].forEach(function (name) {
    viewer.renderer.domElement.addEventListener(name, function () {
      follow = false;
      document.getElementById('drake-mm-camera').textContent =
        'camera: yours (reload to follow the story again)';
    }, {passive: true});
  });
  function setCamera(t) {
    var view = cameraAt(t);
    viewer.set_property(['Cameras', 'default', 'rotated', '<object>'], 'position',
                        toViewer(view[0]));
    viewer.set_camera_target(toViewer(view[1]));
    window.__drake_mm_camera = {t: t, eye: view[0], target: view[1]};
    viewer.set_dirty();
  }
  setCamera(0);
  var layer = document.getElementById('drake-mm-markers');
  var markers = cfg.markers.map(function (m) {
    var el = document.createElement('div');
    el.className = 'drake-mm-marker';
    el.textContent = m[1];
    el.style.background = m[2];
    layer.appendChild(el);
    return {node: viewer.scene_tree.find(m[0]), from: m[3], el: el};
  });
  var v = new THREE.Vector3();
  function placeMarkers(t) {
    var w = viewer.renderer.domElement.clientWidth, h = viewer.renderer.domElement.clientHeight;
    viewer.camera.updateMatrixWorld();
    markers.forEach(function (m) {
      if (!m.node.object) { return; }
      m.node.object.getWorldPosition(v);
      v.project(viewer.camera);
      var on = v.z < 1 && Math.abs(v.x) <= 1 && Math.abs(v.y) <= 1;
      m.el.style.display = on ? 'block' : 'none';
      m.el.style.left = ((v.x + 1) / 2 * w) + 'px';
      m.el.style.top = ((1 - v.y) / 2 * h) + 'px';
      m.el.style.opacity = t + 1e-6 >= m.from ? '1' : '0.35';
    });
  }
  var seek = location.hash.match(/t=([0-9.]+)/);
  var clock = document.getElementById('drake-mm-clock');
  function now() {
    var an = viewer.animator;
    if (!an || an.actions.length === 0) { return null; }
    an.mixer.timeScale = cfg.speed;
    if (seek) { an.pause(); an.seek(parseFloat(seek[1])); seek = null; }
    return an.actions[0].time;
  }
  function frame() {
    var t = now();
    if (t !== null) {
      if (follow) { setCamera(t); }
      placeMarkers(t);
    }
    requestAnimationFrame(frame);
  }
  requestAnimationFrame(frame);
  var timer = setInterval(function () {
    var t = now();
    if (t === null) { return; }
    var state = '';
    for (var i = 0; i < cfg.events.length; i++) {
      if (cfg.events[i][0] <= t + 1e-6) { state = cfg.events[i][1]; }
    }
    clock.textContent = 't = ' + t.toFixed(1) + ' s of ' + cfg.duration.toFixed(1) + ' s' +
      (state ? ': ' + state : '');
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
#drake-mm-legend { position: fixed; left: 12px; top: 12px; max-width: 380px; z-index: 10;
  max-height: calc(100vh - 24px); overflow-y: auto;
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
#drake-mm-markers { position: fixed; left: 0; top: 0; width: 0; height: 0; z-index: 5; }
.drake-mm-marker { position: absolute; transform: translate(-50%, -50%); min-width: 18px;
  height: 18px; border-radius: 9px; border: 2px solid #fff; color: #fff; text-align: center;
  font: bold 12px/18px system-ui, sans-serif; box-shadow: 0 0 3px rgba(0, 0, 0, 0.6);
  pointer-events: none; }
#drake-mm-status, #drake-mm-errors { display: none; }
</style>"""


@dc.dataclass
class LegendEntry:
    """One colour key: a swatch (an sRGB "#RRGGBB" colour) and what it means."""

    colour: str
    text: str
    gradient: str | None = None  # a CSS linear-gradient for a colour scale instead of a swatch


PROJECT_ROOT = Path(__file__).resolve().parents[1]
_ABSOLUTE_PATH = re.compile(r"(?<![\w.:/~-])/(?:[\w.@+-]+/)*[\w.@+-]+/?")


def display_path(path: str | Path) -> str:
    """How a page names a file or folder: relative to the project (or to the working
    folder), otherwise by its name alone, never by an absolute path of this machine."""
    p = Path(path)
    if not p.is_absolute():
        return str(p)
    for root in (PROJECT_ROOT, Path.cwd().resolve()):
        try:
            return str(p.resolve().relative_to(root)) or "."
        except ValueError:
            continue
    return p.name or str(p)


def no_absolute_paths(text: str) -> str:
    """``text`` with every absolute path in it replaced by :func:`display_path`'s name."""
    return _ABSOLUTE_PATH.sub(lambda m: display_path(m.group(0)), text)


def legend_html(title: str, lines: Sequence[str], entries: Sequence[LegendEntry]) -> str:
    """The legend box: a heading, caption lines (outcome, times, playback) and colour keys
    (each swatch shows the colour the viewer renders for what it keys)."""
    rows, scales = [], []
    for e in entries:
        text = html.escape(no_absolute_paths(e.text))
        if e.gradient:
            scales.append(
                f'<p class="caption"><span class="bar" style="background: {e.gradient}"></span>'
                f" {text}</p>"
            )
            continue
        key = ""
        if e.colour:
            key = (
                f'<span class="sw" style="background: {e.colour}" data-colour="{e.colour}"></span>'
            )
        rows.append(f"<tr><td>{key}</td><td>{text}</td></tr>")
    caption = "".join(f'<p class="caption">{html.escape(no_absolute_paths(s))}</p>' for s in lines)
    return (
        f'<div id="drake-mm-legend"><h1>{html.escape(no_absolute_paths(title))}</h1>{caption}'
        f"<table>{''.join(rows)}</table>{''.join(scales)}"
        '<p class="caption"><span id="drake-mm-clock"></span></p>'
        '<p class="caption">Open Controls &rarr; Animations to pause, scrub or change the speed. '
        '<span id="drake-mm-camera">The camera follows the story; drag or scroll to take it '
        "over.</span></p></div>"
        '<div id="drake-mm-markers"></div>'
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
    camera: Sequence[tuple[float, np.ndarray, np.ndarray]] = (),
    markers: Sequence[tuple[str, str, str, float]] = (),
) -> Path:
    """Writes the self-contained page of the Meshcat scene with its title, legend, camera and
    playback speed; ``page.html#t=3.5`` opens paused at 3.5 s (used by the browser test).

    Args:
        camera: (time (s), eye (3,), target (3,)) keys in W of the camera the page moves
            along the animation (see :func:`camera_at`); empty: ``eye`` and ``target`` always.
        markers: (Meshcat path, label, CSS colour, time (s) from which it is current) of the
            numbered labels drawn over the scene at each path's origin (the plans).
    """
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"--speed must be a positive number, got {speed}")
    page = meshcat.StaticHtml()
    page = page.replace(
        "<title>Drake MeshCat</title>", f"<title>{html.escape(no_absolute_paths(title))}</title>", 1
    )
    page = page.replace("<head>", "<head>\n" + _HEAD_SCRIPT, 1)
    keys = list(camera) or [(0.0, eye, target)]
    cfg = json.dumps(
        {
            "speed": float(speed),
            "duration": float(duration),
            "events": [[float(t), no_absolute_paths(str(label))] for t, label in events],
            "camera": [
                [float(t), [float(x) for x in e], [float(x) for x in g]] for t, e, g in keys
            ],
            "markers": [
                [[p for p in path.split("/") if p], str(label), str(colour), float(t)]
                for path, label, colour, t in markers
            ],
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


def playback_line(speed: float, dt: float | None = None) -> str:
    """The playback caption: the rate, the control step (``dt``, s; None where the page has
    no control steps), the hold at the end and the loop."""
    if speed == 1.0:
        rate = "real episode time"
    else:
        rate = f"{speed:g}x real episode time"
    step = f"; one control step = {dt:g} s" if dt is not None else ""
    return (
        f"Plays in {rate}{step}; every robot holds its final pose {HOLD_S:g} s at the end, "
        "then all loop together."
    )


# -- colours ---------------------------------------------------------------------------------
def model_colour(station: Station, model: str, body: str) -> str:
    """ "#RRGGBB" the viewer renders for the first illustration geometry of a body (its
    model's diffuse colour, as Meshcat sends it)."""
    plant, inspector = station.plant, station.scene_graph.model_inspector()
    b = plant.GetBodyByName(body, plant.GetModelInstanceByName(model))
    for g in inspector.GetGeometries(plant.GetBodyFrameIdOrThrow(b.index()), Role.kIllustration):
        props = inspector.GetIllustrationProperties(g)
        if props is not None and props.HasProperty("phong", "diffuse"):
            d = props.GetProperty("phong", "diffuse")
            return material_hex((d.r(), d.g(), d.b()))
    return material_hex((0.9, 0.9, 0.9))  # Meshcat's default


def paint(meshcat: Meshcat, paths: Sequence[str], colour: str) -> None:
    """Recolours the objects at ``paths`` so that they render as the sRGB ``colour``: the one
    place a recording sets a ``color`` property (the viewer reads it as linear)."""
    value = palette.viewer_rgba(colour)
    for path in paths:
        meshcat.SetProperty(path, "color", value)


def arm_paths(station: Station) -> list[str]:
    """Meshcat paths of the arm's illustration geometries (what the arm tint colours; not
    the frame triads drawn on its bodies)."""
    plant = station.plant
    out = []
    for b in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(b))
        model = plant.GetModelInstanceName(body.model_instance())
        if model in ARM_MODELS:
            out += [p for p in geometry_paths(station, model, body.name()) if "/_frames/" not in p]
    return out


def paint_robot(meshcat: Meshcat, station: Station, style: palette.Style) -> tuple[str, str]:
    """Base in the method's colour, arm in its tint; returns (base, arm) colours."""
    base, arm = style.colour, palette.tint(style.colour)
    paint(meshcat, geometry_paths(station, "mobile_base", "base_link"), base)
    paint(meshcat, arm_paths(station), arm)
    return base, arm


def scene_entries(station: Station) -> list["LegendEntry"]:
    """Legend keys of the table and the object, in the colours they render in."""
    return [
        LegendEntry(model_colour(station, "table", "table"), "table"),
        LegendEntry(model_colour(station, "object", "object"), "object (true pose)"),
    ]


# -- the top-view still ------------------------------------------------------------------------
def footprint_corners(pose, size) -> np.ndarray:
    """Corners (5, 2) of the base's footprint rectangle (closed) at a planar pose."""
    a, b = size[0] / 2, size[1] / 2
    c, s = math.cos(pose[2]), math.sin(pose[2])
    local = np.array([[a, b], [-a, b], [-a, -b], [a, -b], [a, b]])
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(pose[:2])


def irm_range(counts: np.ndarray) -> tuple[int, int]:
    """(lowest, highest) |IK| of an IRM slice: the ends of its colour scale everywhere."""
    counts = np.asarray(counts)
    return int(counts.min()), max(int(counts.max()), int(counts.min()) + 1)


def plot_top_view(
    path: str | Path,
    traces: Sequence[EpisodeTrace],
    station: Station,
    title: str,
    irm: tuple[np.ndarray, np.ndarray] | None = None,
    irm_label: str = "the first object estimate",
) -> Path:
    """Top view PNG: table, object, IRM slice (points (M, 2) and |IK| (M,)), numbered plans,
    executed paths, start and final footprints, a legend; each method in its palette style."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 6.5), dpi=110)
    table_r = station.table_radius
    ax.add_patch(
        plt.Circle(
            (0, 0),
            table_r,
            fc=model_colour(station, "table", "table"),
            ec="#5C4632",
            lw=1.2,
            alpha=0.6,
            label="table",
            zorder=1,
        )
    )
    if irm is not None and len(irm[0]):
        pts, counts = irm
        lo, hi = irm_range(counts)
        sc = ax.scatter(
            pts[:, 0],
            pts[:, 1],
            c=counts,
            cmap="cividis",
            vmin=lo,
            vmax=hi,
            s=3,
            alpha=0.5,
            lw=0,
            zorder=2,
            label="IRM cells",
        )
        cb = fig.colorbar(sc, ax=ax, fraction=0.04, pad=0.02)
        cb.set_label(f"|IK| at the cell (best yaw), {irm_label}: {lo} to {hi}")
    size = station.footprint[:2]
    everything = [np.zeros((1, 2))]
    if irm is not None and len(irm[0]):
        everything.append(np.asarray(irm[0]))
    styles = palette.figure_styles(tr.method for tr in traces)
    for tr in traces:
        style = styles[tr.method]
        col, name = style.colour, tr.method
        P = np.asarray(tr.base_poses)
        everything.append(P[:, :2])
        ax.plot(P[:, 0], P[:, 1], style.linestyle, color=col, lw=2, zorder=4, label=f"{name}: path")
        ax.plot(P[:, 0], P[:, 1], ".", color=col, ms=5, zorder=4)
        ax.plot([P[0, 0]], [P[0, 1]], style.marker, color=col, ms=8, mfc="white", zorder=5)
        s = footprint_corners(P[0], size)
        ax.plot(s[:, 0], s[:, 1], ":", color=col, lw=1.5, zorder=4)
        f = footprint_corners(P[-1], size)
        ax.fill(f[:, 0], f[:, 1], color=col, alpha=0.35, zorder=3)
        ax.plot(f[:, 0], f[:, 1], "-", color=col, lw=1.5, zorder=4, label=f"{name}: final base")
        for i, g in enumerate(tr.plans):
            c = footprint_corners(g, size)
            label = f"{name}: plans (numbered)" if i == 0 else None
            ax.plot(c[:, 0], c[:, 1], "--", color=col, lw=1.5, zorder=4, label=label)
            ax.annotate(
                str(i + 1),
                (g[0], g[1]),
                color="white",
                fontsize=8,
                fontweight="bold",
                ha="center",
                va="center",
                zorder=6,
                bbox={"boxstyle": "circle,pad=0.25", "fc": col, "ec": "white"},
            )
            everything.append(np.asarray(g[:2])[None])
        if tr.predicted_pose is not None:
            c = footprint_corners(tr.predicted_pose, size)
            ax.plot(
                c[:, 0],
                c[:, 1],
                "-.",
                color=palette.SCENE["ghost"],
                lw=1.2,
                zorder=4,
                label=f"{name}: BP-Net's predicted grasp base pose",
            )
        ax.annotate(
            "start", (P[0, 0], P[0, 1]), textcoords="offset points", xytext=(0, 8), fontsize=8
        )
    obj = traces[0].object_pose
    ax.annotate(
        "",
        xy=(obj[0] + 0.2 * math.cos(obj[2]), obj[1] + 0.2 * math.sin(obj[2])),
        xytext=(obj[0], obj[1]),
        arrowprops={"arrowstyle": "->", "color": palette.SCENE["object"], "lw": 2},
        zorder=6,
    )
    ax.plot([obj[0]], [obj[1]], "s", color=palette.SCENE["object"], ms=6, zorder=6, label="object")
    allp = np.vstack(everything)
    lo_xy, hi_xy = allp.min(axis=0) - 0.8, allp.max(axis=0) + 0.8
    ax.set_xlim(lo_xy[0], hi_xy[0])
    ax.set_ylim(lo_xy[1], hi_xy[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(no_absolute_paths(title), fontsize=10)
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


def irm_colours(counts: np.ndarray) -> np.ndarray:
    """sRGB colours (M, 3) in [0, 1] of IRM cells on the cividis scale of :func:`irm_range`."""
    import matplotlib

    lo, hi = irm_range(counts)
    cmap = matplotlib.colormaps["cividis"]
    return np.asarray(cmap((np.asarray(counts, float) - lo) / (hi - lo)))[:, :3]


def _irm_cloud(points: np.ndarray, counts: np.ndarray):
    from pydrake.perception import BaseField, Fields, PointCloud

    rgb = palette.viewer_rgb255(irm_colours(counts))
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


def _merge_events(events, methods):
    """Events of several tracks as one line per instant: every method's latest state."""
    state = dict.fromkeys(methods, "")
    out = []
    for t, label in events:
        m, _, what = label.partition(": ")
        state[m] = what
        out.append((t, "; ".join(f"{k}: {v}" for k, v in state.items() if v)))
    return out


def trace_events(tr: EpisodeTrace, tag: str = "") -> list[tuple[float, str]]:
    """(time (s), what the robot is doing from then on) of one episode, the re-plans
    included; ``tag`` prefixes every label (the method's name on a comparison page)."""
    n = len(tr.base_poses) - 1
    first = " to plan 1" if tr.plans else ""
    events = [(0.0, f"{tag}driving{first}")]
    for i, t in enumerate(tr.plan_times[1 : len(tr.plans)], start=1):
        events.append((float(t), f"{tag}re-plan {i} at {t:.1f} s: driving to plan {i + 1}"))
    to = f" to {tr.grasp_name}" if tr.grasp_name else ""
    stopped = f"grasp motion{to}" if tr.success else tr.outcome()
    events.append((n * tr.dt, f"{tag}base stopped at {n * tr.dt:.1f} s, {stopped}"))
    if tr.success:
        end = tr.nav_time + tr.manip_time
        events.append((end, f"{tag}grasp reached at {end:.1f} s, held"))
    return events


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
    its method's palette colours), with paths, numbered plans, ghosts and the IRM slice, on one
    timeline; returns the recording and the page parameters for :func:`write_recording_html`
    (title, legend, camera keys, markers, duration, events)."""
    from pydrake.geometry import Box, Rgba, Sphere
    from pydrake.math import RotationMatrix

    from drake_mm.station import make_station

    if not traces:
        raise ValueError("no episode to record")
    extras = extras or Extras()
    meshcat.Delete("/drake_mm")
    rec = Recording(meshcat)
    styles = palette.figure_styles(tr.method for tr in traces)
    entries: list[LegendEntry] = []
    lines = [
        f"Scene {traces[0].scene}"
        + (f" of seed {traces[0].seed}" if traces[0].seed is not None else "")
        + f", observation noise: {traces[0].noise}.",
    ]
    markers: list[tuple[str, str, str, float]] = []
    stations = []
    for k, tr in enumerate(traces):
        style = styles[tr.method]
        colour = style.colour
        prefix = f"robot{k}_{tr.method}".replace("-", "_")
        st = make_station(scenario, meshcat, illustrate_frames=(k == 0), prefix=prefix)
        stations.append(st)
        arm = scenario.arm
        times, bases, arms = tr.keyframes(arm.velocity_limits(), arm.acceleration_limits())
        rec.add(tr.method, st, times, bases, arms, tr.object_pose)
        if k > 0:  # the scene (table, object) is drawn once
            for model in ("table", "object"):
                meshcat.SetProperty(f"/drake/{prefix}/{model}", "visible", False)
        base_colour, arm_colour = paint_robot(meshcat, st, style)
        P = np.asarray(tr.base_poses)
        line = np.column_stack([P[:, 0], P[:, 1], np.full(len(P), 0.02 + 0.005 * k)]).T
        meshcat.SetLine(f"/drake_mm/{prefix}/path", line, 4.0, Rgba(*palette.rgba(colour)))
        for i, p in enumerate(P):  # a dot per control step: the path reads at any line width
            meshcat.SetObject(
                f"/drake_mm/{prefix}/steps/{i}", Sphere(0.03), Rgba(*palette.rgba(colour))
            )
            meshcat.SetTransform(
                f"/drake_mm/{prefix}/steps/{i}", RigidTransform([p[0], p[1], 0.03])
            )
        a, b, _ = st.footprint
        for i, g in enumerate(tr.plans):
            path = f"/drake_mm/{prefix}/plan_{i + 1}"
            h = 0.02
            meshcat.SetObject(path, Box(a, b, h), Rgba(*palette.rgba(colour, 0.45)))
            meshcat.SetTransform(
                path, RigidTransform(RotationMatrix.MakeZRotation(g[2]), [g[0], g[1], h / 2])
            )
            t_plan = float(tr.plan_times[i]) if i < len(tr.plan_times) else 0.0
            markers.append((path, str(i + 1), colour, t_plan))
        if tr.predicted_pose is not None:
            g = tr.predicted_pose
            path = f"/drake_mm/{prefix}/bpnet_ghost"
            ghost = palette.SCENE["ghost"]
            meshcat.SetObject(path, Box(a, b, 0.35), Rgba(*palette.rgba(ghost, 0.25)))
            meshcat.SetTransform(
                path, RigidTransform(RotationMatrix.MakeZRotation(g[2]), [g[0], g[1], 0.175])
            )
        lines.append(tr.summary() + ".")
        entries.append(
            LegendEntry(base_colour, f"{tr.method}: robot base, executed path (a dot per step)")
        )
        entries.append(LegendEntry(arm_colour, f"{tr.method}: arm"))
        for i, g in enumerate(tr.plans):
            t_plan = float(tr.plan_times[i]) if i < len(tr.plan_times) else 0.0
            kind = "first plan" if i == 0 else f"re-plan {i}"
            entries.append(
                LegendEntry(
                    colour,
                    f"{tr.method}: flat box with disc {i + 1} = plan {i + 1} ({kind}, made at "
                    f"{t_plan:.1f} s): base goal ({g[0]:.2f}, {g[1]:.2f}, {g[2]:.2f})",
                )
            )
        if tr.predicted_pose is not None:
            entries.append(
                LegendEntry(
                    palette.SCENE["ghost"],
                    f"{tr.method}: tall ghost box = BP-Net's predicted grasp base pose",
                )
            )
    entries += scene_entries(stations[0])
    if extras.irm is not None and len(extras.irm[0]):
        pts, counts = extras.irm
        lo, hi = irm_range(counts)
        meshcat.SetObject("/drake_mm/irm", _irm_cloud(pts, counts), point_size=0.012)
        entries.append(
            LegendEntry(
                "",
                f"IRM cells for {extras.irm_label}: |IK| from {lo} to {hi} "
                "(best base yaw per cell)",
                gradient=cividis_gradient(),
            )
        )
    lines += list(extras.lines)
    entries += list(extras.entries)
    if len(traces) > 1:
        lines.append(
            "Each robot ran its own episode alone in this scene; drawn together, they may "
            "pass through each other."
        )
    lines.append(playback_line(speed, traces[0].dt))
    rec.publish()
    camera = story_camera(rec, traces)
    events: list[tuple[float, str]] = []
    for tr in traces:
        events += trace_events(tr, f"{tr.method}: " if len(traces) > 1 else "")
    events.sort(key=lambda e: e[0])
    if len(traces) > 1:  # keep the latest line per method only
        events = _merge_events(events, [t.method for t in traces])
    page = {
        "events": events,
        "title": title,
        "legend": legend_html(title, lines, entries),
        "eye": camera[0][1],
        "target": camera[0][2],
        "camera": camera,
        "markers": markers,
        "duration": rec.duration,
        "speed": speed,
    }
    return rec, page


def story_camera(
    rec: Recording, traces: Sequence[EpisodeTrace], approach_s: float = 3.0
) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Camera keys (time (s), eye (3,), target (3,)) in W: a wide view of the whole scene
    (every start, path and plan) at t = 0, held until ``approach_s`` before the first robot
    stops, then a close view of every robot from then on and of the object, held to the end."""
    obj = np.asarray(traces[0].object_pose, float)
    seen: list[np.ndarray] = [np.zeros((1, 2))]
    seen += [np.asarray(t.base_poses)[:, :2] for t in traces]
    seen += [np.asarray(g)[None, :2] for t in traces for g in t.plans]
    start = np.asarray(traces[0].base_poses[0])
    wide = framing_camera(np.vstack(seen), start[:2] - obj[:2])
    t_stop = min((len(t.base_poses) - 1) * t.dt for t in traces)
    t_from = max(0.0, t_stop - approach_s)
    top = 0.72 + 0.15  # the table's top and the object on it (m)
    points = [np.array([[obj[0], obj[1], 0.0], [obj[0], obj[1], top]])]
    points += [robot_points(tr, t_from) for tr in rec.tracks]
    final = np.asarray(traces[0].base_poses[-1])
    look = final[:2] - obj[:2]
    c, s = math.cos(1.1), math.sin(1.1)  # beside the robot, a little behind it
    look = np.array([c * look[0] - s * look[1], s * look[0] + c * look[1]])
    close = close_camera(np.vstack(points), look)
    if t_stop <= 0:
        return [(0.0, close[0], close[1])]
    return [(0.0, wide[0], wide[1]), (t_from, wide[0], wide[1]), (t_stop, close[0], close[1])]
