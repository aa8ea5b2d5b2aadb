"""Grid files: JSON round trip, GeoTIFF georeferencing, ROS map_server layout, PNG."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import rasterio
import yaml
from PIL import Image

from pipeline.errors import InputError
from pipeline.geodesy import LocalFrame
from stages.grid import GridConfig, OccupancyGrid, build_grid, cell_centre, shortest_route
from stages.grid.io import (
    geotiff_transform,
    grid_from_json,
    grid_to_json,
    read_grid_json,
    write_geotiff,
    write_grid_json,
    write_png,
    write_ros_map,
)


@pytest.fixture(scope="module")
def grid30(make_survey) -> OccupancyGrid:
    s = make_survey(azimuth_deg=30.0, seed=4)
    return build_grid(s.positions, GridConfig(), 0.3)


@pytest.fixture(scope="module")
def frame() -> LocalFrame:
    return LocalFrame(43.0731, -89.5322, 270.0)  # west of zone 16's central meridian: gamma about -1.7 deg


def test_json_round_trip_is_bit_identical(grid30, tmp_path):
    data = json.loads(json.dumps(grid_to_json(grid30)))
    back = grid_from_json(data)
    np.testing.assert_array_equal(back.accessible, grid30.accessible)
    assert (back.rows, back.cols, back.cell_size_m) == (grid30.rows, grid30.cols, 0.3)
    for k in ("origin_xy", "col_axis", "row_axis", "up"):
        np.testing.assert_array_equal(getattr(back, k), getattr(grid30, k))
    write_grid_json(grid30, tmp_path / "g.json")
    np.testing.assert_array_equal(read_grid_json(tmp_path / "g.json").accessible, grid30.accessible)


def test_json_bit_order_is_numpy_big_endian():
    acc = np.zeros((3, 5), bool)
    acc[0, 0] = acc[1, 4] = True  # flat indices 0 and 9
    g = OccupancyGrid(0.3, 3, 5, np.zeros(2), np.array([1.0, 0]), np.array([0, 1.0]), acc)
    raw = __import__("base64").b64decode(grid_to_json(g)["accessible"])
    assert raw == bytes([0b1000_0000, 0b0100_0000])


def test_json_errors_name_the_key(grid30):
    data = grid_to_json(grid30)
    del data["row_axis"]
    with pytest.raises(InputError, match="row_axis"):
        grid_from_json(data, "occupancy_30cm.json")
    data = grid_to_json(grid30)
    data["rows"] += 1
    with pytest.raises(InputError, match="bytes"):
        grid_from_json(data)


def test_geotiff_pixels_land_on_their_cells(grid30, frame, tmp_path):
    path = tmp_path / "occupancy_30cm.tif"
    write_geotiff(grid30, path, frame)
    with rasterio.open(path) as src:
        assert src.crs.to_epsg() == frame.utm_epsg == 32616
        assert src.dtypes == ("uint8",) and src.nodata is None
        band = src.read(1)
        inv = ~src.transform
    np.testing.assert_array_equal(band, grid30.accessible.astype(np.uint8))
    rng = np.random.default_rng(2)
    acc = np.argwhere(grid30.accessible)
    rc = np.vstack([acc[rng.choice(len(acc), 20)], np.column_stack([rng.integers(0, grid30.rows, 20),
                                                                     rng.integers(0, grid30.cols, 20)])])
    for r, c in rc:
        x, y = cell_centre(grid30, r, c)
        east, north, _ = frame.enu_to_utm(x, y, 0.0)
        col_f, row_f = inv @ (float(east), float(north))
        assert (math.floor(row_f), math.floor(col_f)) == (r, c)
        assert abs(row_f - (r + 0.5)) < 0.01 and abs(col_f - (c + 0.5)) < 0.01  # within 3 mm of the centre
        assert band[r, c] == grid30.accessible[r, c]


def test_geotiff_affine_carries_the_grid_convergence(grid30, frame):
    transform, residual = geotiff_transform(grid30, frame)
    assert residual < 1e-3
    gamma = frame.grid_convergence_deg()
    assert gamma == pytest.approx(-1.7, abs=0.1)
    col_azimuth = math.degrees(math.atan2(grid30.col_axis[0], grid30.col_axis[1]))
    grid_bearing = math.degrees(math.atan2(transform.a, transform.d))  # pixel column step in UTM (E, N)
    assert grid_bearing == pytest.approx(col_azimuth - gamma, abs=0.01)
    assert math.hypot(transform.a, transform.d) == pytest.approx(0.3, rel=1e-3)  # scale: k0 and height


def test_ros_map_puts_cells_where_map_server_would(grid30, tmp_path):
    pgm, yml = tmp_path / "occupancy_30cm.pgm", tmp_path / "occupancy_30cm.yaml"
    write_ros_map(grid30, pgm, yml)
    meta = yaml.safe_load(yml.read_text())
    assert meta["image"] == "occupancy_30cm.pgm"
    assert meta["negate"] == 0 and meta["occupied_thresh"] == 0.65 and meta["free_thresh"] == 0.196
    assert meta["resolution"] == 0.3
    assert pgm.read_bytes().startswith(f"P5\n{grid30.cols} {grid30.rows}\n255\n".encode())
    img = np.asarray(Image.open(pgm))
    assert img.shape == (grid30.rows, grid30.cols)
    ox, oy, yaw = meta["origin"]
    assert yaw == pytest.approx(math.radians(60.0), abs=math.radians(1))  # col_axis at azimuth 30 deg
    c_, s_ = math.cos(yaw), math.sin(yaw)
    height = img.shape[0]
    acc = np.argwhere(grid30.accessible)
    blocked = np.argwhere(~grid30.accessible)
    for r, c in [tuple(acc[0]), tuple(acc[len(acc) // 2]), tuple(blocked[5])]:
        # map_server (nav2 map_io.cpp): image pixel (x, y) -> data[width * (height - y - 1) + x], i.e. map cell
        # (mx = x, my = height - 1 - y) at origin + R(yaw) ((mx + 0.5) res, (my + 0.5) res)
        y_img, x_img = height - 1 - r, c
        occ = 1.0 - img[y_img, x_img] / 255.0
        free = occ < meta["free_thresh"]
        assert free == bool(grid30.accessible[r, c])
        assert free or occ > meta["occupied_thresh"]
        mx, my = (x_img + 0.5) * 0.3, (height - 1 - y_img + 0.5) * 0.3
        world = np.array([ox + c_ * mx - s_ * my, oy + s_ * mx + c_ * my])
        np.testing.assert_allclose(world, cell_centre(grid30, r, c), atol=1e-9)


def test_png_is_written(grid30, tmp_path):
    acc = np.argwhere(grid30.accessible)
    route = shortest_route(grid30, tuple(acc[0]), tuple(acc[-1]))
    assert route.ok
    path = tmp_path / "grid.png"
    write_png(grid30, path, route=route, destinations={"gate": tuple(acc[-1])})
    img = Image.open(path)
    assert img.format == "PNG" and img.size[0] >= grid30.cols and img.size[1] >= grid30.rows
