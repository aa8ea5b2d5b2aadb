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
from stages.sfm.sim3 import (Similarity, level_about_axis, levelled_fit, refit_given_rotation, robust_sim3, rotation_std,
                              umeyama, up_from_cameras)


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
    gnss_tilt_deg: float | None = None  # angle between the GNSS fit's up of the cameras and ENU up (auto level prior)
    scale_rel_std: float | None = None  # 1-sigma relative uncertainty of the scale
    scale_source: str | None = None  # "gnss" or "odometry": where the metric scale came from
    gnss_scale: float | None = None  # the scale GNSS alone gives (diagnostic when odometry sets it)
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
                "gnss_tilt_deg": r(self.gnss_tilt_deg, 3),
                "scale_rel_std": r(self.scale_rel_std), "scale_source": self.scale_source,
                "gnss_scale": r(self.gnss_scale, 6), "warnings": list(self.warnings)}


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
                lever_arm_cam: NDArray[np.float64] | None = None, odom_t: NDArray[np.float64] | None = None,
                odom_xy: NDArray[np.float64] | None = None, odom_distance_m: NDArray[np.float64] | None = None,
                base_in_cam: NDArray[np.float64] | None = None) -> GeoregResult:
    """Fit and apply (in place) the robust Sim3 model -> ENU; gnss_t (N,), gnss_enu (N, 3), gnss_sigma m or (N,).

    With wheel odometry (odom_t and odom_xy (M, 2) or odom_distance_m (M,)) and config.scale_source "auto" or
    "odometry", the scale is fixed from odometry (odometry_ratio) and GNSS gives only rotation and translation: a
    slowly varying GNSS bias is correlated along the track and a free Sim3 scale absorbs it (on a field of some ten
    metres with standard GNSS, tens of percent), while wheel odometry's distances are metric to about a percent.
    """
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
    fixed_scale: float | None = None
    result.gnss_scale, result.scale_source = float(transform.scale), "gnss"
    if config.scale_source != "gnss" and odom_t is not None and (odom_xy is not None or odom_distance_m is not None):
        odo = odometry_ratio(names, centres, rots, image_times, odom_t, odom_distance_m, config, odom_xy, base_in_cam)
        if odo is not None:
            fixed_scale, result.scale_source = odo.scale, "odometry"
            odo_rel_std = odo.rel_std
            transform = umeyama(centres[idx][inl], target[inl], weights=1.0 / sigma[inl] ** 2, scale=fixed_scale)
        else:
            result.warnings.append("odometry gives no scale (too few keyframe segments with motion): scale from GNSS")
    if fixed_scale is None and config.scale_source == "odometry":
        result.warnings.append("scale_source is odometry but there is no usable odometry: scale from GNSS")
    std, axis = rotation_std(transform.apply(centres[idx][inl]), sigma[inl])  # fitted, not noisy, geometry
    result.rotation_std_deg = float(min(np.degrees(std), 180.0))  # 180: not observable at all
    use_level = config.level_prior == "always" or (
        config.level_prior == "auto" and result.rotation_std_deg > config.max_rotation_uncertainty_deg)
    level_reason = (f"GNSS leaves the rotation uncertain ({result.rotation_std_deg:.1f} deg about "
                    f"{np.round(axis, 2).tolist()})")
    if config.level_prior == "auto" and not use_level:
        # rotation_std assumes independent fixes; GNSS bias wanders slowly, so on a small field its height can tilt
        # the fit far more than that figure says (six lanes of 4 m: 1.9 deg "std", 24.5 deg tilted). A ground robot's
        # cameras tell up within the ground's slope: when the GNSS fit disagrees by more, the cameras decide up.
        up_cam = up_from_cameras(rots[idx][inl], centres[idx][inl])
        if up_cam is not None:
            up_fit = transform.R @ up_cam
            result.gnss_tilt_deg = float(np.degrees(np.arccos(np.clip(up_fit[2] / np.linalg.norm(up_fit), -1.0, 1.0))))
            if result.gnss_tilt_deg > config.max_level_disagreement_deg:
                use_level = True
                level_reason = (f"GNSS tilts the cameras' up {result.gnss_tilt_deg:.1f} deg from ENU up, more than "
                                f"max_level_disagreement_deg {config.max_level_disagreement_deg:g} (correlated GNSS "
                                "height bias)")
    for _ in range(6 if lever_arm_cam is not None else 2 if use_level or fixed_scale is not None else 1):  # fixed point: pose <-> arm, inliers
        goal = target
        if lever_arm_cam is not None:  # GNSS = camera centre + R_enu_cam @ lever arm
            goal = target - np.einsum("ij,kjl,l->ki", transform.R, rots[idx], np.asarray(lever_arm_cam, float))
        if use_level:
            up_src = up_from_cameras(rots[idx][inl], centres[idx][inl])
            levelled = None if up_src is not None else level_about_axis(transform.R, axis, rots[idx][inl, :, 0],
                                                                        rots[idx][inl, :, 1])
            if up_src is not None:
                # the ground-robot prior decides up (camera x axes and travel horizontal), GNSS the rest in 2-D: a
                # short straight track whose vertical GNSS drift rivals its travel was fitted 82 deg tilted, with
                # its worst axis vertical, and levelling the roll about that axis cannot fix a tilted track
                transform = levelled_fit(centres[idx][inl], goal[inl], up_src, 1.0 / sigma[inl] ** 2, scale=fixed_scale)
                result.level_prior_used = True
            elif levelled is None:
                result.warnings.append("level prior not applicable (worst axis near vertical); rotation from GNSS only")
                use_level = False
            else:
                transform = refit_given_rotation(centres[idx][inl], goal[inl], levelled, 1.0 / sigma[inl] ** 2,
                                                 scale=fixed_scale)
                result.level_prior_used = True
        if not use_level:
            if lever_arm_cam is not None or fixed_scale is not None:
                transform = umeyama(centres[idx][inl], goal[inl], weights=1.0 / sigma[inl] ** 2, scale=fixed_scale)
        res = np.linalg.norm(transform.apply(centres[idx]) - goal, axis=1)
        inl = res < thr
        if inl.sum() < config.georeg_min_inliers:
            return not_georegistered(reconstruction, "the levelled / lever-arm Sim3 keeps too few GNSS inliers")
    reconstruction.transform(transform.to_pycolmap())
    fitted = transform.apply(centres[idx][inl])
    q = fitted - fitted.mean(axis=0)
    # white-noise figure for GNSS: a correlated bias makes the true uncertainty larger (see gnss_scale vs odometry)
    result.scale_rel_std = float(1.0 / np.sqrt(((q**2).sum(axis=1) / sigma[inl] ** 2).sum()))
    if fixed_scale is not None:
        result.scale_rel_std = odo_rel_std
        if abs(result.gnss_scale / fixed_scale - 1.0) > 0.05:
            result.warnings.append(f"GNSS alone would scale the model by {result.gnss_scale / fixed_scale:.3f} x the "
                                   "odometry scale (correlated GNSS bias); the odometry scale is used")
    result.georegistered = result.metric = True
    result.source, result.transform = "gnss", transform
    result.residuals_m = {names[i]: float(r) for i, r in zip(idx, res)}
    result.inliers = {names[i]: bool(b) for i, b in zip(idx, inl)}
    if result.level_prior_used:
        result.warnings.append(f"{level_reason}: levelled with the ground-robot prior (no camera roll, level travel)")
    if result.scale_rel_std is not None and result.scale_rel_std > 0.05:
        result.warnings.append(f"scale uncertain: {result.scale_rel_std:.0%} (1 sigma), the track is short for its GNSS noise")
    if inl.mean() < 0.5:
        result.warnings.append(f"only {inl.sum()} of {len(inl)} keyframes agree with GNSS")
    if len(idx) < len(names):
        result.warnings.append(f"{len(names) - len(idx)} registered keyframes have no GNSS position (gap or no time)")
    return result


