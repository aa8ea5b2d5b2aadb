"""L-PC localisation in the G-PC (seed 001 §2.3 and §3.3): where is the platform in the map?

The seed registers the local cloud (L-PC, in the platform's odometry frame)
onto the general one (G-PC) in two phases, a coarse alignment (NDT, from the
normals) then key points; here:

1. candidates: without a guess, global RANSAC over mutual FPFH matches of
   voxel keypoints; with a guess (GNSS, odometry), the guess itself plus a
   RANSAC over matches gated around it (register.gated_ransac), against the
   G-PC cropped to the guessed footprint;
2. each candidate is refined by coarse-to-fine point-to-plane ICP (or GICP) on the G-PC's surface: each G-PC
   point moved along its normal onto the mean of its neighbours (register.smooth_surface), since the raw
   points' noise makes local minima on bare soil (LpcConfig.surface_radius_m);
3. the best is verified: inlier fraction of all points and of the structure
   points (plants: the ground of the next row fits as well as this one's, the
   plants do not), inlier RMSE, and with a guess the gate itself.

A guess one row off (ARCHITECTURE.md, "crop rows repeat") is REJECTED, never
corrected: the true pose lies outside the gate by construction, every match
that could reach it is gated out, and what remains inside the gate (the wrong
row) fails the structure test, so the answer is `ok=False` with the reason.
Correcting it would mean trusting a match beyond the stated prior, which is
the row jump the pose graph must be protected from.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import open3d as o3d
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from pipeline.errors import InputError
from stages.lpc.config import LpcConfig
from stages.lpc.register import Features, cloud, features, gated_ransac, global_ransac, refine_icp, smooth_surface


class GpcLike(Protocol):
    """What localisation needs of a G-PC; stages.gpc.Gpc has it (a stage imports no other stage)."""

    @property
    def points(self) -> NDArray[np.float64]: ...  # (N, 3) field ENU

    @property
    def normals(self) -> NDArray[np.float64]: ...  # (N, 3) unit

    def ground_height_at(self, xy: NDArray[np.float64]) -> NDArray[np.float64]: ...  # (M, 2) -> (M,)

    def __len__(self) -> int: ...


@dataclass(frozen=True, eq=False)
class LpcMap:
    """A G-PC prepared for many localisations (`prepare_map`): the map's keypoints with their FPFH descriptors and
    a KD-tree of its points, computed once for the whole map.

    A robot loads a map once and then localises many times. Without a prepared map, every query computes FPFH for
    the map keypoints around its guess again (1.1 s of a 6.4 s one-sweep query on 2018-05-04), builds a KD-tree
    over the cropped G-PC again (0.4 s) and smooths the crop into its surface again (about 20 s for the 1.2 M
    points of a 12 m L-PC's crop). The descriptors are the whole map's, so none is cut short at the edge of
    a query's crop. The keypoints lie on the whole map's voxel grid, not the crop's, so answers can differ from an
    unprepared query's by the ICP's noise. The ICP still runs on the cropped G-PC."""

    gpc: GpcLike
    surface: NDArray[np.float64]  # (N, 3) the G-PC's points on its surface (register.smooth_surface)
    keypoints: o3d.geometry.PointCloud  # the surface voxel down-sampled to feature_voxel_m, with normals
    descriptors: NDArray[np.float64]  # (K, 33) FPFH of every keypoint
    keypoint_tree: cKDTree  # over the keypoints
    tree: cKDTree  # over every G-PC point as measured (the verification's nearest neighbours)
    feature_config: tuple[float, ...]  # (feature_voxel_m, fpfh_normal_radius_m, fpfh_radius_m, surface_radius_m,
    # surface_neighbours) used


def _feature_config(config: LpcConfig) -> tuple[float, ...]:
    return (config.feature_voxel_m, config.fpfh_normal_radius_m, config.fpfh_radius_m, config.surface_radius_m,
            config.surface_neighbours)


def prepare_map(gpc: GpcLike, config: LpcConfig) -> LpcMap:
    """The G-PC with its surface, keypoints, FPFH descriptors and KD-trees for localize_lpc (about 40 s on a full
    date of 1.7 M points, two cores: the surface takes 30 of them; once per map)."""
    if len(gpc) < 10:
        raise InputError(f"prepare_map: the G-PC has {len(gpc)} points (need 10)")
    tree = cKDTree(gpc.points)  # the surface's neighbours and the verification's
    surface = smooth_surface(gpc.points, gpc.normals, config.surface_radius_m, config.surface_neighbours, tree)
    kp, desc = features(cloud(surface, gpc.normals), config)
    return LpcMap(gpc, surface, kp, desc, cKDTree(np.asarray(kp.points)), tree, _feature_config(config))


def _map_features(prepared: LpcMap, near: NDArray[np.float64] | None, radius: float) -> Features:
    """The prepared map's keypoints and descriptors, all of them (near None) or those within radius of a point of
    near (P, 3)."""
    if near is None:
        return prepared.keypoints, prepared.descriptors
    hits = prepared.keypoint_tree.query_ball_point(near, r=radius)
    sel = np.unique(np.fromiter(itertools.chain.from_iterable(hits), dtype=np.int64))
    return prepared.keypoints.select_by_index(sel.tolist()), prepared.descriptors[sel]


@dataclass(frozen=True, eq=False)
class LpcResult:
    """Answer of one localisation; a failed one (ok False) carries the reason and no trusted pose."""

    ok: bool
    T_map_local: NDArray[np.float64]  # (4, 4) local (odometry) frame -> G-PC frame (field ENU)
    fitness: float  # inlier fraction of the L-PC within verify_distance_m
    inlier_rmse: float  # metres
    reason: str = ""
    structure_fitness: float = math.nan  # inlier fraction of the structure points, NaN when too few
    report: dict[str, Any] = field(default_factory=dict)


def pose_error(T_est: NDArray[np.float64], T_true: NDArray[np.float64]) -> tuple[float, float]:
    """Translation error (mm) of the local origin and rotation error (deg) of T_est (4, 4) against T_true (4, 4)."""
    dt = float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3])) * 1000.0
    dR = T_true[:3, :3].T @ T_est[:3, :3]
    return dt, math.degrees(math.acos(float(np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0))))


def _yaw(T: NDArray[np.float64]) -> float:
    return math.atan2(float(T[1, 0]), float(T[0, 0]))


def _crop(gpc: GpcLike, local_xyz: NDArray[np.float64], guess: NDArray[np.float64], grow: float) -> NDArray[np.int64]:
    """Indices of the G-PC points within `grow` (horizontally) of a guessed L-PC point: a spinning lidar's L-PC is
    a set of rings, and the G-PC between them has nothing to match (and would cost FPFH time)."""
    xy = (local_xyz @ guess[:3, :3].T + guess[:3, 3])[:, :2]
    lo, hi = xy.min(axis=0) - grow, xy.max(axis=0) + grow
    inside = np.flatnonzero(np.all((gpc.points[:, :2] >= lo) & (gpc.points[:, :2] <= hi), axis=1))
    cell = grow / 2  # the footprint thinned to cells of grow / 2: a point within grow / 2 of one is within grow
    seeds = np.unique(np.floor(xy / cell), axis=0) * cell + cell / 2
    d, _ = cKDTree(seeds).query(gpc.points[inside, :2], distance_upper_bound=grow + cell)
    return inside[d <= grow + cell * 0.7072]


def _verify(
    local_xyz: NDArray[np.float64], T: NDArray[np.float64], tree: cKDTree, normals: NDArray[np.float64], gpc: GpcLike,
    config: LpcConfig,
) -> tuple[float, float, float, int]:
    """(fitness, inlier RMSE m, structure fitness or NaN, structure point count) of a pose.

    Inliers have a map point within verify_distance_m; their residual is the
    point-to-plane distance along the map normal (the point-to-point distance
    would measure the G-PC's voxel spacing, not the fit).
    """
    p = local_xyz @ T[:3, :3].T + T[:3, 3]
    d, j = tree.query(p, distance_upper_bound=config.verify_distance_m)
    inl = np.isfinite(d)
    q = tree.data[j[inl]]
    res = np.abs(np.sum((p[inl] - q) * normals[j[inl]], axis=1))
    rmse = float(np.sqrt(np.mean(res**2))) if inl.any() else math.inf
    structure = p[:, 2] - gpc.ground_height_at(p[:, :2]) > config.structure_height_m
    n_s = int(structure.sum())
    s_fit = float(inl[structure].mean()) if n_s >= min(config.structure_test_min_points,
                                                         max(config.min_structure_points, 1)) else math.nan
    return float(inl.mean()), rmse, s_fit, n_s


def _checks(
    T: NDArray[np.float64], guess: NDArray[np.float64] | None, fit: float, rmse: float, s_fit: float, config: LpcConfig
) -> list[str]:
    """Why a refined pose fails verification (empty: it passes)."""
    reasons: list[str] = []
    if guess is not None:
        shift = float(np.linalg.norm(T[:2, 3] - guess[:2, 3]))
        dyaw = abs(math.degrees((_yaw(T) - _yaw(guess) + math.pi) % (2 * math.pi) - math.pi))
        if shift > config.gate_radius_m or dyaw > config.gate_yaw_deg:
            reasons.append(f"pose {shift:.2f} m / {dyaw:.1f} deg from the guess, outside the gate")
    if fit < config.min_fitness:
        reasons.append(f"fitness {fit:.2f} < {config.min_fitness}")
    if not math.isnan(s_fit) and s_fit < config.min_structure_fitness:
        reasons.append(f"structure fitness {s_fit:.2f} < {config.min_structure_fitness} (wrong row?)")
    if rmse > config.max_rmse_m:
        reasons.append(f"inlier rmse {rmse * 1000:.1f} mm > {config.max_rmse_m * 1000:.1f} mm")
    return reasons


def localize_lpc(
    local_points: NDArray[np.float64], gpc: GpcLike | LpcMap, initial_guess: NDArray[np.float64] | None,
    config: LpcConfig, tracked: bool = False,
) -> LpcResult:
    """T_map_local of an L-PC (M, 3) in its local frame, against the G-PC (or one prepared by prepare_map, for
    many queries); initial_guess (4, 4) or None.

    tracked: the guess is a verified answer for this local frame (the L-PC has grown since), so the ICP starts from
    it alone, without keypoints and RANSAC; verification and the gate are the same."""
    if tracked and initial_guess is None:
        raise InputError("localize_lpc: tracked=True needs the previous answer as initial_guess")
    prepared = gpc if isinstance(gpc, LpcMap) else None
    if prepared is not None:
        if prepared.feature_config != _feature_config(config):
            raise InputError(f"localize_lpc: the map was prepared with (feature_voxel_m, fpfh_normal_radius_m, "
                             f"fpfh_radius_m, surface_radius_m, surface_neighbours) = {prepared.feature_config}, "
                             f"the config asks for "
                             f"{_feature_config(config)}: prepare it again with this config")
        gpc = prepared.gpc
    t0 = time.perf_counter()
    pts = np.asarray(local_points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 10:
        raise InputError(f"localize_lpc: expected an (M >= 10, 3) L-PC, got shape {pts.shape}")
    pts = pts[np.isfinite(pts).all(axis=1)]
    n_in = len(pts)
    pts = pts[np.hypot(pts[:, 0], pts[:, 1]) <= config.max_range_m]
    if len(pts) < 10:
        raise InputError(f"localize_lpc: {len(pts)} of {n_in} L-PC points lie within lpc.max_range_m = "
                         f"{config.max_range_m} m of the local origin (need 10)")
    o3d.utility.random.seed(config.seed)
    local = cloud(pts).voxel_down_sample(config.voxel_m)
    local.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=config.normal_radius_m, max_nn=30))
    local_xyz = np.asarray(local.points)
    guess = None if initial_guess is None else np.asarray(initial_guess, dtype=np.float64)
    if guess is not None:
        idx = _crop(gpc, local_xyz, guess, config.gate_radius_m + config.crop_margin_m)
    else:
        idx = np.arange(len(gpc))
    identity = np.eye(4)
    if len(idx) < 10:
        return LpcResult(False, guess if guess is not None else identity, 0.0, math.inf, "no G-PC points around the guess")
    # the surface of the crop (a prepared map's, or smoothed here: the crop reaches gate + margin past every L-PC
    # point, so the surface near the answer sees the same neighbours as the whole map's)
    if prepared is not None:
        tree, normals, surface = prepared.tree, gpc.normals, prepared.surface[idx]
    else:  # one KD-tree over the crop: the surface's neighbours and the verification's
        tree, normals = cKDTree(gpc.points[idx]), gpc.normals[idx]
        surface = smooth_surface(gpc.points[idx], normals, config.surface_radius_m, config.surface_neighbours, tree)
    target = cloud(surface, gpc.normals[idx])
    candidates: list[NDArray[np.float64]] = []
    n_keypoints = [0, 0]
    if tracked:
        assert guess is not None
        candidates.append(guess)
    else:
        local_f = features(local, config)
        # with a guess, only the map keypoints the gated matching can reach: within the gate of a guessed L-PC one
        near = None if guess is None else np.asarray(local_f[0].points) @ guess[:3, :3].T + guess[:3, 3]
        if prepared is not None:
            target_f = _map_features(prepared, near, config.gate_radius_m)
        elif near is None:
            target_f = features(target, config)
        else:
            target_f = features(target, config, near, config.gate_radius_m)
        n_keypoints = [len(local_f[0].points), len(target_f[0].points)]
        if guess is None:
            candidates.append(global_ransac(local_f, target_f, config))
        else:
            gated = gated_ransac(local_f, target_f, guess, config)
            candidates.extend([guess] if gated is None else [gated, guess])
    t1 = time.perf_counter()
    # the verification (the tree above) judges against the points as measured, the surface is the ICP's: smoothing
    # pulls a small plant's points towards the soil around it, and on the surface the right answers of 2018-05-15 S02
    # and S03 fitted 69 % of their structure points, under min_structure_fitness. The prepared tree holds the whole map:
    # every point within verify_distance_m of an answer inside the gate lies in the crop too, so the verification
    # is the same
    best: tuple[tuple[float, float], NDArray[np.float64], float, float, float, int, list[str]] | None = None
    for c in candidates:  # the first candidate that verifies wins; otherwise the best scoring one is reported
        T = refine_icp(local, target, c, config)
        fit, rmse, s_fit, n_s = _verify(local_xyz, T, tree, normals, gpc, config)
        reasons = _checks(T, guess, fit, rmse, s_fit, config)
        score = (0.0 if math.isnan(s_fit) else s_fit, fit)
        if best is None or not reasons or score > best[0]:
            best = (score, T, fit, rmse, s_fit, n_s, reasons)
        if not reasons:
            break
    assert best is not None
    _, T, fit, rmse, s_fit, n_s, reasons = best
    ok = not reasons
    tested = s_fit  # the structure test's fitness, on as few as structure_test_min_points
    if n_s < config.min_structure_points:  # too few to place the platform: the ground did, and it is not tracked
        s_fit = math.nan
        if ok:
            reasons.append(f"only {n_s} structure points: verified on the ground alone")
    report = {
        "n_local": int(n_in),
        "n_local_in_range": int(len(pts)),
        "n_local_down": int(len(local_xyz)),
        "n_map": int(len(idx)),
        "n_keypoints": n_keypoints,
        "tracked": tracked,
        "n_candidates": len(candidates),
        "used_guess": guess is not None,
        "prepared_map": prepared is not None,
        "n_structure": n_s,
        "structure_fitness_tested": tested,
        "timings_s": {"global": t1 - t0, "icp_verify": time.perf_counter() - t1},
    }
    return LpcResult(ok, T, fit, rmse, "; ".join(reasons), s_fit, report)
