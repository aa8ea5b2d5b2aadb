"""Shared synthetic runs of the trajectory tests: the survey path, kiss-icp over simulated sweeps, wheel odometry."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from trajsim import Scene, Serpentine, rpy, spinning_sweep

from pipeline.types import Odometry
from stages.trajectory import OdometryResult, TrajectoryConfig, kiss_icp_odometry, se3

F64 = NDArray[np.float64]
T_BASE_LIDAR = rpy(0, 0, 0, (0.2, 0.0, 1.2))  # a level 16-beam lidar 1.2 m up, 0.2 m ahead of base_link
SWEEP_STEP_S = 0.5  # every 5th sweep of a 10 Hz lidar: decimated, so deskew="farmmap"
KISS = {"data": {"max_range": 20.0, "min_range": 0.5}, "mapping": {"voxel_size": 0.3},
        "registration": {"max_num_threads": 1}}


@dataclass
class Run:
    path: Serpentine
    scene: Scene
    config: TrajectoryConfig
    result: OdometryResult

    def truth_sensor(self, t: F64) -> F64:
        """True sensor poses (K, 4, 4) at t in the odometry frame of the first sweep."""
        T = self.path.T_world_base(t) @ T_BASE_LIDAR
        T0 = self.path.T_world_base(self.result.t[:1]) @ T_BASE_LIDAR
        return se3.inv(T0[0]) @ T


def survey_path() -> Serpentine:
    """~30 m serpentine at 0.28 m/s (1 km/h, seed 001), starting from standstill like a real survey."""
    return Serpentine(lanes=3, length=8.0, spacing=2.0, speed=0.28, still_s=3.0, ramp_s=3.0)


def run_kiss(scene: Scene, path: Serpentine, config: TrajectoryConfig, step_s: float = SWEEP_STEP_S,
             t_end: float | None = None, seed: int = 0) -> OdometryResult:
    rng = np.random.default_rng(seed)
    times = np.arange(0.0, path.duration if t_end is None else t_end, step_s)

    def sweeps():  # generated lazily: kiss_icp_odometry streams
        for t0 in times:
            pts, dt = spinning_sweep(scene, path.T_world_base, T_BASE_LIDAR, t0, noise_m=0.01, rng=rng)
            yield t0, pts, dt

    return kiss_icp_odometry(sweeps(), config)


def wheel_odometry(path: Serpentine, rate_hz: float = 20.0, scale_sigma: float = 0.002,
                   yaw_sigma_per_m: float = 0.002, seed: int = 1) -> tuple[Odometry, F64]:
    """Accurate wheel odometry (0.2 % scale noise, 0.002 rad/m heading noise per step) and its poses (K, 4, 4)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, path.duration, 1.0 / rate_hz)
    T = path.T_world_base(t)
    rel = se3.inv(T[:-1]) @ T[1:]
    d = np.linalg.norm(rel[:, :2, 3], axis=1)
    noisy = se3.pose2(rel[:, 0, 3] * (1 + rng.normal(0, scale_sigma, d.shape)),
                      rel[:, 1, 3] + rng.normal(0, scale_sigma, d.shape) * d,
                      se3.yaw_of(rel) + rng.normal(0, yaw_sigma_per_m, d.shape) * d)
    acc = [np.eye(4)]
    for R in noisy:
        acc.append(acc[-1] @ R)
    P = np.stack(acc)
    return Odometry(t=t, x=P[:, 0, 3], y=P[:, 1, 3], yaw=se3.yaw_of(P)), P
