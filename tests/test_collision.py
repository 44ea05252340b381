"""Collision classification of hand-built configurations, each justified by a hand computation.

Geometry used below (from the model files):
  * Base B: box 0.90 x 0.60 x 0.35 on the floor, centred on B: x_B in [-0.45, 0.45],
    y_B in [-0.3, 0.3], z in [0, 0.35].
  * Arm DH base A at (0.30, 0, 0.35) in B, same orientation; UR5e official DH table
    (d1 = 0.1625, a2 = -0.425, a3 = -0.3922, d4 = 0.1333, d5 = 0.0997, d6 = 0.0996).
  * Table: cylinder of radius 0.425 about the world z axis, z in [0, 0.72]; object on its top.
  * Filtered by design: {ur_base, shoulder, upper arm, base}, {shoulder, upper arm, forearm},
    {forearm, wrist 1, wrist 2}, {wrist 1, wrist 2, wrist 3, gripper}.
DH facts used: joint 2 is at height d1 in A; its axis z1 = (sin q1, -cos q1, 0) is horizontal,
and joints 2, 3, 4 are parallel with all their origins in one plane (d2 = d3 = 0). With q1 = 0
and q2 = -pi/2 the upper arm points straight up (x2 = -z0 and a2 < 0); with q2 = +pi/2 it points
straight down; q = 0 stretches the arm along -x_A, q1 = pi along +x_A.
"""

import math

import numpy as np
import pytest

from drake_mm.collision import CATEGORIES
from drake_mm.config import Scenario

D1, A2, A3, D4, D5, D6 = 0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996
FAR = (3.0, 0.0, 0.0)  # arm base at x = 3.3: even the 1.5 m of arm + gripper cannot reach 0.425
UP = [0.0, -math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0]


def contacts_at(station, checker, base_pose, q):
    checker.set_positions(station.full_q(base_pose, q))
    contacts = checker.contacts()
    assert checker.in_collision() == bool(contacts)
    return contacts


def pair_distance(station, checker, body_a, body_b, name_b=None):
    """Signed distance of one geometry pair, picked by body (and geometry) name."""
    ins = station.scene_graph.model_inspector()

    def gid(body, name=None):
        ids = [
            g
            for g, b in station.geometry_body.items()
            if b == body and (name is None or ins.GetName(g) == name)
        ]
        assert len(ids) == 1
        return ids[0]

    return (
        checker.query()
        .ComputeSignedDistancePairClosestPoints(gid(body_a), gid(body_b, name_b))
        .distance
    )


def test_categories_listed():
    for c in ("base-table", "arm-table", "arm-base", "arm-self", "arm-object"):
        assert c in CATEGORIES


@pytest.mark.parametrize("base_pose", [FAR, (-3.0, 1.0, 2.0), (0.5, -2.5, -1.0)])
def test_arm_straight_up_far_from_table_is_free(station, checker, base_pose):
    # q = UP: upper arm and forearm vertical above A, elbow at z_A = d1 - a2 = 0.5875, wrist 1 at
    # d1 - a2 - a3 = 0.9797; every arm geometry below the forearm (shoulder, upper arm, ur_base)
    # is filtered against the base; the forearm's lowest point is 0.5875 - 0.045 above the base
    # top. Wrist 1's capsule (horizontal, radius 0.045) starts at z_A = 0.935, far above the
    # shoulder capsule (z_A <= 0.215) and base; the gripper is horizontal at z_A = d1 - a2 - a3
    # + d5 = 1.079. The table is > 2 m away. So: no contact, positive clearance.
    assert contacts_at(station, checker, base_pose, UP) == []
    assert checker.minimum_distance() > 0.05


def test_arm_pointing_down_into_base_is_arm_base(station, checker):
    # q2 = +pi/2: x2 = +z0, so the elbow is at z_A = d1 + a2 = -0.2625, i.e. 0.0875 m above the
    # floor at (x_B, y_B) = (0.30, 0): inside the base box (0.15 m from its front face, 0.26 m
    # below its top). The forearm capsule (radius 0.045) starts at the elbow, so it penetrates
    # the base. The upper arm is filtered against the base; wrist 1 is at z_A = d1 + a2 + a3 =
    # -0.6547, z_B = -0.305 (its capsule, radius 0.045, stays below z_B = -0.26: under the box)
    # and the wrist 2/3 and gripper lower still.
    q = [0.0, math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0]
    contacts = contacts_at(station, checker, FAR, q)
    assert {c.category for c in contacts} == {"arm-base"}
    assert ("mobile_base::base_link", "ur5e::forearm_link") in {
        (c.body_a, c.body_b) for c in contacts
    }


