"""Registration building blocks of the L-PC localisation (open3d.pipelines.registration).

- keypoints and FPFH descriptors (`voxel_down_sample`, `estimate_normals`,
  `compute_fpfh_feature`), as seed 001 §3.2.2 extracts key points to match;
- global RANSAC over mutual feature matches
  (`registration_ransac_based_on_feature_matching`), when nothing is known;
- gated RANSAC (`registration_ransac_based_on_correspondence`) when a guess
  exists: each L-PC keypoint is matched to the map keypoint nearest in
  descriptor space among those within the gate of where the guess puts it, so
  a repeating row further away can never supply a match;
- coarse-to-fine ICP (`registration_icp` point-to-plane on the G-PC normals,
  or `registration_generalized_icp`), standing in for the seed's NDT stage
  (§2.3.1), which open3d does not have.
"""

from __future__ import annotations

import itertools

import numpy as np
import open3d as o3d
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from stages.lpc.config import LpcConfig

reg = o3d.pipelines.registration
Features = tuple[o3d.geometry.PointCloud, NDArray[np.float64]]  # keypoint cloud, (K, 33) FPFH descriptors


def cloud(points: NDArray[np.float64], normals: NDArray[np.float64] | None = None) -> o3d.geometry.PointCloud:
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=np.float64)))
    if normals is not None:
        pcd.normals = o3d.utility.Vector3dVector(np.ascontiguousarray(normals, dtype=np.float64))
    return pcd


def features(pcd: o3d.geometry.PointCloud, config: LpcConfig, near: NDArray[np.float64] | None = None,
             radius: float = 0.0) -> Features:
    """Keypoints (voxel down-sampled) and their FPFH descriptors (K, 33).

    near (P, 3), radius: only the keypoints within radius of one of these points get a descriptor and are returned
    (the gated matching never looks elsewhere); their neighbourhoods still use every keypoint, so the descriptors
    are those of the whole cloud.
    """
    kp = pcd.voxel_down_sample(config.feature_voxel_m)
    kp.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=config.fpfh_normal_radius_m, max_nn=30))
    kp.orient_normals_to_align_with_direction(np.array([0.0, 0.0, 1.0]))
    search = o3d.geometry.KDTreeSearchParamHybrid(radius=config.fpfh_radius_m, max_nn=100)
    if near is None:
        fpfh = reg.compute_fpfh_feature(kp, search)  # type: ignore[call-arg]  # the stub drops indices' default (all)
        return kp, np.asarray(fpfh.data, dtype=np.float64).T
    d, _ = cKDTree(near).query(np.asarray(kp.points), distance_upper_bound=radius)
    sel = np.flatnonzero(np.isfinite(d))
    fpfh = reg.compute_fpfh_feature(kp, search, sel.tolist())
    return kp.select_by_index(sel.tolist()), np.asarray(fpfh.data, dtype=np.float64).T


def _checkers(config: LpcConfig) -> list[reg.CorrespondenceChecker]:
    return [
        reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
        reg.CorrespondenceCheckerBasedOnDistance(config.ransac_distance_m),
    ]


def global_ransac(local: Features, target: Features, config: LpcConfig) -> NDArray[np.float64]:
    """T_map_local (4, 4) from RANSAC over mutual FPFH matches (no prior)."""
    to_feature = reg.Feature()
    to_feature.data = local[1].T.copy()
    tg_feature = reg.Feature()
    tg_feature.data = target[1].T.copy()
    result = reg.registration_ransac_based_on_feature_matching(
        local[0], target[0], to_feature, tg_feature, True, config.ransac_distance_m,
        reg.TransformationEstimationPointToPoint(False), 3, _checkers(config),
        reg.RANSACConvergenceCriteria(config.ransac_iterations, config.ransac_confidence),
    )
    return np.asarray(result.transformation, dtype=np.float64)


