"""Ground plane and grid axes on serpentine surveys with a known tilt and lane direction."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from pipeline.errors import InputError
from stages.grid import GridConfig, build_mesh_map, fit_ground_plane, grid_axes, principal_direction


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(abs(a @ b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def test_plane_normal_recovered_despite_outliers(serpentine):
    fit = fit_ground_plane(serpentine.positions, GridConfig())
    assert angle_deg(fit.normal, serpentine.normal) < 0.5
    assert fit.normal[2] > 0
    assert not fit.inliers[serpentine.outliers].any()
    n = len(serpentine.positions)
    assert fit.inlier_fraction == pytest.approx((n - len(serpentine.outliers)) / n)
    assert fit.rms_m < 0.02  # the 1 cm height jitter
    assert fit.tilt_deg == pytest.approx(4.0, abs=0.5)


def test_single_lane_is_degenerate_and_uses_enu_up():
    x = np.arange(0.0, 20.0, 0.5)
    pts = np.column_stack([x, np.zeros_like(x), 1.0 + 0.05 * x])  # a ramp along a line: tilt unobservable across
    fit = fit_ground_plane(pts, GridConfig())
    assert fit.degenerate
    np.testing.assert_allclose(fit.normal, [0, 0, 1])


def test_steep_plane_is_refused():
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 10, (50, 2))
    pts = np.column_stack([xy, xy[:, 0] * np.tan(np.radians(40))])
    with pytest.raises(InputError, match="max_tilt_deg"):
        fit_ground_plane(pts, GridConfig())


def test_axes_along_the_lanes_on_the_tilted_plane(serpentine):
    fit = fit_ground_plane(serpentine.positions, GridConfig())
    axes = grid_axes(serpentine.positions, fit.normal, GridConfig())
    assert axes.source == "pca"
    assert angle_deg(axes.col_axis, serpentine.lane_dir) < 1.0
    assert axes.col_axis[0] + axes.col_axis[1] > 0  # folded sense
    # col x row = up, in map view and in the plane
    assert axes.col_axis[0] * axes.row_axis[1] - axes.col_axis[1] * axes.row_axis[0] == pytest.approx(1.0)
    np.testing.assert_allclose(np.cross(axes.col_axis_3d, axes.row_axis_3d), axes.up, atol=1e-12)
    assert abs(axes.col_axis_3d @ serpentine.normal) < 0.01  # in the true plane
    lane3 = np.array([*serpentine.lane_dir, 0.0])
    lane3[2] = -(serpentine.normal[:2] @ serpentine.lane_dir) / serpentine.normal[2]
    assert angle_deg(axes.col_axis_3d, lane3) < 1.0


@pytest.mark.parametrize("azimuth", [30.0, 0.0, 90.0, 120.0])
def test_rotated_field_gives_col_axis_along_its_lanes(make_survey, azimuth):
    s = make_survey(azimuth_deg=azimuth, seed=3)
    m = build_mesh_map(s.positions, s.rotations, s.times, GridConfig(), [0.3])
    assert m.axes.azimuth_deg == pytest.approx(azimuth, abs=1.0)


def test_both_directions_along_a_row_agree():
    east = np.column_stack([np.arange(0, 10, 0.5), np.zeros(20)])
    back = east[::-1] + [0, 3]
    u1 = principal_direction(east)
    u2 = principal_direction(back)
    u12 = principal_direction(np.vstack([east, back]))
    for u in (u1, u2, u12):
        np.testing.assert_allclose(u, [1, 0], atol=0.05)


def test_col_axis_from_config():
    pts = np.column_stack([np.arange(0, 10, 0.5), np.zeros(20)])
    axes = grid_axes(pts, None, GridConfig(col_axis_azimuth_deg=30.0))
    assert axes.source == "config"
    np.testing.assert_allclose(axes.col_axis, [0.5, np.sqrt(3) / 2])
    np.testing.assert_allclose(axes.row_axis, [-np.sqrt(3) / 2, 0.5])


def test_config_forbids_unknown_keys_and_documents_fields():
    with pytest.raises(ValidationError):
        GridConfig(cell_size=0.3)
    for name, f in GridConfig.model_fields.items():
        assert f.description, name
