"""The 8 directions of the mesh grid (seed 000 §III.C, "Projecting SLAM orientation", Fig. 5).

Each cell has 8 neighbours, so an orientation is one of 8 directions, numbered
0..7 counter-clockwise from col_axis (towards row_axis) in 45 deg steps
(MAP_FORMAT.md "Directions"): 0 = +col, 2 = +row, 4 = -col, 6 = -row.

The seed's forward vector of the mesh is v_g = R_sg v, v the camera's forward
vector. Here v is the optical z axis of the camera-to-world rotation (OpenCV
optical frame: z forward, x right, y down), projected onto the ground plane
(grid.up), so a camera pitched down towards the ground still gives the
robot's heading on a slope; its angle from col_axis_3d towards row_axis_3d
(the grid axes lifted into the plane) is rounded to the nearest multiple of
45 deg, ties (exactly 22.5 + k * 45 deg) going counter-clockwise.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError
from stages.grid.axes import lift_to_plane
from stages.grid.grid import OccupancyGrid

STEP_DEG = 45.0
# (drow, dcol) of the neighbour in direction k: round(sin k*45), round(cos k*45)
NEIGHBOUR_OFFSETS: tuple[tuple[int, int], ...] = ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))
_MIN_IN_PLANE = 1e-6  # a forward vector shorter than this in the plane has no heading


def neighbour_offset(direction: int) -> tuple[int, int]:
    """(drow, dcol) of the neighbouring cell in direction 0..7."""
    if not 0 <= int(direction) <= 7:
        raise InputError(f"neighbour_offset: direction must be 0..7, got {direction}")
    return NEIGHBOUR_OFFSETS[int(direction)]


def heading_angles_deg(grid: OccupancyGrid, R_world_cam: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angles (M,) in [0, 360) of the camera forward vectors from col_axis towards row_axis, in the plane.

    R_world_cam: (M, 3, 3) or (3, 3) camera-to-world rotations in field ENU. NaN
    where the camera looks along the plane normal (no heading).
    """
    R = np.asarray(R_world_cam, dtype=np.float64).reshape(-1, 3, 3)
    f = R[:, :, 2]  # (M, 3) optical z axis in the world
    up = grid.up / np.linalg.norm(grid.up)
    f_plane = f - (f @ up)[:, None] * up  # (M, 3)
    col3 = lift_to_plane(grid.col_axis, up)  # (3,)
    row3 = np.cross(up, col3)  # (3,)
    a, b = f_plane @ col3, f_plane @ row3  # (M,)
    ang = np.degrees(np.arctan2(b, a)) % 360.0
    ang[ang >= 360.0] = 0.0  # -tiny % 360 rounds to 360.0
    ang[np.hypot(a, b) < _MIN_IN_PLANE] = np.nan
    return np.asarray(ang, dtype=np.float64)


def angles_to_directions(angles_deg: NDArray[np.float64]) -> NDArray[np.int64]:
    """Direction 0..7 (M,) nearest to each angle (M,) in degrees from col_axis; -1 where NaN."""
    ang = np.asarray(angles_deg, dtype=np.float64)
    out = np.full(ang.shape, -1, dtype=np.int64)
    ok = np.isfinite(ang)
    out[ok] = np.floor(ang[ok] / STEP_DEG + 0.5).astype(np.int64) % 8
    return out


def directions_of(grid: OccupancyGrid, R_world_cam: NDArray[np.float64]) -> NDArray[np.int64]:
    """Directions (M,) of camera-to-world rotations (M, 3, 3); -1 where the camera looks along the normal."""
    return angles_to_directions(heading_angles_deg(grid, R_world_cam))


def direction_of(grid: OccupancyGrid, R_world_cam: NDArray[np.float64]) -> int:
    """Direction 0..7 of one camera-to-world rotation (3, 3) in field ENU.

    Raises InputError when the camera looks straight along the plane normal
    (its forward vector has no heading on the ground).
    """
    d = int(directions_of(grid, R_world_cam)[0])
    if d < 0:
        raise InputError("direction_of: the camera looks along the ground normal; its direction is undefined")
    return d
