"""The mn-scaled mesh occupancy grid (seed 000 §III.B, Algorithm 1 / Fig. 4).

Seed 000 sets a mesh cell to true when at least one keyframe projects into it
(assumption 3: every accessible area has a keyframe). With 30 cm cells and
keyframes every half metre or so that leaves holes along the path, so here a
cell is accessible when the robot's path crosses it: consecutive keyframes are
joined by straight segments and each segment is rasterised exactly (a
supercover: every cell whose closed square the segment touches, including both
side cells where it passes exactly through a cell corner, so the 8-connected
router without corner cutting can always follow the path). Segments longer than
`max_bridge_m` (or `max_bridge_s`) are not joined: a relocalisation jump or a
break in the survey must not invent a drivable strip; their keyframes still
mark their own cells (the seed's rule).

Cell indexing is MAP_FORMAT.md's: row = floor(dot(p - origin, row_axis) / size),
col = floor(dot(p - origin, col_axis) / size), p in field ENU (x east, y north).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from pipeline.errors import InputError
from stages.grid.axes import GridAxes, grid_axes
from stages.grid.config import GridConfig
from stages.grid.plane import UP, fit_ground_plane

_EPS = 1e-9  # in cell units: a crossing point this close to a boundary touches both sides


def size_key(cell_size_m: float) -> str:
    """The key of a cell size in JSON files ("0.3", "0.6"; MAP_FORMAT.md metrics and destinations)."""
    return f"{cell_size_m:g}"


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A mesh grid: cell (row, col) covers origin + [col, col+1) * size * col_axis + [row, row+1) * size * row_axis."""

    cell_size_m: float
    rows: int
    cols: int
    origin_xy: NDArray[np.float64]  # (2,) ENU of the outer corner of cell (0, 0)
    col_axis: NDArray[np.float64]  # (2,) unit ENU
    row_axis: NDArray[np.float64]  # (2,) unit ENU, col_axis x row_axis = +up
    accessible: NDArray[np.bool_]  # (rows, cols)
    up: NDArray[np.float64] = field(default_factory=lambda: UP.copy())  # (3,) ground-plane normal

    def __post_init__(self) -> None:
        if self.accessible.shape != (self.rows, self.cols) or self.accessible.dtype != np.bool_:
            raise InputError(
                f"OccupancyGrid: accessible must be bool ({self.rows}, {self.cols}), "
                f"got {self.accessible.dtype} {self.accessible.shape}"
            )
        cross = float(self.col_axis[0] * self.row_axis[1] - self.col_axis[1] * self.row_axis[0])
        if abs(cross - 1.0) > 1e-6:
            raise InputError(f"OccupancyGrid: col_axis x row_axis must be +1 (unit, counter-clockwise), got {cross}")

    @property
    def key(self) -> str:
        return size_key(self.cell_size_m)

    def in_grid(self, row: int, col: int) -> bool:
        return 0 <= row < self.rows and 0 <= col < self.cols

    def is_accessible(self, row: int, col: int) -> bool:
        """False outside the grid."""
        return self.in_grid(row, col) and bool(self.accessible[row, col])


