"""The mn-scaled mesh occupancy grid (seed 000 §III.A-C): plane, axes, grid, directions, destinations, routes.

Modules: config (GridConfig), plane (ground plane), axes (col/row axes), grid
(OccupancyGrid, rasterisation, cell indexing), directions (8 directions),
destinations (the destinations hash table), routes (A*), evaluate (Table IV,
Eq. (1)), mesh (the stage in one call), io and picture (files; the artefact
layer calls them).
"""

from stages.grid.axes import GridAxes, grid_axes, principal_direction
from stages.grid.config import GridConfig
from stages.grid.destinations import destinations_json, destinations_table, snap_to_accessible
from stages.grid.directions import direction_of, directions_of, neighbour_offset
from stages.grid.evaluate import CellErrors, cell_errors, cell_metrics, rmse_eq1_cm
from stages.grid.grid import (
    OccupancyGrid,
    build_grid,
    cell_centre,
    cell_centres,
    cell_of,
    cells_of,
    joined_segments,
    moved_grid,
    size_key,
)
from stages.grid.mesh import MeshMap, build_mesh_map
from stages.grid.plane import PlaneFit, fit_ground_plane
from stages.grid.routes import Route, shortest_route

__all__ = [
    "CellErrors",
    "GridAxes",
    "GridConfig",
    "MeshMap",
    "OccupancyGrid",
    "PlaneFit",
    "Route",
    "build_grid",
    "build_mesh_map",
    "cell_centre",
    "cell_centres",
    "cell_errors",
    "cell_metrics",
    "cell_of",
    "cells_of",
    "destinations_json",
    "destinations_table",
    "direction_of",
    "directions_of",
    "fit_ground_plane",
    "grid_axes",
    "joined_segments",
    "moved_grid",
    "neighbour_offset",
    "principal_direction",
    "rmse_eq1_cm",
    "shortest_route",
    "size_key",
    "snap_to_accessible",
]
