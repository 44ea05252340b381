"""Arm Jacobian and Yoshikawa manipulability against finite differences and the UR closed form."""

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable
from scipy.spatial.transform import Rotation

# Official UR5e DH table (typed in again here, independent of drake_mm.ur_kinematics).
D = [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996]
A = [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0]
ALPHA = [np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0]
a2, a3, d5 = A[1], A[2], D[4]


def dh_frames(q):
    """Frames 0..6 of the standard DH chain (plain 4x4 products)."""
    X, out = np.eye(4), [np.eye(4)]
    for i in range(6):
        ct, st = np.cos(q[i]), np.sin(q[i])
        ca, sa = np.cos(ALPHA[i]), np.sin(ALPHA[i])
        X = X @ np.array(
            [
                [ct, -st * ca, st * sa, A[i] * ct],
                [st, ct * ca, -ct * sa, A[i] * st],
                [0.0, sa, ca, D[i]],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
        out.append(X)
    return out


def dh_jacobian(q):
    """Textbook geometric Jacobian of the flange origin, in frame 0: (angular; translational)."""
    F = dh_frames(q)
    p = F[6][:3, 3]
    J = np.zeros((6, 6))
    for i in range(6):
        z, o = F[i][:3, 2], F[i][:3, 3]
        J[:3, i] = z
        J[3:, i] = np.cross(z, p - o)
    return J


def closed_form(q):
    """|det J| of a UR arm: |a2 a3 s3 s5 (a2 c2 + a3 c23 + d5 s234)|."""
    s3, s5 = np.sin(q[2]), np.sin(q[4])
    c2, c23, s234 = np.cos(q[1]), np.cos(q[1] + q[2]), np.sin(q[1] + q[2] + q[3])
    return abs(a2 * a3 * s3 * s5 * (a2 * c2 + a3 * c23 + d5 * s234))


@pytest.fixture(scope="module")
def qs():
    return np.random.default_rng(11).uniform(-np.pi, np.pi, size=(40, 6))


def test_closed_form_equals_det_of_dh_jacobian(qs):
    # Verifies the closed form itself against the independently coded DH Jacobian.
    for q in qs:
        assert abs(abs(np.linalg.det(dh_jacobian(q))) - closed_form(q)) < 1e-12


def test_jacobian_matches_central_differences(kin, qs):
    h = 1e-5
    for q in qs[:20]:
        J = kin.arm_jacobian(q)
        assert J.shape == (6, 6)
        J_fd = np.zeros((6, 6))
        for i in range(6):
            e = np.zeros(6)
            e[i] = h
            Xp, Xm = kin.arm_fk(q + e), kin.arm_fk(q - e)
            J_fd[3:, i] = (Xp[:3, 3] - Xm[:3, 3]) / (2 * h)
            # Angular velocity in A: R(q+h) R(q-h)^T = exp([w]x 2h).
            J_fd[:3, i] = Rotation.from_matrix(Xp[:3, :3] @ Xm[:3, :3].T).as_rotvec() / (2 * h)
        np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-8)


def test_jacobian_matches_dh_jacobian(kin, qs):
    for q in qs:
        np.testing.assert_allclose(kin.arm_jacobian(q), dh_jacobian(q), rtol=0, atol=1e-12)


def test_manipulability_matches_closed_form(kin, qs):
    m = np.array([kin.manipulability(q) for q in qs])
    ref = np.array([closed_form(q) for q in qs])
    np.testing.assert_allclose(m, ref, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(kin.manipulabilities(qs), ref, rtol=1e-7, atol=1e-12)
    assert ref.max() > 1e-2  # the sample is not degenerate


@pytest.mark.parametrize("joint,value", [(2, 0.0), (2, np.pi), (4, 0.0), (4, np.pi)])
def test_manipulability_vanishes_at_elbow_and_wrist_singularities(kin, joint, value):
    q = np.array([0.3, -1.1, 1.4, -0.7, 1.2, 0.5])
    assert kin.manipulability(q) > 1e-3
    q[joint] = value
    # sqrt(det(J J^T)) has a rounding floor of ~sqrt(eps) * |J|^3 ~ 1e-8 at a singularity.
    assert kin.manipulability(q) < 1e-7


def test_manipulability_vanishes_at_shoulder_singularity(kin):
    # Wrist centre on the shoulder axis: a2 c2 + a3 c23 + d5 s234 = 0.
    # Pick q2 and q3 so that a2 c2 + a3 c23 = -0.05 (needs |.| <= d5), then s234 = 0.05 / d5.
    q2 = -1.5
    q3 = np.arccos((-0.05 - a2 * np.cos(q2)) / a3) - q2
    s234 = -(a2 * np.cos(q2) + a3 * np.cos(q2 + q3)) / d5
    assert abs(s234 - 0.05 / d5) < 1e-12
    q = np.array([0.4, q2, q3, np.arcsin(s234) - q2 - q3, 0.9, 0.1])
    assert closed_form(q) < 1e-15
    assert kin.manipulability(q) < 1e-7


def test_manipulability_is_invariant_to_reference_point_and_frame(station, kin, qs):
    plant, f = station.plant, station.frames
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(5)
    for q in qs[:20]:
        m = kin.manipulability(q)
        # Shifted reference point, by hand: v_P = v_F + w x r_FP (r expressed in A).
        J = kin.arm_jacobian(q)
        r = rng.uniform(-0.5, 0.5, 3)
        Jp = J.copy()
        Jp[3:] = J[3:] - np.cross(r, J[:3].T).T
        assert abs(np.sqrt(max(np.linalg.det(Jp @ Jp.T), 0.0)) - m) < 1e-9 * max(1.0, m)
        # Drake's Jacobian of the TCP point, expressed in the world, for a random base pose.
        plant.SetPositions(ctx, station.full_q(rng.uniform(-2, 2, 3), q))
        Jw = plant.CalcJacobianSpatialVelocity(
            ctx,
            JacobianWrtVariable.kV,
            f["tcp"],
            np.array([0.01, -0.02, 0.03]),
            f["world"],
            f["world"],
        )[:, station.arm_q]
        assert abs(np.sqrt(max(np.linalg.det(Jw @ Jw.T), 0.0)) - m) < 1e-9


def test_product_closed_form_matches_drake_jacobian(kin, qs):
    from drake_mm.ur_kinematics import ur_manipulability

    ref = np.array([abs(np.linalg.det(kin.arm_jacobian(q))) for q in qs])
    np.testing.assert_allclose(ur_manipulability(qs), ref, rtol=1e-9, atol=1e-14)
    assert ur_manipulability(qs.reshape(4, 10, 6)).shape == (4, 10)
    assert float(ur_manipulability(qs[0])) == pytest.approx(ref[0], rel=1e-9)
