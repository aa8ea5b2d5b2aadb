"""Cross-lane consistency of the lidar map (issue 4): lane clouds registered onto each other, as graph factors.

A row crop is driven in lanes (straight runs between U-turns) and each row is seen
from the two lanes beside it. When the trajectory of one lane is off against its
neighbour's by a few cm (the camera map's scale error moves lanes apart across the
field; its keyframe priors are correlated within a lane), the ground of the lidar map
gets two layers and the plants double. Here:
- find_lanes: the straight runs of a trajectory (heading rate below a threshold,
  moving, long enough), each split into chunks of `chunk_m` along the track;
- lane_clouds: every sweep placed by the trajectory (pushbroom.place_scan, points
  within `max_range_m` of their sensor), one voxel-thinned cloud per lane chunk;
- register_lanes: each chunk of lane i registered (open3d point-to-plane ICP, robust
  Tukey loss, about the overlap's centroid) onto the whole cloud of every other lane
  j > i within `max_lane_distance_m`: the world-frame correction C with C @ chunk ~ lane j;
- lane_factors: each match as BetweenFactorPose3 measurements between keys of the
  chunk (a) and the keys of lane j nearest to them (b): inv(T_a) @ inv(C) @ T_b, the
  relative pose the corrected clouds would have. fuse_trajectory adds them with a robust kernel
  (`loop_closures`), so the camera-map priors and the odometry bend smoothly through the turns.
cross_lane_factors does the three in one call over a stream of sweeps.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.types import Rig, Sweep
from stages.trajectory import se3
from stages.trajectory.config import LanesConfig, TrajectoryConfig
from stages.trajectory.pushbroom import TimedPoses, place_scan

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Lane:
    """One straight run of the trajectory, t0..t1, cut into chunks at the times `chunk_t` (n_chunks + 1,)."""

    index: int
    t0: float
    t1: float
    chunk_t: tuple[float, ...]
    heading_rad: float
    length_m: float


@dataclass(frozen=True, eq=False)
class LaneMatch:
    """Chunk `chunk` of lane i registered onto lane j: C (4, 4) world frame, C @ points_i ~ points_j."""

    lane_i: int
    chunk: int
    lane_j: int
    C: F64
    fitness: float
    rmse_m: float
    n_points: int
    accepted: bool
    reason: str = ""
    centre: F64 | None = None  # (3,) centroid of the chunk, where the report gives C's translation


@dataclass(frozen=True, eq=False)
class LaneFactors:
    """Loop closures (key a, key b, T_rel (4, 4), sigmas (6,) gtsam [rot, trans]) and what made them."""

    factors: list[tuple[int, int, F64, F64]]
    lanes: list[Lane]
    matches: list[LaneMatch]
    report: dict[str, Any] = field(default_factory=dict)


def _heading(T: F64) -> F64:
    return np.unwrap(np.arctan2(T[:, 1, 0], T[:, 0, 0]))


def find_lanes(t: F64, T_world_base: F64, config: LanesConfig) -> list[Lane]:
    """The straight runs (Lane) of a base_link trajectory t (M,), T (M, 4, 4), in time order."""
    t = np.asarray(t, dtype=np.float64)
    T = np.asarray(T_world_base, dtype=np.float64)
    if len(t) < 3:
        return []
    # heading rate and speed over a centred window (the fused poses jitter from key to key)
    half = config.window_s / 2
    lo = np.searchsorted(t, t - half, side="left")
    hi = np.clip(np.searchsorted(t, t + half, side="right") - 1, 0, len(t) - 1)
    dt = np.maximum(t[hi] - t[lo], 1e-9)
    yaw = _heading(T)
    rate = np.abs(yaw[hi] - yaw[lo]) / dt
    speed = np.linalg.norm(T[hi, :2, 3] - T[lo, :2, 3], axis=1) / dt
    straight = (rate <= config.max_yaw_rate_rad_s) & (speed >= config.min_speed_m_s) & (hi > lo)
    edges = np.flatnonzero(np.diff(np.r_[0, straight.astype(np.int8), 0]))
    lanes: list[Lane] = []
    for a, b in zip(edges[::2], edges[1::2]):
        seg = slice(int(a), int(b))
        p = T[seg, :2, 3]
        s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
        if s[-1] < config.min_length_m:
            continue
        n = max(1, int(round(s[-1] / config.chunk_m)))
        cuts = np.interp(np.linspace(0, s[-1], n + 1), s, t[seg])
        lanes.append(Lane(len(lanes), float(t[a]), float(t[b - 1]), tuple(float(c) for c in cuts),
                          float(np.median(yaw[seg])), float(s[-1])))
    return lanes


def _voxel(points: F64, voxel_m: float) -> F64:
    import open3d as o3d

    if not len(points):
        return points
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    return np.asarray(pcd.voxel_down_sample(voxel_m).points)


def lane_clouds(scans: Iterable[Sweep], trajectory: TimedPoses, rig: Rig, lanes: list[Lane],
                config: TrajectoryConfig) -> list[list[F64]]:
    """Per lane, per chunk, the cloud (K, 3) in ENU of the sweeps fired in that chunk, voxel-thinned.

    Points beyond lanes.max_range_m of their sensor are left out (their position depends most on the heading and the
    tilt, and the near ground is what both lanes see densely)."""
    lc = config.lanes
    bufs: list[list[list[F64]]] = [[[] for _ in range(len(L.chunk_t) - 1)] for L in lanes]
    sizes = [[0] * (len(L.chunk_t) - 1) for L in lanes]
    starts = np.array([L.t0 for L in lanes])
    for scan in scans:
        if scan.sensor not in rig or not len(lanes):
            continue
        k = int(np.searchsorted(starts, scan.t, side="right")) - 1
        if k < 0 or scan.t > lanes[k].t1:
            continue
        L = lanes[k]
        c = int(np.clip(np.searchsorted(L.chunk_t, scan.t, side="right") - 1, 0, len(L.chunk_t) - 2))
        r = np.linalg.norm(scan.points_xyz, axis=1)
        keep = r <= lc.max_range_m
        if not keep.any():
            continue
        sub = replace(scan, points_xyz=scan.points_xyz[keep],
                      point_dt=None if scan.point_dt is None else scan.point_dt[keep])
        pts = place_scan(sub, trajectory, rig[scan.sensor].T_base_sensor, config)
        if len(pts):
            bufs[k][c].append(pts)
            sizes[k][c] += len(pts)
            if sizes[k][c] > 400_000:  # bound memory by the area covered
                bufs[k][c] = [_voxel(np.concatenate(bufs[k][c]), lc.voxel_m)]
                sizes[k][c] = len(bufs[k][c][0])
    return [[_voxel(np.concatenate(b), lc.voxel_m) if b else np.zeros((0, 3)) for b in lane] for lane in bufs]


def _lateral_distance(lane_a: Lane, lane_b: Lane, trajectory: TimedPoses) -> float:
    """Median horizontal distance of lane b's positions from lane a's line (m)."""
    t = np.asarray(trajectory.t)
    T = np.asarray(trajectory.T_world_base)
    pa = T[(t >= lane_a.t0) & (t <= lane_a.t1), :2, 3]
    pb = T[(t >= lane_b.t0) & (t <= lane_b.t1), :2, 3]
    if not len(pa) or not len(pb):
        return float("inf")
    d = np.array([np.cos(lane_a.heading_rad), np.sin(lane_a.heading_rad)])
    n = np.array([-d[1], d[0]])
    return float(abs(np.median((pb - pa.mean(0)) @ n)))


def _with_normals(points: F64, config: LanesConfig) -> tuple[F64, F64]:
    """points (N, 3) and their normals (N, 3) (hybrid radius / 30-NN PCA)."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=config.normal_radius_m, max_nn=30))
    return points, np.asarray(pcd.normals, dtype=np.float64)


