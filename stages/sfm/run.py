"""Thin adapter (CONVENTIONS §3): keyframes + GNSS/odometry -> georegistered SfM model and one report."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline.types import Calibration
from stages.sfm.config import SfmConfig
from stages.sfm.drift import correct_scale_drift
from stages.sfm.georegister import GeoregResult, georegister, interpolate_track, not_georegistered, odometry_scale
from stages.sfm.io import Keyframes
from stages.sfm.reconstruct import SfmModel, reconstruct


@dataclass(eq=False)
class SfmRun:
    model: SfmModel
    georeg: GeoregResult

    def report(self) -> dict[str, object]:
        return {**self.model.report, "georegistration": self.georeg.report(),
                "warnings": self.model.warnings + self.georeg.warnings}


def keyframe_priors(keyframes: Keyframes, config: SfmConfig, gnss_t: NDArray[np.float64] | None = None,
                    gnss_enu: NDArray[np.float64] | None = None, gnss_sigma: float | NDArray[np.float64] | None = None
                    ) -> tuple[dict[str, NDArray[np.float64]] | None, dict[str, float]]:
    """GNSS interpolated at each keyframe's time (name -> ENU (3,)) and its sigma: the spatial-matching priors."""
    if gnss_t is None or gnss_enu is None or not len(gnss_t):
        return None, {}
    t = np.array([keyframes.times[n] for n in keyframes.names])
    sig = np.broadcast_to(np.asarray(config.gnss_default_sigma_m if gnss_sigma is None else gnss_sigma, float),
                          np.shape(gnss_t))
    vals, ok = interpolate_track(t, np.asarray(gnss_t, float), np.column_stack([gnss_enu, sig]), config.gnss_max_gap_s)
    positions = {n: vals[i, :3] for i, n in enumerate(keyframes.names) if ok[i]}
    sigmas = {n: float(vals[i, 3]) if np.isfinite(vals[i, 3]) else config.gnss_default_sigma_m
              for i, n in enumerate(keyframes.names) if ok[i]}
    return positions, sigmas


def scale_and_georegister(model: SfmModel, keyframes: Keyframes, config: SfmConfig,
                          gnss_t: NDArray[np.float64] | None = None, gnss_enu: NDArray[np.float64] | None = None,
                          gnss_sigma: float | NDArray[np.float64] | None = None,
                          lever_arm_cam: NDArray[np.float64] | None = None, odom_t: NDArray[np.float64] | None = None,
                          odom_distance_m: NDArray[np.float64] | None = None, odom_xy: NDArray[np.float64] | None = None,
                          base_in_cam: NDArray[np.float64] | None = None) -> SfmRun:
    """The model's scale drift corrected by odometry, then georegistered to GNSS, else odometry-scaled, else flagged."""
    rec = model.reconstruction
    if config.drift_correction and odom_t is not None and (odom_xy is not None or odom_distance_m is not None):
        model.report["drift_correction"] = correct_scale_drift(rec, keyframes.times, odom_t, odom_xy, odom_distance_m,
                                                               config, base_in_cam)
    if gnss_t is not None and gnss_enu is not None and keyframe_priors(keyframes, config, gnss_t, gnss_enu, gnss_sigma)[0]:
        geo = georegister(rec, keyframes.times, gnss_t, gnss_enu, gnss_sigma, config, lever_arm_cam,
                          odom_t, odom_xy, odom_distance_m, base_in_cam)
    elif odom_t is not None and (odom_distance_m is not None or odom_xy is not None):
        geo = odometry_scale(rec, keyframes.times, odom_t, odom_distance_m, config, odom_xy=odom_xy,
                             base_in_cam=base_in_cam)
    else:
        geo = not_georegistered(rec, "no GNSS and no odometry")
    return SfmRun(model, geo)


def run_sfm(keyframes: Keyframes, work_dir: Path, config: SfmConfig, calibration: Calibration | None = None,
            gnss_t: NDArray[np.float64] | None = None, gnss_enu: NDArray[np.float64] | None = None,
            gnss_sigma: float | NDArray[np.float64] | None = None, lever_arm_cam: NDArray[np.float64] | None = None,
            odom_t: NDArray[np.float64] | None = None, odom_distance_m: NDArray[np.float64] | None = None,
            odom_xy: NDArray[np.float64] | None = None, base_in_cam: NDArray[np.float64] | None = None) -> SfmRun:
    """reconstruct (GNSS at keyframe times as spatial-matching priors) -> georegister, else odometry scale, else unscaled.

    Odometry (odom_t with odom_xy (M, 2) positions and/or odom_distance_m (M,) path length) sets the metric scale with
    or without GNSS (config.scale_source); base_in_cam (3,) is the base_link origin in the camera frame (the inverse
    camera mount), so that SfM distances are measured where the wheels are.
    """
    positions, sigmas = keyframe_priors(keyframes, config, gnss_t, gnss_enu, gnss_sigma)
    model = reconstruct(keyframes.image_dir, keyframes.names, work_dir, config, calibration, positions, sigmas)
    return scale_and_georegister(model, keyframes, config, gnss_t, gnss_enu, gnss_sigma, lever_arm_cam, odom_t,
                                 odom_distance_m, odom_xy, base_in_cam)
