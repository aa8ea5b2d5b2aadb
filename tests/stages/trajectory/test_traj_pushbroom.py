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
