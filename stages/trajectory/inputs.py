"""Inputs of the fusion in field ENU: GNSS fixes with sigmas, a robust initial alignment, gtsam kernels.

WGS84 -> ENU goes through `pipeline.geodesy.LocalFrame` (PROJ topocentric),
never through local formulas. Kernels are gtsam's `noiseModel.mEstimator`
(Cauchy, Huber, Tukey) wrapped by `noiseModel.Robust.Create`.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError
from pipeline.geodesy import LocalFrame
from pipeline.types import GnssTrack
from stages.trajectory.config import FusionConfig

F64 = NDArray[np.float64]
FREE_SIGMA_M = 1e3  # the sigma of an unknown altitude: the fix says nothing about up


@dataclass(frozen=True, eq=False)
class GnssEnu:
    """GNSS antenna positions in field ENU with per-axis 1-sigma, time ordered."""

    t: F64  # (N,)
    xyz: F64  # (N, 3) east, north, up, metres
    sigma: F64  # (N, 3) metres

    def __post_init__(self) -> None:
        n = self.t.shape[0]
        if self.xyz.shape != (n, 3) or self.sigma.shape != (n, 3) or np.any(self.sigma <= 0):
            raise InputError(f"GnssEnu: need t (N,), xyz (N, 3), sigma (N, 3) > 0; got {self.t.shape}, "
                             f"{self.xyz.shape}, {self.sigma.shape}")

    def __len__(self) -> int:
        return int(self.t.shape[0])


def gnss_enu(track: GnssTrack, frame: LocalFrame, config: FusionConfig) -> GnssEnu:
    """Fixes of track in the field ENU of frame; sigma from h_acc_m, else config.gnss_sigma_m; up x gnss_vertical_factor.

    An unknown altitude (NaN) becomes up = 0 with a free sigma.
    """
    alt = np.where(np.isfinite(track.alt), track.alt, frame.alt0)
    e, n, u = frame.to_enu(track.lat, track.lon, alt)
    h = np.where(np.isfinite(track.h_acc_m) & (track.h_acc_m > 0), track.h_acc_m, config.gnss_sigma_m)
    up_known = np.isfinite(track.alt)
    sigma = np.stack([h, h, np.where(up_known, h * config.gnss_vertical_factor, FREE_SIGMA_M)], 1)
    xyz = np.stack([e, n, np.where(up_known, u, 0.0)], 1).astype(np.float64)
    return GnssEnu(np.asarray(track.t, dtype=np.float64), xyz, sigma)


def robust(base: gtsam.noiseModel.Base, kernel: str, k: float) -> gtsam.noiseModel.Base:
    """base wrapped in a gtsam robust kernel of width k (in sigmas), or base itself for 'none'."""
    if kernel == "none":
        return base
    m = gtsam.noiseModel.mEstimator
    est: gtsam.noiseModel.mEstimator.Base
    if kernel == "cauchy":
        est = m.Cauchy.Create(k)
    elif kernel == "huber":
        est = m.Huber.Create(k)
    elif kernel == "tukey":
        est = m.Tukey.Create(k)
    else:
        raise InputError(f"unknown robust kernel {kernel!r} (cauchy, huber, tukey, none)")
    return gtsam.noiseModel.Robust.Create(est, base)


def align_2d(src: F64, dst: F64, sigma_h: F64, *, iterations: int = 5, min_spread_m: float = 1.0) -> tuple[F64, int]:
    """Robust rigid fit T (4, 4) (heading about up + 3-D translation) of src (N, 3) onto dst (N, 3), inliers count.

    Weighted 2-D Kabsch (Umeyama 1991 without scale) in east-north, the mean
    offset in up; fixes whose residual exceeds 3x max(sigma, median residual)
    are dropped and the fit redone (a GNSS jump must not rotate the start).
    A track spanning less than min_spread_m only gets the translation.
    """
    n = src.shape[0]
    keep = np.ones(n, bool)
    T = np.eye(4)
    w = 1.0 / np.maximum(sigma_h, 1e-3) ** 2
    for _ in range(iterations):
        if keep.sum() < 1:
            break
        ws = w[keep] / w[keep].sum()
        a, b = src[keep], dst[keep]
        ca, cb = ws @ a, ws @ b
        R = np.eye(3)
        if np.ptp(a[:, :2], axis=0).max() >= min_spread_m and keep.sum() >= 2:
            H = ((a[:, :2] - ca[:2]) * ws[:, None]).T @ (b[:, :2] - cb[:2])
            yaw = np.arctan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1])
            R[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, cb - R @ ca
        res = np.linalg.norm((src @ R.T + T[:3, 3] - dst)[:, :2], axis=1)
        new = res <= 3 * np.maximum(sigma_h, np.median(res[keep]))
        if np.array_equal(new, keep):
            break
        keep = new
    return T, int(keep.sum())
