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
    cfg.fusion.camera_anchor = False  # increments only: the camera map's tilt, turn and offset must stay out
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


def test_camera_anchor_keeps_the_maps_shape_where_a_slow_gnss_bias_bends_the_increments() -> None:
    """Standard GNSS: a bias of 1.5 m drifting over minutes (the simulator's 'standard' noise). Per-fix priors
    bend a trajectory held only by the camera map's increments; anchored on the camera map's keyframe poses (one
    Sim3 over all fixes placed it, 2 m off here) the lidar trajectory keeps the camera map's shape and frame."""
    path = survey_path()
    wheel, _ = wheel_odometry(path, scale_sigma=0.0, yaw_sigma_per_m=0.02)
    t_g = np.arange(0.0, path.duration, 0.2)
    bias = 1.5 * np.column_stack([np.sin(2 * np.pi * t_g / 120.0), np.cos(2 * np.pi * t_g / 150.0), 0.0 * t_g])
    gnss = GnssEnu(t_g, path.T_world_base(t_g)[:, :3, 3] + bias, np.tile([1.5, 1.5, 3.0], (len(t_g), 1)))
    t_kf = np.arange(0.0, path.duration, 0.5)
    offset = np.eye(4)
    offset[:3, 3] = [2.0, -1.0, 0.0]
    camera = camera_base_trajectory(t_kf, offset @ path.T_world_base(t_kf) @ T_BASE_CAM, T_BASE_CAM)
    keys = keys_with_keyframes(wheel.t[::2], camera.t)
    rmse, fused = {}, {}
    for anchor in (False, True):
        cfg = TrajectoryConfig()
        cfg.fusion.camera_anchor = anchor
        fused[anchor] = fuse_trajectory(keys, cfg, wheel=wheel, gnss=gnss, camera=camera)
        truth = path.T_world_base(fused[anchor].t)
        est = fused[anchor].T_world_base[:, :3, 3]
        A, _ = align_2d(truth[:, :3, 3], est, np.full(len(keys), 0.01), iterations=1)
        rmse[anchor] = float(np.sqrt(np.mean(np.sum((est - se3.transform(A, truth[:, :3, 3])) ** 2, axis=1))))
    print(f"\nshape RMSE after a rigid fit, slow GNSS bias: increments + GNSS {rmse[False] * 100:.1f} cm, "
          f"anchored {rmse[True] * 100:.2f} cm")
    assert rmse[True] < 0.01
    assert rmse[False] > 3 * rmse[True]
    on_kf = key_indices(fused[True].t, camera.t)
    frame_gap = fused[True].T_world_base[on_kf[on_kf >= 0], :3, 3] - camera.T_world_base[on_kf >= 0, :3, 3]
    assert np.abs(frame_gap).max() < 0.01  # the camera map's frame, its 2 m georegistration offset included
    assert fused[True].report["anchored_to_camera_map"] and "n_gnss" not in fused[True].report
    assert fused[True].report["camera_anchored"] and fused[True].report["camera_map_tilt_deg"] < 0.1


def test_camera_anchor_takes_its_scale_from_the_lidar() -> None:
    """A camera map 1.3 % short (its scale is the wheels'), exact lidar odometry (ranges are metric): anchored and
    rescaled by the lidar's travel, the trajectory's shape is right without a scale in the fit."""
    from stages.trajectory.odometry import OdometryResult

    path = survey_path()
    wheel, _ = wheel_odometry(path, scale_sigma=0.0, yaw_sigma_per_m=0.02)
    T_base_lidar = np.eye(4)
    T_base_lidar[:3, 3] = [0.1, 0.0, 1.45]
    t_l = np.arange(0.0, path.duration, 0.1)
    m = len(t_l)
    lidar = OdometryResult(t_l, se3.inv(path.T_world_base(t_l[:1]))[0] @ path.T_world_base(t_l) @ T_base_lidar,
                           np.zeros(m, bool), np.ones((m, 3)), np.tile(np.eye(3), (m, 1, 1)), np.ones((m, 3)),
                           np.tile(np.eye(3), (m, 1, 1)), np.full(m, 1000), np.full(m, 500))
    t_kf = np.arange(0.0, path.duration, 0.5)
    T_kf = path.T_world_base(t_kf)
    centre = T_kf[:, :3, 3].mean(axis=0)
    T_kf[:, :3, 3] = centre + 0.987 * (T_kf[:, :3, 3] - centre)
    camera = camera_base_trajectory(t_kf, T_kf @ T_BASE_CAM, T_BASE_CAM)
    keys = keys_with_keyframes(t_l, camera.t)
    rmse, scale = {}, {}
    for on in (False, True):
        cfg = TrajectoryConfig()
        cfg.fusion.camera_scale_from_lidar = on
        fused = fuse_trajectory(keys, cfg, lidar=lidar, T_base_lidar=T_base_lidar, wheel=wheel, camera=camera)
        truth = path.T_world_base(fused.t)[:, :3, 3]
        est = fused.T_world_base[:, :3, 3]
        A, _ = align_2d(truth, est, np.full(len(keys), 0.01), iterations=1)
        rmse[on] = float(np.sqrt(np.mean(np.sum((est - se3.transform(A, truth)) ** 2, axis=1))))
        scale[on] = fused.report.get("camera_scale_from_lidar")
    print(f"\nrigid-fit RMSE: camera scale {rmse[False] * 100:.2f} cm, lidar scale {rmse[True] * 100:.2f} cm")
    assert scale[True] == pytest.approx(1 / 0.987, abs=2e-4) and scale[False] is None
    assert rmse[False] > 0.03
    assert rmse[True] < 0.005


