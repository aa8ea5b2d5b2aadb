"""The general point cloud (G-PC) of a survey: seed 001 §2.3 and §3.2.1, with open3d.

Steps, in the seed's order: voxel down-sampling (open3d `voxel_down_sample`,
one averaged point per occupied voxel), local-density outlier removal
(`remove_radius_outlier` by default, or `remove_statistical_outlier`: the
config says why), the SMRF ground
split (ground.py) and normals (`estimate_normals` with a
`KDTreeSearchParamHybrid`, then `orient_normals_to_align_with_direction` up).

View sectors: given each point's unit vector to the sensor that measured it, the
G-PC keeps for each voxel the azimuth sectors it was seen from (a bit per
22.5 deg sector, OR-ed over the voxel's points: `view_sectors`,
`voxel_down_sample_sides`). A side of a plant seen at all from a lane is then
known exactly, however many returns came from the other side; a mean view
vector would not tell (stages.plants.detect.view_lean).

Down-sampling against the seed: the seed keeps 22 % of its G-PC
(2,361,060 -> 524,313 points = 0.222, §3.2.2) and finds it the best trade
between normals and cost (Fig. 7). A voxel grid keeps a density-dependent
fraction, so the voxel edge is a choice made against a density. On the test
field (ground points ~1 cm apart, ~10 k / m^2; plants denser on their near
side; a pushbroom SICK at walking speed gives more) the default 0.0235 m
voxel keeps 0.224 (455,505 -> 102,136 points, measured by
tests/stages/gpc/test_gpc_build.py), the seed's fraction within 0.002, and
bisection finds 0.0236 m for exactly 0.222. Every run reports the voxel edge
and the fraction it kept beside the seed's (`kept_fraction`,
`seed_kept_fraction`); `target_kept_fraction` finds the edge by bisection
instead, for surveys of another density.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import open3d as o3d
from numpy.typing import NDArray

from pipeline.errors import InputError
from stages.gpc.config import SEED_KEPT_FRACTION, GpcConfig
from stages.gpc.ground import GroundModel, split_ground


@dataclass(frozen=True, eq=False)
class Gpc:
    """The G-PC: down-sampled, cleaned points with normals, ground labels and the ground model."""

    points: NDArray[np.float64]  # (N, 3) field ENU, metres
    normals: NDArray[np.float64]  # (N, 3) unit, oriented up (n_z >= 0)
    is_ground: NDArray[np.bool_]  # (N,)
    ground: GroundModel
    report: dict[str, Any] = field(default_factory=dict)
    sides: NDArray[np.uint16] | None = None  # (N,) bit k: seen from view azimuth sector k (view_sectors), or None

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def ground_height_at(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Ground height (M,) at xy (M, 2) from the SMRF DEM (bilinear)."""
        return self.ground.height_at(xy)

    def to_open3d(self) -> o3d.geometry.PointCloud:
        """The points and normals as an open3d PointCloud (for registration)."""
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points))
        pcd.normals = o3d.utility.Vector3dVector(self.normals)
        return pcd


N_SECTORS = 16  # view azimuth sectors of 22.5 deg, bit k of a uint16: [k, k + 1) * 22.5 deg from +x anticlockwise


def view_sectors(views: NDArray[np.float64]) -> NDArray[np.uint16]:
    """Bit (N,) of the azimuth sector that each view (N, 3), the unit vector from a point to its sensor, points in."""
    az = np.mod(np.arctan2(views[:, 1], views[:, 0]), 2.0 * np.pi)
    k = np.minimum((az / (2.0 * np.pi / N_SECTORS)).astype(np.int64), N_SECTORS - 1)
    return np.left_shift(1, k).astype(np.uint16)


def voxel_down_sample_sides(pcd: o3d.geometry.PointCloud, sides: NDArray[np.uint16] | None, voxel_m: float
                            ) -> tuple[o3d.geometry.PointCloud, NDArray[np.uint16] | None]:
    """open3d's voxel_down_sample of pcd and, for each of its voxels, the OR of its points' sector bits (N,).

    open3d's grid starts half a voxel below the cloud's minimum bound; each averaged point lies in its own voxel,
    so its voxel index finds the OR of its points' bits (one that rounding put on a face: its nearest point's)."""
    down = pcd.voxel_down_sample(voxel_m)
    if sides is None:
        return down, None
    pts, out_pts = np.asarray(pcd.points), np.asarray(down.points)
    origin = pts.min(axis=0) - voxel_m / 2
    cells = np.floor((pts - origin) / voxel_m).astype(np.int64)
    dims = cells.max(axis=0) + 2

    def key(c: NDArray[np.int64]) -> NDArray[np.int64]:
        c = np.clip(c, 0, dims - 1)
        return (c[:, 0] * dims[1] + c[:, 1]) * dims[2] + c[:, 2]

    k_in = key(cells)
    order = np.argsort(k_in, kind="stable")
    uniq, start = np.unique(k_in[order], return_index=True)
    ors = np.bitwise_or.reduceat(np.asarray(sides, dtype=np.uint16)[order], start)
    k_out = key(np.floor((out_pts - origin) / voxel_m).astype(np.int64))
    pos = np.searchsorted(uniq, k_out).clip(max=len(uniq) - 1)
    found = uniq[pos] == k_out
    out = np.where(found, ors[pos], 0).astype(np.uint16)
    if not found.all():
        from scipy.spatial import cKDTree

        out[~found] = np.asarray(sides)[cKDTree(pts).query(out_pts[~found])[1]]
    return down, out