def to_axes(grid: OccupancyGrid, p_xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Points (M, 2) ENU -> (M, 2) grid coordinates (row, col) in cells, continuous."""
    d = np.asarray(p_xy, dtype=np.float64)[..., :2] - grid.origin_xy
    return np.stack([d @ grid.row_axis, d @ grid.col_axis], axis=-1) / grid.cell_size_m


def cells_of(grid: OccupancyGrid, p_xy: NDArray[np.float64]) -> NDArray[np.int64]:
    """(row, col) (M, 2) of points (M, 2|3) ENU, MAP_FORMAT.md's floor formula; may lie outside the grid."""
    return np.floor(to_axes(grid, p_xy)).astype(np.int64)


def cell_of(grid: OccupancyGrid, p_xy: NDArray[np.float64] | tuple[float, float]) -> tuple[int, int]:
    """(row, col) of one ENU point (x, y[, z]); not clipped to the grid (check grid.in_grid)."""
    r, c = cells_of(grid, np.asarray(p_xy, dtype=np.float64)[None, :2])[0]
    return int(r), int(c)


def cell_centres(grid: OccupancyGrid, rc: NDArray[np.int64]) -> NDArray[np.float64]:
    """ENU (M, 2) of the centres of cells (M, 2) given as (row, col)."""
    mid = np.asarray(rc, dtype=np.float64) + 0.5  # (M, 2)
    return np.asarray(
        grid.origin_xy + grid.cell_size_m * (mid[..., 1:2] * grid.col_axis + mid[..., 0:1] * grid.row_axis),
        dtype=np.float64,
    )


def cell_centre(grid: OccupancyGrid, row: int, col: int) -> NDArray[np.float64]:
    """ENU (2,) of the centre of cell (row, col)."""
    return np.asarray(cell_centres(grid, np.array([[row, col]]))[0], dtype=np.float64)


def moved_grid(grid: OccupancyGrid, T: NDArray[np.float64]) -> OccupancyGrid:
    """The grid carried by a transform T (4, 4) of the map (e.g. a seasonal-merge correction): the origin and axes
    turn by T's heading and move by its horizontal translation. T's small roll and pitch (a correction between two
    levelled maps) are left out, as the grid lies on the ground plane. A rigid T keeps the cells; a similarity
    (T[:3, :3] = s R, a date's camera map at the season's scale) keeps the cell size and resamples the cells: each
    new cell takes the old cell under its centre (nearest), so the grid covers s times the old extent."""
    T = np.asarray(T, dtype=np.float64)
    scale = float(np.cbrt(np.linalg.det(T[:3, :3])))
    yaw = float(np.arctan2(T[1, 0], T[0, 0]))
    R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    origin = scale * (R @ grid.origin_xy) + T[:2, 3]
    up = T[:3, :3] @ grid.up / scale
    if abs(scale - 1.0) < 1e-9:
        return OccupancyGrid(grid.cell_size_m, grid.rows, grid.cols, origin, R @ grid.col_axis, R @ grid.row_axis,
                             grid.accessible.copy(), up)
    rows, cols = int(np.ceil(grid.rows * scale)), int(np.ceil(grid.cols * scale))
    r_old = np.floor((np.arange(rows) + 0.5) / scale).astype(np.int64)
    c_old = np.floor((np.arange(cols) + 0.5) / scale).astype(np.int64)
    inside = (r_old[:, None] < grid.rows) & (c_old[None, :] < grid.cols)
    acc = np.zeros((rows, cols), dtype=np.bool_)
    acc[inside] = grid.accessible[np.minimum(r_old, grid.rows - 1)[:, None].repeat(cols, 1)[inside],
                                  np.minimum(c_old, grid.cols - 1)[None, :].repeat(rows, 0)[inside]]
    return OccupancyGrid(grid.cell_size_m, rows, cols, origin, R @ grid.col_axis, R @ grid.row_axis, acc, up)


def joined_segments(
    positions: NDArray[np.float64], config: GridConfig, times: NDArray[np.float64] | None = None
) -> NDArray[np.bool_]:
    """(N-1,) True where consecutive keyframes are joined by the path (not a jump or a survey break)."""
    p = np.asarray(positions, dtype=np.float64)
    ok = np.asarray(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1) <= config.max_bridge_m)  # (N-1,)
    if times is not None and config.max_bridge_s is not None:
        ok &= np.diff(np.asarray(times, dtype=np.float64)) <= config.max_bridge_s
    return ok


