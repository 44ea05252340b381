"""Navigation of the differential-drive base around the table.

* :func:`plan_path` — the fast closed-form path used as the navigation cost inside the planners
  and executed by the baselines: turn in place, straight lines tangent to a safety circle, arcs
  on it, and a straight final approach along the goal heading. Every piece is collision-free by
  construction, so its time is an upper bound of the true minimum time.
* :func:`solve_min_time_nlp` — the casadi minimum-time NLP (unicycle, velocity limits,
  box-footprint keep-out of the table), the oracle the closed form is validated against.
* :class:`SafetyFilter` — a discrete control-barrier QP solved with osqp every step that keeps
  the footprint off the table whatever command comes in.

Poses are planar (x, y, theta) of the base frame B in W; the table is centred at the origin.
"""

import dataclasses as dc
from collections.abc import Iterator

import numpy as np
import osqp
from scipy import sparse

from drake_mm.se2 import wrap_angle
from drake_mm.station import Station
from drake_mm.stepped import integrate_unicycle


@dc.dataclass(frozen=True)
class Footprint:
    """Box footprint (half length a along x_B, half width b) and the table it must avoid."""

    a: float
    b: float
    table_radius: float
    margin: float

    @classmethod
    def of(cls, station: Station) -> "Footprint":
        return cls(
            station.footprint[0] / 2,
            station.footprint[1] / 2,
            station.table_radius,
            station.scenario.navigation.table_margin,
        )

    @property
    def keep_out(self) -> float:
        """Table radius plus margin (m)."""
        return self.table_radius + self.margin

    @property
    def safe_radius(self) -> float:
        """Base-centre distance beyond which any heading is collision-free (m)."""
        return self.keep_out + float(np.hypot(self.a, self.b))

    def clearance(
        self, pose: np.ndarray, extra_length: float = 0.0, offset: float = 0.0
    ) -> np.ndarray:
        """Signed distance (m) between the footprint and the grown table, batch (..., 3).

        ``extra_length``/``offset`` stretch the box along x_B (for swept straight motions):
        the box spans x_B in [offset - a - extra/2, offset + a + extra/2].
        """
        p = np.asarray(pose, float)
        c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
        u = -(c * p[..., 0] + s * p[..., 1]) - offset
        w = -(-s * p[..., 0] + c * p[..., 1])
        a = self.a + extra_length / 2
        du, dw = np.maximum(np.abs(u) - a, 0.0), np.maximum(np.abs(w) - self.b, 0.0)
        return np.hypot(du, dw) - self.keep_out


@dc.dataclass(frozen=True)
class Segment:
    """One primitive of a path: "turn" (angle, rad), "line" (length, m, signed by direction of
    travel along the heading), "arc" (length along the arc, signed, and turn per metre)."""

    kind: str
    amount: float
    curvature: float = 0.0

    def duration(self, v_max: float, omega_max: float) -> float:
        if self.kind == "turn":
            return abs(self.amount) / omega_max
        speed = v_max if self.kind == "line" else min(v_max, omega_max / abs(self.curvature))
        return abs(self.amount) / speed


@dc.dataclass
class Path:
    """A collision-free path and its time at the velocity limits."""

    segments: list[Segment]
    time: float
    goal: np.ndarray

    def commands(self, v_max: float, omega_max: float, dt: float) -> list[np.ndarray]:
        """(v, omega) per control step that execute the path exactly under exact unicycle
        integration: full-speed steps, then one slower step finishing each segment."""
        out = []
        for seg in self.segments:
            T = seg.duration(v_max, omega_max)
            if T < 1e-12:
                continue
            n = int(np.ceil(T / dt - 1e-9))
            for _ in range(n):
                if seg.kind == "turn":
                    out.append(np.array([0.0, seg.amount / (n * dt)]))
                else:
                    v = seg.amount / (n * dt)
                    out.append(np.array([v, v * seg.curvature]))
        return out