def register_cloud(source: F64, target: F64, config: LanesConfig, target_normals: F64 | None = None,
                   ) -> tuple[F64, float, float, int]:
    """C (4, 4) with C @ source ~ target by point-to-plane ICP (coarse to fine, Tukey loss), about the centroid of the
    overlap; with its fitness, inlier RMSE (m) and the source points in the overlap. The target is cropped to the
    source's horizontal extent (plus the coarsest correspondence distance)."""
    import open3d as o3d
    from scipy.spatial import cKDTree

    reg = o3d.pipelines.registration
    d0 = config.icp_distances_m[0]
    if len(source) and len(target):
        lo, hi = source[:, :2].min(0) - d0, source[:, :2].max(0) + d0
        box = np.all((target[:, :2] >= lo) & (target[:, :2] <= hi), axis=1)
        target = target[box]
        target_normals = None if target_normals is None else target_normals[box]
    near = (np.isfinite(cKDTree(target).query(source, distance_upper_bound=d0)[0]) if len(source) and len(target)
            else np.zeros(len(source), bool))
    if near.sum() < config.min_overlap_points:
        return np.eye(4), 0.0, float("nan"), int(near.sum())
    if target_normals is None:
        target, target_normals = _with_normals(target, config)
    centre = source[near].mean(axis=0)
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(source[near] - centre))
    tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(target - centre))
    tgt.normals = o3d.utility.Vector3dVector(target_normals)
    T = np.eye(4)
    res = None
    for dist in config.icp_distances_m:
        est = reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=dist))
        res = reg.registration_icp(src, tgt, dist, T, est,
                                   reg.ICPConvergenceCriteria(max_iteration=config.icp_iterations))
        T = np.asarray(res.transformation)
    assert res is not None
    Tc = np.eye(4)
    Tc[:3, 3] = centre
    return Tc @ T @ se3.inv(Tc), float(res.fitness), float(res.inlier_rmse), int(near.sum())


