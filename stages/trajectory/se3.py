"""SE(3) on batches of 4x4 matrices: exp/log, inverse, geodesic interpolation.

Twists are `xi = [v, w]` (translation part first, then rotation, body frame):
`T(s) = T_0 @ exp(s * xi)` is the constant-velocity (screw) motion that deskew
and per-point pose interpolation assume. Follows Barfoot, "State Estimation for
Robotics" §7.1 (closed forms of exp, log and the left Jacobian of SE(3)).
Note the order differs from gtsam's Pose3 tangent `[w, v]`; `fusion.py` does the
reordering where it talks to gtsam.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError

F64 = NDArray[np.float64]
_SMALL = 1e-8


def hat(w: F64) -> F64:
    """Skew matrices (N, 3, 3) of vectors w (N, 3)."""
    W = np.zeros((*w.shape[:-1], 3, 3))
    W[..., 0, 1], W[..., 0, 2], W[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    W[..., 1, 0], W[..., 2, 0], W[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return W


def _coeffs(theta: F64) -> tuple[F64, F64, F64]:
    """sin(t)/t, (1-cos t)/t^2, (t - sin t)/t^3 with Taylor series near 0; theta (N,)."""
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    a = np.where(small, 1 - t2 / 6, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24, (1 - np.cos(t)) / (t * t))
    c = np.where(small, 1 / 6 - t2 / 120, (t - np.sin(t)) / (t * t * t))
    return a, b, c


def so3_exp(w: F64) -> F64:
    """Rotation matrices (N, 3, 3) of rotation vectors w (N, 3) (Rodrigues)."""
    theta = np.linalg.norm(w, axis=-1)
    a, b, _ = _coeffs(theta)
    W = hat(w)
    return np.eye(3) + a[..., None, None] * W + b[..., None, None] * (W @ W)


def so3_log(R: F64) -> F64:
    """Rotation vectors (N, 3) of rotation matrices R (N, 3, 3), valid up to pi."""
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0)
    theta = np.arccos(cos)
    vee = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    near_pi = theta > np.pi - 1e-3
    sin = np.sin(theta)
    scale = np.where(theta < 1e-4, 0.5 + theta**2 / 12, theta / (2 * np.where(sin < _SMALL, 1.0, sin)))
    w = scale[..., None] * vee
    if np.any(near_pi):  # sin(theta) ~ 0 loses the axis: take it from the symmetric part
        Rp = R[near_pi]
        B = (Rp + np.swapaxes(Rp, -1, -2)) / 2 - np.eye(3) * cos[near_pi][:, None, None]
        axis = np.sqrt(np.clip(np.diagonal(B, axis1=-2, axis2=-1) / (1 - cos[near_pi][:, None]), 0, None))
        sign = np.where(np.sign(vee[near_pi]) == 0, 1.0, np.sign(vee[near_pi]))
        w[near_pi] = theta[near_pi][:, None] * axis * sign
    return w


def se3_exp(xi: F64) -> F64:
    """Poses (N, 4, 4) of twists xi (N, 6) = [v, w]."""
    xi = np.asarray(xi, dtype=np.float64)
    v, w = xi[..., :3], xi[..., 3:]
    theta = np.linalg.norm(w, axis=-1)
    _, b, c = _coeffs(theta)
    W = hat(w)
    V = np.eye(3) + b[..., None, None] * W + c[..., None, None] * (W @ W)
    T = np.zeros((*xi.shape[:-1], 4, 4))
    T[..., :3, :3] = so3_exp(w)
    T[..., :3, 3] = np.einsum("...ij,...j->...i", V, v)
    T[..., 3, 3] = 1.0
    return T


def se3_log(T: F64) -> F64:
    """Twists (N, 6) = [v, w] of poses T (N, 4, 4)."""
    w = so3_log(T[..., :3, :3])
    theta = np.linalg.norm(w, axis=-1)
    W = hat(w)
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    # V^-1 = I - W/2 + (1/t^2)(1 - t sin t / (2(1 - cos t))) W^2
    d = np.where(small, 1 / 12 + theta**2 / 720, (1 - t * np.sin(t) / (2 * (1 - np.cos(t)))) / (t * t))
    Vinv = np.eye(3) - 0.5 * W + d[..., None, None] * (W @ W)
    v = np.einsum("...ij,...j->...i", Vinv, T[..., :3, 3])
    return np.concatenate([v, w], -1)


def inv(T: F64) -> F64:
    """Inverses (N, 4, 4) of rigid transforms T (N, 4, 4)."""
    R = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = R
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", R, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def transform(T: F64, points: F64) -> F64:
    """Points (N, 3) mapped by one pose T (4, 4) or by one pose each T (N, 4, 4)."""
    if T.ndim == 2:
        return points @ T[:3, :3].T + T[:3, 3]
    return np.einsum("nij,nj->ni", T[:, :3, :3], points) + T[:, :3, 3]


def pose2(x: F64, y: F64, yaw: F64) -> F64:
    """Planar poses (N, 4, 4) from x, y, yaw (N,) each: z = roll = pitch = 0."""
    x, y, yaw = (np.atleast_1d(np.asarray(a, dtype=np.float64)) for a in (x, y, yaw))
    T = np.zeros((x.shape[0], 4, 4))
    c, s = np.cos(yaw), np.sin(yaw)
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 2], T[:, 3, 3] = x, y, 1.0, 1.0
    return T


def yaw_of(T: F64) -> F64:
    """Heading (N,) of the x axis of poses T (N, 4, 4) in the world x-y plane, radians."""
    return np.arctan2(T[..., 1, 0], T[..., 0, 0])


def interpolate(t: F64, T: F64, t_query: F64, *, tolerance_s: float = 0.0) -> F64:
    """Poses (K, 4, 4) at t_query (K,) on the SE(3) geodesic between the bracketing poses of (t (M,), T (M, 4, 4)).

    Constant body twist between consecutive poses (screw motion), the model
    kiss-icp uses for deskewing. A query outside [t[0] - tolerance, t[-1] + tolerance]
    is an InputError: extrapolating a trajectory is not interpolating it; inside the
    tolerance the end segment's twist is extended.
    """
    t = np.asarray(t, dtype=np.float64)
    t_query = np.atleast_1d(np.asarray(t_query, dtype=np.float64))
    if t.ndim != 1 or T.shape != (t.shape[0], 4, 4) or t.shape[0] == 0:
        raise InputError(f"interpolate: need t (M,) and T (M, 4, 4), got {t.shape} and {T.shape}")
    if t_query.size and (t_query.min() < t[0] - tolerance_s or t_query.max() > t[-1] + tolerance_s):
        raise InputError(
            f"interpolate: query times [{t_query.min():.3f}, {t_query.max():.3f}] s outside the trajectory "
            f"[{t[0]:.3f}, {t[-1]:.3f}] s (tolerance {tolerance_s} s)"
        )
    if t.shape[0] == 1:
        return np.repeat(T, t_query.shape[0], axis=0)
    if np.any(np.diff(t) <= 0):
        raise InputError("interpolate: trajectory times must be strictly increasing")
    i = np.clip(np.searchsorted(t, t_query, side="right") - 1, 0, t.shape[0] - 2)  # (K,)
    seg = np.unique(i)
    xi_seg = se3_log(inv(T[seg]) @ T[seg + 1])  # (S, 6): one log per segment, not per query
    xi = xi_seg[np.searchsorted(seg, i)]
    s = (t_query - t[i]) / (t[i + 1] - t[i])
    return T[i] @ se3_exp(s[:, None] * xi)


def twist_between(T_a: F64, T_b: F64, duration_s: float) -> F64:
    """Body twist per second (6,) = [v, w] that moves pose T_a (4, 4) to T_b (4, 4) in duration_s."""
    if duration_s <= 0:
        raise InputError(f"twist_between: duration must be > 0 s, got {duration_s}")
    return se3_log((inv(T_a) @ T_b)[None])[0] / duration_s
