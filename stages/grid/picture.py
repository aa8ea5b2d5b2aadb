"""A picture of a mesh grid for reports (PIL): accessible cells, a route, the destinations.

Drawn in map view like the ROS map: row 0 at the bottom, col 0 at the left
(with col_axis east and row_axis north, north is up). Each cell is a square of
`scale` pixels, chosen so the longer side is about 1600 px (at least 1 px per
cell).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from stages.grid.grid import OccupancyGrid

FREE_RGB = (245, 245, 235)
BLOCKED_RGB = (60, 60, 60)
ROUTE_RGB = (220, 30, 30)
DEST_RGB = (30, 90, 220)
TARGET_PX = 1600


def _cell_px(grid: OccupancyGrid, scale: int, row: int, col: int) -> tuple[float, float]:
    """Pixel (x, y) of the centre of cell (row, col)."""
    return (col + 0.5) * scale, (grid.rows - 1 - row + 0.5) * scale


def _dest_cells(grid: OccupancyGrid, destinations: Mapping[str, Any]) -> dict[str, tuple[int, int]]:
    """(row, col) per name from {name: (row, col)} or a destinations table ({name: {"cells": {key: ...}}})."""
    out: dict[str, tuple[int, int]] = {}
    for name, v in destinations.items():
        rc = v["cells"].get(grid.key) if isinstance(v, Mapping) else v
        if rc is not None:
            out[name] = (int(rc[0]), int(rc[1]))
    return out


def write_png(
    grid: OccupancyGrid,
    path: Path,
    route: Any = None,
    destinations: Mapping[str, Any] | None = None,
) -> None:
    """PNG of the grid; `route` is a routes.Route or a sequence of (row, col), drawn as a red line."""
    scale = max(1, TARGET_PX // max(grid.rows, grid.cols))
    acc = grid.accessible[::-1]  # (rows, cols), top image row = last grid row
    rgb = np.where(acc[..., None], np.array(FREE_RGB, np.uint8), np.array(BLOCKED_RGB, np.uint8))
    img = Image.fromarray(np.ascontiguousarray(rgb.astype(np.uint8)), "RGB")
    img = img.resize((grid.cols * scale, grid.rows * scale), Image.Resampling.NEAREST)
    draw = ImageDraw.Draw(img)
    cells: Sequence[tuple[int, int]] = getattr(route, "cells", route) or []
    if len(cells) >= 2:
        draw.line([_cell_px(grid, scale, r, c) for r, c in cells], fill=ROUTE_RGB, width=max(1, scale // 2))
    elif len(cells) == 1:
        x, y = _cell_px(grid, scale, *cells[0])
        draw.ellipse([x - scale, y - scale, x + scale, y + scale], outline=ROUTE_RGB)
    for name, (r, c) in _dest_cells(grid, destinations or {}).items():
        x, y = _cell_px(grid, scale, r, c)
        rad = max(2.0, scale * 0.8)
        draw.ellipse([x - rad, y - rad, x + rad, y + rad], fill=DEST_RGB)
        draw.text((x + rad + 1, y - rad), name, fill=DEST_RGB)
    img.save(Path(path), format="PNG")
