"""A level pose, shared by the L-PC tests."""

from __future__ import annotations

import math

import numpy as np


def level_pose(yaw_deg: float, t: np.ndarray) -> np.ndarray:
    """(4, 4): turned by yaw_deg about z (counter-clockwise), at t (3,)."""
    a = math.radians(yaw_deg)
    T = np.eye(4)
    T[:3, :3] = [[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = t
    return T
