"""tiles/<edge-node>/ of a staged version: each region grown by its margin, cut from the staged files."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from pipeline import geodesy
from pipeline.field import EdgeNode
from pipeline.steps.publish import write_edge_tiles
from stages.grid import OccupancyGrid, cell_of, destinations_json
from stages.grid import io as grid_io


def _stage(tmp_path: Path) -> Path:
    staging = tmp_path / "staging"
    (staging / "grid").mkdir(parents=True)
    grid = OccupancyGrid(0.3, 20, 80, np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0]),
                         np.ones((20, 80), dtype=bool))
    grid_io.write_grid_json(grid, staging / "grid" / "occupancy_30cm.json")
    table = {"west": {"x": 2.0, "y": 3.0, "cells": {"0.3": list(cell_of(grid, (2.0, 3.0)))}},
             "east": {"x": 20.0, "y": 3.0, "cells": {"0.3": list(cell_of(grid, (20.0, 3.0)))}}}
    (staging / "destinations.json").write_text(json.dumps(destinations_json(table)))
    with open(staging / "keyframes.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["image", "t", "date", "x", "y", "z", "qw", "qx", "qy", "qz"])
        for i, x in enumerate(np.arange(0.5, 24.0, 1.0)):
            w.writerow([f"{i:06d}.png", i, "2018-05-04", x, 3.0, 1.0, 1, 0, 0, 0])
    with open(staging / "plants.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["plant_id", "x", "y", "radius_m", "height_m", "first_seen", "last_seen"])
        for i, x in enumerate(np.arange(1.0, 24.0, 2.0)):
            w.writerow([f"p{i:04d}", x, 1.0, 0.1, 0.2, "2018-05-04", "2018-05-04"])
    return staging


def test_each_node_gets_its_region_and_margin(tmp_path: Path):
    staging = _stage(tmp_path)
    nodes = {"west": EdgeNode(polygon=[(0, 0), (10, 0), (10, 6), (0, 6)], margin_m=2.0),
             "east": EdgeNode(polygon=[(10, 0), (24, 0), (24, 6), (10, 6)], margin_m=0.0)}
    frame = geodesy.LocalFrame(43.0607, -89.5315, 290.0)
    report = write_edge_tiles(staging, nodes, frame)
    west, east = staging / "tiles" / "west", staging / "tiles" / "east"
    # keyframes at x = 0.5 .. 23.5: west keeps x <= 12 (its margin), east x >= 10
    assert report["west"]["keyframes.csv"] == 12 and report["east"]["keyframes.csv"] == 14
    xs = [float(r["x"]) for r in csv.DictReader(open(west / "keyframes.csv"))]
    assert max(xs) <= 12.0
    assert report["west"]["plants.csv"] == 6 and report["east"]["plants.csv"] == 7  # plants at x = 1, 3, .. 23
    assert report["west"]["destinations"] == ["west"] and report["east"]["destinations"] == ["east"]
    crop = grid_io.read_grid_json(west / "grid" / "occupancy_30cm.json")
    assert crop.cols == 40 and crop.rows == 20  # x 0..12 of the 24 m grid (the margin reaches past y = 6 m)
    d = json.loads((east / "destinations.json").read_text())["0.3"]["east"]
    east_grid = grid_io.read_grid_json(east / "grid" / "occupancy_30cm.json")
    assert cell_of(east_grid, (d["x"], d["y"])) == (d["row"], d["col"])  # the cell in the extract's own indices
    assert east_grid.accessible[d["row"], d["col"]]
    for f in ("occupancy_30cm.tif", "occupancy_30cm.pgm", "occupancy_30cm.yaml", "occupancy_30cm.png"):
        assert (west / "grid" / f).is_file()
    assert json.loads((west / "edge_node.json").read_text())["margin_m"] == 2.0
