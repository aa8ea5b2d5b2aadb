"""Edge-node extracts of a map (seed 000 Fig. 2: each edge node serves one region of the field).

An edge node answers localisation and routing requests for its "managing
region" and hands a robot over to its neighbour at the border, so it needs the
map of its region plus a margin around it (the field config's
`edge_nodes.<name>.polygon` and `margin_m`). These are the pure parts of cutting
that extract: which points lie in the region grown by the margin, and the
grid cropped to it (the cells whose centres lie in it keep their values, the
others of the bounding box are not accessible). The publish step writes the
extracts under `tiles/<edge-node>/` with the version's layout.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.path import Path as PolygonPath
from numpy.typing import NDArray

from pipeline.errors import InputError
from stages.grid import OccupancyGrid, cell_centres

F64 = NDArray[np.float64]


def _polygon(polygon: Sequence[Sequence[float]]) -> F64:
    poly = np.asarray(polygon, dtype=np.float64)
    if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3 or not np.all(np.isfinite(poly)):
        raise InputError(f"edge-node polygon must be >= 3 finite [x, y] vertices, got shape {poly.shape}")
    return poly


def distance_to_boundary(xy: F64, polygon: Sequence[Sequence[float]]) -> F64:
    """Distance (N,) of each point (N, 2) to the polygon's outline (its edges, closed)."""
    poly = _polygon(polygon)
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    a, b = poly, np.roll(poly, -1, axis=0)  # edges a[k] -> b[k]
    ab = b - a  # (E, 2)
    t = np.einsum("nek,ek->ne", p[:, None, :] - a[None], ab) / np.maximum(np.einsum("ek,ek->e", ab, ab), 1e-18)
    closest = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]  # (N, E, 2)
    return np.linalg.norm(p[:, None, :] - closest, axis=2).min(axis=1) if len(p) else np.zeros(0)


def region_mask(xy: F64, polygon: Sequence[Sequence[float]], margin_m: float) -> NDArray[np.bool_]:
    """True (N,) for the points (N, 2) inside the polygon or within margin_m of it."""
    if margin_m < 0:
        raise InputError(f"edge-node margin_m must be >= 0, got {margin_m}")
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if not len(p):
        return np.zeros(0, dtype=bool)
    inside = PolygonPath(_polygon(polygon)).contains_points(p)
    return inside | (distance_to_boundary(p, polygon) <= margin_m)


def crop_grid(grid: OccupancyGrid, polygon: Sequence[Sequence[float]], margin_m: float) -> OccupancyGrid | None:
    """The grid cut to the region grown by margin_m, on the same axes and cells (None: no cell centre in it).

    The crop is the bounding box (in rows and columns) of the cells whose centres lie in the region; inside it,
    the cells outside the region are not accessible, so no route leaves the extract's region."""
    rc = np.indices((grid.rows, grid.cols)).reshape(2, -1).T  # (R*C, 2)
    keep = region_mask(cell_centres(grid, rc), polygon, margin_m).reshape(grid.rows, grid.cols)
    if not keep.any():
        return None
    rows, cols = np.flatnonzero(keep.any(axis=1)), np.flatnonzero(keep.any(axis=0))
    r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    origin = grid.origin_xy + grid.cell_size_m * (c0 * grid.col_axis + r0 * grid.row_axis)
    return OccupancyGrid(grid.cell_size_m, r1 - r0, c1 - c0, origin, grid.col_axis.copy(), grid.row_axis.copy(),
                         grid.accessible[r0:r1, c0:c1] & keep[r0:r1, c0:c1], grid.up.copy())


__all__ = ["crop_grid", "distance_to_boundary", "region_mask"]