def gated_ransac(
    local: Features, target: Features, guess: NDArray[np.float64], config: LpcConfig
) -> NDArray[np.float64] | None:
    """T_map_local (4, 4) from RANSAC over matches within the gate of the guess, or None without enough matches."""
    src = np.asarray(local[0].points) @ guess[:3, :3].T + guess[:3, 3]  # (K, 3) where the guess puts the keypoints
    tgt = np.asarray(target[0].points)
    near = cKDTree(tgt).query_ball_point(src, r=config.gate_radius_m)
    lens = np.fromiter((len(c) for c in near), dtype=np.int64, count=len(near))
    cand = np.fromiter(itertools.chain.from_iterable(near), dtype=np.int64, count=int(lens.sum()))
    owner = np.repeat(np.arange(len(near)), lens)
    cost = np.empty(len(cand))
    for lo in range(0, len(cand), 200_000):  # bounded memory: (chunk, 33) descriptor differences
        sl = slice(lo, lo + 200_000)
        cost[sl] = np.sum((target[1][cand[sl]] - local[1][owner[sl]]) ** 2, axis=1)
    order = np.lexsort((cost, owner))
    first = order[np.r_[True, owner[order][1:] != owner[order][:-1]]] if len(order) else order
    pairs = np.column_stack([owner[first], cand[first]]).astype(np.int32)
    if len(pairs) < 3:
        return None
    result = reg.registration_ransac_based_on_correspondence(
        local[0], target[0], o3d.utility.Vector2iVector(pairs), config.ransac_distance_m,
        reg.TransformationEstimationPointToPoint(False), 3, _checkers(config),
        reg.RANSACConvergenceCriteria(config.ransac_iterations, config.ransac_confidence),
    )
    return np.asarray(result.transformation, dtype=np.float64)


def refine_icp(
    local: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud, init: NDArray[np.float64], config: LpcConfig
) -> NDArray[np.float64]:
    """Coarse-to-fine ICP from init (4, 4): one run per `icp_distances_m`; returns T_map_local (4, 4)."""
    T = np.asarray(init, dtype=np.float64)
    criteria = reg.ICPConvergenceCriteria(
        relative_fitness=1e-7, relative_rmse=1e-7, max_iteration=config.icp_iterations
    )
    for dist in config.icp_distances_m:
        if config.icp_method == "gicp":
            res = reg.registration_generalized_icp(
                local, target, dist, T, reg.TransformationEstimationForGeneralizedICP(), criteria
            )
        else:
            res = reg.registration_icp(local, target, dist, T, reg.TransformationEstimationPointToPlane(), criteria)
        if len(res.correspondence_set) >= 3:
            T = np.asarray(res.transformation, dtype=np.float64)
    return T


def smooth_surface(
    points: NDArray[np.float64], normals: NDArray[np.float64], radius: float, neighbours: int,
    tree: cKDTree | None = None, chunk: int = 20_000,
) -> NDArray[np.float64]:
    """The points (N, 3) moved along their unit normals (N, 3) onto the mean of their nearest `neighbours` within
    radius (the point itself included): a moving-least-squares projection of degree 0, the surface the ICP
    registers on (LpcConfig.surface_radius_m). Only the offset along the normal is applied, so the points keep
    their spacing on the surface. tree: a KD-tree over these points when the caller has one (it is built here
    otherwise). Chunked: memory is bounded by chunk times neighbours."""
    pts = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    out = pts.copy()
    if radius <= 0 or neighbours < 2 or len(pts) < 2:
        return out
    tree = cKDTree(pts) if tree is None else tree
    k = min(neighbours, len(pts))
    for lo in range(0, len(pts), chunk):
        p, n = pts[lo:lo + chunk], nrm[lo:lo + chunk]
        d, j = tree.query(p, k=k, distance_upper_bound=radius, workers=-1)
        found = np.isfinite(d)  # a missing neighbour comes back as index len(pts)
        offset = np.einsum("ikj,ij->ik", pts[np.where(found, j, 0)] - p[:, None, :], n) * found
        out[lo:lo + chunk] += n * (offset.sum(axis=1) / found.sum(axis=1))[:, None]
    return out