def _approach_options(fp: Footprint, pose: np.ndarray, R: float, min_length: float = 0.0):
    """Points from which the base reaches ``pose`` by driving straight along its heading
    (forward s=+1 or backward s=-1) without touching the table, at least ``min_length`` away
    and outside radius R (so that turning in place there is safe); yields (point, s, length).
    With ``min_length`` 0 and the pose outside R, the pose itself is the only option."""
    d = np.hypot(pose[0], pose[1])
    if d >= R and min_length <= 0.0:
        yield pose[:2].copy(), 0, 0.0
        return
    h = np.array([np.cos(pose[2]), np.sin(pose[2])])
    for s in (1.0, -1.0):
        L = min_length
        if np.hypot(*(pose[:2] - s * L * h)) < R:
            # |pose - s L h| = R  ->  L^2 - 2 s L (p.h) + d^2 - R^2 = 0: the larger root.
            ph = s * float(pose[:2] @ h)
            L = max(L, ph + np.sqrt(max(ph**2 + R**2 - d**2, 0.0)))
        point = pose[:2] - s * L * h
        # The swept box spans from the point to the pose along x_B.
        if fp.clearance(pose, extra_length=L, offset=-s * L / 2) >= 0.0:
            yield point, s, float(L)


def circle_path_options(
    D: np.ndarray, P: np.ndarray, R: float
) -> Iterator[tuple[list, np.ndarray]]:
    """The shortest point paths from one point D (2,) to points P (N, 2) outside the circle of
    radius R about the origin (the table's safety circle): a straight line where it clears the
    circle, else tangent line / arc / tangent line either way round. Yields (pieces, valid
    (N,)), a piece being (kind, heading, length, curvature) with heading and length scalars or
    arrays (N,); the one geometry of :func:`plan_path` and of MNMM's vectorised path times."""
    seg = P - D
    L = np.hypot(seg[:, 0], seg[:, 1])
    empty = L < 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip(-(D[0] * seg[:, 0] + D[1] * seg[:, 1]) / L**2, 0.0, 1.0)
    closest = D + np.where(empty, 0.0, t)[:, None] * seg
    straight = np.hypot(closest[:, 0], closest[:, 1]) >= R - 1e-9
    yield [], empty
    yield [("line", np.arctan2(seg[:, 1], seg[:, 0]), L, 0.0)], ~empty & straight
    around = ~empty & ~straight
    if not around.any():
        return
    dD, dP = np.hypot(*D), np.hypot(P[:, 0], P[:, 1])
    aD, aP = np.arccos(min(1.0, R / dD)), np.arccos(np.minimum(1.0, R / dP))
    phD, phP = np.arctan2(D[1], D[0]), np.arctan2(P[:, 1], P[:, 0])
    lD, lP = np.sqrt(max(dD**2 - R**2, 0.0)), np.sqrt(np.maximum(dP**2 - R**2, 0.0))
    for sense in (1.0, -1.0):  # counter-clockwise, clockwise
        b_in, b_out = phD + sense * aD, phP - sense * aP
        sweep = np.mod(sense * (b_out - b_in), 2 * np.pi)
        # A tangent line runs perpendicular to the radius at its tangent point, in the arc's
        # direction of travel: the headings in closed form. (Taken from the tangent points
        # instead, they are undefined for a point on the circle, where departures and
        # approaches from inside it start and end: the direction of a vector of rounding
        # error, which differs between numpy's vector and scalar maths.)
        h_in, h_out = b_in + sense * np.pi / 2, b_out + sense * np.pi / 2
        arc = ("arc", h_in, R * sweep, sense / R)
        yield [("line", h_in, lD, 0.0), arc, ("line", h_out, lP, 0.0)], around


def _circle_paths(D: np.ndarray, P: np.ndarray, R: float):
    """Shortest point paths D -> P outside the circle of radius R (:func:`circle_path_options`
    for one P): lists of (kind, heading at start, length, curvature)."""
    paths = []
    for pieces, valid in circle_path_options(D, np.asarray(P, float)[None], R):
        if valid[0]:
            paths.append([(k, _first(h), _first(n), c) for k, h, n, c in pieces])
    return paths


def _first(x) -> float:
    """A scalar, or the one entry of an array (1,), as a float."""
    return float(np.asarray(x).reshape(-1)[0])


