"""Motion compensation ("deskew") of one sweep under constant velocity.

A spinning lidar or a 2-D scanner fires its points over a sweep while the
platform moves; each point is in the sensor frame of its own firing time.
Deskewing maps every point into the sensor frame at the sweep's reference
time `t` with the constant body twist of the sensor during the sweep,
`T_ref_sensor(dt) = exp(dt * xi)` (se3.py), as kiss-icp's
`Preprocessor::Preprocess` does (there with the last inter-frame delta and
times normalised to [0, 1], referenced to the sweep's end). kiss_icp_odometry
uses kiss-icp's own deskewing by default; this function serves the pushbroom
and fused trajectories, and kiss_icp_odometry's `deskew="farmmap"` mode for
streams whose sweep span is not the frame period.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError
from stages.trajectory import se3

F64 = NDArray[np.float64]


def deskew(sweep_points: F64, point_dt: F64, motion: F64) -> F64:
    """Points (N, 3) of one sweep, each moved into the sensor frame at the sweep time.

    sweep_points (N, 3): sensor frame at each point's firing time.
    point_dt (N,): firing time of each point minus the sweep time, seconds.
    motion (6,): body twist of the sensor per second, `[v (m/s), w (rad/s)]`
        (se3.twist_between / sweep_motion), so that the sensor pose at
        `t + dt` in the frame of the pose at `t` is `se3_exp(dt * motion)`.
    """
    pts = np.asarray(sweep_points, dtype=np.float64)
    dt = np.asarray(point_dt, dtype=np.float64)
    motion = np.asarray(motion, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or dt.shape != (pts.shape[0],) or motion.shape != (6,):
        raise InputError(
            f"deskew: need points (N, 3), point_dt (N,), motion (6,); got {pts.shape}, {dt.shape}, {motion.shape}"
        )
    if pts.shape[0] == 0:
        return pts.copy()
    # Firing times repeat (a column of 16 beams shares one): one exp per distinct dt.
    u, idx = np.unique(dt, return_inverse=True)
    T = se3.se3_exp(u[:, None] * motion[None, :])  # (U, 4, 4)
    R, tr = T[idx, :3, :3], T[idx, :3, 3]
    return np.einsum("nij,nj->ni", R, pts) + tr


def sweep_motion(t: F64, T_world_sensor: F64, t_start: float, t_end: float) -> F64:
    """Body twist per second (6,) of the sensor during [t_start, t_end]: constant velocity between the two poses.

    t (M,), T_world_sensor (M, 4, 4): a trajectory of the sensor (M >= 1),
    interpolated on SE(3) at the start and the end of the sweep (the previous
    and the next pose when the sweep lies between two trajectory poses).
    """
    if not t_end > t_start:
        raise InputError(f"sweep_motion: need t_end > t_start, got [{t_start}, {t_end}]")
    T0, T1 = se3.interpolate(t, T_world_sensor, np.array([t_start, t_end]))
    return se3.twist_between(T0, T1, t_end - t_start)
