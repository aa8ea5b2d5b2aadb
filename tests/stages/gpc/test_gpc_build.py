"""G-PC on the synthetic field: down-sampling against the seed's 22 %, outliers, SMRF ground split, normals."""

from __future__ import annotations

import farm_field as ff
import numpy as np
import open3d as o3d
import pytest
from scipy.spatial import cKDTree

from pipeline.errors import InputError
from stages.gpc import (
    SEED_KEPT_FRACTION,
    Gpc,
    GpcConfig,
    build_gpc,
    split_ground,
    view_sectors,
    voxel_down_sample_sides,
    voxel_for_fraction,
)


def _labels(gpc: Gpc, survey: ff.Pass) -> tuple[np.ndarray, np.ndarray]:
    """Kind of each G-PC point (that of its nearest raw point) and that distance (voxel centroids move a little)."""
    d, i = cKDTree(survey.points).query(gpc.points)
    return survey.kind[i], d


def test_downsampling_keeps_about_the_seed_fraction(gpc: Gpc) -> None:
    r = gpc.report
    print(f"\nvoxel {r['voxel_size_m']} m: {r['n_input']} -> {r['n_downsampled']} points, kept {r['kept_fraction']:.3f}"
          f" (seed 001: {SEED_KEPT_FRACTION:.3f})")
    assert r["voxel_size_m"] == GpcConfig().voxel_size_m
    assert abs(r["kept_fraction"] - SEED_KEPT_FRACTION) < 0.02
    assert r["n_points"] == len(gpc) == r["n_downsampled"] - r["n_outliers_removed"]


def test_voxel_bisection_hits_a_target_fraction(survey: ff.Pass) -> None:
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(survey.points))
    voxel, kept = voxel_for_fraction(pcd, SEED_KEPT_FRACTION)
    print(f"\nvoxel for {SEED_KEPT_FRACTION:.4f}: {voxel:.4f} m keeps {kept / len(survey.points):.4f}")
    assert abs(kept / len(survey.points) - SEED_KEPT_FRACTION) < 0.005


def test_isolated_outliers_are_removed(gpc: Gpc, survey: ff.Pass) -> None:
    iso = survey.points[survey.isolated]  # in the air or below ground, > 5 cm from any surface
    d, _ = cKDTree(gpc.points).query(iso)
    survivors = int((d < 1e-9).sum())  # alone in its voxel, an outlier comes through the voxel grid unchanged
    removed = gpc.report["n_outliers_removed"]
    print(f"\n{len(iso)} isolated outliers, {survivors} survive; {removed} points removed in all")
    assert survivors <= 0.01 * len(iso)
    assert removed - (len(iso) - survivors) <= 0.005 * gpc.report["n_downsampled"]  # clean points lost


def test_ground_split_precision_recall(gpc: Gpc, survey: ff.Pass) -> None:
    kind, _ = _labels(gpc, survey)
    keep = kind != ff.OUTLIER
    truth, pred = kind[keep] == ff.GROUND, gpc.is_ground[keep]
    tp = int((truth & pred).sum())
    precision, recall = tp / pred.sum(), tp / truth.sum()
    print(f"\nsynthetic ground split: precision {precision:.4f} recall {recall:.4f}")
    assert precision > 0.98 and recall > 0.98


def test_ground_model_under_the_canopies(gpc: Gpc, field: ff.Field) -> None:
    centres = np.array([[t.x, t.y] for t in field.truth])  # the soil there is occluded: inpainted DEM
    err = gpc.ground_height_at(centres) - ff.ground_z(centres)
    print(f"\nground height at the plant centres: median |error| {np.median(np.abs(err)) * 1000:.1f} mm,"
          f" max {np.abs(err).max() * 1000:.1f} mm")
    assert np.median(np.abs(err)) < 0.005 and np.abs(err).max() < 0.015


