"""The camera map's trajectory as a fusion input (issue 4: "the camera map's trajectory where it exists").

The SfM gives camera-to-world poses T_world_cam at the keyframe times; base_link is
T_world_base = T_world_cam @ inv(T_base_cam) with the camera mount of rig.yaml. The fusion
uses the camera map through its *relative* motion only (BetweenFactorPose3 between consecutive
keyframes, fusion._camera_factors): a relative pose is unchanged by a rigid error of the whole
camera map, so the few-degree tilt and the metre-level offset that GNSS leaves in its
georegistration do not enter the lidar map, while its local motion (a few mm per keyframe
interval; the scale is the wheel odometry's, 1-2 % off) does. GNSS then places the graph in
field ENU, as without a camera map.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError
from pipeline.types import Trajectory
from stages.trajectory import se3

F64 = NDArray[np.float64]
KEY_MATCH_S = 1e-6  # a keyframe time this close to a lidar key shares that key


def camera_base_trajectory(t: F64, T_world_cam: F64, T_base_cam: F64) -> Trajectory:
    """base_link poses (N, 4, 4) at the keyframe times t (N,) from camera-to-world poses (N, 4, 4), time ordered.

    T_base_cam (4, 4): the camera mount (camera -> base_link). Keyframes sharing a time keep the first.
    """
    t = np.asarray(t, dtype=np.float64)
    T = np.asarray(T_world_cam, dtype=np.float64)
    if t.ndim != 1 or T.shape != (t.shape[0], 4, 4) or np.asarray(T_base_cam).shape != (4, 4):
        raise InputError(f"camera_base_trajectory: need t (N,), T_world_cam (N, 4, 4), T_base_cam (4, 4); got "
                         f"{t.shape}, {T.shape}, {np.asarray(T_base_cam).shape}")
    if not (np.isfinite(t).all() and np.isfinite(T).all()):
        raise InputError("camera_base_trajectory: non-finite keyframe time or pose")
    order = np.argsort(t, kind="stable")
    t, T = t[order], T[order]
    keep = np.concatenate([[True], np.diff(t) > KEY_MATCH_S])
    return Trajectory(t=t[keep].copy(), T_world_base=T[keep] @ se3.inv(np.asarray(T_base_cam, dtype=np.float64)))


def keys_with_keyframes(t_keys: F64, t_keyframes: F64) -> F64:
    """t_keys (M,) joined by the keyframe times (K,) inside their span, so that each camera factor sits on two keys.

    A keyframe within KEY_MATCH_S of a key uses that key (no near-duplicate keys).
    """
    t_keys = np.asarray(t_keys, dtype=np.float64)
    kf = np.asarray(t_keyframes, dtype=np.float64)
    kf = kf[(kf >= t_keys[0]) & (kf <= t_keys[-1])]
    if kf.size:
        j = np.clip(np.searchsorted(t_keys, kf), 1, len(t_keys) - 1)
        near = np.minimum(np.abs(kf - t_keys[j - 1]), np.abs(kf - t_keys[j])) <= KEY_MATCH_S
        kf = kf[~near]
    return np.unique(np.concatenate([t_keys, kf]))


def key_indices(t_keys: F64, t: F64) -> NDArray[np.int64]:
    """Index (N,) of the key within KEY_MATCH_S of each time t (N,), -1 where there is none."""
    j = np.clip(np.searchsorted(t_keys, t), 1, len(t_keys) - 1)
    j = np.where(np.abs(t - t_keys[j - 1]) <= np.abs(t - t_keys[j]), j - 1, j)
    return np.where(np.abs(t - t_keys[j]) <= KEY_MATCH_S, j, -1).astype(np.int64)
