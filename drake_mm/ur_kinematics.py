"""UR5e kinematics in the official DH convention: numpy FK and the vectorised analytic IK.

Frames: A is the DH base frame 0 (``ur5e::ur_base`` in the plant), F the DH flange frame 6
(``ur5e::tool0``). Joint angles are the official UR ones. Everything is batched, batch first.
"""

import dataclasses as dc

import numpy as np

__all__ = [
    "UR5E",
    "DhParameters",
    "analytic_ik",
    "dh_forward_kinematics",
    "ur_manipulability",
    "wrap_to_pi",
]


@dc.dataclass(frozen=True)
class DhParameters:
    """Standard DH table of a UR arm: F_i = F_{i-1} Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)."""

    d: tuple[float, ...]
    a: tuple[float, ...]
    alpha: tuple[float, ...]


UR5E = DhParameters(
    d=(0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996),
    a=(0.0, -0.425, -0.3922, 0.0, 0.0, 0.0),
    alpha=(np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0),
)


def wrap_to_pi(q: np.ndarray) -> np.ndarray:
    """Wraps angles to (-pi, pi]."""
    w = np.mod(np.asarray(q, dtype=float) + np.pi, 2 * np.pi) - np.pi  # [-pi, pi)
    return np.where(w <= -np.pi, w + 2 * np.pi, w)


def _dh_transforms(q: np.ndarray, dh: DhParameters) -> np.ndarray:
    """Per-joint DH transforms, shape (N, 6, 4, 4), for q of shape (N, 6)."""
    n = q.shape[0]
    ct, st = np.cos(q), np.sin(q)
    ca, sa = np.cos(dh.alpha), np.sin(dh.alpha)
    d, a = np.asarray(dh.d), np.asarray(dh.a)
    T = np.zeros((n, 6, 4, 4))
    T[..., 0, 0] = ct
    T[..., 0, 1] = -st * ca
    T[..., 0, 2] = st * sa
    T[..., 0, 3] = a * ct
    T[..., 1, 0] = st
    T[..., 1, 1] = ct * ca
    T[..., 1, 2] = -ct * sa
    T[..., 1, 3] = a * st
    T[..., 2, 1] = sa
    T[..., 2, 2] = ca
    T[..., 2, 3] = d
    T[..., 3, 3] = 1.0
    return T


def dh_forward_kinematics(q: np.ndarray, dh: DhParameters = UR5E) -> np.ndarray:
    """Flange pose X_AF from the DH chain.

    Args:
        q: Joint angles (rad), shape (6,) or (N, 6).

    Returns:
        Homogeneous transforms, shape (4, 4) or (N, 4, 4).
    """
    q = np.asarray(q, dtype=float)
    if q.ndim not in (1, 2) or q.shape[-1] != 6:
        raise ValueError(f"q must have shape (6,) or (N, 6), got {q.shape}")
    single = q.ndim == 1
    T = _dh_transforms(np.atleast_2d(q), dh)
    X = T[:, 0]
    for i in range(1, 6):
        X = X @ T[:, i]
    return X[0] if single else X


def analytic_ik(X_AF: np.ndarray, dh: DhParameters = UR5E) -> tuple[np.ndarray, np.ndarray]:
    """All closed-form IK branches of a UR arm for a batch of flange poses.

    The eight branches are ordered by (shoulder sign, wrist sign, elbow sign) as bits
    (b1, b5, b3) -> index 4*b1 + 2*b5 + b3. At a wrist singularity (sin q5 = 0) q6 is set to 0
    and the rest of the chain absorbs it, so the returned configuration still reaches X_AF.

    Args:
        X_AF: Target flange poses in the DH base frame, shape (4, 4) or (N, 4, 4).

    Returns:
        (q, valid): q of shape (N, 8, 6) with angles wrapped to (-pi, pi] (NaN where a branch
        does not exist) and valid of shape (N, 8), bool. For a single pose the batch axis is
        dropped: (8, 6) and (8,).
    """
    X = np.asarray(X_AF, dtype=float)
    if X.shape[-2:] != (4, 4) or X.ndim not in (2, 3):
        raise ValueError(f"X_AF must have shape (4, 4) or (N, 4, 4), got {X.shape}")
    single = X.ndim == 2
    X = X.reshape(-1, 4, 4)
    # Chunks keep the temporaries in cache; 4096 poses is the sweet spot measured on x86_64.
    chunks = [_analytic_ik_chunk(X[i : i + _CHUNK], dh) for i in range(0, X.shape[0], _CHUNK)]
    if not chunks:
        return np.zeros((0, 8, 6)), np.zeros((0, 8), dtype=bool)
    q = np.concatenate([c[0] for c in chunks])
    valid = np.concatenate([c[1] for c in chunks])
    if single:
        return q[0], valid[0]
    return q, valid


_CHUNK = 4096


