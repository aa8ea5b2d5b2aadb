"""The grid stage in one call: keyframe poses -> ground plane, axes, grids per cell size, directions, report.

Follows seed 000 §III.B (Algorithm 1): surface matching onto the keyframe
coordinates (plane.py), projection onto the mesh (axes.py, grid.py) and the
orientation of each keyframe (directions.py). The plane is fitted to the
keyframe camera positions (the seed's assumption 2 is about them); the path
rasterised is the base_link track when given (where the wheels were), else the
camera positions. One set of axes serves every cell size, so the grids share
their origin and nest.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError
from stages.grid.axes import GridAxes, grid_axes
from stages.grid.config import GridConfig
from stages.grid.directions import directions_of
from stages.grid.grid import OccupancyGrid, build_grid, joined_segments
from stages.grid.plane import PlaneFit, fit_ground_plane


@dataclass(frozen=True, eq=False)
class MeshMap:
    """The grid stage's result."""

    plane: PlaneFit
    axes: GridAxes
    grids: dict[float, OccupancyGrid]  # by cell size in metres
    directions: NDArray[np.int64]  # (N,) direction 0..7 of each keyframe in the first grid, -1 if undefined
    report: dict[str, Any]


def build_mesh_map(
    positions: NDArray[np.float64],
    rotations: NDArray[np.float64],
    times: NDArray[np.float64],
    config: GridConfig,
    cell_sizes: list[float],
    base_positions: NDArray[np.float64] | None = None,
) -> MeshMap:
    """Keyframe camera-to-world poses (positions (N, 3), rotations (N, 3, 3), times (N,)) in field ENU -> MeshMap."""
    t0 = time.perf_counter()
    p = np.asarray(positions, dtype=np.float64)
    R = np.asarray(rotations, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    if R.shape != (len(p), 3, 3) or t.shape != (len(p),):
        raise InputError(f"build_mesh_map: rotations {R.shape} / times {t.shape} do not match {len(p)} positions")
    if not cell_sizes:
        raise InputError("build_mesh_map: no cell sizes (field config cell_sizes_m)")
    path = p if base_positions is None else np.asarray(base_positions, dtype=np.float64)
    if path.shape != p.shape:
        raise InputError(f"build_mesh_map: base_positions {path.shape} do not match positions {p.shape}")

    plane = fit_ground_plane(p, config)
    joined = joined_segments(path, config, t)
    axes = grid_axes(path, plane.normal, config, joined)
    grids = {float(s): build_grid(path, config, float(s), axes=axes, times=t) for s in sorted(cell_sizes)}
    first = grids[min(grids)]
    directions = directions_of(first, R)

    seg = np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1)  # (N-1,)
    report: dict[str, Any] = {
        "keyframes": int(len(p)),
        "path_source": "base_link" if base_positions is not None else "camera",
        "path_length_m": float(seg[joined].sum()),
        "gaps_not_bridged": int(np.count_nonzero(~joined)),
        "plane": plane.as_report(),
        "col_axis": [float(v) for v in axes.col_axis],
        "col_axis_azimuth_deg": axes.azimuth_deg,
        "col_axis_source": axes.source,
        "undefined_directions": int(np.count_nonzero(directions < 0)),
        "grids": {
            g.key: {
                "rows": g.rows,
                "cols": g.cols,
                "accessible_cells": int(g.accessible.sum()),
                "accessible_area_m2": float(g.accessible.sum() * g.cell_size_m**2),
            }
            for g in grids.values()
        },
        "timings_s": {"grid": time.perf_counter() - t0},
    }
    return MeshMap(plane=plane, axes=axes, grids=grids, directions=directions, report=report)
