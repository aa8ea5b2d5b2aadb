"""Real data of ../shared/data: a g2o benchmark, a Husky bag (wheel odometry + NavSatFix), an Ouster OS-1 pcap."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from ouster_pcap import sweeps as ouster_sweeps

from pipeline.geodesy import LocalFrame
from pipeline.types import GnssTrack, Odometry
from stages.trajectory import (GnssEnu, TrajectoryConfig, fuse_trajectory, gnss_enu, kiss_icp_odometry,
                               optimise_pose_graph, read_g2o, se3)

DATA = Path(__file__).resolve().parents[4] / "shared" / "data"
pytestmark = pytest.mark.realdata


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"{path} not present")
    return path


def test_parking_garage_g2o_optimises() -> None:
    graph, values = read_g2o(_need(DATA / "pose_graph_parking_garage" / "parking-garage.g2o"), is3d=True)
    assert values.size() == 1661 and graph.size() == 6275  # SOURCE.txt: 1661 VERTEX_SE3:QUAT, 6275 EDGE_SE3:QUAT
    result, report = optimise_pose_graph(graph, values)
    print(f"\nparking-garage: error {report['error_initial']:.4g} -> {report['error_final']:.4g} in "
          f"{report['iterations']} LM iterations, {report['elapsed_s']} s")
    assert report["error_final"] < 0.01 * report["error_initial"]
    assert result.size() == values.size()


def _husky(bag: Path) -> tuple[Odometry, GnssTrack]:
    from rosbags.highlevel import AnyReader

    odo: list[tuple[float, float, float, float]] = []
    fix: list[tuple[float, float, float, float, float]] = []
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in ("/husky_velocity_controller/odom", "/fix")]
        for conn, _, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, conn.msgtype)
            t = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
            if conn.msgtype == "nav_msgs/msg/Odometry":
                q = m.pose.pose.orientation
                odo.append((t, m.pose.pose.position.x, m.pose.pose.position.y,
                            np.arctan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))))
            elif m.status.status >= 0:  # NavSatStatus STATUS_FIX or better
                fix.append((t, m.latitude, m.longitude, m.altitude, float(np.sqrt(m.position_covariance[0]))))
    o, f = np.array(sorted(odo)), np.array(sorted(fix))
    _, keep = np.unique(o[:, 0], return_index=True)
    o = o[keep]
    return (Odometry(t=o[:, 0], x=o[:, 1], y=o[:, 2], yaw=o[:, 3]),
            GnssTrack(t=f[:, 0], lat=f[:, 1], lon=f[:, 2], alt=f[:, 3], h_acc_m=f[:, 4], source="navsatfix"))


def test_husky_wheel_odometry_and_navsatfix_fuse() -> None:
    wheel, track = _husky(_need(DATA / "husky_gps_imu_odom_bag" / "test1.bag"))
    frame = LocalFrame(float(track.lat[0]), float(track.lon[0]), float(track.alt[0]))  # ENU at the first fix
    cfg = TrajectoryConfig()
    gnss = gnss_enu(track, frame, cfg.fusion)
    keys = wheel.t[::5]  # 2 Hz keys on the 10 Hz odometry
    t0 = time.perf_counter()
    fused = fuse_trajectory(keys, cfg, wheel=wheel, gnss=gnss)
    elapsed = time.perf_counter() - t0
    r = fused.report
    raw = _wheel_alone_residual(wheel, gnss)
    print(f"\nhusky test1: {len(keys)} keys, {r['n_gnss']} fixes; RMS GNSS residual {r['gnss_rms_residual_m']:.2f} m "
          f"(inliers {r['gnss_rms_residual_inliers_m']:.2f} m, {r['n_gnss_rejected']} rejected; receiver sigma "
          f"{np.median(gnss.sigma[:, 0]):.2f} m/axis); wheel odometry alone, best rigid fit: {raw:.2f} m; "
          f"marginal sigma_h median {r['sigma_horizontal_median_m']:.2f} m; {elapsed:.2f} s")
    assert len(track) > 950 and r["n_gnss"] > 950
    assert r["gnss_rms_residual_inliers_m"] < 2.0  # fixes report 0.9 m per axis: ~1.3 m horizontal
    assert r["gnss_rms_residual_m"] < raw  # the fusion follows the fixes better than the wheels alone can


def _wheel_alone_residual(wheel: Odometry, gnss: GnssEnu) -> float:
    """RMS horizontal distance of the fixes to the wheel odometry after the best 2-D rigid fit (no fusion)."""
    from stages.trajectory.inputs import align_2d

    t = np.clip(gnss.t, wheel.t[0], wheel.t[-1])
    P = se3.interpolate(wheel.t, se3.pose2(wheel.x, wheel.y, wheel.yaw), t)[:, :3, 3]
    T, _ = align_2d(P, gnss.xyz, gnss.sigma[:, 0], iterations=1)
    return float(np.sqrt(np.mean(np.sum((P @ T[:3, :3].T + T[:3, 3] - gnss.xyz)[:, :2] ** 2, 1))))


def test_ouster_os1_kiss_icp_matches_reference_poses() -> None:
    """Three real OS-1-128 sweeps, decoded from the pcap (ouster_pcap.py), against poses_kitti.txt.

    deskew none: with three sweeps kiss-icp's deskew would apply the 0->1 delta to sweep 2 against a map of
    the two skewed sweeps, a start-up transient of half a sweep's motion (~0.12 m at 2.4 m/s); the reference
    was made the same way (SOURCE.txt: 0.252 / 0.494 m with kiss-icp). voxel 0.5 m: max_range 50 / 100.
    """
    d = _need(DATA / "ouster_os1_128_3frames")
    frames = list(ouster_sweeps(d / "OS-1-128_v2.3.0_1024x10_lb_n3.pcap", d / "OS-1-128_v2.3.0_1024x10.json"))
    assert len(frames) == 3 and all(105_000 < len(p) < 110_000 for _, p, _ in frames)  # ~107.5k valid points
    cfg = TrajectoryConfig(deskew="none", kiss_icp={"data": {"max_range": 50.0}})
    r = kiss_icp_odometry(iter(frames), cfg)
    ref = np.loadtxt(d / "OS-1-128_v2.3.0_1024x10_lb_n3_poses_kitti.txt").reshape(-1, 3, 4)
    err = np.linalg.norm(r.T_odom_sensor[:, :3, 3] - ref[:, :, 3], axis=1)
    rot = [np.degrees(np.linalg.norm(se3.so3_log((a[:3, :3].T @ b[:3, :3])[None])[0]))
           for a, b in zip(r.T_odom_sensor, ref)]
    print(f"\nouster: travel {np.linalg.norm(r.T_odom_sensor[:, :3, 3], axis=1).round(4).tolist()} m vs reference "
          f"{np.linalg.norm(ref[:, :, 3], axis=1).round(4).tolist()} m; position error {err.round(4).tolist()} m, "
          f"rotation {np.round(rot, 3).tolist()} deg; translation ratio {r.translation_ratio.round(3).tolist()}; "
          f"{r.report['elapsed_s']} s")
    assert err.max() < 0.02 and max(rot) < 0.5
    assert not r.degenerate.any()
