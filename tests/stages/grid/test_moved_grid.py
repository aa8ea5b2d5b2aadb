"""A grid carried by a rigid map correction keeps its cells: cell_of(moved, T p) == cell_of(grid, p)."""

from __future__ import annotations

import numpy as np

from stages.grid import OccupancyGrid, cells_of, moved_grid


def test_cells_follow_the_correction():
    rng = np.random.default_rng(0)
    a = np.radians(20.0)
    grid = OccupancyGrid(0.3, 30, 50, np.array([1.0, -2.0]), np.array([np.cos(a), np.sin(a)]),
                         np.array([-np.sin(a), np.cos(a)]), rng.random((30, 50)) > 0.3)
    yaw = np.radians(-7.5)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
    T[:3, 3] = [2.3, -1.1, 0.4]
    moved = moved_grid(grid, T)
    p = grid.origin_xy + rng.uniform(0, 1, (200, 2)) @ np.array([50 * 0.3 * grid.col_axis, 30 * 0.3 * grid.row_axis])
    q = np.column_stack([p, np.zeros(len(p))]) @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_array_equal(cells_of(moved, q[:, :2]), cells_of(grid, p))
    np.testing.assert_array_equal(moved.accessible, grid.accessible)
    assert moved.accessible is not grid.accessible


def test_a_similarity_keeps_the_cell_size_and_resamples_the_cells():
    """A date's camera map 1.5 % off the season's scale: the moved grid keeps 30 cm cells over 1.5 % more of them,
    and a point's accessibility is its old cell's wherever it is not within half a cell of a cell border."""
    rng = np.random.default_rng(1)
    acc = np.kron(rng.random((15, 25)) > 0.4, np.ones((2, 2), dtype=bool))  # 2 x 2 blocks: the resampling's seams
    grid = OccupancyGrid(0.3, 30, 50, np.array([1.0, -2.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0]), acc)
    yaw, s = np.radians(12.0), 1.015
    T = np.eye(4)
    T[:3, :3] = s * np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    T[:3, 3] = [0.7, 2.0, -0.3]
    moved = moved_grid(grid, T)
    assert moved.cell_size_m == 0.3 and (moved.rows, moved.cols) == (31, 51)
    np.testing.assert_allclose(np.linalg.norm(moved.col_axis), 1.0)
    np.testing.assert_allclose(moved.up, [0.0, 0.0, 1.0], atol=1e-12)
    p = grid.origin_xy + rng.uniform(0, 1, (2000, 2)) * [50 * 0.3, 30 * 0.3]
    old = cells_of(grid, p)
    q = (np.column_stack([p, np.zeros(len(p))]) @ T[:3, :3].T + T[:3, 3])[:, :2]
    new = cells_of(moved, q)
    frac = (p - grid.origin_xy) / 0.3 % 2.0  # position inside its 2 x 2 block, in cells
    inner = np.all((frac > 0.5) & (frac < 1.5), axis=1)
    assert inner.sum() > 300
    np.testing.assert_array_equal(moved.accessible[new[inner, 0], new[inner, 1]], acc[old[inner, 0], old[inner, 1]])
