"""Pushbroom assembly of three 2-D scanners (seed 001 §2.3) over a known scene and trajectory."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from trajsim import Scene, line_scan, rpy

from pipeline.errors import InputError
from pipeline.types import Rig, SensorMount, Sweep, Trajectory
from stages.trajectory import PushbroomReport, TrajectoryConfig, assemble_pushbroom, se3

SCAN_HZ = 25.0  # SICK LMS111
# left / centre / right, 1.5 m up, scan plane across the travel direction, looking down (rig.yaml rpy_deg [0, 90, 0])
MOUNTS = {name: rpy(0, 90, 0, (0.4, y, 1.5)) for name, y in (("lidar_left", 0.5), ("lidar_centre", 0.0),
                                                               ("lidar_right", -0.5))}


def row_scene() -> Scene:
    """A cabbage row (seed 001: ~50 cm wide, 25 cm high) on ridged soil, with stakes."""
    rng = np.random.default_rng(4)
    xs = np.arange(0.5, 6.0, 0.45)
    plants = np.array([[x, rng.uniform(-0.05, 0.05), 0.0, rng.uniform(0.2, 0.27)] for x in xs])
    stakes = np.array([[x, 0.35, 0.02, 0.6] for x in (1.0, 3.0, 5.0)])
    relief = np.array([[0.03, 0.0, 2 * np.pi / 0.75, 0.0], [0.02, 2.0, 0.5, 1.0]])
    return Scene(True, posts=stakes, spheres=plants, relief=relief)


def pose_fn(t: np.ndarray) -> np.ndarray:
    """Along the row at 0.28 m/s (1 km/h), weaving +-3 cm and +-2 deg, rolling +-1 deg on the ridges."""
    t = np.atleast_1d(np.asarray(t, float))
    x, y = 0.28 * t - 0.5, 0.03 * np.sin(0.6 * t)
    yaw, roll = np.deg2rad(2.0) * np.cos(0.6 * t), np.deg2rad(1.0) * np.sin(1.7 * t)
    T = se3.pose2(x, y, yaw)
    c, s = np.cos(roll), np.sin(roll)
    Rx = np.zeros((len(t), 3, 3))
    Rx[:, 0, 0], Rx[:, 1, 1], Rx[:, 1, 2], Rx[:, 2, 1], Rx[:, 2, 2] = 1, c, -s, s, c
    T[:, :3, :3] = T[:, :3, :3] @ Rx
    T[:, 2, 3] = 0.02 * np.sin(1.7 * t)
    return T


def scans(scene: Scene, duration_s: float, noise_m: float = 0.005) -> Iterator[Sweep]:
    rng = np.random.default_rng(5)
    for k in range(int(duration_s * SCAN_HZ)):
        for name, T in MOUNTS.items():
            t0 = k / SCAN_HZ + 0.004 * list(MOUNTS).index(name)  # scanners not synchronised
            pts, dt = line_scan(scene, pose_fn, T, t0, scan_time_s=0.02)
            r = np.linalg.norm(pts, axis=1, keepdims=True)
            pts = pts * (1 + rng.normal(0, noise_m, r.shape) / r)
            yield Sweep(t=t0, sensor=name, kind="scan", points_xyz=pts, point_dt=dt)


def rig() -> Rig:
    return Rig({n: SensorMount(frame=n, topic=f"/{n}/scan", T_base_sensor=T) for n, T in MOUNTS.items()})


def test_pushbroom_cloud_lies_on_the_scene() -> None:
    scene = row_scene()
    tk = np.arange(0.0, 12.5, 0.1)  # the trajectory at 10 Hz, e.g. fuse_trajectory's keys
    traj = Trajectory(t=tk, T_world_base=pose_fn(tk))
    cfg = TrajectoryConfig(pushbroom={"chunk_points": 20_000})
    report = PushbroomReport()
    chunks = list(assemble_pushbroom(scans(scene, 12.0), traj, rig(), cfg, report))
    sizes = [len(c) for c in chunks]
    cloud = np.concatenate(chunks)
    sample = cloud[np.random.default_rng(0).choice(len(cloud), 40_000, replace=False)]
    d = scene.distance(sample)
    print(f"\npushbroom: {report.n_scans} scans, {report.n_points} points in {len(chunks)} chunks, "
          f"distance to the surface median {np.median(d) * 1000:.1f} mm, 95% {np.percentile(d, 95) * 1000:.1f} mm")
    assert report.n_scans == 3 * 300 and report.n_points == len(cloud)
    assert set(report.points_per_sensor) == set(MOUNTS)
    assert len(chunks) > 5 and max(sizes[:-1]) < 20_000 + 400  # streamed: a chunk is chunk_points plus one scan
    assert np.median(d) < 0.01 and np.percentile(d, 95) < 0.02
    on_plants = sample[(sample[:, 2] > 0.12) & (np.abs(sample[:, 1]) < 0.3)]
    assert len(on_plants) > 1000  # the row itself is covered, not only the soil


def test_each_point_can_carry_its_unit_vector_to_the_sensor() -> None:
    """views=True: (K, 6) chunks; the point plus its range along the view vector is the scanner at its firing."""
    scene = row_scene()
    tk = np.arange(0.0, 2.5, 0.1)
    traj = Trajectory(t=tk, T_world_base=pose_fn(tk))
    sweeps = [s for s in scans(scene, 2.0, noise_m=0.0) if s.sensor == "lidar_left"][:5]
    for sweep in sweeps:
        sweep = Sweep(t=sweep.t, sensor=sweep.sensor, kind="scan", points_xyz=sweep.points_xyz, point_dt=None)
        plain = np.concatenate(list(assemble_pushbroom([sweep], traj, rig(), TrajectoryConfig())))
        out = np.concatenate(list(assemble_pushbroom([sweep], traj, rig(), TrajectoryConfig(), views=True)))
        assert out.shape == (len(plain), 6)
        np.testing.assert_allclose(out[:, :3], plain)
        np.testing.assert_allclose(np.linalg.norm(out[:, 3:], axis=1), 1.0, atol=1e-9)
        r = np.linalg.norm(sweep.points_xyz, axis=1)
        r = r[(r >= TrajectoryConfig().pushbroom.min_range_m) & (r <= TrajectoryConfig().pushbroom.max_range_m)]
        origin = (se3.interpolate(tk, pose_fn(tk), np.array([sweep.t]))[0] @ MOUNTS["lidar_left"])[:3, 3]
        np.testing.assert_allclose(out[:, :3] + r[:, None] * out[:, 3:], np.tile(origin, (len(out), 1)), atol=1e-6)


def test_pushbroom_drops_points_outside_the_trajectory_and_names_unknown_scanners() -> None:
    scene = row_scene()
    tk = np.arange(0.0, 1.0, 0.1)
    traj = Trajectory(t=tk, T_world_base=pose_fn(tk))
    report = PushbroomReport()
    list(assemble_pushbroom(scans(scene, 1.2), traj, rig(), TrajectoryConfig(), report))
    assert report.n_dropped_time > 0 and report.n_points > 0
    bad = Sweep(t=0.5, sensor="lidar_rear", kind="scan", points_xyz=np.ones((3, 3)), point_dt=np.zeros(3))
    with pytest.raises(InputError, match="lidar_rear"):
        list(assemble_pushbroom([bad], traj, rig(), TrajectoryConfig()))


def test_sweeps_fired_in_a_turn_are_left_out() -> None:
    """Straight for 4 s, a turn at 0.3 rad/s (a U-turn's rate) for 4 s, straight again: only the turn's scans go."""
    t = np.arange(0.0, 12.0, 0.05)
    yaw = 0.3 * np.clip(t - 4.0, 0.0, 4.0)
    T = se3.pose2(0.28 * t, np.zeros_like(t), yaw)
    traj = Trajectory(t=t, T_world_base=T)
    sweeps = [Sweep(float(s), "lidar_centre", "scan", np.array([[1.0, 0.0, 0.0], [1.2, 0.1, 0.0]]), None)
              for s in np.arange(0.0, 11.9, 0.1)]
    report = PushbroomReport()
    kept = np.concatenate(list(assemble_pushbroom(sweeps, traj, rig(), TrajectoryConfig(), report)))
    turning = sum(abs(np.interp(s.t, t, np.gradient(yaw, t))) > 0.15 for s in sweeps)
    assert report.n_dropped_turning > 0 and abs(report.n_dropped_turning - turning) <= 10  # the 1 s window blurs the edges
    assert report.n_scans == len(sweeps) - report.n_dropped_turning and len(kept) == 2 * report.n_scans
    everything = PushbroomReport()
    list(assemble_pushbroom(sweeps, traj, rig(), TrajectoryConfig(pushbroom={"max_yaw_rate_rad_s": None}), everything))
    assert everything.n_dropped_turning == 0 and everything.n_scans == len(sweeps)


def test_sweeps_of_a_standing_platform_are_kept_once_per_sensor() -> None:
    """2 s standing, then 0.28 m/s: of the standing scans each sensor keeps its first; every moving scan is kept."""
    t = np.arange(0.0, 6.0, 0.05)
    T = se3.pose2(0.28 * np.clip(t - 2.0, 0.0, None), np.zeros_like(t), np.zeros_like(t))
    traj = Trajectory(t=t, T_world_base=T)
    pts = np.array([[1.0, 0.0, 0.0]])
    sweeps = [Sweep(float(s), name, "scan", pts, None) for s in np.arange(0.0, 5.9, 0.04) for name in ("lidar_left", "lidar_right")]
    report = PushbroomReport()
    list(assemble_pushbroom(sweeps, traj, rig(), TrajectoryConfig(), report))
    standing = sum(s.t <= 2.0 for s in sweeps)
    assert report.n_dropped_still == standing - 2 and report.n_scans == len(sweeps) - standing + 2  # 1.1 cm per scan > 5 mm
    every = PushbroomReport()
    list(assemble_pushbroom(sweeps, traj, rig(), TrajectoryConfig(pushbroom={"min_travel_m": 0.0}), every))
    assert every.n_dropped_still == 0 and every.n_scans == len(sweeps)
