"""Assembly of 2-D pushbroom scans into a 3-D cloud in field ENU, streamed in chunks.

Seed 001 §2.3: three SICK 2-D lidars whose scan planes sweep the crop row as
the platform advances at 1 km/h; the G-PC is the scans placed by the
platform's motion. Each point is placed by the platform pose at its own firing
time (SE(3) interpolation of the trajectory, se3.interpolate) composed with
the scanner's mount: p_world = T_world_base(t + dt) @ T_base_sensor @ p_sensor.
Sweeps fired while the platform turns fast (pushbroom.max_yaw_rate_rad_s) are
left out: in a U-turn the heading is least certain and moves every point at range;
so are a sensor's sweeps while the platform stands still (pushbroom.min_travel_m):
they measure the same surface again, and only its noise grows.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError
from pipeline.types import Rig, Sweep
from stages.trajectory import se3
from stages.trajectory.config import TrajectoryConfig

F64 = NDArray[np.float64]


class TimedPoses(Protocol):
    """A trajectory of base_link in ENU: pipeline.types.Trajectory or fusion.FusedTrajectory."""

    t: F64  # (M,)
    T_world_base: F64  # (M, 4, 4)


@dataclass
class PushbroomReport:
    """Counts of an assembly, filled while the chunks are consumed (CONVENTIONS.md §10)."""

    n_scans: int = 0
    n_points: int = 0
    n_dropped_range: int = 0
    n_dropped_time: int = 0  # points outside the trajectory's time span (+ tolerance)
    n_dropped_turning: int = 0  # sweeps fired while the platform turned faster than max_yaw_rate_rad_s
    n_dropped_still: int = 0  # sweeps fired before the platform moved min_travel_m since the sensor's last kept one
    points_per_sensor: dict[str, int] = field(default_factory=dict)


def yaw_rate(trajectory: TimedPoses, window_s: float) -> F64:
    """Heading rate (M,) rad/s at the trajectory's times: the heading change over window_s centred on each."""
    t = np.asarray(trajectory.t, dtype=np.float64)
    if t.size < 2:
        return np.zeros(t.size)
    yaw = np.unwrap(se3.yaw_of(np.asarray(trajectory.T_world_base)))
    lo, hi = np.maximum(t - window_s / 2, t[0]), np.minimum(t + window_s / 2, t[-1])
    span = np.maximum(hi - lo, 1e-9)
    return (np.interp(hi, t, yaw) - np.interp(lo, t, yaw)) / span


def place_scan(scan: Sweep, trajectory: TimedPoses, T_base_sensor: F64, config: TrajectoryConfig,
               report: PushbroomReport | None = None, views: bool = False) -> F64:
    """Points (K, 3) of one scan in ENU, each by the pose at its own time; out-of-range and out-of-span points dropped.

    views: (K, 6) instead, each point followed by the unit vector from it to the sensor that measured it (the
    side a plant was seen from: stages.plants.detect)."""
    p = config.pushbroom
    pts = np.asarray(scan.points_xyz, dtype=np.float64)
    dt = np.zeros(pts.shape[0]) if scan.point_dt is None else np.asarray(scan.point_dt, dtype=np.float64)
    if dt.shape != (pts.shape[0],):
        raise InputError(f"assemble_pushbroom: scan of {scan.sensor} at t={scan.t}: "
                         f"point_dt {dt.shape} vs points {pts.shape}")
    r = np.linalg.norm(pts, axis=1)
    ok_r = (r >= p.min_range_m) & (r <= p.max_range_m)
    t = scan.t + dt
    ok_t = (t >= trajectory.t[0] - p.tolerance_s) & (t <= trajectory.t[-1] + p.tolerance_s)
    keep = ok_r & ok_t
    if report is not None:
        report.n_scans += 1
        report.n_dropped_range += int((~ok_r).sum())
        report.n_dropped_time += int((ok_r & ~ok_t).sum())
    if not keep.any():
        return np.zeros((0, 6 if views else 3))
    u, inv = np.unique(t[keep], return_inverse=True)  # beams of one firing share a pose
    T_ws = se3.interpolate(trajectory.t, trajectory.T_world_base, u, tolerance_s=p.tolerance_s) @ T_base_sensor
    out = se3.transform(T_ws[inv], pts[keep])
    if report is not None:
        report.n_points += out.shape[0]
        report.points_per_sensor[scan.sensor] = report.points_per_sensor.get(scan.sensor, 0) + out.shape[0]
    if views:
        to_sensor = T_ws[inv, :3, 3] - out
        out = np.hstack([out, to_sensor / np.maximum(np.linalg.norm(to_sensor, axis=1, keepdims=True), 1e-12)])
    return out


def assemble_pushbroom(scans: Iterable[Sweep], trajectory: TimedPoses, rig: Rig, config: TrajectoryConfig,
                       report: PushbroomReport | None = None, views: bool = False) -> Iterator[F64]:
    """Chunks (K, 3) of the assembled cloud in ENU, about config.pushbroom.chunk_points each; never the whole cloud.
    views: chunks (K, 6), each point followed by its unit vector to the sensor (place_scan).

    scans: time-ordered Sweeps (kind 'scan'; a 'cloud' with per-point times works the same), each
    placed with rig[sweep.sensor].T_base_sensor. trajectory: base_link in ENU, e.g. fuse_trajectory's.
    """
    if len(trajectory.t) < 1:
        raise InputError("assemble_pushbroom: empty trajectory")
    buf: list[F64] = []
    n = 0
    rate = yaw_rate(trajectory, config.pushbroom.yaw_rate_window_s)
    limit = config.pushbroom.max_yaw_rate_rad_s
    xy = np.asarray(trajectory.T_world_base)[:, :2, 3]
    travelled = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))]  # path length at the poses
    last: dict[str, float] = {}  # path length at each sensor's last kept sweep
    for scan in scans:
        if scan.sensor not in rig:
            raise InputError(f"assemble_pushbroom: sensor {scan.sensor!r} of the scan at t={scan.t} is not in rig.yaml "
                             f"(known: {', '.join(sorted(rig.sensors))})")
        if limit is not None and abs(float(np.interp(scan.t, trajectory.t, rate))) > limit:
            if report is not None:
                report.n_dropped_turning += 1
            continue
        at = float(np.interp(scan.t, trajectory.t, travelled))
        if scan.sensor in last and at - last[scan.sensor] < config.pushbroom.min_travel_m:
            if report is not None:
                report.n_dropped_still += 1
            continue
        last[scan.sensor] = at
        pts = place_scan(scan, trajectory, rig[scan.sensor].T_base_sensor, config, report, views)
        if pts.shape[0]:
            buf.append(pts)
            n += pts.shape[0]
        if n >= config.pushbroom.chunk_points:
            yield np.concatenate(buf)
            buf, n = [], 0
    if buf:
        yield np.concatenate(buf)
