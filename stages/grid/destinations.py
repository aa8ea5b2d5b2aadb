"""Destinations: the seed's hash table from a name to its place and mesh cells (seed 000 §III.A).

Seed 000 records each destination as a pair (SLAM coordinates, unique string
key), turns it into (mesh coordinates, key) and keeps the pairs in a hash
table. Here the places come from the field config (`FieldConfig.destinations`,
WGS84 lat/lon converted to field ENU through the field's LocalFrame at the
origin's height, or ENU x/y as given), and each gets its cell in every grid.

A destination whose cell is off the grid or not accessible snaps to the
accessible cell whose centre is nearest to it (Euclidean, ties to the lowest
row-major index); `snap_m` is then the distance from the destination to that
cell's centre, and 0 when it was not snapped.

The in-memory table (`destinations_table`):
    {name: {"x": float, "y": float,
            "cells": {"0.3": [row, col], "0.6": [row, col]},
            "snap_m": {"0.3": 0.0, "0.6": 0.42}}}
destinations.json (MAP_FORMAT.md, `destinations_json`): one object per cell
size, keyed like metrics.json's cells ("0.3"), of {name: {x, y, row, col}}:
    {"0.3": {"gate": {"x": 1.5, "y": -2.0, "row": 12, "col": 40}, ...},
     "0.6": {"gate": {"x": 1.5, "y": -2.0, "row": 6, "col": 20}, ...}}
x, y are the destination's own ENU place (not the snapped cell's centre), so a
robot drives to the place and plans on the cell.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import FarmmapError, InputError
from pipeline.field import FieldConfig
from pipeline.geodesy import LocalFrame
from stages.grid.grid import OccupancyGrid, cell_centres, cell_of


def destination_xy(field: FieldConfig, frame: LocalFrame | None) -> dict[str, tuple[float, float]]:
    """Field ENU (x, y) of every destination of the field config."""
    out: dict[str, tuple[float, float]] = {}
    for name, dest in field.destinations.items():
        if dest.x is not None and dest.y is not None:
            out[name] = (float(dest.x), float(dest.y))
            continue
        if frame is None or dest.lat is None or dest.lon is None:
            raise InputError(
                f"field {field.field!r}: destinations.{name} is given in lat/lon but the field has no "
                "georeferenced frame (no origin); give it as x/y instead"
            )
        e, n, _ = frame.to_enu(dest.lat, dest.lon, frame.alt0)
        out[name] = (float(e), float(n))
    return out


def snap_to_accessible(grid: OccupancyGrid, p_xy: NDArray[np.float64]) -> tuple[tuple[int, int], float]:
    """((row, col), snap_m): the point's cell when accessible (snap 0), else the nearest accessible cell."""
    r, c = cell_of(grid, p_xy)
    if grid.is_accessible(r, c):
        return (r, c), 0.0
    rc = np.argwhere(grid.accessible)  # (K, 2), row-major order
    if rc.size == 0:
        raise FarmmapError(f"grid {grid.key} m has no accessible cell to snap a destination to")
    dist = np.linalg.norm(cell_centres(grid, rc) - np.asarray(p_xy, dtype=np.float64)[:2], axis=1)  # (K,)
    i = int(np.argmin(dist))
    return (int(rc[i, 0]), int(rc[i, 1])), float(dist[i])


def destinations_table(
    grids: dict[float, OccupancyGrid], field: FieldConfig, frame: LocalFrame | None
) -> dict[str, dict[str, Any]]:
    """The destinations hash table: {name: {x, y, cells: {size key: [row, col]}, snap_m: {size key: m}}}."""
    table: dict[str, dict[str, Any]] = {}
    for name, (x, y) in destination_xy(field, frame).items():
        cells: dict[str, list[int]] = {}
        snaps: dict[str, float] = {}
        for size in sorted(grids):
            grid = grids[size]
            (r, c), snap = snap_to_accessible(grid, np.array([x, y]))
            cells[grid.key], snaps[grid.key] = [r, c], snap
        table[name] = {"x": x, "y": y, "cells": cells, "snap_m": snaps}
    return table


def destinations_json(table: dict[str, dict[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    """destinations.json's layout {size key: {name: {x, y, row, col}}} from a destinations table."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for name, entry in table.items():
        for key, (r, c) in entry["cells"].items():
            out.setdefault(key, {})[name] = {"x": entry["x"], "y": entry["y"], "row": int(r), "col": int(c)}
    return out
