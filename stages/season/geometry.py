"""Small rigid-geometry helpers of the merge: planar poses, weighted Kabsch (Umeyama 1991 without scale), yaw.

Poses are 4x4 float64 T_a_b (docs/design.md); a stage imports no other stage,
so these few lines are not shared with stages.trajectory.se3.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def rot_z(yaw: float) -> F64:
    """Rotation (3, 3) about up by yaw radians."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pose(R: F64, t: F64) -> F64:
    """T (4, 4) of a rotation (3, 3) and a translation (3,)."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def inv(T: F64) -> F64:
    """Inverse of rigid transforms (..., 4, 4)."""
    out = np.zeros_like(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ T[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def apply(T: F64, p: F64) -> F64:
    """Points (N, 3) moved by one T (4, 4), or each by its own T (N, 4, 4)."""
    if T.ndim == 3:
        return np.einsum("nij,nj->ni", T[:, :3, :3], p) + T[:, :3, 3]
    return p @ T[:3, :3].T + T[:3, 3]


def yaw_of(T: F64) -> float:
    """Heading of a pose or transform (4, 4): the angle of its x axis in the horizontal plane."""
    return float(np.arctan2(T[1, 0], T[0, 0]))


def rot_xy(angle_x: float, angle_y: float) -> F64:
    """Small tilt (3, 3): rotation about x by angle_x then about y by angle_y."""
    cx, sx, cy, sy = np.cos(angle_x), np.sin(angle_x), np.cos(angle_y), np.sin(angle_y)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    Ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    return Ry @ Rx


def kabsch_2d(src: F64, dst: F64, w: F64) -> tuple[float, F64]:
    """Weighted rigid fit dst ~ R(yaw) src + t of xy points (N, 2): (yaw, t (2,))."""
    w = w / w.sum()
    cs, cd = w @ src, w @ dst
    a, b = src - cs, dst - cd
    s = np.sum(w * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    c = np.sum(w * (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    yaw = float(np.arctan2(s, c))
    R = rot_z(yaw)[:2, :2]
    return yaw, cd - R @ cs


def kabsch_3d(src: F64, dst: F64, w: F64) -> F64:
    """Weighted rigid fit T (4, 4) with dst ~ T src for points (N, 3), N >= 3 not collinear."""
    w = w / w.sum()
    cs, cd = w @ src, w @ dst
    H = (src - cs).T @ ((dst - cd) * w[:, None])
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return pose(R, cd - R @ cs)


def hat(v: F64) -> F64:
    """Skew matrix (3, 3) of v (3,)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def spread_rms(T1: F64, T2: F64, p: F64) -> float:
    """RMS distance (m) between points p (N, 3) moved by T1 and by T2: how different two alignments are there."""
    d = apply(T1, p) - apply(T2, p)
    return float(np.sqrt(np.mean(np.sum(d[:, :2] ** 2, axis=1))))


def split_similarity(T: F64) -> tuple[float, F64, F64]:
    """(s, R (3, 3), t (3,)) of a similarity T (4, 4) = [s R | t] (s = 1 for a rigid T)."""
    T = np.asarray(T, dtype=np.float64)
    s = float(np.cbrt(np.linalg.det(T[:3, :3])))
    return s, T[:3, :3] / s, T[:3, 3].copy()

