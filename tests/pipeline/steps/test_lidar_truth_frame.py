"""The L-PC's local truth frame is carried by the poses whose sweeps build the G-PC (pipeline.steps.lidar.map_poses):
a standstill counts once, a U-turn not at all, as the G-PC's pushbroom rules keep its sweeps."""

from __future__ import annotations

import numpy as np

from pipeline.types import Trajectory
from pipeline.steps.lidar import map_poses
from stages.trajectory import se3
from stages.trajectory.config import PushbroomConfig


def _drive() -> Trajectory:
    """0-10 s along x at 0.5 m/s, 10-20 s standing, 20-30 s a U-turn of radius 1 m (0.314 rad/s), 30-40 s back."""
    t = np.arange(0.0, 40.0, 0.05)
    x, y, yaw = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
    a = t < 10
    x[a] = 0.5 * t[a]
    b = (t >= 10) & (t < 20)
    x[b] = 5.0
    c = (t >= 20) & (t < 30)
    ang = np.pi * (t[c] - 20) / 10
    x[c], y[c], yaw[c] = 5.0 + np.sin(ang), 1.0 - np.cos(ang), ang
    d = t >= 30
    x[d], y[d], yaw[d] = 5.0 - 0.5 * (t[d] - 30), 2.0, np.pi
    return Trajectory(t, se3.pose2(x, y, yaw))


def test_a_standstill_counts_once_and_a_turn_not_at_all() -> None:
    poses = _drive()
    keep = map_poses(poses, PushbroomConfig())
    t = poses.t[keep]
    assert np.sum((t > 10.05) & (t < 20)) == 0  # standing: only the arrival (10.0 s) is kept
    assert np.sum((t > 21) & (t < 29)) == 0  # turning at 0.31 rad/s, above max_yaw_rate_rad_s 0.15
    assert np.sum(t < 10) == 200 and np.sum(t > 31) > 150  # driving: every pose (25 mm apart)
    steps = np.linalg.norm(np.diff(poses.T_world_base[keep, :2, 3], axis=0), axis=1)
    assert steps.min() >= 0.005


def test_every_pose_is_kept_without_the_turn_rule() -> None:
    poses = _drive()
    keep = map_poses(poses, PushbroomConfig(max_yaw_rate_rad_s=None))
    t = poses.t[keep]
    assert np.sum((t > 21) & (t < 29)) > 100 and np.sum((t > 10.05) & (t < 20)) == 0