def test_a_tilted_camera_map_is_not_an_anchor() -> None:
    """A camera map standing 30 deg off level (a bad georegistration) would tilt the lidar map: its increments are
    used instead, which a global tilt does not change."""
    path = survey_path()
    wheel, _ = wheel_odometry(path, scale_sigma=0.0, yaw_sigma_per_m=0.02)
    t_kf = np.arange(0.0, path.duration, 0.5)
    camera = camera_base_trajectory(t_kf, _rot(0, 30.0) @ path.T_world_base(t_kf) @ T_BASE_CAM, T_BASE_CAM)
    fused = fuse_trajectory(keys_with_keyframes(wheel.t[::2], camera.t), TrajectoryConfig(), wheel=wheel, camera=camera)
    assert fused.report["camera_map_tilt_deg"] == pytest.approx(30.0, abs=1.0)
    assert not fused.report["camera_anchored"] and fused.report["n_camera_factors"] == len(t_kf) - 1
    tilt = np.degrees(np.arccos(np.clip(fused.T_world_base[:, 2, 2], -1, 1)))
    assert tilt.max() < 0.5


def test_the_wheels_follow_the_rescaled_anchors() -> None:
    """The demo's camera map has the wheel odometry's scale, 1.2 % short here for both. The lidar map measures the
    scale and the anchors are rescaled by it (camera_scale); wheels left at their old scale pull the graph back
    toward it (here 3 % of the correction, about a tenth on the demo dates), wheels scaled to the anchors' travel do not."""
    from pipeline.types import Odometry
    from stages.sfm.sim3 import umeyama

    path = survey_path()
    true_wheel, _ = wheel_odometry(path, scale_sigma=0.0, yaw_sigma_per_m=0.0)
    short = 0.988
    wheel = Odometry(t=true_wheel.t, x=short * true_wheel.x, y=short * true_wheel.y, yaw=true_wheel.yaw)
    t_kf = np.arange(0.0, path.duration, 0.5)
    T_kf = path.T_world_base(t_kf)
    centre = T_kf[:, :3, 3].mean(axis=0)
    T_kf[:, :3, 3] = centre + short * (T_kf[:, :3, 3] - centre)
    camera = camera_base_trajectory(t_kf, T_kf @ T_BASE_CAM, T_BASE_CAM)
    keys = keys_with_keyframes(true_wheel.t[::2], camera.t)
    got = {}
    for on in (False, True):
        cfg = TrajectoryConfig()
        cfg.fusion.wheel_scale_from_anchors = on
        fused = fuse_trajectory(keys, cfg, wheel=wheel, camera=camera, camera_scale=1 / short)
        truth = path.T_world_base(fused.t)[:, :3, 3]
        got[on] = umeyama(truth, fused.T_world_base[:, :3, 3]).scale
        if on:
            assert fused.report["wheel_scale_applied"] == pytest.approx(1 / short, abs=2e-4)
            assert fused.report["wheel_scale_pairs"] > 10
    print(f"\nscale of the fused trajectory against the truth: wheels unscaled {got[False]:.5f}, "
          f"scaled to the anchors {got[True]:.5f}")
    assert abs(got[False] - 1.0) > 2.5e-4  # measured 0.99964
    assert abs(got[True] - 1.0) < 5e-5  # measured 1.00000
