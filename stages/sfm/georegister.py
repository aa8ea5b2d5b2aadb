"""Georegistration: the SfM model -> field ENU (metres) by a robust Sim3 to GNSS, or metric scale from odometry.

GNSS (already in ENU, pipeline.geodesy.LocalFrame) is interpolated linearly at
each registered keyframe's time; keyframes in a GNSS dropout (bracketing fixes
more than 2 * gnss_max_gap_s apart) or outside the track get no position. A
robust Sim3 camera centres -> ENU is fitted (sim3.robust_sim3: RANSAC over
minimal sets + Umeyama on the inliers; inlier when the residual is below
gnss_inlier_sigmas * sigma, so GNSS jumps on re-acquisition are rejected) and
applied with `pycolmap.Reconstruction.transform(pycolmap.Sim3d)`.

Along a straight row the centres lie on a line and GNSS cannot fix the rotation
about it; the level prior (sim3.level_about_axis) then assumes the camera has
no roll (ground robot). Lever arm: GNSS measures the antenna, not the camera;
with `lever_arm_cam` (camera -> antenna offset in the camera frame, metres,
from the rig) the targets are corrected to camera centres using the fitted
orientations; without it the offset (typically 0.2-1 m on a robot) is ignored
and ends up in the residuals.

Without GNSS nothing is invented: the model is left in SfM units and flagged
`georegistered=False, metric=False`. `odometry_scale` gives metric scale (not
position) from wheel-odometry path length between keyframes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pycolmap
from numpy.typing import NDArray

from stages.sfm.config import SfmConfig
from stages.sfm.sim3 import Similarity, level_about_axis, refit_given_rotation, robust_sim3, rotation_std, umeyama


@dataclass(eq=False)
class GeoregResult:
    """How the model was put into metres / ENU, and how well the keyframes agree with GNSS."""

    georegistered: bool
    metric: bool
    source: str  # "gnss", "odometry" or "none"
    transform: Similarity | None = None  # old model frame -> new (ENU for gnss)
    residuals_m: dict[str, float] = field(default_factory=dict)  # keyframe name -> |centre - GNSS| (m)
    inliers: dict[str, bool] = field(default_factory=dict)  # keyframe name -> inlier of the Sim3
    n_registered: int = 0
    level_prior_used: bool = False
    rotation_std_deg: float | None = None  # GNSS-only 1-sigma of the worst rotation axis
    scale_rel_std: float | None = None  # 1-sigma relative uncertainty of the scale
    warnings: list[str] = field(default_factory=list)

    @property
    def scale(self) -> float | None:
        return self.transform.scale if self.transform is not None else None

    def _stat(self, fn: str) -> float | None:
        r = np.array(list(self.residuals_m.values()))
        if not r.size:
            return None
        return float({"median": np.median(r), "rms": np.sqrt((r**2).mean()), "max": r.max()}[fn])

    @property
    def residual_median_m(self) -> float | None:
        return self._stat("median")

    @property
    def residual_rms_m(self) -> float | None:
        return self._stat("rms")

    @property
    def residual_max_m(self) -> float | None:
        return self._stat("max")

    @property
    def inlier_fraction(self) -> float | None:
        return float(np.mean(list(self.inliers.values()))) if self.inliers else None

    def report(self) -> dict[str, object]:
        def r(x: float | None, nd: int = 4) -> float | None:
            return None if x is None else round(x, nd)
        return {"georegistered": self.georegistered, "metric": self.metric, "source": self.source,
                "scale": r(self.scale, 6), "registered": self.n_registered, "with_reference": len(self.residuals_m),
                "residual_median_m": r(self.residual_median_m), "residual_rms_m": r(self.residual_rms_m),
                "residual_max_m": r(self.residual_max_m), "inlier_fraction": r(self.inlier_fraction),
                "level_prior_used": self.level_prior_used, "rotation_std_deg": r(self.rotation_std_deg, 3),
                "scale_rel_std": r(self.scale_rel_std), "warnings": list(self.warnings)}


def _cameras(rec: pycolmap.Reconstruction) -> tuple[list[str], NDArray[np.float64], NDArray[np.float64]]:
    """Registered names, camera centres (K, 3) and camera-to-world rotations (K, 3, 3)."""
    names, centres, rots = [], [], []
    for image_id in rec.reg_image_ids():
        image = rec.image(image_id)
        names.append(image.name)
        centres.append(image.projection_center())
        rots.append(image.cam_from_world().rotation.matrix().T)
    return names, np.array(centres, dtype=np.float64).reshape(-1, 3), np.array(rots, dtype=np.float64).reshape(-1, 3, 3)


def interpolate_track(t: NDArray[np.float64], track_t: NDArray[np.float64], values: NDArray[np.float64],
                      max_gap_s: float) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Linear interpolation of values (N, D) at times t (K,); valid where bracketed by fixes <= 2 * max_gap_s apart."""
    order = np.argsort(track_t)
    tt, vv = track_t[order], values[order].reshape(len(order), -1)
    if len(tt) < 2:
        exact1 = np.isin(t, tt)
        return np.repeat(vv[:1], len(t), axis=0) if len(tt) else np.full((len(t), vv.shape[1]), np.nan), exact1
    j = np.clip(np.searchsorted(tt, t), 1, len(tt) - 1)
    t0, t1 = tt[j - 1], tt[j]
    w = np.where(t1 > t0, (t - t0) / np.where(t1 > t0, t1 - t0, 1.0), 0.0)
    out = vv[j - 1] * (1 - w)[:, None] + vv[j] * w[:, None]
    valid = (t >= tt[0]) & (t <= tt[-1]) & (t1 - t0 <= 2 * max_gap_s)
    exact = np.isin(t, tt)  # a keyframe at a fix's time (e.g. EXIF GPS of photos)
    return out, valid | exact