def test_base_overlapping_table_is_base_table(station, checker):
    # Base at (-0.7, 0) facing -x: the box spans x_W in [-1.15, -0.25]; the table reaches to
    # x_W = -0.425, so they overlap by 0.175 m. The arm base is at x_W = -1.0, and the vertical
    # arm stays within ~0.4 m of it (TCP at 0.383 m sideways), so nothing of the arm is within
    # the table's radius 0.425: the only contact is base-table.
    contacts = contacts_at(station, checker, (-0.7, 0.0, math.pi), UP)
    assert [(c.category, c.body_a, c.body_b) for c in contacts] == [
        ("base-table", "mobile_base::base_link", "table::table")
    ]
    assert pair_distance(
        station, checker, "mobile_base::base_link", "table::table"
    ) == pytest.approx(-0.175, abs=1e-4)


@pytest.mark.parametrize("yaw,half_extent", [(0.0, 0.45), (math.pi / 2, 0.30)])
@pytest.mark.parametrize("gap", [0.01, -0.01])
def test_base_table_boundary(station, checker, yaw, half_extent, gap):
    # Base centred on the -x axis, facing +x (front half-length 0.45) or +y (side half-width
    # 0.30 toward the table): the face nearest the table is at x_W = -d + half_extent, the table
    # edge at -0.425; gap = d - 0.425 - half_extent. For yaw = 0 the vertical arm is at
    # x_W = -d + 0.3 = -0.585 +- 0.065 (>= 0.52 m from the axis); for yaw = pi/2 it is at x_W = -d,
    # y_W = 0.3, farther still. So only the base can touch the table.
    d = 0.425 + half_extent + gap
    contacts = contacts_at(station, checker, (-d, 0.0, yaw), UP)
    if gap > 0:
        assert contacts == []
    else:
        assert {c.category for c in contacts} == {"base-table"}
    assert pair_distance(
        station, checker, "mobile_base::base_link", "table::table"
    ) == pytest.approx(gap, abs=1e-4)


def test_arm_stretched_into_table_is_arm_table(station, checker):
    # Base at (-1, 0) facing +x: arm base at x_W = -0.7, z_W = 0.35; base front face at -0.55,
    # 0.125 m short of the table edge (-0.425): no base-table. q = (pi, 0, 0, 0, 0, 0) stretches
    # the arm horizontally along +x at shoulder height z_W = 0.35 + d1 = 0.5125 < 0.72 (the
    # table top). The upper arm tube runs from x_W = -0.7 to -0.275 at y_W = 0.138 (its lateral
    # offset along z1 = +y): its end is 0.308 m from the table axis, inside the radius 0.425.
    # The forearm reaches x_W = +0.117, straight through the table; the wrist (z_W ~ 0.41) too.
    contacts = contacts_at(station, checker, (-1.0, 0.0, 0.0), [math.pi, 0, 0, 0, 0, 0])
    assert {c.category for c in contacts} == {"arm-table"}
    bodies = {c.body_b if c.body_a == "table::table" else c.body_a for c in contacts}
    assert {"ur5e::upper_arm_link", "ur5e::forearm_link"} <= bodies
    # The same base pose with the arm straight up is free: the arm's column (x_W = -0.7 +-
    # 0.2) stays outside the table radius below the top, and above z = 0.72 only the object
    # (0.05 m wide, at the centre) exists.
    assert contacts_at(station, checker, (-1.0, 0.0, 0.0), UP) == []