@dataclass(eq=False)
class OdometryRatio:
    """Metric scale of the model from wheel odometry (odometry distance / SfM distance over keyframe segments)."""

    scale: float
    rel_std: float | None
    segments: list[str]  # the later keyframe of each segment used
    residuals_m: NDArray[np.float64]  # |scale * d_sfm - d_odo| per segment (m)
    keep: NDArray[np.bool_]  # segment kept (not wheel slip)


def odometry_ratio(names: list[str], centres: NDArray[np.float64], rots: NDArray[np.float64],
                   image_times: Mapping[str, float], odom_t: NDArray[np.float64], odom_distance_m: NDArray[np.float64] | None,
                   config: SfmConfig, odom_xy: NDArray[np.float64] | None = None,
                   base_in_cam: NDArray[np.float64] | None = None, min_segment_m: float = 0.05) -> OdometryRatio | None:
    """Scale from odometry between consecutive registered keyframes; None with fewer than 2 usable segments.

    With odom_xy (N, 2) the odometry distance of a segment is the chord |xy(t1) - xy(t0)| (heading drift does not change
    a short chord; the arc length would be longer than the SfM chord in turns), else the difference of the cumulative
    path length odom_distance_m (N,). With base_in_cam (3,) (base_link origin in the camera frame, metres) the SfM
    segment is measured between base_link positions, which is what wheel odometry measures (the camera, ahead of the
    axle, sweeps a longer path in turns); the metric offset needs the scale, so it is a fixed point.
    """
    have = [i for i in range(len(names)) if names[i] in image_times]
    have.sort(key=lambda i: image_times[names[i]])
    if len(have) < 3:
        return None
    times = np.array([image_times[names[i]] for i in have], dtype=np.float64)
    odom_t = np.asarray(odom_t, float)
    if odom_xy is not None:
        xy, valid = interpolate_track(times, odom_t, np.asarray(odom_xy, float).reshape(-1, 2), config.gnss_max_gap_s)
        d_odo = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    elif odom_distance_m is not None:
        dist, valid = interpolate_track(times, odom_t, np.asarray(odom_distance_m, float), config.gnss_max_gap_s)
        d_odo = np.diff(dist[:, 0])
    else:
        return None
    c, r = centres[have], rots[have]

    def sfm_segments(scale: float) -> NDArray[np.float64]:
        p = c if base_in_cam is None else c + np.einsum("kij,j->ki", r, np.asarray(base_in_cam, float)) / scale
        return np.linalg.norm(np.diff(p, axis=0), axis=1)

    scale, keep, ok, d_sfm = 1.0, None, None, sfm_segments(1.0) if base_in_cam is None else None
    for it in range(1 if base_in_cam is None else 6):
        if base_in_cam is not None:
            d_sfm = sfm_segments(scale) if it else np.linalg.norm(np.diff(c, axis=0), axis=1)
        assert d_sfm is not None
        ok = valid[1:] & valid[:-1] & (d_odo > min_segment_m) & (d_sfm > 0)
        if ok.sum() < 2:
            return None
        ratio = d_odo[ok] / d_sfm[ok]
        med = float(np.median(ratio))
        mad = 1.4826 * float(np.median(np.abs(ratio - med)))
        keep = np.abs(ratio - med) <= max(3 * mad, 1e-3 * med)
        scale = float(d_odo[ok][keep].sum() / d_sfm[ok][keep].sum())
    assert keep is not None and ok is not None and d_sfm is not None
    ratio = d_odo[ok] / d_sfm[ok]
    seg = [names[have[k + 1]] for k in np.flatnonzero(ok)]
    rel_std = float(np.std(ratio[keep]) / np.sqrt(keep.sum()) / scale) if keep.sum() > 1 else None
    return OdometryRatio(scale, rel_std, seg, np.abs(scale * d_sfm[ok] - d_odo[ok]), keep)


