"""Files of the mesh grid (MAP_FORMAT.md grid/occupancy_<size>.{json,tif,pgm,yaml}, destinations.json).

Functions that take a path; the artefact layer calls them. Three views of the
same OccupancyGrid:

- JSON, in field ENU: the contract's keys, `accessible` = base64 (standard
  alphabet, padded) of np.packbits over the row-major (C order) uint8 0/1 cells,
  numpy's default bit order "big": cell k of the flattened grid is bit
  7 - (k % 8) (the most significant first) of byte k // 8; the last byte is
  zero-padded. One extra key, "up" (the ground-plane normal [nx, ny, nz]),
  carries what directions.py projects on; a file without it reads as ENU up.
- GeoTIFF in the field's UTM zone (EPSG 326xx/327xx), uint8 1 = accessible,
  0 = not, no nodata. Pixel (row, col) of the raster is cell (row, col) of the
  grid, unflipped, so the geotransform is the rotated affine
  (col, row) -> UTM of the grid's corner lattice. It is fitted by least squares
  to the exact ENU -> UTM conversion (pipeline.geodesy) of the grid's corners
  and centre; the conversion turns ENU axes counter-clockwise by the grid
  convergence and scales them by the point scale, so the affine carries both
  (the fit residual is sub-millimetre over a field). With col_axis east and
  row_axis north the affine has a positive north step per row (a "south-up"
  layout): GDAL, QGIS and rasterio honour it; a viewer that ignores rotation
  terms would not.
- ROS map_server (PGM P5 + YAML), in field ENU as the map frame: free
  (accessible) = 254, occupied = 0, negate 0, occupied_thresh 0.65,
  free_thresh 0.196, trinary. map_server puts image row 0 at the top and maps
  image row y to map row height - 1 - y (nav2 map_io.cpp), so the image is the
  grid flipped vertically; origin is the pose of the outer corner of cell
  (0, 0) = origin_xy, with yaw = atan2(col_axis_y, col_axis_x). map_server
  publishes the yaw in the OccupancyGrid's origin orientation, but costmaps
  that ignore the origin's rotation will see the map unrotated: for those,
  use col_axis_azimuth_deg = 90 (col_axis east, yaw 0).
"""

from __future__ import annotations

import base64
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError
from pipeline.geodesy import LocalFrame
from stages.grid.grid import OccupancyGrid
from stages.grid.picture import write_png

__all__ = [
    "grid_to_json",
    "grid_from_json",
    "write_grid_json",
    "read_grid_json",
    "geotiff_transform",
    "write_geotiff",
    "write_ros_map",
    "write_png",
    "write_destinations_json",
]

ROS_FREE, ROS_OCCUPIED = 254, 0
_REQUIRED = ("cell_size_m", "rows", "cols", "origin_xy", "col_axis", "row_axis", "accessible")


def pack_bits(accessible: NDArray[np.bool_]) -> str:
    """base64 of np.packbits (big bit order) of the row-major uint8 cells (rows, cols)."""
    return base64.b64encode(np.packbits(np.ascontiguousarray(accessible, dtype=np.uint8).ravel()).tobytes()).decode()


def unpack_bits(text: str, rows: int, cols: int) -> NDArray[np.bool_]:
    """Inverse of pack_bits: (rows, cols) bool."""
    raw = np.frombuffer(base64.b64decode(text, validate=True), dtype=np.uint8)
    if raw.size != (rows * cols + 7) // 8:
        raise InputError(f"accessible: {raw.size} bytes for a {rows} x {cols} grid, expected {(rows * cols + 7) // 8}")
    return np.unpackbits(raw, count=rows * cols).astype(bool).reshape(rows, cols)


def grid_to_json(grid: OccupancyGrid) -> dict[str, Any]:
    """The grid as MAP_FORMAT.md's grid/occupancy_<size>.json object."""
    return {
        "cell_size_m": float(grid.cell_size_m),
        "rows": int(grid.rows),
        "cols": int(grid.cols),
        "origin_xy": [float(v) for v in grid.origin_xy],
        "col_axis": [float(v) for v in grid.col_axis],
        "row_axis": [float(v) for v in grid.row_axis],
        "up": [float(v) for v in grid.up],
        "accessible": pack_bits(grid.accessible),
    }


