"""The camera map's trajectory in the fusion (stages.trajectory.camera and fusion's camera factors)."""

from __future__ import annotations

import numpy as np
import pytest
from trajruns import survey_path, wheel_odometry

from pipeline.errors import InputError
from stages.trajectory import (GnssEnu, TrajectoryConfig, camera_base_trajectory, fuse_trajectory,
                               keys_with_keyframes, se3)
from stages.trajectory.camera import key_indices
from stages.trajectory.inputs import align_2d

# the demo rig's camera mount: 0.4 m ahead, 1.0 m up, looking forward and 27 deg down (optical z forward, y down)
T_BASE_CAM = np.array([[0.0, -0.45399050, 0.89100652, 0.4], [-1.0, 0.0, 0.0, 0.0],
                       [0.0, -0.89100652, -0.45399050, 1.0], [0.0, 0.0, 0.0, 1.0]])


def _rot(axis: int, deg: float) -> np.ndarray:
    w = np.zeros(3)
    w[axis] = np.radians(deg)
    T = np.eye(4)
    T[:3, :3] = se3.so3_exp(w[None])[0]
    return T


def test_camera_base_trajectory_undoes_the_mount_sorts_and_dedups() -> None:
    path = survey_path()
    t = np.array([3.0, 1.0, 2.0, 2.0])
    T_base = path.T_world_base(t)
    got = camera_base_trajectory(t, T_base @ T_BASE_CAM, T_BASE_CAM)
    assert got.t.tolist() == [1.0, 2.0, 3.0]
    assert np.abs(got.T_world_base - path.T_world_base(got.t)).max() < 1e-6  # the mount is rounded to 1e-8
    with pytest.raises(InputError, match="T_world_cam"):
        camera_base_trajectory(t, T_base[:3], T_BASE_CAM)


def test_keyframe_times_join_the_keys_without_near_duplicates() -> None:
    keys = np.array([0.0, 0.1, 0.2, 0.3])
    kf = np.array([-0.5, 0.1 + 1e-8, 0.15, 0.3, 0.9])  # outside, on a key, between keys, on the last key, outside
    joined = keys_with_keyframes(keys, kf)
    assert np.allclose(joined, [0.0, 0.1, 0.15, 0.2, 0.3])
    assert key_indices(joined, kf).tolist() == [-1, 1, 2, 4, -1]


def test_camera_map_fixes_the_shape_and_its_tilt_and_offset_stay_out() -> None:
    """Wheel odometry with heading drift (0.02 rad/m), GNSS 2 m: alone the shape after a rigid fit is off by
    decimetres. (The scale stays the wheels': the demo's camera map is scaled by them, so the two agree on it.)
    A camera map whose relative motion is exact but which is tilted 3 deg, turned 5 deg and 2 m off (a GNSS
    georegistration error) gives the true shape (measured 0.70 cm: the wheels' heading noise against the camera's
    1 mrad; bounded at 1 cm) and a level trajectory (the tilt cancels in relative poses; the level prior holds the
    absolute roll and pitch)."""
    path = survey_path()
    wheel, _ = wheel_odometry(path, scale_sigma=0.0, yaw_sigma_per_m=0.02)
    rng = np.random.default_rng(4)
    t_g = np.arange(0.0, path.duration, 0.2)
    gnss = GnssEnu(t_g, path.T_world_base(t_g)[:, :3, 3] + rng.normal(0, 2.0, (len(t_g), 3)),
                   np.tile([2.0, 2.0, 4.0], (len(t_g), 1)))
    t_kf = np.arange(0.0, path.duration, 0.5)
    wrong = _rot(0, 3.0) @ _rot(2, 5.0)
    wrong[:3, 3] = [2.0, -1.0, 0.5]
    camera = camera_base_trajectory(t_kf, wrong @ path.T_world_base(t_kf) @ T_BASE_CAM, T_BASE_CAM)
    keys = wheel.t[::2]
    cfg = TrajectoryConfig()
    rmse = {}
    for name, cam in (("wheel", None), ("camera", camera)):
        k = keys if cam is None else keys_with_keyframes(keys, cam.t)
        fused = fuse_trajectory(k, cfg, wheel=wheel, gnss=gnss, camera=cam)
        truth = path.T_world_base(fused.t)
        A, _ = align_2d(truth[:, :3, 3], fused.T_world_base[:, :3, 3], np.full(len(k), 0.01), iterations=1)
        d = fused.T_world_base[:, :3, 3] - se3.transform(A, truth[:, :3, 3])
        rmse[name] = float(np.sqrt(np.mean(np.sum(d**2, axis=1))))
        tilt = np.degrees(np.arccos(np.clip(fused.T_world_base[:, 2, 2], -1, 1)))
        if cam is not None:
            assert fused.report["n_camera_factors"] == len(t_kf) - 1
            assert tilt.max() < 0.2
    print(f"\nshape RMSE after a rigid fit: wheel + GNSS {rmse['wheel'] * 100:.1f} cm, "
          f"+ camera map {rmse['camera'] * 100:.2f} cm")
    assert rmse["wheel"] > 0.1
    assert rmse["camera"] < 0.01