def odometry_scale(reconstruction: pycolmap.Reconstruction, image_times: Mapping[str, float],
                   odom_t: NDArray[np.float64], odom_distance_m: NDArray[np.float64] | None, config: SfmConfig,
                   min_segment_m: float = 0.05, odom_xy: NDArray[np.float64] | None = None,
                   base_in_cam: NDArray[np.float64] | None = None) -> GeoregResult:
    """Metric scale (in place) from wheel odometry: cumulative path length odom_distance_m (N,) (or positions odom_xy
    (N, 2)) at odom_t (N,).

    Each pair of consecutive registered keyframes gives a ratio odometry
    distance / SfM distance; ratios beyond 3 robust sigmas (wheel slip) are
    dropped and the scale is the ratio of the kept sums (see odometry_ratio). Not georegistered.
    """
    names, centres, rots = _cameras(reconstruction)
    fit = odometry_ratio(names, centres, rots, image_times, odom_t, odom_distance_m, config, odom_xy, base_in_cam,
                         min_segment_m)
    if fit is None:
        return not_georegistered(reconstruction, "fewer than 2 keyframe segments with odometry motion")
    transform = Similarity(fit.scale, np.eye(3), np.zeros(3))
    reconstruction.transform(transform.to_pycolmap())
    return GeoregResult(False, True, "odometry", transform, {n: float(r) for n, r in zip(fit.segments, fit.residuals_m)},
                        {n: bool(b) for n, b in zip(fit.segments, fit.keep)}, len(names), scale_rel_std=fit.rel_std,
                        warnings=["metric scale from wheel odometry; not georegistered (no GNSS): frame is arbitrary"])
