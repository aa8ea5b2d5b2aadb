"""Ground plane of the mesh grid, fitted to the keyframe positions (seed 000 §III.B).

Seed 000 starts meshing with "surface matching onto the keyframe coordinates":
the keyframes are captured at a vertical height with small variance (assumption
2), so they lie close to a plane parallel to the ground, and its normal is the
"up" of the mesh. We fit it robustly: RANSAC over 3-point planes (relocalisation
glitches and a robot climbing onto a headland bank are outliers), then a
least-squares refit (SVD) on the inliers, repeated until the inlier set is
stable. The normal is oriented to have a positive ENU up component.

When the keyframes lie on one straight line the tilt about that line is not
observable; then the normal is ENU up (the poses are georeferenced, so ENU up
is the best prior) and `degenerate` is set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError
from stages.grid.config import GridConfig

UP: NDArray[np.float64] = np.array([0.0, 0.0, 1.0])  # (3,) ENU up


@dataclass(frozen=True, eq=False)
class PlaneFit:
    """The plane dot(normal, p) = offset (ENU metres) and how well the keyframes fit it."""

    normal: NDArray[np.float64]  # (3,) unit, normal[2] > 0
    offset_m: float  # dot(normal, p) of points on the plane
    inliers: NDArray[np.bool_]  # (N,) keyframes within plane_inlier_m of the plane
    inlier_fraction: float
    rms_m: float  # RMS distance of the inliers to the plane
    degenerate: bool  # True when the tilt was unobservable and ENU up was used

    @property
    def tilt_deg(self) -> float:
        """Angle between the plane normal and ENU up, degrees."""
        return float(np.degrees(np.arccos(np.clip(self.normal[2], -1.0, 1.0))))

    def distances(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Signed distances (N,) of points (N, 3) to the plane, positive above."""
        return np.asarray(points, dtype=np.float64) @ self.normal - self.offset_m

    def as_report(self) -> dict[str, float | bool | list[float]]:
        return {
            "normal": [float(v) for v in self.normal],
            "offset_m": self.offset_m,
            "tilt_deg": self.tilt_deg,
            "inlier_fraction": self.inlier_fraction,
            "rms_m": self.rms_m,
            "degenerate": self.degenerate,
        }


def _as_points(points: NDArray[np.float64], what: str) -> NDArray[np.float64]:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0:
        raise InputError(f"{what}: expected keyframe positions of shape (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError(f"{what}: keyframe positions contain NaN or infinity")
    return p


def _lsq_plane(p: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """Total least-squares plane of points (K, 3), K >= 3: (unit normal with n_z >= 0, offset)."""
    c = p.mean(axis=0)  # (3,)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    n = vt[2] if vt[2, 2] >= 0 else -vt[2]
    return n, float(n @ c)


def _finish(p: NDArray[np.float64], n: NDArray[np.float64], d: float, thr: float, degenerate: bool) -> PlaneFit:
    dist = np.abs(p @ n - d)  # (N,)
    inl = dist < thr
    rms = float(np.sqrt(np.mean(dist[inl] ** 2))) if inl.any() else float("nan")
    return PlaneFit(n, d, inl, float(inl.mean()), rms, degenerate)


def fit_ground_plane(points: NDArray[np.float64], config: GridConfig) -> PlaneFit:
    """RANSAC + least-squares plane of the keyframe positions (N, 3) in field ENU.

    Raises InputError when the fitted normal tilts more than `max_tilt_deg` from
    ENU up: the poses would not be gravity aligned and a map-view grid would be
    meaningless.
    """
    p = _as_points(points, "fit_ground_plane")
    thr = config.plane_inlier_m
    cross = 0.0  # extent across the main horizontal direction of the keyframes, metres
    if len(p) >= 3:
        centred = p[:, :2] - p[:, :2].mean(axis=0)  # (N, 2)
        minor = np.linalg.svd(centred, full_matrices=False)[2][1]  # (2,)
        cross = float(np.ptp(centred @ minor))
    if len(p) < 3 or cross < config.plane_min_spread_m:
        # a line (or a point): tilt about it unknown; the height is the median one
        return _finish(p, UP.copy(), float(np.median(p[:, 2])), thr, True)

    rng = np.random.default_rng(config.plane_seed)
    best_n, best_d, best_count = UP.copy(), float(np.median(p[:, 2])), -1
    for _ in range(config.plane_ransac_iterations):
        a, b, c = p[rng.choice(len(p), size=3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n = n / norm if n[2] >= 0 else -n / norm
        d = float(n @ a)
        count = int(np.count_nonzero(np.abs(p @ n - d) < thr))
        if count > best_count:
            best_n, best_d, best_count = n, d, count

    n, d = best_n, best_d
    inl = np.abs(p @ n - d) < thr
    for _ in range(10):  # refit on the inliers until the inlier set stops changing
        if np.count_nonzero(inl) < 3:
            break
        n, d = _lsq_plane(p[inl])
        new = np.abs(p @ n - d) < thr
        if np.array_equal(new, inl):
            break
        inl = new
    fit = _finish(p, n, d, thr, False)
    if fit.tilt_deg > config.max_tilt_deg:
        raise InputError(
            f"fit_ground_plane: the keyframes' plane tilts {fit.tilt_deg:.1f} deg from ENU up, more than "
            f"grid.max_tilt_deg = {config.max_tilt_deg}; are the poses gravity aligned?"
        )
    return fit