def test_normals_are_unit_and_up(gpc: Gpc, survey: ff.Pass) -> None:
    assert np.allclose(np.linalg.norm(gpc.normals, axis=1), 1.0, atol=1e-6)
    assert (gpc.normals[:, 2] >= 0).all()
    kind, _ = _labels(gpc, survey)
    xy = gpc.points[(kind == ff.GROUND) & gpc.is_ground, :2]
    h = 0.01  # the terrain's true normal from central differences of its height
    gx = (ff.ground_z(xy + [h, 0]) - ff.ground_z(xy - [h, 0])) / (2 * h)
    gy = (ff.ground_z(xy + [0, h]) - ff.ground_z(xy - [0, h])) / (2 * h)
    true = np.column_stack([-gx, -gy, np.ones(len(xy))])
    true /= np.linalg.norm(true, axis=1, keepdims=True)
    est = gpc.normals[(kind == ff.GROUND) & gpc.is_ground]
    angle = np.degrees(np.arccos(np.clip(np.sum(est * true, axis=1), -1, 1)))
    print(f"\nground normals: median error {np.median(angle):.2f} deg, 95th percentile {np.percentile(angle, 95):.2f} deg")
    assert np.median(angle) < 5.0


def test_view_sectors_are_ored_over_a_voxel_and_follow_the_points_through_the_outlier_filter() -> None:
    az = np.deg2rad([5.0, 100.0, 200.0, 359.0])
    assert view_sectors(np.c_[np.cos(az), np.sin(az), np.ones(4)]).tolist() == [1, 1 << 4, 1 << 8, 1 << 15]
    rng = np.random.default_rng(0)
    a = rng.uniform(0.0, 0.01, (50, 3))  # one 2 cm voxel's worth seen from azimuth sector 2, one from sector 9
    b = rng.uniform(0.0, 0.01, (50, 3)) + [0.5, 0.0, 0.0]  # another, seen from sector 2 alone
    pts = np.vstack([a, b])
    sides = np.r_[np.where(np.arange(50) % 2 == 0, 1 << 2, 1 << 9), np.full(50, 1 << 2)].astype(np.uint16)
    down, down_sides = voxel_down_sample_sides(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)), sides, 0.02)
    assert sorted(down_sides.tolist()) == sorted([(1 << 2) | (1 << 9), 1 << 2])
    # a field's cloud: each G-PC point keeps the OR of the sectors of the raw points in its voxel, outliers dropped
    grid = np.stack(np.meshgrid(np.arange(0, 2, 0.01), np.arange(0, 2, 0.01)), -1).reshape(-1, 2)
    cloud = np.c_[grid, 0.002 * rng.standard_normal(len(grid))]
    stray = np.array([[1.0, 1.0, 3.0]])  # an isolated outlier, removed
    cloud = np.vstack([cloud, stray])
    raw_sides = np.where(cloud[:, 0] < 1.0, 1 << 3, 1 << 12).astype(np.uint16)
    gpc = build_gpc(cloud, GpcConfig(), raw_sides)
    assert gpc.sides is not None and gpc.sides.shape == (len(gpc),) and gpc.report["n_outliers_removed"] >= 1
    west, east = gpc.points[:, 0] < 0.98, gpc.points[:, 0] > 1.02
    assert (gpc.sides[west] == 1 << 3).all() and (gpc.sides[east] == 1 << 12).all()
    assert build_gpc(cloud, GpcConfig()).sides is None
    with pytest.raises(InputError, match="view sector"):
        build_gpc(cloud, GpcConfig(), raw_sides[:10])


def test_bad_input_raises() -> None:
    with pytest.raises(InputError, match="shape"):
        build_gpc(np.zeros((10, 2)), GpcConfig())
    with pytest.raises(InputError, match="finite points"):
        build_gpc(np.full((20, 3), np.nan), GpcConfig())
    with pytest.raises(InputError, match="shape"):
        split_ground(np.zeros((2, 3)), GpcConfig())


def test_config_forbids_unknown_keys() -> None:
    with pytest.raises(ValueError):
        GpcConfig(voxel=0.02)  # type: ignore[call-arg]
