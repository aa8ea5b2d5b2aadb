"""Axes of the mesh grid: col_axis, row_axis in field ENU (seed 000 §III.A "Meshing information").

Seed 000 aligns the mesh to the SLAM map by the horizontal (column) and vertical
(row) unit vectors of the mesh, whose product points up. The contract
(MAP_FORMAT.md) gives them as 2-D ENU unit vectors: the grid is a map-view
(horizontal) grid, the frame the GeoTIFF and the (row, col) formula live in. The
fitted ground plane may be tilted; its in-plane axes `col_axis_3d`,
`row_axis_3d` (the 2-D axes lifted vertically into the plane) are kept for
projecting orientations (directions.py), with col_axis_3d x row_axis_3d = the
plane normal, and row_axis = col_axis turned 90 deg counter-clockwise, so
col_axis x row_axis points up.

col_axis choice (the default): the principal direction of travel, because crop
rows are driven along their length and cells then line up with the rows. It is
the principal eigenvector of the distance-weighted heading tensor
sum_i |d_i| u_i u_i^T over the path segments d_i (u_i = d_i / |d_i|; the
joined segments only, relocalisation jumps don't vote). The tensor is even in
u, so a lane driven east and the next driven west agree (folded modulo
180 deg). Of the two opposite senses, col_axis is the one with east + north
> 0, i.e. its azimuth is folded into [-45, 135) deg: lanes running N-S give
col_axis north, lanes running E-W give east, and the fold sits on the
diagonals, which fields rarely follow. `col_axis_azimuth_deg` overrides it
(needed where the survey drove mostly across the rows).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from stages.grid.config import GridConfig
from stages.grid.plane import UP

AxesSource = Literal["pca", "config", "default"]


@dataclass(frozen=True, eq=False)
class GridAxes:
    """col_axis, row_axis (map view, the contract's) and their lifts into the ground plane."""

    col_axis: NDArray[np.float64]  # (2,) unit, ENU (east, north)
    row_axis: NDArray[np.float64]  # (2,) unit, col_axis turned +90 deg
    up: NDArray[np.float64]  # (3,) unit ground-plane normal, up[2] > 0
    source: AxesSource  # how col_axis was chosen

    @property
    def azimuth_deg(self) -> float:
        """Azimuth of col_axis, degrees clockwise from ENU north, in [-180, 180)."""
        return float(np.degrees(np.arctan2(self.col_axis[0], self.col_axis[1])))

    @property
    def col_axis_3d(self) -> NDArray[np.float64]:
        """(3,) col_axis lifted vertically into the ground plane, unit."""
        return lift_to_plane(self.col_axis, self.up)

    @property
    def row_axis_3d(self) -> NDArray[np.float64]:
        """(3,) up x col_axis_3d: in the plane, with col_axis_3d x row_axis_3d = up."""
        return np.cross(self.up, self.col_axis_3d)


def lift_to_plane(v_xy: NDArray[np.float64], up: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3,) unit vector of the plane with normal `up` (3,) whose map view is along v_xy (2,)."""
    z = -(up[0] * v_xy[0] + up[1] * v_xy[1]) / up[2]
    v = np.array([v_xy[0], v_xy[1], z], dtype=np.float64)
    return v / np.linalg.norm(v)


def axis_from_azimuth(azimuth_deg: float) -> NDArray[np.float64]:
    """(2,) ENU unit vector of an azimuth (degrees clockwise from north)."""
    a = np.radians(azimuth_deg)
    return np.array([np.sin(a), np.cos(a)])


def principal_direction(path_xy: NDArray[np.float64], joined: NDArray[np.bool_] | None = None) -> NDArray[np.float64] | None:
    """Distance-weighted principal heading (2,) of a path (N, 2), folded to east + north > 0; None if no motion.

    `joined` (N-1,) marks the segments that count (default: all).
    """
    d = np.diff(np.asarray(path_xy, dtype=np.float64)[:, :2], axis=0)  # (N-1, 2)
    if joined is not None:
        d = d[np.asarray(joined, dtype=bool)]
    length = np.linalg.norm(d, axis=1)  # (K,)
    keep = length > 1e-9
    if not keep.any():
        return None
    d, length = d[keep], length[keep]
    tensor = (d / length[:, None]).T @ d  # (2, 2) = sum |d| u u^T
    w, v = np.linalg.eigh(tensor)
    u = v[:, int(np.argmax(w))]
    return _fold(u / np.linalg.norm(u))


def _fold(u: NDArray[np.float64]) -> NDArray[np.float64]:
    """The sense of +-u (2,) with east + north > 0 (azimuth in [-45, 135) deg)."""
    s = u[0] + u[1]
    if abs(s) < 1e-12:  # exactly on the fold (azimuth 135 / -45): take -45, i.e. north-west
        return u if u[1] > 0 else -u
    return u if s > 0 else -u


def grid_axes(
    path_xy: NDArray[np.float64],
    up: NDArray[np.float64] | None,
    config: GridConfig,
    joined: NDArray[np.bool_] | None = None,
) -> GridAxes:
    """Axes of the grid for a path (N, 2|3) in field ENU over a ground plane with normal `up` (3,) (None: ENU up)."""
    n = UP.copy() if up is None else np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    if n[2] <= 0:
        n = -n
    source: AxesSource
    if config.col_axis_azimuth_deg is not None:
        col, source = axis_from_azimuth(config.col_axis_azimuth_deg), "config"
    else:
        found = principal_direction(path_xy, joined)
        col, source = (np.array([1.0, 0.0]), "default") if found is None else (found, "pca")
    row = np.array([-col[1], col[0]])
    return GridAxes(col_axis=col, row_axis=row, up=n, source=source)
