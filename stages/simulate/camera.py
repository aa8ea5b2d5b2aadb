"""The survey camera's model and the day's light.

Seed 000 §IV.B records the field with a monocular USB camera calibrated with
the OpenCV pinhole + Brown model (§V.A). The renderer casts rays through the
DISTORTED pixel grid: each pixel centre is undistorted once (cv2's iteration,
then a fixed point to convergence) into a camera-frame direction, so a frame
holds exactly the distortion that calibration.yaml states. The light of a
date is the sun at the field's latitude and the survey's clock (declination
and hour angle) under that date's clouds.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from stages.simulate.config import SimulateConfig
from stages.simulate.rng import key_of, stream

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]


def camera_matrix(config: SimulateConfig) -> F64:
    """The 3x3 intrinsic matrix K of the simulated camera."""
    f = config.camera_focal_px
    cx = config.image_width / 2 + config.camera_principal_offset_px[0]
    cy = config.image_height / 2 + config.camera_principal_offset_px[1]
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def pixel_rays(config: SimulateConfig) -> F64:
    """Unit ray directions (H*W, 3) in the optical frame for every distorted pixel centre, row-major."""
    w, h = config.image_width, config.image_height
    K = camera_matrix(config)
    k1, k2, p1, p2, *rest = config.camera_distortion
    k3 = rest[0] if rest else 0.0
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], 1)
    und = cv2.undistortPoints(pts[:, None, :], K, np.array(config.camera_distortion)).reshape(-1, 2)
    # OpenCV stops after 5 iterations; finish the fixed point so that re-projection is exact
    xd = (pts[:, 0] - K[0, 2]) / K[0, 0]
    yd = (pts[:, 1] - K[1, 2]) / K[1, 1]
    x, y = und[:, 0].copy(), und[:, 1].copy()
    for _ in range(50):
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        x = (xd - (2 * p1 * x * y + p2 * (r2 + 2 * x * x))) / radial
        y = (yd - (p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)) / radial
    d = np.stack([x, y, np.ones_like(x)], 1)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@dataclass(frozen=True)
class Light:
    """The day's light: sun direction (ENU, towards the sun), colours and camera gain."""

    sun_dir: tuple[float, float, float]
    sun_rgb: tuple[float, float, float]
    ambient_rgb: tuple[float, float, float]
    zenith_rgb: tuple[float, float, float]
    horizon_rgb: tuple[float, float, float]
    gain: float
    moisture: float  # soil darkening after rain (1: dry)


def sun_direction(lat_deg: float, lon_deg: float, when_utc: dt.datetime) -> F64:
    """Unit vector (3,) towards the sun in ENU (declination + hour angle; good to ~1 deg)."""
    n = when_utc.timetuple().tm_yday
    decl = np.deg2rad(23.44) * np.sin(2 * np.pi * (284 + n) / 365.0)
    hours = when_utc.hour + when_utc.minute / 60 + when_utc.second / 3600 + lon_deg / 15.0
    ha = np.deg2rad(15.0 * (hours - 12.0))
    lat = np.deg2rad(lat_deg)
    el = np.arcsin(np.sin(lat) * np.sin(decl) + np.cos(lat) * np.cos(decl) * np.cos(ha))
    az = np.arctan2(-np.sin(ha), np.tan(decl) * np.cos(lat) - np.sin(lat) * np.cos(ha))  # from north, eastwards
    return np.array([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)])


def day_light(config: SimulateConfig, date: dt.date, lat: float, lon: float, start_utc: dt.datetime) -> Light:
    """The date's weather: clear to overcast, warm to cool, wet or dry soil (per seed and date)."""
    rng = stream(config.seed, "light", key_of(date.isoformat()))
    cloud = float(rng.uniform(0.0, 0.9))
    warm = float(rng.normal(0.0, 0.06))
    sun = (1.0 - 0.8 * cloud) * 1.35
    sky_grey = np.array([0.70, 0.72, 0.76])
    zenith = (1 - cloud) * np.array([0.22, 0.42, 0.85]) + cloud * sky_grey
    horizon = (1 - cloud) * np.array([0.70, 0.80, 0.92]) + cloud * sky_grey * 1.1
    return Light(
        sun_dir=tuple(sun_direction(lat, lon, start_utc)),
        sun_rgb=(sun * (1.0 + warm), sun, sun * (0.92 - warm)),
        ambient_rgb=tuple((0.30 + 0.45 * cloud) * np.array([0.92, 0.97, 1.08])),
        zenith_rgb=tuple(zenith * 1.2),
        horizon_rgb=tuple(horizon * 1.3),
        gain=float(rng.uniform(0.85, 1.15)),
        moisture=float(rng.uniform(0.8, 1.05)),
    )
