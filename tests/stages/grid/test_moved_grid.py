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
