"""plants.csv and plants.geojson (MAP_FORMAT.md; RFC 7946 coordinate order)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.geodesy import LocalFrame
from stages.plants import Cone, Plant, write_plants_csv, write_plants_geojson

PLANTS = [
    Plant("p0001", 12.3456, 40.0211, 0.1, 0.25, 0.30, 800, Cone(0.25, 0.12, 0.30, 23.4), 0),
    Plant("p0002", 12.9, 40.0, 0.1, 0.22, 0.28, 700, Cone(0.22, 0.22, 0.28, 0.0), 0),
]


def test_csv_columns_and_dates(tmp_path: Path) -> None:
    path = tmp_path / "plants.csv"
    write_plants_csv(PLANTS, path, {"p0001": ("2018-05-04", "2018-06-02"), "p0002": ("2018-05-15", "2018-05-15")})
    rows = list(csv.reader(path.open()))
    assert rows[0] == ["plant_id", "x", "y", "radius_m", "height_m", "first_seen", "last_seen"]
    assert rows[1] == ["p0001", "12.3456", "40.0211", "0.2500", "0.3000", "2018-05-04", "2018-06-02"]
    assert rows[2][5:] == ["2018-05-15", "2018-05-15"]
    write_plants_csv(PLANTS, path, "2018-05-04")
    assert list(csv.reader(path.open()))[2][5:] == ["2018-05-04", "2018-05-04"]
    with pytest.raises(InputError, match="p0002"):
        write_plants_csv(PLANTS, path, {"p0001": ("2018-05-04", "2018-05-04")})


def test_geojson_is_lon_lat(tmp_path: Path, frame: LocalFrame) -> None:
    path = tmp_path / "plants.geojson"
    write_plants_geojson(PLANTS, path, frame, "2018-05-04")
    doc = json.loads(path.read_text())
    assert doc["type"] == "FeatureCollection" and "crs" not in doc
    f0 = doc["features"][0]
    assert f0["type"] == "Feature" and f0["geometry"]["type"] == "Point"
    lon, lat = f0["geometry"]["coordinates"]
    assert -90.0 < lon < -89.0 and 43.0 < lat < 43.2  # Madison, WI: [lon, lat], not [lat, lon]
    e, n, _ = frame.to_enu(lat, lon, frame.alt0 + PLANTS[0].z_ground)
    assert float(e) == pytest.approx(PLANTS[0].x, abs=1e-3) and float(n) == pytest.approx(PLANTS[0].y, abs=1e-3)
    props = f0["properties"]
    assert props["plant_id"] == "p0001" and props["radius_m"] == 0.25 and props["first_seen"] == "2018-05-04"
    assert props["cone_base_radius_m"] == 0.12 and props["cone_apex_depth_m"] > 0
    assert doc["features"][1]["properties"]["cone_apex_depth_m"] is None  # a cylinder: no apex
    assert np.isfinite(doc["features"][1]["geometry"]["coordinates"]).all()