def plan_path(station: Station, start: np.ndarray, goal: np.ndarray) -> Path:
    """The closed-form collision-free path from ``start`` to ``goal`` (time = +inf if none).

    Pieces: optional straight departure along the start heading (when the start is inside the
    safety circle), turn, tangent line / arc / tangent line around the safety circle (driven
    forward or backward), turn, straight final approach along the goal heading of at least
    ``navigation.final_approach`` metres (no turning in place at the goal, where an arm held
    in its pre-grasp configuration would sweep across the object).
    """
    sc = station.scenario
    v, w = sc.base.v_max, sc.base.omega_max
    fp = Footprint.of(station)
    R = fp.safe_radius
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    if fp.clearance(goal) < 0:
        return Path([], float("inf"), goal)
    best = Path([], float("inf"), goal)
    # Departure: reversing the roles, a straight leg along the start heading out of the circle.
    departures = [(p, s, L) for p, s, L in _approach_options(fp, start, R)]
    approaches = list(_approach_options(fp, goal, R, sc.navigation.final_approach))
    for D, s_d, L_d in departures:
        for P, s_a, L_a in approaches:
            for pieces in _circle_paths(D, P, R):
                for direction in (1.0, -1.0):
                    segs: list[Segment] = []
                    heading = start[2]
                    if L_d > 0:
                        segs.append(Segment("line", -s_d * L_d))  # away from the table
                    for kind, h, length, curv in pieces:
                        travel = h if direction > 0 else h + np.pi
                        if kind == "line" or not segs or segs[-1].kind != "arc":
                            turn = float(wrap_angle(travel - heading))
                            if abs(turn) > 1e-12:
                                segs.append(Segment("turn", turn))
                        segs.append(Segment(kind, direction * length, curv * direction))
                        heading = travel + (curv * length if kind == "arc" else 0.0)
                    if L_a > 0:
                        turn = float(wrap_angle(goal[2] - heading))
                        if abs(turn) > 1e-12:
                            segs.append(Segment("turn", turn))
                        segs.append(Segment("line", s_a * L_a))
                    else:
                        turn = float(wrap_angle(goal[2] - heading))
                        if abs(turn) > 1e-12:
                            segs.append(Segment("turn", turn))
                    segs = [sg for sg in segs if abs(sg.amount) > 1e-12]
                    T = sum(sg.duration(v, w) for sg in segs)
                    if T < best.time:
                        best = Path(segs, T, goal)
    return best


def execute_path(pose: np.ndarray, commands: list[np.ndarray], dt: float) -> np.ndarray:
    """Pose after applying step commands with exact unicycle integration (no collisions)."""
    p = np.asarray(pose, float)
    for c in commands:
        p = integrate_unicycle(p, c[0], c[1], dt)
    return p


# -- the casadi minimum-time NLP ------------------------------------------------------------
@dc.dataclass
class NlpResult:
    """Solution of the minimum-time NLP: time (s), states (N+1, 3), controls (N, 2)."""

    time: float
    states: np.ndarray
    controls: np.ndarray
    success: bool
    status: str


#: Largest constraint violation (m, rad) of an NLP point accepted as converged when IPOPT stops
#: on a search direction too small to resolve.
NLP_FEASIBILITY = 1e-7


