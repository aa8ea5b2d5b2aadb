"""Wheel odometry (odometry.csv): the true planar motion with the errors of real wheels.

ARCHITECTURE.md fuses wheel odometry with camera and GNSS in the gtsam graph
and uses its disagreement with lidar odometry to detect degenerate ICP, so it
must drift like the real thing: a per-date wheel-radius scale error, a yaw-rate
scale error (track width) and a yaw-rate bias that random-walks, integrated
from (0, 0, 0) in the odometry's own frame.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from stages.simulate.config import SimulateConfig
from stages.simulate.path import Trajectory
from stages.simulate.rng import stream

F64 = NDArray[np.float64]


def wheel_odometry(config: SimulateConfig, traj: Trajectory, date_key: int) -> tuple[F64, F64, F64, F64]:
    """(t, x, y, yaw) (N,) at odometry_rate_hz, seconds from survey start."""
    rng = stream(config.seed, "odometry", date_key)
    t = np.arange(0.0, traj.duration + 1e-9, 1.0 / config.odometry_rate_hz)
    dt = np.diff(t)
    xyz = np.stack([np.interp(t, traj.t, traj.xyz[:, k]) for k in range(2)], 1)
    yaw = np.interp(t, traj.t, traj.ypr[:, 0])
    step = np.diff(xyz, axis=0)
    mid = yaw[:-1] + 0.5 * np.diff(yaw)
    fwd = step[:, 0] * np.cos(mid) + step[:, 1] * np.sin(mid)  # (N-1,) metres driven per tick
    dyaw = np.diff(yaw)
    scale = 1.0 + rng.normal(0.0, config.odometry_scale_sigma)
    yaw_scale = 1.0 + rng.normal(0.0, config.odometry_yaw_scale_sigma)
    rw = np.deg2rad(config.odometry_yaw_rw_deg_per_sqrt_s)
    bias = np.cumsum(rng.normal(0.0, 1.0, len(dt)) * rw * np.sqrt(dt))  # rad/s
    moving = np.abs(fwd) > 1e-6  # the gyro-free wheel model drifts only while the wheels turn
    o_yaw = np.concatenate([[0.0], np.cumsum(dyaw * yaw_scale + bias * dt * moving)])
    o_fwd = fwd * scale * (1.0 + 0.004 * rng.normal(0.0, 1.0, len(fwd)))  # tick quantisation / slip
    heading = o_yaw[:-1] + 0.5 * np.diff(o_yaw)
    x = np.concatenate([[0.0], np.cumsum(o_fwd * np.cos(heading))])
    y = np.concatenate([[0.0], np.cumsum(o_fwd * np.sin(heading))])
    return t, x, y, o_yaw
