"""The destinations hash table: ENU and lat/lon places, snapping, destinations.json layout."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.field import FieldConfig
from pipeline.geodesy import LocalFrame
from stages.grid import GridConfig, build_grid, cell_centre, cell_of, destinations_json, destinations_table
from stages.grid.io import write_destinations_json

ORIGIN = {"lat": 43.0731, "lon": -89.5322, "alt": 270.0}


@pytest.fixture(scope="module")
def grids():
    xy = np.column_stack([np.arange(0.0, 10.01, 0.5), np.zeros(21)])  # one lane along y = 0.1 east
    xy[:, 1] = 0.1
    cfg = GridConfig(col_axis_azimuth_deg=90.0)
    return {s: build_grid(xy, cfg, s) for s in (0.3, 0.6)}


def test_table_converts_snaps_and_lays_out_json(grids, tmp_path):
    frame = LocalFrame(ORIGIN["lat"], ORIGIN["lon"], ORIGIN["alt"])
    lat, lon, _ = frame.to_geodetic(5.0, 0.1, 0.0)
    field = FieldConfig(
        field="demo",
        origin=ORIGIN,
        destinations={
            "shed": {"x": 2.0, "y": 0.1},  # on the path
            "tank": {"x": 4.0, "y": 2.0},  # 1.9 m off the lane: snaps
            "gate": {"lat": float(lat), "lon": float(lon)},  # on the path, given in WGS84
        },
    )
    table = destinations_table(grids, field, frame)
    assert set(table) == {"shed", "tank", "gate"}
    for key, size in (("0.3", 0.3), ("0.6", 0.6)):
        g = grids[size]
        assert table["shed"]["cells"][key] == list(cell_of(g, (2.0, 0.1)))
        assert table["shed"]["snap_m"][key] == 0.0
        assert table["gate"]["x"] == pytest.approx(5.0, abs=1e-6)
        assert table["gate"]["cells"][key] == list(cell_of(g, (5.0, 0.1)))
        r, c = table["tank"]["cells"][key]
        assert g.accessible[r, c]
        # the nearest accessible cell centre, by brute force
        acc = np.argwhere(g.accessible)
        d = [np.linalg.norm(cell_centre(g, *rc) - [4.0, 2.0]) for rc in acc]
        assert table["tank"]["snap_m"][key] == pytest.approx(min(d))
        assert np.linalg.norm(cell_centre(g, r, c) - [4.0, 2.0]) == pytest.approx(min(d))
    out = destinations_json(table)
    assert set(out) == {"0.3", "0.6"}
    assert out["0.6"]["tank"] == {"x": 4.0, "y": 2.0, "row": table["tank"]["cells"]["0.6"][0],
                                  "col": table["tank"]["cells"]["0.6"][1]}
    write_destinations_json(out, tmp_path / "destinations.json")
    assert json.loads((tmp_path / "destinations.json").read_text()) == out


def test_latlon_destination_without_frame_is_an_input_error(grids):
    field = FieldConfig(field="demo", destinations={"gate": {"lat": 43.0, "lon": -89.0}})
    with pytest.raises(InputError, match="destinations.gate"):
        destinations_table(grids, field, None)