def not_georegistered(rec: pycolmap.Reconstruction, why: str) -> GeoregResult:
    """The honest answer without a reference: SfM units, arbitrary frame."""
    return GeoregResult(False, False, "none", n_registered=rec.num_reg_images(),
                        warnings=[f"{why}: model left in arbitrary SfM units and frame (not metric, not georegistered)"])


def georegister(reconstruction: pycolmap.Reconstruction, image_times: Mapping[str, float],
                gnss_t: NDArray[np.float64] | None, gnss_enu: NDArray[np.float64] | None,
                gnss_sigma: float | NDArray[np.float64] | None, config: SfmConfig,
                lever_arm_cam: NDArray[np.float64] | None = None) -> GeoregResult:
    """Fit and apply (in place) the robust Sim3 model -> ENU; gnss_t (N,), gnss_enu (N, 3), gnss_sigma m or (N,)."""
    if gnss_t is None or gnss_enu is None or len(gnss_t) == 0:
        return not_georegistered(reconstruction, "no GNSS")
    names, centres, rots = _cameras(reconstruction)
    known = [i for i, n in enumerate(names) if n in image_times]
    times = np.array([image_times[names[i]] for i in known], dtype=np.float64)
    t_fix = np.asarray(gnss_t, dtype=np.float64)
    sig = np.broadcast_to(np.asarray(config.gnss_default_sigma_m if gnss_sigma is None else gnss_sigma, float), t_fix.shape)
    sig = np.where(np.isfinite(sig) & (sig > 0), sig, config.gnss_default_sigma_m)
    track = np.column_stack([np.asarray(gnss_enu, dtype=np.float64).reshape(-1, 3), sig])
    values, valid = interpolate_track(times, t_fix, track, config.gnss_max_gap_s)
    idx = np.array(known, dtype=int)[valid]
    target, sigma = values[valid, :3], values[valid, 3]
    result = GeoregResult(False, False, "none", n_registered=len(names))
    if len(idx) < config.georeg_min_inliers:
        return not_georegistered(reconstruction, f"only {len(idx)} registered keyframes have a GNSS position")
    thr = config.gnss_inlier_sigmas * sigma
    arm = 0.0 if lever_arm_cam is None else 2.0 * float(np.linalg.norm(lever_arm_cam))  # uncorrected at first
    fit = robust_sim3(centres[idx], target, thr + arm, config.georeg_ransac_iterations, config.random_seed,
                      config.georeg_min_inliers)
    if fit is None:
        return not_georegistered(reconstruction, f"no Sim3 agrees with >= {config.georeg_min_inliers} of {len(idx)} GNSS positions")
    transform, inl = fit.transform, fit.inliers
    std, axis = rotation_std(transform.apply(centres[idx][inl]), sigma[inl])  # fitted, not noisy, geometry
    result.rotation_std_deg = float(min(np.degrees(std), 180.0))  # 180: not observable at all
    use_level = config.level_prior == "always" or (
        config.level_prior == "auto" and result.rotation_std_deg > config.max_rotation_uncertainty_deg)
    for _ in range(6 if lever_arm_cam is not None else 2 if use_level else 1):  # fixed point: pose <-> arm, inliers
        goal = target
        if lever_arm_cam is not None:  # GNSS = camera centre + R_enu_cam @ lever arm
            goal = target - np.einsum("ij,kjl,l->ki", transform.R, rots[idx], np.asarray(lever_arm_cam, float))
        if use_level:
            right, down = rots[idx][inl, :, 0].mean(axis=0), rots[idx][inl, :, 1].mean(axis=0)
            levelled = level_about_axis(transform.R, axis, right, down)
            if levelled is None:
                result.warnings.append("level prior not applicable (worst axis near vertical); rotation from GNSS only")
                use_level = False
            else:
                transform = refit_given_rotation(centres[idx][inl], goal[inl], levelled, 1.0 / sigma[inl] ** 2)
                result.level_prior_used = True
        if not use_level:
            if lever_arm_cam is not None:
                transform = umeyama(centres[idx][inl], goal[inl], weights=1.0 / sigma[inl] ** 2)
        res = np.linalg.norm(transform.apply(centres[idx]) - goal, axis=1)
        inl = res < thr
        if inl.sum() < config.georeg_min_inliers:
            return not_georegistered(reconstruction, "the levelled / lever-arm Sim3 keeps too few GNSS inliers")
    reconstruction.transform(transform.to_pycolmap())
    fitted = transform.apply(centres[idx][inl])
    q = fitted - fitted.mean(axis=0)
    result.scale_rel_std = float(1.0 / np.sqrt(((q**2).sum(axis=1) / sigma[inl] ** 2).sum()))
    result.georegistered = result.metric = True
    result.source, result.transform = "gnss", transform
    result.residuals_m = {names[i]: float(r) for i, r in zip(idx, res)}
    result.inliers = {names[i]: bool(b) for i, b in zip(idx, inl)}
    if result.level_prior_used:
        result.warnings.append(f"GNSS leaves the rotation uncertain ({result.rotation_std_deg:.1f} deg about "
                               f"{np.round(axis, 2).tolist()}): levelled with the no-roll camera prior")
    if result.scale_rel_std > 0.05:
        result.warnings.append(f"scale uncertain: {result.scale_rel_std:.0%} (1 sigma), the track is short for its GNSS noise")
    if inl.mean() < 0.5:
        result.warnings.append(f"only {inl.sum()} of {len(inl)} keyframes agree with GNSS")
    if len(idx) < len(names):
        result.warnings.append(f"{len(names) - len(idx)} registered keyframes have no GNSS position (gap or no time)")
    return result


