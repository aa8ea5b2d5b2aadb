"""Similarity transforms between point sets: Umeyama, RANSAC over minimal sets, and the level prior.

- `umeyama`: least-squares similarity (Umeyama 1991, "Least-squares estimation of
  transformation parameters between two point patterns", IEEE PAMI 13(4)).
- `robust_sim3`: RANSAC over minimal sets of 3 points scored by MSAC (truncated
  squared residuals), then Umeyama refits on the inliers until the set is stable.
  pycolmap.estimate_sim3d_robust (LO-RANSAC) does the same for one scalar
  threshold; this one takes a per-point threshold (GNSS sigmas differ per fix)
  and weights the refit by 1 / threshold^2.
- `rotation_std`: the 1-sigma uncertainty of the fitted rotation about its worst
  axis, from the information matrix sum_i (|q_i|^2 I - q_i q_i^T) / sigma_i^2 of a
  small rotation applied to the centred target points q_i. A straight row puts the
  centres on a line and leaves the rotation about that line undetermined.
- `up_from_cameras` / `levelled_fit`: when GNSS cannot even tell up (a short
  straight survey whose vertical GNSS drift is as large as its travel), the model's
  up comes from the ground-robot prior alone (camera x axes and the direction of
  travel are horizontal), and GNSS gives heading, scale and position in 2-D.
- `level_about_axis`: resolve that rotation with the ground-robot prior that the
  cameras' x axes (image right) are horizontal (each camera's, least squares) and
  their y axes point down.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pycolmap
from numpy.typing import NDArray


@dataclass(frozen=True, eq=False)
class Similarity:
    """x_dst = scale * R @ x_src + t."""

    scale: float
    R: NDArray[np.float64]  # (3, 3)
    t: NDArray[np.float64]  # (3,)

    def apply(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Transform points (N, 3) -> (N, 3)."""
        return self.scale * np.asarray(points, dtype=np.float64) @ self.R.T + self.t

    def to_pycolmap(self) -> pycolmap.Sim3d:
        """The same transform as pycolmap.Sim3d (for Reconstruction.transform)."""
        return pycolmap.Sim3d(float(self.scale), pycolmap.Rotation3d(self.R), self.t.reshape(3, 1))

    def compose(self, inner: Similarity) -> Similarity:
        """self o inner: first `inner`, then self."""
        return Similarity(self.scale * inner.scale, self.R @ inner.R, self.scale * self.R @ inner.t + self.t)

    def inverse(self) -> Similarity:
        """The transform back: x_src = R^T (x_dst - t) / scale."""
        return Similarity(1.0 / self.scale, self.R.T, -self.R.T @ self.t / self.scale)

    @staticmethod
    def identity() -> Similarity:
        return Similarity(1.0, np.eye(3), np.zeros(3))


@dataclass(frozen=True, eq=False)
class RobustFit:
    """A robust similarity and how each point agrees with it."""

    transform: Similarity
    inliers: NDArray[np.bool_]  # (N,)
    residuals: NDArray[np.float64]  # (N,) |dst - T(src)|


