"""Planar poses (x, y, theta) and their homogeneous transforms, batch first."""

import math

import numpy as np

__all__ = ["compose", "matrix_to_planar", "planar_to_matrix", "relative", "wrap_angle"]


def wrap_angle(a: np.ndarray | float) -> np.ndarray | np.float64:
    """Wraps angles (rad) to [-pi, pi). A Python or numpy scalar comes back as a numpy float
    (Python's float ``%`` is numpy's ``mod``, ~20x cheaper on one number)."""
    if isinstance(a, float | int):
        return np.float64((a + math.pi) % (2 * math.pi) - math.pi)
    return np.mod(np.asarray(a, dtype=float) + np.pi, 2 * np.pi) - np.pi


def planar_to_matrix(pose: np.ndarray, z: float = 0.0) -> np.ndarray:
    """4x4 transform of a planar pose (x, y, theta), shape (3,) -> (4, 4) or (N, 3) -> (N, 4, 4)."""
    pose = np.asarray(pose, dtype=float)
    P = np.atleast_2d(pose)
    c, s = np.cos(P[:, 2]), np.sin(P[:, 2])
    X = np.zeros((P.shape[0], 4, 4))
    X[:, 0, 0], X[:, 0, 1], X[:, 1, 0], X[:, 1, 1] = c, -s, s, c
    X[:, 2, 2] = X[:, 3, 3] = 1.0
    X[:, 0, 3], X[:, 1, 3], X[:, 2, 3] = P[:, 0], P[:, 1], z
    return X[0] if pose.ndim == 1 else X


def matrix_to_planar(X: np.ndarray) -> np.ndarray:
    """(x, y, yaw) of transforms, shape (4, 4) -> (3,) or (N, 4, 4) -> (N, 3)."""
    X = np.asarray(X, dtype=float)
    out = np.stack([X[..., 0, 3], X[..., 1, 3], np.arctan2(X[..., 1, 0], X[..., 0, 0])], axis=-1)
    return out


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Planar pose of X_a * X_b for poses (..., 3)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack(
        [
            a[..., 0] + c * b[..., 0] - s * b[..., 1],
            a[..., 1] + s * b[..., 0] + c * b[..., 1],
            wrap_angle(a[..., 2] + b[..., 2]),
        ],
        axis=-1,
    )


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Planar pose of b expressed in a, i.e. X_a^-1 * X_b, for poses (..., 3)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[..., 2] - a[..., 2])], axis=-1)
