"""report.html: three embedded figures when the data is there, a plain line when it is not."""

from __future__ import annotations

import base64
import io

import numpy as np
from PIL import Image

from stages.grid import OccupancyGrid, shortest_route
from stages.report import PlantGrowth, ReportInputs, figure_count, render_report


def _grid() -> OccupancyGrid:
    acc = np.ones((10, 30), dtype=bool)
    acc[3:7, 10:12] = False  # a block the route goes around
    return OccupancyGrid(0.3, 10, 30, np.zeros(2), np.array([1.0, 0.0]), np.array([0.0, 1.0]), acc)


def test_full_report_embeds_three_readable_figures():
    grid = _grid()
    route = shortest_route(grid, (5, 2), (5, 25))
    assert route.ok
    plants = [PlantGrowth("p0001", 1.0, 1.0, (("2018-05-04", 0.05, 0.04), ("2018-06-02", 0.2, 0.3))),
              PlantGrowth("p0002", 2.0, 1.0, (("2018-06-02", 0.1, 0.1),))]
    assert abs(plants[0].growth_m - 0.26) < 1e-12 and plants[1].growth_m == 0.1
    text = render_report(ReportInputs("demo <v0002>", grid, {"a": (5, 2), "b": (5, 25)}, [("a", "b", route.cells)],
                                      plants, {"2018-05-04": [1.0, float("nan"), 2.5]},
                                      {"dates": {"2018-05-04": {"camera": {"keyframe_rmse_cm": 1.9}}}}))
    assert figure_count(text) == 3
    assert "demo &lt;v0002&gt;" in text  # escaped
    assert "dates.2018-05-04.camera.keyframe_rmse_cm" in text and "1.9" in text
    uri = text.split("src='data:image/png;base64,")[1].split("'")[0]
    img = Image.open(io.BytesIO(base64.b64decode(uri)))
    assert img.size[0] > 300 and img.size[1] > 200


def test_empty_version_says_what_is_missing():
    text = render_report(ReportInputs("empty"))
    assert figure_count(text) == 0
    for line in ("no occupancy grid", "no plants", "no queries with ground truth"):
        assert line in text
