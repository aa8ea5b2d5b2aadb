"""`farmmap route` on a grid with a known shortest route."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from stages.grid import GridConfig, build_grid, cell_centre
from stages.grid import io as grid_io


def test_route_between_destinations(tmp_path: Path):
    xs = np.arange(0.05, 6.0, 0.05)
    path = np.column_stack([xs, np.full_like(xs, 0.05), np.zeros_like(xs)])  # a straight 6 m lane
    grid = build_grid(path, GridConfig(col_axis_azimuth_deg=90.0), 0.3)
    folder = tmp_path / "work" / "f" / "2018-05-04" / "grid-abc" / "grid"
    folder.mkdir(parents=True)
    grid_io.write_grid_json(grid, folder / "occupancy_30cm.json")
    start = [int(v) for v in np.argwhere(grid.accessible)[0]]
    goal = [int(v) for v in np.argwhere(grid.accessible)[-1]]
    places = {"0.3": {"west": {"x": 0.0, "y": 0.0, "row": start[0], "col": start[1]},
                      "east": {"x": 6.0, "y": 0.0, "row": goal[0], "col": goal[1]}}}
    (folder.parent / "destinations.json").write_text(json.dumps(places))
    png = tmp_path / "route.png"
    run = subprocess.run([sys.executable, "-m", "pipeline.cli", "route", "--from", "west", "--to", "east",
                          "--date", "2018-05-04", "--field", "f", "--work", str(tmp_path / "work"),
                          "--picture", str(png)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out["ok"] and out["cells"][0] == start and out["cells"][-1] == goal
    expected = np.linalg.norm(cell_centre(grid, *goal) - cell_centre(grid, *start))
    assert out["length_m"] == round(expected, 3)
    assert png.stat().st_size > 0
    bad = subprocess.run([sys.executable, "-m", "pipeline.cli", "route", "--from", "west", "--to", "nowhere",
                          "--date", "2018-05-04", "--field", "f", "--work", str(tmp_path / "work")],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "nowhere" in bad.stderr