def _segment_cells(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.int64]:
    """Supercover of the segment a -> b, both (2,) in continuous (row, col) cell units: (K, 2) cells."""
    pts = [a, b]
    d = b - a
    for axis in (0, 1):
        lo, hi = sorted((a[axis], b[axis]))
        ks = np.arange(np.floor(lo) + 1.0, np.ceil(hi))  # integer boundaries strictly inside
        if ks.size == 0 or d[axis] == 0.0:
            continue
        t = (ks - a[axis]) / d[axis]  # (K,)
        q = a + t[:, None] * d  # (K, 2) crossing points
        q[:, axis] = ks  # exact on the boundary
        pts.append(q)
    q = np.vstack([np.atleast_2d(x) for x in pts])  # (K, 2)
    out = [np.floor(q + np.array([dr, dc])) for dr in (-_EPS, _EPS) for dc in (-_EPS, _EPS)]
    return np.vstack(out).astype(np.int64)


def _check_path(positions: NDArray[np.float64], times: NDArray[np.float64] | None) -> NDArray[np.float64]:
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3) or p.shape[0] == 0:
        raise InputError(f"build_grid: expected path positions of shape (N, 2) or (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError("build_grid: path positions contain NaN or infinity")
    if times is not None and np.shape(times) != (p.shape[0],):
        raise InputError(f"build_grid: times shape {np.shape(times)} does not match {p.shape[0]} positions")
    return p


def default_axes(positions: NDArray[np.float64], config: GridConfig, joined: NDArray[np.bool_]) -> GridAxes:
    """Axes from the path alone: plane fitted to it when it is 3-D (N >= 3), else ENU up."""
    up = fit_ground_plane(positions, config).normal if positions.shape[1] == 3 and len(positions) >= 3 else None
    return grid_axes(positions, up, config, joined)


def build_grid(
    positions: NDArray[np.float64],
    config: GridConfig,
    cell_size: float,
    *,
    axes: GridAxes | None = None,
    times: NDArray[np.float64] | None = None,
) -> OccupancyGrid:
    """The occupancy grid of a path (N, 2|3) in field ENU, in keyframe order.

    `positions` are where the robot was: base_link positions when known, else
    the keyframe camera positions. `axes` default to `default_axes`; pass the
    same axes to every cell size (the extent and the origin then agree too).
    """
    if not cell_size > 0:
        raise InputError(f"build_grid: cell size must be > 0 m, got {cell_size}")
    p = _check_path(positions, times)
    joined = joined_segments(p, config, times)
    ax = axes if axes is not None else default_axes(p, config, joined)
    col, row = ax.col_axis, ax.row_axis
    s, t = p[:, :2] @ col, p[:, :2] @ row  # (N,) metres along the axes from the ENU origin
    margin = config.margin_m + config.robot_half_width_m
    step = config.origin_step_m
    s0 = np.floor((s.min() - margin) / step) * step
    t0 = np.floor((t.min() - margin) / step) * step
    cols = int(np.ceil((s.max() + margin - s0) / cell_size)) + 1
    rows = int(np.ceil((t.max() + margin - t0) / cell_size)) + 1
    origin = s0 * col + t0 * row  # (2,)

    uv = np.stack([t - t0, s - s0], axis=1) / cell_size  # (N, 2) continuous (row, col)
    cells = [np.floor(uv).astype(np.int64)]
    for i in np.flatnonzero(joined):
        cells.append(_segment_cells(uv[i], uv[i + 1]))
    rc = np.vstack(cells)  # (K, 2)
    rc = rc[(rc[:, 0] >= 0) & (rc[:, 0] < rows) & (rc[:, 1] >= 0) & (rc[:, 1] < cols)]
    acc = np.zeros((rows, cols), dtype=bool)
    acc[rc[:, 0], rc[:, 1]] = True
    if config.robot_half_width_m > 0:
        # centre-to-centre distance to the nearest crossed cell, in metres
        acc = ndimage.distance_transform_edt(~acc) * cell_size <= config.robot_half_width_m + 1e-9
    return OccupancyGrid(cell_size, rows, cols, origin, col.copy(), row.copy(), acc, ax.up.copy())