def odometry_scale(reconstruction: pycolmap.Reconstruction, image_times: Mapping[str, float],
                   odom_t: NDArray[np.float64], odom_distance_m: NDArray[np.float64], config: SfmConfig,
                   min_segment_m: float = 0.05) -> GeoregResult:
    """Metric scale (in place) from wheel odometry: cumulative path length odom_distance_m (N,) at odom_t (N,).

    Each pair of consecutive registered keyframes gives a ratio odometry
    distance / SfM distance; ratios beyond 3 robust sigmas (wheel slip) are
    dropped and the scale is the ratio of the kept sums. Not georegistered.
    """
    names, centres, _ = _cameras(reconstruction)
    have = [i for i in range(len(names)) if names[i] in image_times]
    have.sort(key=lambda i: image_times[names[i]])
    times = np.array([image_times[names[i]] for i in have], dtype=np.float64)
    dist, valid = interpolate_track(times, np.asarray(odom_t, float), np.asarray(odom_distance_m, float), config.gnss_max_gap_s)
    d_odo = np.diff(dist[:, 0])
    d_sfm = np.linalg.norm(np.diff(centres[have], axis=0), axis=1) if have else np.zeros(0)
    ok = valid[1:] & valid[:-1] & (d_odo > min_segment_m) & (d_sfm > 0)
    if ok.sum() < 2:
        return not_georegistered(reconstruction, f"only {int(ok.sum())} keyframe segments with odometry motion")
    ratio = d_odo[ok] / d_sfm[ok]
    med = float(np.median(ratio))
    mad = 1.4826 * float(np.median(np.abs(ratio - med)))
    keep = np.abs(ratio - med) <= max(3 * mad, 1e-3 * med)
    scale = float(d_odo[ok][keep].sum() / d_sfm[ok][keep].sum())
    transform = Similarity(scale, np.eye(3), np.zeros(3))
    reconstruction.transform(transform.to_pycolmap())
    seg = [names[have[k + 1]] for k in np.flatnonzero(ok)]
    res = np.abs(scale * d_sfm[ok] - d_odo[ok])
    return GeoregResult(False, True, "odometry", transform, {n: float(r) for n, r in zip(seg, res)},
                        {n: bool(b) for n, b in zip(seg, keep)}, len(names),
                        scale_rel_std=float(np.std(ratio[keep]) / np.sqrt(keep.sum()) / med) if keep.sum() > 1 else None,
                        warnings=["metric scale from wheel odometry; not georegistered (no GNSS): frame is arbitrary"])