def umeyama(src: NDArray[np.float64], dst: NDArray[np.float64], with_scale: bool = True,
            weights: NDArray[np.float64] | None = None, scale: float | None = None) -> Similarity:
    """Least-squares similarity dst ~ s R src + t from (N, 3) point pairs, N >= 3 (Umeyama 1991, eq. 40-42).

    `weights` (N,), e.g. 1 / sigma^2, make it the weighted least-squares fit.
    `scale`, when given, is held fixed (known from elsewhere, e.g. odometry):
    only R and t are fitted (the rotation does not depend on the scale).
    """
    src, dst = np.asarray(src, dtype=np.float64), np.asarray(dst, dtype=np.float64)
    w = np.ones(len(src)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    mu_s, mu_d = w @ src, w @ dst
    xs, xd = src - mu_s, dst - mu_d
    var_s = float(w @ (xs**2).sum(axis=1))
    cov = (xd * w[:, None]).T @ xs  # (3, 3)
    u, d, vt = np.linalg.svd(cov)
    signs = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        signs[2] = -1.0
    R = u @ np.diag(signs) @ vt
    if scale is None:
        scale = float((d * signs).sum() / var_s) if with_scale and var_s > 0 else 1.0
    return Similarity(float(scale), R, mu_d - scale * R @ mu_s)


def refit_given_rotation(src: NDArray[np.float64], dst: NDArray[np.float64], R: NDArray[np.float64],
                         weights: NDArray[np.float64] | None = None, scale: float | None = None) -> Similarity:
    """(Weighted) least-squares scale and translation of dst ~ s R src + t with R (and `scale`, if given) held fixed."""
    w = np.ones(len(src)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    mu_s, mu_d = w @ src, w @ dst
    xs, xd = (src - mu_s) @ R.T, dst - mu_d
    denom = float(w @ (xs**2).sum(axis=1))
    if scale is None:
        scale = float(w @ (xs * xd).sum(axis=1) / denom) if denom > 0 else 1.0
    return Similarity(float(scale), R, mu_d - scale * R @ mu_s)


def _residuals(fit: Similarity, src: NDArray[np.float64], dst: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.linalg.norm(fit.apply(src) - dst, axis=1)


def robust_sim3(src: NDArray[np.float64], dst: NDArray[np.float64], threshold: float | NDArray[np.float64],
                iterations: int = 500, seed: int = 0, min_inliers: int = 3) -> RobustFit | None:
    """RANSAC similarity dst ~ s R src + t, src/dst (N, 3), threshold scalar or (N,) in dst units.

    Minimal sets of 3 points are fitted with Umeyama and scored by MSAC; the best
    is refitted on its inliers until the inlier set stops changing. Returns None
    when fewer than `min_inliers` (>= 3) points agree.
    """
    src, dst = np.asarray(src, dtype=np.float64), np.asarray(dst, dtype=np.float64)
    n = len(src)
    thr = np.broadcast_to(np.asarray(threshold, dtype=np.float64), (n,))
    if n < max(3, min_inliers):
        return None
    rng = np.random.default_rng(seed)
    best_score, best_fit = np.inf, None
    trials = 1 if n == 3 else iterations
    for _ in range(trials):
        idx = np.arange(3) if n == 3 else rng.choice(n, size=3, replace=False)
        if np.ptp(src[idx], axis=0).max() == 0:  # identical points: no scale
            continue
        fit = umeyama(src[idx], dst[idx])
        if not np.isfinite(fit.scale) or fit.scale <= 0:
            continue
        score = float(np.minimum(_residuals(fit, src, dst) ** 2, thr**2).sum())
        if score < best_score:
            best_score, best_fit = score, fit
    if best_fit is None:
        return None
    fit, inliers = best_fit, _residuals(best_fit, src, dst) < thr
    for _ in range(10):
        if inliers.sum() < 3:
            return None
        fit = umeyama(src[inliers], dst[inliers], weights=1.0 / thr[inliers] ** 2)
        new = _residuals(fit, src, dst) < thr
        if np.array_equal(new, inliers):
            break
        inliers = new
    if inliers.sum() < max(3, min_inliers):
        return None
    return RobustFit(fit, inliers, _residuals(fit, src, dst))


def rotation_std(dst_points: NDArray[np.float64], sigma: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
    """1-sigma uncertainty (rad) of a similarity's rotation about its worst axis, and that axis (3,) in dst.

    dst_points (N, 3) are the fitted (target-frame) points, sigma (N,) their
    isotropic 1-sigma errors. The information of a small rotation w is
    J = sum_i (|q_i|^2 I - q_i q_i^T) / sigma_i^2 over the centred points q_i.
    """
    q = dst_points - dst_points.mean(axis=0)
    w = 1.0 / np.asarray(sigma, dtype=np.float64) ** 2
    J = (w * (q**2).sum(axis=1)).sum() * np.eye(3) - (q * w[:, None]).T @ q
    evals, evecs = np.linalg.eigh(J)
    lam = max(float(evals[0]), 1e-300)
    return float(1.0 / np.sqrt(lam)), evecs[:, 0]


def level_about_axis(R: NDArray[np.float64], axis: NDArray[np.float64], right_src: NDArray[np.float64],
                     down_src: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Rotate R (src -> dst, dst z up) about the dst `axis` so that the cameras' R @ right_src are horizontal (least
    squares) and their mean R @ down_src points down.

    right_src / down_src: (3,) or (N, 3), each camera's x (image right) and y (image down) axis in the source frame.
    Each camera is levelled, not their mean: on a serpentine survey the rows are driven both ways, their right axes
    cancel, and the mean left is the turns' (a two-row survey came out tilted 26 deg that way). Returns the
    corrected rotation, or None when the axis is nearly vertical (rotating about it cannot level anything).
    """
    a = axis / np.linalg.norm(axis)
    right = np.asarray(right_src, dtype=np.float64).reshape(-1, 3)
    V = (right / np.linalg.norm(right, axis=1, keepdims=True)) @ R.T  # (N, 3) in dst
    d = R @ np.asarray(down_src, dtype=np.float64).reshape(-1, 3).mean(axis=0)
    # z of Rot(a, th) v = A cos th + B sin th + C (Rodrigues), per camera; cost = sum of squares = u^T G u
    along = V @ a
    M = np.column_stack([V[:, 2] - a[2] * along, np.cross(a, V)[:, 2], a[2] * along])  # (N, 3)
    if abs(a[2]) > 0.9 or float(np.hypot(M[:, 0], M[:, 1]).max()) < 1e-9:
        return None
    G = M.T @ M
    theta = np.linspace(-np.pi, np.pi, 7201)[:-1]  # 0.05 deg steps, then a parabola through the best three
    u = np.stack([np.cos(theta), np.sin(theta), np.ones_like(theta)])
    cost = np.einsum("in,ij,jn->n", u, G, u)
    best: tuple[bool, float, NDArray[np.float64]] | None = None
    n = len(theta)
    for k in np.flatnonzero((cost <= np.roll(cost, 1)) & (cost < np.roll(cost, -1))):  # local minima (two, th and th + pi)
        c0, c1, c2 = cost[k - 1], cost[k], cost[(k + 1) % n]
        den = c0 - 2 * c1 + c2
        th = theta[k] + (0.5 * (c0 - c2) / den if den > 0 else 0.0) * (theta[1] - theta[0])
        for _ in range(4):  # Newton on cost(th) = u^T G u: exact to rounding
            u0 = np.array([np.cos(th), np.sin(th), 1.0])
            u1, u2 = np.array([-np.sin(th), np.cos(th), 0.0]), np.array([-np.cos(th), -np.sin(th), 0.0])
            curv = u2 @ G @ u0 + u1 @ G @ u1
            if curv <= 0:
                break
            th -= (u1 @ G @ u0) / curv
        Q = pycolmap.Rotation3d(a * th).matrix()
        key = (bool((Q @ d)[2] < 0), -float(c1), Q)
        if best is None or key[:2] > best[:2]:
            best = key
    if best is None:
        return None
    return best[2] @ R


def up_from_cameras(rots: NDArray[np.float64], centres: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """The model's up (3,) of a ground robot's cameras: the direction most nearly perpendicular to every camera x
    axis (image right: no roll) and to every step of the travel (flat ground), pointing against the cameras' mean y
    (image down). rots (K, 3, 3) camera-to-model, centres (K, 3). None when that direction is not determined."""
    right = rots[:, :, 0]
    steps = np.diff(centres, axis=0)
    length = np.linalg.norm(steps, axis=1)
    moving = length > 1e-6 * max(float(length.max(initial=0.0)), 1e-12)
    dirs = steps[moving] / length[moving, None]
    M = right.T @ right / max(len(right), 1) + (dirs.T @ dirs / len(dirs) if len(dirs) else 0.0)
    evals, evecs = np.linalg.eigh(M)
    if evals[1] < 1e-3 or evals[0] > 0.25 * evals[1]:  # two directions equally free (or none): no unique up
        return None
    up = evecs[:, 0]
    return -up if up @ rots[:, :, 1].mean(axis=0) > 0 else up


def levelled_fit(src: NDArray[np.float64], dst: NDArray[np.float64], up_src: NDArray[np.float64],
                 weights: NDArray[np.float64] | None = None, scale: float | None = None) -> Similarity:
    """dst ~ s R src + t with R @ up_src = +z: the rotation about z, the scale (unless given) and the horizontal
    translation from the horizontal coordinates (2-D weighted Umeyama), the height from the weighted mean."""
    u = up_src / np.linalg.norm(up_src)
    axis = np.cross(u, [0.0, 0.0, 1.0])
    angle = float(np.arctan2(np.linalg.norm(axis), u[2]))
    R0 = pycolmap.Rotation3d(axis / np.linalg.norm(axis) * angle).matrix() if np.linalg.norm(axis) > 1e-12 else (
        np.eye(3) if u[2] > 0 else np.diag([1.0, -1.0, -1.0]))
    p = np.asarray(src, dtype=np.float64) @ R0.T
    q = np.asarray(dst, dtype=np.float64)
    w = np.ones(len(p)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    mp, mq = w @ p[:, :2], w @ q[:, :2]
    a, b = p[:, :2] - mp, q[:, :2] - mq
    C = (b * w[:, None]).T @ a  # 2 x 2 cross-covariance
    yaw = float(np.arctan2(C[1, 0] - C[0, 1], C[0, 0] + C[1, 1]))
    c, s_ = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    if scale is None:
        var = float(w @ (a**2).sum(axis=1))
        scale = float((C[0, 0] + C[1, 1]) * c + (C[1, 0] - C[0, 1]) * s_) / var if var > 0 else 1.0
    R = Rz @ R0
    t = np.empty(3)
    t[:2] = mq - scale * (Rz[:2, :2] @ mp)
    t[2] = float(w @ (q[:, 2] - scale * p[:, 2]))
    return Similarity(float(scale), R, t)
