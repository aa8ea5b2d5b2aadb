"""The 8 directions: camera forward vectors at known angles from col_axis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.errors import InputError
from stages.grid import (
    GridConfig,
    OccupancyGrid,
    build_mesh_map,
    cell_centre,
    cell_of,
    direction_of,
    directions_of,
    neighbour_offset,
)
from stages.grid.directions import heading_angles_deg


def rotation_looking(forward: np.ndarray, up=np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    z = forward / np.linalg.norm(forward)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def grid_at(azimuth_deg: float, up=(0.0, 0.0, 1.0)) -> OccupancyGrid:
    a = math.radians(azimuth_deg)
    col = np.array([math.sin(a), math.cos(a)])
    row = np.array([-col[1], col[0]])
    return OccupancyGrid(0.3, 10, 10, np.array([-1.5, -1.5]), col, row, np.ones((10, 10), bool), np.array(up))


def forward_at(grid: OccupancyGrid, angle_deg: float, pitch_deg: float = 0.0) -> np.ndarray:
    """Forward vector at angle_deg from col_axis towards row_axis, pitched down."""
    t = math.radians(angle_deg)
    h = math.cos(t) * grid.col_axis + math.sin(t) * grid.row_axis
    p = math.radians(pitch_deg)
    return np.array([h[0] * math.cos(p), h[1] * math.cos(p), -math.sin(p)])


@pytest.mark.parametrize("azimuth", [90.0, 30.0, -100.0])
def test_forward_at_multiples_of_45_gives_k(azimuth):
    grid = grid_at(azimuth)
    for k in range(8):
        assert direction_of(grid, rotation_looking(forward_at(grid, 45.0 * k, pitch_deg=20))) == k


def test_rounding_to_the_nearest_direction():
    grid = grid_at(30.0)
    cases = {44.0: 1, 22.4: 0, 22.6: 1, -10.0: 0, 350.0: 0, 337.4: 7, 200.0: 4, 292.0: 6}
    for angle, k in cases.items():
        assert direction_of(grid, rotation_looking(forward_at(grid, angle))) == k, angle
    Rs = np.stack([rotation_looking(forward_at(grid, a)) for a in cases])
    np.testing.assert_array_equal(directions_of(grid, Rs), list(cases.values()))


def test_neighbour_offsets_match_the_directions():
    grid = grid_at(30.0)
    r, c = 5, 5
    centre = cell_centre(grid, r, c)
    for k in range(8):
        dr, dc = neighbour_offset(k)
        step = 0.3 * (math.sqrt(2) if k % 2 else 1.0)
        t = math.radians(45 * k)
        p = centre + step * (math.cos(t) * grid.col_axis + math.sin(t) * grid.row_axis)
        assert cell_of(grid, p) == (r + dr, c + dc)
    with pytest.raises(InputError):
        neighbour_offset(8)


def test_tilted_plane_projects_in_the_plane():
    # plane tilted 8 deg; a camera pitched 30 deg down towards the ground, driving across the slope
    tilt = math.radians(8.0)
    up = np.array([math.sin(tilt), 0.0, math.cos(tilt)])  # ground rises to the west
    grid = grid_at(0.0, up=tuple(up))  # col_axis north, row_axis west (uphill)
    heading = np.array([0.0, 1.0, 0.0])  # north, in the plane (perpendicular to the slope direction)
    forward = math.cos(math.radians(30)) * heading - math.sin(math.radians(30)) * up
    R = rotation_looking(forward, up)
    assert direction_of(grid, R) == 0
    # in the plane the heading is exact; dropping z alone would be 4.6 deg off
    assert heading_angles_deg(grid, R)[0] == pytest.approx(0.0, abs=1e-6)
    flat = math.degrees(math.atan2(-forward[0], forward[1]))  # from north towards west
    assert abs(flat) > 4.0


def test_straight_down_is_undefined():
    grid = grid_at(0.0)
    R = np.column_stack([[1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]])  # optical z = -up
    assert directions_of(grid, R[None])[0] == -1
    with pytest.raises(InputError):
        direction_of(grid, R)


def test_keyframes_on_the_lanes_get_their_travel_direction(serpentine):
    m = build_mesh_map(serpentine.positions, serpentine.rotations, serpentine.times, GridConfig(), [0.3])
    heading = serpentine.headings
    along = heading @ m.axes.col_axis
    on_lane = np.abs(along) > 0.999
    assert on_lane.sum() > 100
    expect = np.where(along[on_lane] > 0, 0, 4)
    np.testing.assert_array_equal(m.directions[on_lane], expect)
