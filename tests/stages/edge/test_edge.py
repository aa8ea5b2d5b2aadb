"""Edge-node extracts: the region grown by its margin, and the grid cropped to it (known answers)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import InputError
from stages.edge import crop_grid, distance_to_boundary, region_mask
from stages.grid import OccupancyGrid, cell_centres, cells_of

SQUARE = [(0.0, 0.0), (4.0, 0.0), (4.0, 2.0), (0.0, 2.0)]


def test_distance_and_region_with_a_margin():
    pts = np.array([[2.0, 1.0], [5.0, 1.0], [5.0, 3.0], [-0.5, 1.0], [2.0, -2.1]])
    np.testing.assert_allclose(distance_to_boundary(pts, SQUARE), [1.0, 1.0, np.sqrt(2.0), 0.5, 2.1])
    assert region_mask(pts, SQUARE, 0.0).tolist() == [True, False, False, False, False]
    assert region_mask(pts, SQUARE, 1.0).tolist() == [True, True, False, True, False]
    assert region_mask(pts, SQUARE, 1.5).tolist() == [True, True, True, True, False]
    assert region_mask(np.zeros((0, 2)), SQUARE, 1.0).shape == (0,)
    # a concave L: the notch is outside although inside the bounding box
    ell = [(0, 0), (4, 0), (4, 1), (1, 1), (1, 4), (0, 4)]
    assert region_mask(np.array([[3.0, 3.0], [0.5, 3.0]]), ell, 0.0).tolist() == [False, True]
    with pytest.raises(InputError, match="polygon"):
        region_mask(pts, [(0, 0), (1, 1)], 1.0)
    with pytest.raises(InputError, match="margin"):
        region_mask(pts, SQUARE, -1.0)


def test_crop_keeps_cells_in_place_and_closes_the_rest():
    a = np.radians(30.0)
    col, row = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
    grid = OccupancyGrid(0.3, 40, 60, np.array([-3.0, -1.0]), col, row, np.ones((40, 60), dtype=bool))
    grid.accessible[::7, :] = False  # some structure to carry over
    crop = crop_grid(grid, SQUARE, 0.5)
    assert crop is not None and crop.rows < grid.rows and crop.cols < grid.cols
    # every accessible cell of the crop is the same ground as in the full grid, and lies in the grown region
    rc = np.argwhere(crop.accessible)
    xy = cell_centres(crop, rc)
    full_rc = cells_of(grid, xy)
    assert grid.accessible[full_rc[:, 0], full_rc[:, 1]].all()
    assert region_mask(xy, SQUARE, 0.5).all()
    # and every accessible full-grid cell whose centre is in the region is in the crop
    frc = np.argwhere(grid.accessible)
    fxy = cell_centres(grid, frc)
    inside = region_mask(fxy, SQUARE, 0.5)
    assert crop.accessible.sum() == inside.sum()
    np.testing.assert_allclose(crop.col_axis, grid.col_axis)
    assert crop_grid(grid, [(100, 100), (101, 100), (101, 101)], 0.0) is None