def solve_min_time_nlp(
    station: Station,
    start: np.ndarray,
    goal: np.ndarray,
    initial: Path | None = None,
    intervals: int | None = None,
    smoothing: float = 200.0,
) -> NlpResult:
    """Minimum-time unicycle path with velocity limits and the footprint kept off the table.

    Multiple shooting with RK4 on N intervals of free duration T/N; the footprint-table
    distance (box vs grown circle, smoothed) is constrained at every knot. Seeded with the
    closed-form path (sampled in time) when ``initial`` is given.
    """
    import casadi as ca

    sc = station.scenario
    v_max, w_max = sc.base.v_max, sc.base.omega_max
    fp = Footprint.of(station)
    N = intervals or sc.navigation.nlp_intervals
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    initial = initial or plan_path(station, start, goal)

    opti = ca.Opti()
    X = opti.variable(3, N + 1)
    U = opti.variable(2, N)
    T = opti.variable()
    h = T / N

    def f(x, u):
        return ca.vertcat(u[0] * ca.cos(x[2]), u[0] * ca.sin(x[2]), u[1])

    for k in range(N):
        xk, uk = X[:, k], U[:, k]
        k1 = f(xk, uk)
        k2 = f(xk + h / 2 * k1, uk)
        k3 = f(xk + h / 2 * k2, uk)
        k4 = f(xk + h * k3, uk)
        opti.subject_to(X[:, k + 1] == xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
    opti.subject_to(opti.bounded(-v_max, U[0, :], v_max))
    opti.subject_to(opti.bounded(-w_max, U[1, :], w_max))
    opti.subject_to(X[:, 0] == start)
    opti.subject_to(X[0, N] == goal[0])
    opti.subject_to(X[1, N] == goal[1])
    opti.subject_to(ca.cos(X[2, N]) == np.cos(goal[2]))
    opti.subject_to(ca.sin(X[2, N]) == np.sin(goal[2]))
    opti.subject_to(opti.bounded(1e-2, T, 1e4))
    eps = 1e-6
    for k in range(N + 1):
        c, s = ca.cos(X[2, k]), ca.sin(X[2, k])
        u = -(c * X[0, k] + s * X[1, k])
        w = -(-s * X[0, k] + c * X[1, k])
        du = ca.log(1 + ca.exp(smoothing * (ca.sqrt(u**2 + eps) - fp.a))) / smoothing
        dw = ca.log(1 + ca.exp(smoothing * (ca.sqrt(w**2 + eps) - fp.b))) / smoothing
        opti.subject_to(ca.sqrt(du**2 + dw**2 + eps) >= fp.keep_out)
    opti.minimize(T + 1e-3 * ca.sumsqr(U[1, :]) / N)

    # Initial guess: the closed-form path sampled uniformly in time.
    T0 = initial.time if np.isfinite(initial.time) else 60.0
    states, controls = _sample_path(initial, start, N, T0, v_max, w_max)
    opti.set_initial(X, states.T)
    opti.set_initial(U, controls.T)
    opti.set_initial(T, T0)
    opti.solver(
        "ipopt",
        {"print_time": False},
        {"print_level": 0, "sb": "yes", "max_iter": 1000, "tol": 1e-8},
    )
    try:
        sol = opti.solve()
        ok, get = True, sol.value
        status = "solved"
    except RuntimeError as e:
        ok, get = False, opti.debug.value
        stats = opti.stats()
        status = str(stats.get("return_status") or str(e).splitlines()[0])
        # IPOPT stops so when its step falls below what the arithmetic resolves: converged to
        # the precision possible (its documentation), a success where the point is feasible.
        # Which CPU rounds the last iterations decides between it and "Solve_Succeeded".
        inf_pr = stats.get("iterations", {}).get("inf_pr") or [np.inf]
        if status == "Search_Direction_Becomes_Too_Small" and inf_pr[-1] <= NLP_FEASIBILITY:
            ok, status = True, "solved (search direction too small)"
    return NlpResult(float(get(T)), np.array(get(X)).T, np.array(get(U)).T, ok, status)


def _sample_path(
    path: Path, start: np.ndarray, N: int, T: float, v_max: float, w_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """States (N+1, 3) and controls (N, 2) of a path at N+1 evenly spaced times."""
    times = np.linspace(0.0, T, N + 1)
    edges, cmds = [0.0], []
    for seg in path.segments:
        d = seg.duration(v_max, w_max)
        if seg.kind == "turn":
            cmds.append((0.0, np.sign(seg.amount) * w_max))
        else:
            speed = abs(seg.amount) / d
            v = np.sign(seg.amount) * speed
            cmds.append((v, v * seg.curvature))
        edges.append(edges[-1] + d)
    states = [np.asarray(start, float)]
    controls = []
    for k in range(N):
        t0, t1 = times[k], times[k + 1]
        i = min(int(np.searchsorted(edges, (t0 + t1) / 2) - 1), max(len(cmds) - 1, 0))
        cmd = cmds[i] if cmds else (0.0, 0.0)
        controls.append(cmd)
    # Integrate the piecewise commands exactly at the sample times.
    p = np.asarray(start, float)
    t = 0.0
    for k in range(1, N + 1):
        target = times[k]
        while t < target - 1e-12:
            i = min(int(np.searchsorted(edges, t + 1e-12) - 1), max(len(cmds) - 1, 0))
            seg_end = edges[i + 1] if cmds else target
            step = min(target, seg_end) - t
            if step <= 0:
                step = target - t
            cmd = cmds[i] if cmds else (0.0, 0.0)
            p = integrate_unicycle(p, cmd[0], cmd[1], step)
            t += step
        states.append(p.copy())
    # Keep the heading continuous for the NLP.
    S = np.array(states)
    S[:, 2] = np.unwrap(S[:, 2])
    return S, np.array(controls)


# -- the osqp safety filter -----------------------------------------------------------------
class SafetyFilter:
    """Discrete control-barrier filter keeping the footprint off the (grown) table.

    Each step solves, with osqp, min ||u - u_nom||^2 subject to the linearised barrier
    condition h + dh/dp * dp(u) >= (1 - gamma) h and the velocity box, where h is the
    footprint-table clearance; the exact next pose (and the collision sub-instants) is then
    checked and the command scaled toward zero until h stays >= 0, so safety does not depend on
    the linearisation. u = 0 keeps h unchanged, so a safe command always exists.
    """

    def __init__(self, station: Station):
        sc = station.scenario
        self.fp = Footprint.of(station)
        self.dt = sc.control.dt
        self.substeps = max(sc.control.collision_substeps, 4)
        self.gamma = sc.navigation.barrier_rate
        self.limits = np.array([sc.base.v_max, sc.base.omega_max])
        self._solver = osqp.OSQP()
        P = sparse.csc_matrix(np.diag([1.0 / self.limits[0] ** 2, 1.0 / self.limits[1] ** 2]))
        A = sparse.csc_matrix(np.array([[1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]))
        self._solver.setup(
            P=P,
            q=np.zeros(2),
            A=A,
            l=np.array([-np.inf, -1.0, -1.0]),
            u=np.array([np.inf, 1.0, 1.0]),
            verbose=False,
            polishing=False,
            eps_abs=1e-9,
            eps_rel=1e-9,
        )

    def h(self, pose: np.ndarray) -> float:
        return float(self.fp.clearance(pose))

    def _grad(self, pose: np.ndarray) -> np.ndarray:
        e = 1e-6
        return np.array(
            [(self.h(pose + e * d) - self.h(pose - e * d)) / (2 * e) for d in np.eye(3)]
        )

    def _safe(self, pose: np.ndarray, u: np.ndarray) -> bool:
        for k in range(1, self.substeps + 1):
            if self.h(integrate_unicycle(pose, u[0], u[1], self.dt * k / self.substeps)) < 0:
                return False
        return True

    def filter(self, pose: np.ndarray, u_nom: np.ndarray) -> tuple[np.ndarray, bool]:
        """The safe command closest to ``u_nom`` (v, omega) at ``pose``; and whether it changed."""
        pose = np.asarray(pose, float)
        u_nom = np.clip(np.asarray(u_nom, float), -self.limits, self.limits)
        if self._safe(pose, u_nom) and self.h(
            integrate_unicycle(pose, u_nom[0], u_nom[1], self.dt)
        ) >= (1 - self.gamma) * self.h(pose):
            return u_nom, False
        h0, g = self.h(pose), self._grad(pose)
        # dp(u) ~ dt * [v cos th, v sin th, omega]; constraint a . u >= -(gamma) h0.
        a = self.dt * np.array([g[0] * np.cos(pose[2]) + g[1] * np.sin(pose[2]), g[2]])
        P_w = np.diag(1.0 / self.limits**2)
        self._solver.update(
            q=-(P_w @ u_nom),
            Ax=np.array([a[0], 1.0, a[1], 1.0]),
            l=np.array([-self.gamma * h0, -self.limits[0], -self.limits[1]]),
            u=np.array([np.inf, self.limits[0], self.limits[1]]),
        )
        res = self._solver.solve(raise_error=False)
        u = (
            np.asarray(res.x, float)
            if res.x is not None and np.all(np.isfinite(res.x))
            else np.zeros(2)
        )
        u = np.clip(u, -self.limits, self.limits)
        scale = 1.0
        while not self._safe(pose, scale * u) and scale > 1e-3:
            scale *= 0.5
        u = scale * u if self._safe(pose, scale * u) else np.zeros(2)
        return u, True