def grid_from_json(data: dict[str, Any], source: str = "grid JSON") -> OccupancyGrid:
    """OccupancyGrid from grid_to_json's object; errors name `source` and the key."""
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise InputError(f"{source}: missing key {missing[0]}")
    try:
        rows, cols = int(data["rows"]), int(data["cols"])
        vec = {k: np.asarray(data[k], dtype=np.float64) for k in ("origin_xy", "col_axis", "row_axis")}
        up = np.asarray(data.get("up", [0.0, 0.0, 1.0]), dtype=np.float64)
        acc = unpack_bits(str(data["accessible"]), rows, cols)
    except (TypeError, ValueError, InputError) as exc:
        raise InputError(f"{source}: {exc}") from None
    for k, v in vec.items():
        if v.shape != (2,):
            raise InputError(f"{source}: key {k} must be [x, y], got shape {v.shape}")
    return OccupancyGrid(float(data["cell_size_m"]), rows, cols, vec["origin_xy"], vec["col_axis"], vec["row_axis"], acc, up)


def write_grid_json(grid: OccupancyGrid, path: Path) -> None:
    Path(path).write_text(json.dumps(grid_to_json(grid), indent=1) + "\n")


def read_grid_json(path: Path) -> OccupancyGrid:
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: cannot read grid JSON ({exc})") from None
    return grid_from_json(data, str(path))


def geotiff_transform(grid: OccupancyGrid, frame: LocalFrame) -> tuple[Any, float]:
    """(rasterio Affine (col, row) pixel -> UTM metres, max fit residual in m) of the grid in the frame's UTM zone."""
    from rasterio.transform import Affine

    cr = np.array(
        [[0, 0], [grid.cols, 0], [0, grid.rows], [grid.cols, grid.rows], [grid.cols / 2, grid.rows / 2]], dtype=np.float64
    )  # (5, 2) pixel (col, row) of corners and centre
    enu = grid.origin_xy + grid.cell_size_m * (cr[:, :1] * grid.col_axis + cr[:, 1:] * grid.row_axis)  # (5, 2)
    east, north, _ = frame.enu_to_utm(enu[:, 0], enu[:, 1], np.zeros(len(enu)))
    design = np.column_stack([cr, np.ones(len(cr))])  # (5, 3)
    utm = np.column_stack([east, north])  # (5, 2)
    coef, *_ = np.linalg.lstsq(design, utm, rcond=None)  # (3, 2)
    residual = float(np.max(np.linalg.norm(design @ coef - utm, axis=1)))
    (a, d), (b, e), (c, f) = coef
    return Affine(a, b, c, d, e, f), residual


def write_geotiff(grid: OccupancyGrid, path: Path, frame: LocalFrame) -> Any:
    """Write the grid as a uint8 GeoTIFF (1 accessible, 0 not) in EPSG frame.utm_epsg; returns the Affine."""
    import rasterio

    transform, _ = geotiff_transform(grid, frame)
    profile = {
        "driver": "GTiff",
        "height": grid.rows,
        "width": grid.cols,
        "count": 1,
        "dtype": "uint8",
        "crs": f"EPSG:{frame.utm_epsg}",
        "transform": transform,
        "nodata": None,
        "compress": "deflate",
    }
    with rasterio.open(Path(path), "w", **profile) as dst:
        dst.write(grid.accessible.astype(np.uint8), 1)
        dst.update_tags(cell_size_m=f"{grid.cell_size_m:g}", values="1 = accessible, 0 = not accessible")
    return transform


def ros_map_yaml(grid: OccupancyGrid, image_name: str) -> dict[str, Any]:
    """map_server's YAML of the grid (image path relative to the YAML)."""
    yaw = math.atan2(float(grid.col_axis[1]), float(grid.col_axis[0]))
    return {
        "image": image_name,
        "mode": "trinary",
        "resolution": float(grid.cell_size_m),
        "origin": [float(grid.origin_xy[0]), float(grid.origin_xy[1]), yaw],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }


def write_ros_map(grid: OccupancyGrid, pgm_path: Path, yaml_path: Path) -> None:
    """Write the grid as ROS map_server PGM (P5, 254 free / 0 occupied) + YAML, image flipped (row 0 at top)."""
    import yaml

    img = np.where(grid.accessible[::-1], ROS_FREE, ROS_OCCUPIED).astype(np.uint8)  # (rows, cols), top row = last
    header = f"P5\n{grid.cols} {grid.rows}\n255\n".encode("ascii")
    Path(pgm_path).write_bytes(header + img.tobytes())
    pgm = Path(pgm_path).resolve()
    ydir = Path(yaml_path).resolve().parent
    name = pgm.name if pgm.parent == ydir else str(pgm)
    Path(yaml_path).write_text(yaml.safe_dump(ros_map_yaml(grid, name), sort_keys=False, default_flow_style=None))


def write_destinations_json(json_object: dict[str, Any], path: Path) -> None:
    """Write destinations.json (the layout of destinations.destinations_json)."""
    Path(path).write_text(json.dumps(json_object, indent=1, sort_keys=True) + "\n")