def register_lanes(clouds: list[list[F64]], lanes: list[Lane], trajectory: TimedPoses,
                   config: LanesConfig) -> list[LaneMatch]:
    """Each chunk of lane i registered onto the whole of every lane j > i within max_lane_distance_m."""
    out: list[LaneMatch] = []
    whole = [np.concatenate(c) if c else np.zeros((0, 3)) for c in clouds]
    normals: dict[int, tuple[F64, F64]] = {}
    for i, Li in enumerate(lanes):
        for j in range(i + 1, len(lanes)):
            if _lateral_distance(Li, lanes[j], trajectory) > config.max_lane_distance_m or len(whole[j]) < 100:
                continue
            if j not in normals:
                normals[j] = _with_normals(whole[j], config)
            for c, chunk in enumerate(clouds[i]):
                C, fit, rmse, n = register_cloud(chunk, *normals[j][:1], config, target_normals=normals[j][1])
                dt = float(np.linalg.norm(C[:3, 3]))
                da = float(np.linalg.norm(se3.so3_log(C[:3, :3][None])[0]))
                why = ("overlap" if n < config.min_overlap_points else "fitness" if fit < config.min_fitness
                       else "too large" if dt > config.max_correction_m or da > config.max_correction_rad else "")
                centre = chunk.mean(axis=0) if len(chunk) else np.zeros(3)
                out.append(LaneMatch(i, c, j, C, fit, rmse, n, not why, why, centre))
    return out


def lane_factors(matches: list[LaneMatch], lanes: list[Lane], t_keys: F64, T_keys: F64,
                 config: LanesConfig) -> list[tuple[int, int, F64, F64]]:
    """(key a, key b, inv(T_a) inv(C) T_b, sigmas (6,)) for every `key_step`-th key a of each accepted chunk,
    b the key of lane j nearest to a horizontally."""
    t_keys, T_keys = np.asarray(t_keys, np.float64), np.asarray(T_keys, np.float64)
    sig = np.array([config.factor_sigma_rad] * 3 + [config.factor_sigma_m] * 3)
    out = []
    for m in matches:
        if not m.accepted:
            continue
        Li, Lj = lanes[m.lane_i], lanes[m.lane_j]
        a_keys = np.flatnonzero((t_keys >= Li.chunk_t[m.chunk]) & (t_keys <= Li.chunk_t[m.chunk + 1]))[::config.key_step]
        b_keys = np.flatnonzero((t_keys >= Lj.t0) & (t_keys <= Lj.t1))
        if not a_keys.size or not b_keys.size:
            continue
        Cinv = se3.inv(m.C)
        pb = T_keys[b_keys, :2, 3]
        for a in a_keys:
            b = int(b_keys[np.argmin(np.linalg.norm(pb - T_keys[a, :2, 3], axis=1))])
            out.append((int(a), b, se3.inv(T_keys[a]) @ Cinv @ T_keys[b], sig))
    return out


def _summary(m: LaneMatch) -> dict[str, Any]:
    from scipy.spatial.transform import Rotation

    rpy = Rotation.from_matrix(m.C[:3, :3]).as_euler("xyz", degrees=True)
    c = np.zeros(3) if m.centre is None else m.centre
    moved = se3.transform(m.C[None], c[None])[0] - c  # the correction's translation at the chunk, not at the origin
    return {"lane_i": m.lane_i, "chunk": m.chunk, "lane_j": m.lane_j, "accepted": m.accepted, "reason": m.reason,
            "dxyz_cm": [round(float(v) * 100, 2) for v in moved], "drpy_deg": [round(float(v), 3) for v in rpy],
            "fitness": round(m.fitness, 3), "rmse_cm": round(m.rmse_m * 100, 2), "n_points": m.n_points}


def cross_lane_factors(scans: Iterable[Sweep], trajectory: TimedPoses, rig: Rig, t_keys: F64,
                       config: TrajectoryConfig) -> LaneFactors:
    """Lanes of `trajectory` (the fused poses at t_keys), their clouds from `scans`, the cross-lane registrations
    and the loop closures for fuse_trajectory(loop_closures=...)."""
    t0 = time.perf_counter()
    lc = config.lanes
    T_keys = se3.interpolate(np.asarray(trajectory.t), np.asarray(trajectory.T_world_base), np.asarray(t_keys))
    lanes = find_lanes(np.asarray(trajectory.t), np.asarray(trajectory.T_world_base), lc)
    report: dict[str, Any] = {"n_lanes": len(lanes),
                              "lanes": [{"t0": L.t0, "t1": L.t1, "length_m": round(L.length_m, 2),
                                         "chunks": len(L.chunk_t) - 1} for L in lanes]}
    if len(lanes) < 2:
        report["elapsed_s"] = round(time.perf_counter() - t0, 3)
        return LaneFactors([], lanes, [], report)
    clouds = lane_clouds(scans, trajectory, rig, lanes, config)
    t1 = time.perf_counter()
    matches = register_lanes(clouds, lanes, trajectory, lc)
    factors = lane_factors(matches, lanes, t_keys, T_keys, lc)
    report.update(n_matches=len(matches), n_accepted=sum(m.accepted for m in matches), n_factors=len(factors),
                  matches=[_summary(m) for m in matches],
                  timings_s={"clouds": round(t1 - t0, 2), "registration": round(time.perf_counter() - t1, 2)})
    report["elapsed_s"] = round(time.perf_counter() - t0, 3)
    return LaneFactors(factors, lanes, matches, report)