def _analytic_ik_chunk(X: np.ndarray, dh: DhParameters) -> tuple[np.ndarray, np.ndarray]:
    n = X.shape[0]
    d1, d4, d5, d6 = dh.d[0], dh.d[3], dh.d[4], dh.d[5]
    a2, a3 = dh.a[1], dh.a[2]
    eps = 1e-12

    R, p = X[:, :3, :3], X[:, :3, 3]
    # Wrist centre (origin of frame 5) and q1 (two shoulder branches).
    p05 = p - d6 * R[:, :, 2]
    r = np.hypot(p05[:, 0], p05[:, 1])
    c = d4 / np.maximum(r, eps)
    ok1 = np.abs(c) <= 1.0 + 1e-12
    phi = np.arccos(np.clip(c, -1.0, 1.0))
    psi = np.arctan2(p05[:, 1], p05[:, 0])
    q1 = np.stack([psi + phi + np.pi / 2, psi - phi + np.pi / 2], axis=1)  # (N, 2)

    # q5 (two wrist branches per q1).
    s1, c1 = np.sin(q1), np.cos(q1)
    c5 = (p[:, None, 0] * s1 - p[:, None, 1] * c1 - d4) / d6
    ok5 = np.abs(c5) <= 1.0 + 1e-12
    a5 = np.arccos(np.clip(c5, -1.0, 1.0))
    q5 = np.stack([a5, -a5], axis=2)  # (N, 2, 2)
    s5 = np.sin(q5)

    # q6 from the base x and y axes expressed in the flange frame (rows of R_AF).
    xx, xy = R[:, None, None, 0, 0], R[:, None, None, 0, 1]
    yx, yy = R[:, None, None, 1, 0], R[:, None, None, 1, 1]
    s1e, c1e = s1[:, :, None], c1[:, :, None]
    singular = np.abs(s5) < 1e-10
    s5_safe = np.where(singular, 1.0, s5)
    q6 = np.arctan2((-xy * s1e + yy * c1e) / s5_safe, (xx * s1e - yx * c1e) / s5_safe)
    q6 = np.where(singular, 0.0, q6)  # (N, 2, 2)

    # Frame 4 relative to frame 1, T14 = T01^-1 X (T45 T56)^-1, written out element-wise.
    # With w = R46^T p46 = (-d5 s6, -d5 c6, d6) and u = first row of R46 = (c5c6, -c5s6, -s5):
    # p14 = R01^T (p - d1 e_z - R w) and the first column of R14 = R01^T R u, where
    # R01^T v = (c1 vx + s1 vy, vz, s1 vx - c1 vy).
    c1e, c5, c6, s6 = np.cos(q1)[:, :, None], np.cos(q5), np.cos(q6), np.sin(q6)
    Rb = R[:, None, None]  # (N, 1, 1, 3, 3)
    pb = p[:, None, None]
    w0, w1 = -d5 * s6, -d5 * c6
    v = [
        pb[..., i] - w0 * Rb[..., i, 0] - w1 * Rb[..., i, 1] - d6 * Rb[..., i, 2] for i in range(3)
    ]
    v[2] = v[2] - d1
    px = c1e * v[0] + s1e * v[1]
    py = v[2]
    u0, u1, u2 = c5 * c6, -c5 * s6, -s5
    g = [Rb[..., i, 0] * u0 + Rb[..., i, 1] * u1 + Rb[..., i, 2] * u2 for i in range(3)]
    q234 = np.arctan2(g[2], c1e * g[0] + s1e * g[1])[..., None]

    c3 = (px**2 + py**2 - a2**2 - a3**2) / (2 * a2 * a3)
    ok3 = np.abs(c3) <= 1.0 + 1e-12
    a3ang = np.arccos(np.clip(c3, -1.0, 1.0))
    q3 = np.stack([a3ang, -a3ang], axis=-1)  # (N, 2, 2, 2)
    q2 = np.arctan2(py, px)[..., None] - np.arctan2(a3 * np.sin(q3), a2 + a3 * np.cos(q3))
    q4 = q234 - q2 - q3

    shape = q3.shape  # (N, 2, 2, 2)
    q = np.stack(
        [
            np.broadcast_to(q1[:, :, None, None], shape),
            q2,
            q3,
            q4,
            np.broadcast_to(q5[..., None], shape),
            np.broadcast_to(q6[..., None], shape),
        ],
        axis=-1,
    ).reshape(n, 8, 6)
    valid = np.broadcast_to(
        ok1[:, None, None, None] & ok5[:, :, None, None] & ok3[..., None], shape
    ).reshape(n, 8)
    valid &= np.isfinite(q).all(axis=-1)
    q = np.where(valid[..., None], wrap_to_pi(q), np.nan)
    return q, valid


def ur_manipulability(q: np.ndarray, dh: DhParameters = UR5E) -> np.ndarray:
    """Yoshikawa manipulability of a UR arm in closed form, batch (..., 6) -> (...).

    For the 6x6 geometric Jacobian, sqrt(det(J J^T)) = |det J| =
    |a2 a3 s3 s5 (a2 c2 + a3 c23 + d5 s234)| (checked against Drake's Jacobian in the tests).
    """
    q = np.asarray(q)
    if q.dtype != object:  # object arrays (e.g. Drake AutoDiffXd) are differentiated through
        q = q.astype(float)
    a2, a3, d5 = dh.a[1], dh.a[2], dh.d[4]
    q2, q3, q4, q5 = q[..., 1], q[..., 2], q[..., 3], q[..., 4]
    return np.abs(
        a2
        * a3
        * np.sin(q3)
        * np.sin(q5)
        * (a2 * np.cos(q2) + a3 * np.cos(q2 + q3) + d5 * np.sin(q2 + q3 + q4))
    )