def voxel_for_fraction(pcd: o3d.geometry.PointCloud, fraction: float, iterations: int = 20) -> tuple[float, int]:
    """Voxel edge (m) whose voxel_down_sample keeps about `fraction` of pcd, by bisection on log(edge)."""
    n = len(pcd.points)
    extent = float(np.max(pcd.get_max_bound() - pcd.get_min_bound()))
    lo, hi = extent * 1e-6, max(extent, 1e-3)
    best = (hi, 1)
    for _ in range(iterations):
        mid = float(np.sqrt(lo * hi))
        kept = len(pcd.voxel_down_sample(mid).points)
        best = min(best, (mid, kept), key=lambda b: abs(b[1] / n - fraction))
        lo, hi = (mid, hi) if kept / n > fraction else (lo, mid)
    return best


def _remove_outliers(pcd: o3d.geometry.PointCloud, config: GpcConfig
                     ) -> tuple[o3d.geometry.PointCloud, NDArray[np.int64]]:
    """Local-density outlier removal (seed 001 §2.3, refs 51-52); returns the kept cloud and the kept indices."""
    if config.outlier_method == "none" or len(pcd.points) <= config.outlier_nb_neighbors:
        return pcd, np.arange(len(pcd.points))
    if config.outlier_method == "statistical":
        kept, idx = pcd.remove_statistical_outlier(config.outlier_nb_neighbors, config.outlier_std_ratio)
    else:
        kept, idx = pcd.remove_radius_outlier(config.outlier_min_points, config.outlier_radius_m)
    return kept, np.asarray(idx, dtype=np.int64)


def estimate_up_normals(points: NDArray[np.float64], radius_m: float, max_nn: int) -> NDArray[np.float64]:
    """Unit normals (N, 3) of points (N, 3): PCA of a hybrid radius/k-NN neighbourhood, flipped to point up."""
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius_m, max_nn=max_nn))
    pcd.orient_normals_to_align_with_direction(np.array([0.0, 0.0, 1.0]))
    return np.asarray(pcd.normals, dtype=np.float64)


def build_gpc(points: NDArray[np.float64], config: GpcConfig, sides: NDArray[np.uint16] | None = None) -> Gpc:
    """G-PC of a survey cloud (N, 3) in field ENU: down-sample, outliers, ground split, normals.

    sides (N,): each point's view sector bits (view_sectors); the G-PC then keeps each voxel's OR of them."""
    t0 = time.perf_counter()
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"build_gpc: expected an (N, 3) point array, got shape {pts.shape}")
    if sides is not None and np.shape(sides) != (pts.shape[0],):
        raise InputError(f"build_gpc: {np.shape(sides)} view sector masks for {pts.shape[0]} points")
    finite = np.isfinite(pts).all(axis=1)
    pts = pts[finite]
    sides = None if sides is None else np.asarray(sides, dtype=np.uint16)[finite]
    if pts.shape[0] < 10:
        raise InputError(f"build_gpc: the survey cloud has {pts.shape[0]} finite points; at least 10 are needed")
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    if config.target_kept_fraction is not None:
        voxel, _ = voxel_for_fraction(pcd, config.target_kept_fraction)
    else:
        voxel = float(config.voxel_size_m)
    down, down_sides = voxel_down_sample_sides(pcd, sides, voxel)
    n_down = len(down.points)
    t1 = time.perf_counter()
    clean, kept_idx = _remove_outliers(down, config)
    n_outliers = n_down - len(kept_idx)
    t2 = time.perf_counter()
    xyz = np.asarray(clean.points, dtype=np.float64)
    is_ground, model, ground_counts = split_ground(xyz, config)
    t3 = time.perf_counter()
    normals = estimate_up_normals(xyz, config.normal_radius_m, config.normal_max_nn)
    t4 = time.perf_counter()
    report: dict[str, Any] = {
        "n_input": int(points.shape[0]),
        "n_nonfinite": int((~finite).sum()),
        "voxel_size_m": voxel,
        "voxel_from": "fixed" if config.target_kept_fraction is None else "bisection",
        "n_downsampled": n_down,
        "kept_fraction": n_down / pts.shape[0],
        "seed_kept_fraction": SEED_KEPT_FRACTION,
        "outlier_method": config.outlier_method,
        "n_outliers_removed": n_outliers,
        "n_points": int(xyz.shape[0]),
        **ground_counts,
        "timings_s": {
            "downsample": t1 - t0,
            "outliers": t2 - t1,
            "ground": t3 - t2,
            "normals": t4 - t3,
        },
    }
    kept_sides = None if down_sides is None else down_sides[kept_idx]
    return Gpc(points=xyz, normals=normals, is_ground=is_ground, ground=model, report=report, sides=kept_sides)
