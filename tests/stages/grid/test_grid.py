"""Occupancy grid: path coverage without gaps, no bridging of jumps, indexing per MAP_FORMAT.md."""

from __future__ import annotations

import numpy as np
import pytest

from stages.grid import (
    GridConfig,
    build_grid,
    build_mesh_map,
    cell_centre,
    cell_centres,
    cell_of,
    cells_of,
)


@pytest.fixture(scope="module")
def mesh(serpentine):
    return build_mesh_map(serpentine.positions, serpentine.rotations, serpentine.times, GridConfig(), [0.3, 0.6])


@pytest.mark.parametrize("size", [0.3, 0.6])
def test_every_cell_on_the_path_is_accessible(serpentine, mesh, size):
    grid = mesh.grids[size]
    xy = serpentine.positions[:, :2]
    t = np.linspace(0, 1, 60)[:, None]
    dense = (xy[:-1, None] + t * (xy[1:, None] - xy[:-1, None])).reshape(-1, 2)  # every ~1 cm along the path
    rc = cells_of(grid, dense)
    assert np.all((rc >= 0) & (rc < [grid.rows, grid.cols]))
    assert grid.accessible[rc[:, 0], rc[:, 1]].all()


@pytest.mark.parametrize("size", [0.3, 0.6])
def test_cells_away_from_the_path_are_not_accessible(serpentine, mesh, path_distance, size):
    grid = mesh.grids[size]
    rc = np.argwhere(np.ones((grid.rows, grid.cols), bool))
    dist = path_distance(cell_centres(grid, rc), serpentine.positions[:, :2])
    far = dist > size  # a crossed cell has its centre within size / sqrt(2) of the path
    assert far.sum() > 0.5 * len(rc)  # between the lanes and the margin
    assert not grid.accessible[rc[far, 0], rc[far, 1]].any()
    near = dist < 0.02
    assert grid.accessible[rc[near, 0], rc[near, 1]].all()


def test_grids_nest_and_cover_the_path_with_margin(mesh, serpentine):
    g3, g6 = mesh.grids[0.3], mesh.grids[0.6]
    np.testing.assert_allclose(g3.origin_xy, g6.origin_xy)
    # every accessible 0.3 m cell lies inside an accessible 0.6 m cell
    rc = np.argwhere(g3.accessible)
    assert g6.accessible[rc[:, 0] // 2, rc[:, 1] // 2].all()
    # margin: no accessible cell on the border rows / cols
    for g in (g3, g6):
        assert not g.accessible[[0, -1], :].any() and not g.accessible[:, [0, -1]].any()
    assert mesh.report["grids"]["0.3"]["accessible_cells"] == int(g3.accessible.sum())
    assert mesh.report["gaps_not_bridged"] == 0


def test_keyframes_far_apart_are_not_bridged():
    xy = np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0], [6.0, 0.0], [6.5, 0.0]])  # a 5 m jump
    cfg = GridConfig(col_axis_azimuth_deg=90.0, max_bridge_m=3.0)
    grid = build_grid(xy, cfg, 0.3)
    for x in np.arange(1.35, 5.7, 0.1):
        assert not grid.is_accessible(*cell_of(grid, (x, 0.0))), x
    for x in (0.0, 0.7, 1.0, 6.0, 6.3, 6.5):
        assert grid.is_accessible(*cell_of(grid, (x, 0.0))), x
    bridged = build_grid(xy, GridConfig(col_axis_azimuth_deg=90.0, max_bridge_m=6.0), 0.3)
    assert all(bridged.is_accessible(*cell_of(bridged, (x, 0.0))) for x in np.arange(0.0, 6.5, 0.1))


def test_time_gap_is_not_bridged():
    xy = np.column_stack([np.arange(0, 3.01, 0.5), np.zeros(7)])
    times = np.array([0, 1, 2, 100, 101, 102, 103.0])  # a break between keyframes 2 and 3 (1.0 -> 1.5 m)
    grid = build_grid(xy, GridConfig(col_axis_azimuth_deg=90.0, max_bridge_s=10.0), 0.1, times=times)
    assert grid.is_accessible(*cell_of(grid, (1.05, 0.0)))
    assert not grid.is_accessible(*cell_of(grid, (1.25, 0.0)))


def test_diagonal_through_corners_is_a_supercover():
    # a 45 deg path through cell corners: both side cells of every corner are accessible (no corner-only links)
    xy = np.array([[0.0, 0.0], [3.0, 3.0]])
    cfg = GridConfig(col_axis_azimuth_deg=90.0, margin_m=0.0, origin_step_m=1.0, max_bridge_m=10.0)
    grid = build_grid(xy, cfg, 1.0)
    r0, c0 = cell_of(grid, (0.5, 0.5))
    for k in range(3):
        assert grid.is_accessible(r0 + k, c0 + k)
        if k < 2:
            assert grid.is_accessible(r0 + k, c0 + k + 1) and grid.is_accessible(r0 + k + 1, c0 + k)


def test_robot_half_width_dilates():
    xy = np.column_stack([np.arange(0, 5.01, 0.5), np.zeros(11)])
    thin = build_grid(xy, GridConfig(col_axis_azimuth_deg=90.0), 0.3)
    wide = build_grid(xy, GridConfig(col_axis_azimuth_deg=90.0, robot_half_width_m=0.6), 0.3)
    assert wide.accessible.sum() > thin.accessible.sum()
    assert wide.is_accessible(*cell_of(wide, (2.5, 0.55)))
    assert not wide.is_accessible(*cell_of(wide, (2.5, 1.2)))
    assert not thin.is_accessible(*cell_of(thin, (2.5, 0.55)))


def test_cell_of_follows_map_format_and_round_trips(make_survey):
    s = make_survey(azimuth_deg=30.0, seed=5)
    grid = build_grid(s.positions, GridConfig(), 0.3)
    rng = np.random.default_rng(0)
    rc = np.column_stack([rng.integers(0, grid.rows, 50), rng.integers(0, grid.cols, 50)])
    for r, c in rc:
        assert cell_of(grid, cell_centre(grid, r, c)) == (r, c)
    p = rng.uniform(-20, 40, (200, 2))
    d = p - grid.origin_xy
    expect = np.column_stack(
        [np.floor(d @ grid.row_axis / grid.cell_size_m), np.floor(d @ grid.col_axis / grid.cell_size_m)]
    )
    np.testing.assert_array_equal(cells_of(grid, p), expect)
    # the centre is within half a diagonal of every point of its cell
    back = cell_centres(grid, cells_of(grid, p))
    assert np.all(np.linalg.norm(back - p, axis=1) <= 0.3 / np.sqrt(2) + 1e-9)