def test_elbow_folded_is_arm_self(station, checker):
    # q3 = 3.0 folds the forearm back onto the upper arm. Joint 4 (wrist 1) then lies at
    # |a2 + a3 e^{i q3}| = sqrt(a2^2 + a3^2 + 2 a2 a3 cos q3) = 0.0664 m from the shoulder-lift
    # axis. The upper arm's first capsule is coaxial with that axis (radius 0.065, axial range
    # [-0.055, 0.195]) and wrist 1's capsule is parallel to it (radius 0.045, range
    # [-0.02, 0.16]); the axes are 0.0664 apart < 0.065 + 0.045 = 0.11, so they penetrate by
    # 0.0436 m. Wrist 1 and the upper arm are not filtered. With the upper arm vertical above a
    # far base nothing else is near.
    q3 = 3.0
    axis_gap = math.sqrt(A2**2 + A3**2 + 2 * A2 * A3 * math.cos(q3))
    assert axis_gap == pytest.approx(0.0664, abs=1e-4)
    for q4 in (-2.6, 0.0):
        q = [0.0, -math.pi / 2, q3, q4, 0.0, 0.0]
        contacts = contacts_at(station, checker, FAR, q)
        assert {c.category for c in contacts} == {"arm-self"}
        assert ("ur5e::upper_arm_link", "ur5e::wrist_1_link") in {
            (c.body_a, c.body_b) for c in contacts
        }
        assert pair_distance(
            station, checker, "ur5e::wrist_1_link", "ur5e::upper_arm_link", "ur5e::upper_arm_link_0"
        ) == pytest.approx(axis_gap - 0.11, abs=1e-6)


def test_gripper_into_object_is_arm_object(station, checker, kin):
    from drake_mm.ur_kinematics import analytic_ik

    # Flange pointing straight down at z_W = 0.90 above the table centre (base at (-1, 0),
    # within reach). The palm (box 0.07 x 0.12 x 0.10 from the flange along z_F) spans z_W
    # [0.80, 0.90] and covers the object (0.05 x 0.05, z_W [0.72, 0.87]) in x-y: 0.07 m of
    # overlap. The fingers (at +-0.045 +- 0.0075 along y_F, outside the object's half width
    # 0.025) end at z_W = 0.73, 1 cm above the table top. So every IK branch hits the object,
    # and at least one (elbow up) touches nothing else.
    X_WA = kin.fk((-1.0, 0.0, 0.0), np.zeros(6)).X_WA
    X_WF = np.eye(4)
    X_WF[:3, :3] = np.diag([1.0, -1.0, -1.0])  # z_F = -z_W (pointing down), y_F = -y_W
    X_WF[:3, 3] = [0.0, 0.0, 0.90]
    q, valid = analytic_ik(np.linalg.inv(X_WA) @ X_WF)
    found = False
    for qb in q[valid]:
        contacts = contacts_at(station, checker, (-1.0, 0.0, 0.0), qb)
        cats = {c.category for c in contacts}
        assert "arm-object" in cats
        if cats == {"arm-object"}:
            found = True
    assert found


def test_tucked_is_collision_free(station, checker):
    assert contacts_at(station, checker, FAR, Scenario().arm.tucked) == []
    assert checker.minimum_distance() > 0.0


def _tcp_in_base(kin, base_pose, q):
    r = kin.fk(base_pose, q)
    x, y, th = base_pose
    c, s = math.cos(th), math.sin(th)
    dx, dy = r.X_WT[0, 3] - x, r.X_WT[1, 3] - y
    return np.array([c * dx + s * dy, -s * dx + c * dy, r.X_WT[2, 3]])


def test_tucked_tcp_inside_footprint(kin):
    # The TCP of the transport configuration must not stick out of the base in x-y (it would
    # hit the table before the base does). Checked at an arbitrary base pose.
    p = _tcp_in_base(kin, (1.0, -2.0, 0.8), Scenario().arm.tucked)
    assert abs(p[0]) <= 0.45 and abs(p[1]) <= 0.3, p
    assert p[2] > 0.35  # above the base top


def test_the_elbow_cannot_pass_plus_minus_pi(station, checker):
    """Why the arm gap of eqs. (6)/(7) measures the elbow to the wrapped solution only: every
    configuration with the elbow near +-pi folds the forearm into the upper arm."""
    rng = np.random.default_rng(5)
    far = np.array([50.0, 50.0, 0.0])
    for _ in range(300):
        q = rng.uniform(-2 * np.pi, 2 * np.pi, 6)
        q[2] = np.pi * rng.choice([-1, 1]) + rng.uniform(-0.14, 0.14)
        checker.set_positions(station.full_q(far, q))
        assert checker.in_collision()
        assert "arm-self" in {c.category for c in checker.contacts()}
