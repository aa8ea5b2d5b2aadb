"""Degenerate lidar registrations: conditioning of the point-to-plane problem and disagreement with other odometry.

ARCHITECTURE.md "Hard cases": on flat ground the rings of a spinning lidar
move with the sensor and ICP reports no motion. kiss-icp (point-to-point)
exposes no Hessian, so the conditioning is measured on the geometry it
registered: for each registered (source) point at the final pose, the plane
of its k nearest local-map points gives a normal n, and the point-to-plane
Jacobian row is [n^T, (p x n)^T] (translation, rotation about the sensor).
The eigenvalues of the translation block sum(n n^T) and of the rotation block
sum((p x n)(p x n)^T) say which directions the scene constrains (Zhang, Kaess
& Singh, "On degeneracy of optimization-based state estimation problems",
ICRA 2016; per-block as in Tuna et al., X-ICP, T-RO 2023). Ground only:
translation x, y and yaw are unconstrained, the min/max ratio is ~0.

Conditioning does not see a biased but well-conditioned registration (a
ground-dominated scene with a few posts): `flag_disagreement` compares the
travel and turn of the lidar trajectory with wheel odometry (or GNSS) over a
window, as the hard case asks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from kiss_icp.voxelization import voxel_down_sample
from scipy.spatial import cKDTree

from stages.trajectory import se3
from stages.trajectory.config import DegeneracyConfig

F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Conditioning:
    """Conditioning of one registration, in the sensor frame: eigen-decompositions of the two blocks of J^T J / n."""

    eig_translation: F64  # (3,) ascending eigenvalues of sum(n n^T) / n_used
    axes_translation: F64  # (3, 3) columns: the matching unit directions
    eig_rotation: F64  # (3,) ascending eigenvalues of sum((p x n)(p x n)^T) / n_used, m^2
    axes_rotation: F64  # (3, 3) columns: the matching rotation axes
    n_used: int  # source points that had a planar neighbourhood

    @property
    def translation_ratio(self) -> float:
        """Smallest / largest translation eigenvalue: 0 when a direction is unconstrained."""
        return float(self.eig_translation[0] / max(self.eig_translation[2], 1e-12))

    @property
    def rotation_ratio(self) -> float:
        return float(self.eig_rotation[0] / max(self.eig_rotation[2], 1e-12))


DEGENERATE = Conditioning(np.zeros(3), np.eye(3), np.zeros(3), np.eye(3), 0)


def _plane_normals(points: F64, cloud: F64, k: int, max_dist: float, min_planarity: float) -> tuple[F64, NDArray[np.bool_]]:
    """Normals (N, 3) of the k-neighbourhoods in cloud (K, 3) of points (N, 3), and which are planar (N,)."""
    normals, ok = np.zeros_like(points), np.zeros(points.shape[0], bool)
    k = min(k, cloud.shape[0])
    if k < 3 or points.shape[0] == 0:
        return normals, ok
    tree = cKDTree(cloud, balanced_tree=False, compact_nodes=False)  # built once per frame: faster unbalanced
    dist, idx = tree.query(points, k=k)
    near = np.flatnonzero(dist[:, -1] <= max_dist)
    nb = cloud[idx[near]]
    nb = nb - nb.mean(1, keepdims=True)
    lam, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))
    planar = lam[:, 1] >= min_planarity * np.maximum(lam[:, 2], 1e-12)  # a line has no normal
    ok[near[planar]] = True
    normals[near[planar]] = vec[planar, :, 0]  # eigenvector of the smallest eigenvalue
    return normals, ok


def normals_from_map(points_world: F64, map_world: F64, config: DegeneracyConfig) -> tuple[F64, NDArray[np.bool_]]:
    """Unit normals (N, 3) of the local-map plane at each point (N, 3) and which points had one (N,).

    Two scales: the map as kiss-icp keeps it, then, where that neighbourhood is a line (the ring of
    a spinning lidar on bare ground, only 0.1 m from its neighbours along the ring but 0.7 m or
    more from the next ring), the map thinned to coarse_voxel_m (kiss-icp's voxel_down_sample), whose
    neighbourhoods span several rings and find the ground plane.
    """
    normals, ok = _plane_normals(points_world, map_world, config.neighbours, config.max_neighbour_distance_m,
                                 config.min_planarity)
    rest = np.flatnonzero(~ok)
    if rest.size:
        coarse = voxel_down_sample(map_world, config.coarse_voxel_m)
        reach = 3 * config.coarse_voxel_m + config.max_neighbour_distance_m
        n2, ok2 = _plane_normals(points_world[rest], coarse, config.neighbours, reach, config.min_planarity)
        normals[rest[ok2]], ok[rest[ok2]] = n2[ok2], True
    return normals, ok


def registration_conditioning(source_sensor: F64, T_world_sensor: F64, map_world: F64,
                              config: DegeneracyConfig, rng: np.random.Generator | None = None) -> Conditioning:
    """Conditioning of the registration of source_sensor (N, 3) at T_world_sensor (4, 4) against map_world (K, 3)."""
    if source_sensor.shape[0] == 0 or map_world.shape[0] < 3:
        return DEGENERATE
    if source_sensor.shape[0] > config.max_points:
        rng = rng or np.random.default_rng(0)
        source_sensor = source_sensor[rng.choice(source_sensor.shape[0], config.max_points, replace=False)]
    n_world, ok = normals_from_map(se3.transform(T_world_sensor, source_sensor), map_world, config)
    if ok.sum() < 6:
        return DEGENERATE
    n = n_world[ok] @ T_world_sensor[:3, :3]  # rotate into the sensor frame: R^T n
    pxn = np.cross(source_sensor[ok], n)
    m = int(ok.sum())
    et, vt = np.linalg.eigh(n.T @ n / m)
    er, vr = np.linalg.eigh(pxn.T @ pxn / m)
    return Conditioning(np.clip(et, 0, None), vt, np.clip(er, 0, None), vr, m)


def weak_axes(eig: F64, axes: F64, min_ratio: float) -> F64:
    """Unit directions (W, 3) whose eigenvalue is below min_ratio times the largest (eig (3,), axes (3, 3) columns)."""
    if not eig[-1] > 1e-12:  # nothing measured: every direction is unconstrained
        return axes.T.copy()
    return axes[:, eig < min_ratio * float(eig[-1])].T


def is_degenerate(c: Conditioning, config: DegeneracyConfig) -> bool:
    """A registration is degenerate when translation or rotation is ill-conditioned."""
    return c.translation_ratio < config.min_translation_ratio or c.rotation_ratio < config.min_rotation_ratio


def flag_disagreement(t: F64, T_odom_base: F64, ref_t: F64, ref_T_base: F64, config: DegeneracyConfig,
                      *, use_heading: bool = True) -> NDArray[np.bool_]:
    """Poses (M,) whose travel over the last `window_s` disagrees with a reference trajectory.

    t (M,), T_odom_base (M, 4, 4): base_link poses from lidar odometry.
    ref_t (K,), ref_T_base (K, 4, 4): base_link poses of the reference (wheel
    odometry via se3.pose2, or GNSS positions with use_heading=False), any frame.
    Travel is compared as distance (frame-free) and, with use_heading, as the
    change of heading; disagreement: |d_lidar - d_ref| > disagreement_m +
    disagreement_rel * d_ref, or the headings change differently by > disagreement_rad.
    Poses outside the reference's time span are not flagged.
    """
    t = np.asarray(t, dtype=np.float64)
    out = np.zeros(t.shape[0], bool)
    inside = (t >= ref_t[0]) & (t <= ref_t[-1])
    if t.shape[0] < 2 or not inside.any():
        return out
    ti = t[inside]
    t0 = np.maximum(ti - config.window_s, max(t[0], ref_t[0]))
    valid = ti - t0 > 1e-6
    L0, L1 = se3.interpolate(t, T_odom_base, t0), T_odom_base[inside]
    R0, R1 = se3.interpolate(ref_t, ref_T_base, t0), se3.interpolate(ref_t, ref_T_base, ti)
    d_l = np.linalg.norm(L1[:, :3, 3] - L0[:, :3, 3], axis=1)
    d_r = np.linalg.norm(R1[:, :3, 3] - R0[:, :3, 3], axis=1)
    bad = np.abs(d_l - d_r) > config.disagreement_m + config.disagreement_rel * d_r
    if use_heading:
        turn_l = np.angle(np.exp(1j * (se3.yaw_of(L1) - se3.yaw_of(L0))))
        turn_r = np.angle(np.exp(1j * (se3.yaw_of(R1) - se3.yaw_of(R0))))
        bad |= np.abs(np.angle(np.exp(1j * (turn_l - turn_r)))) > config.disagreement_rad
    out[np.flatnonzero(inside)] = bad & valid
    return out
