"""Files of the plants (MAP_FORMAT.md plants.csv and plants.geojson); the artefact layer calls them.

- plants.csv: `plant_id,x,y,radius_m,height_m,first_seen,last_seen`, field ENU
  metres to 0.1 mm, ISO dates.
- plants.geojson: an RFC 7946 FeatureCollection of WGS84 Points, coordinates
  `[longitude, latitude]` (that order, RFC 7946 §3.1.1; no "crs" member, which
  RFC 7946 removed), converted by `LocalFrame.to_geodetic`; the properties
  repeat the CSV columns and add the ground height, the point count, the row
  and the cone (seed 001 §2.2.2).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.geodesy import LocalFrame
from stages.plants.detect import Plant

CSV_COLUMNS = ("plant_id", "x", "y", "radius_m", "height_m", "first_seen", "last_seen")
Dates = str | tuple[str, str] | Mapping[str, tuple[str, str]]

__all__ = ["CSV_COLUMNS", "write_plants_csv", "write_plants_geojson"]


def _seen(dates: Dates, plant_id: str) -> tuple[str, str]:
    """(first_seen, last_seen) of a plant: one date for all, one pair for all, or a pair per plant id."""
    if isinstance(dates, str):
        return dates, dates
    if isinstance(dates, tuple):
        return dates
    try:
        return dates[plant_id]
    except KeyError:
        raise InputError(f"plants: no first_seen/last_seen dates given for plant {plant_id}") from None


def write_plants_csv(plants: Sequence[Plant], path: Path, dates: Dates) -> None:
    """plants.csv (MAP_FORMAT.md) in the plants' order."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        for p in plants:
            first, last = _seen(dates, p.plant_id)
            w.writerow([p.plant_id, f"{p.x:.4f}", f"{p.y:.4f}", f"{p.radius_m:.4f}", f"{p.height_m:.4f}", first, last])


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None  # JSON has no infinity: a cylinder's apex is null


def write_plants_geojson(plants: Sequence[Plant], path: Path, frame: LocalFrame, dates: Dates | None = None) -> None:
    """plants.geojson: RFC 7946 WGS84 Points [lon, lat] with the plants' measures as properties."""
    xyz = np.array([[p.x, p.y, p.z_ground] for p in plants], dtype=np.float64).reshape(-1, 3)
    lat, lon, _ = frame.to_geodetic(xyz[:, 0], xyz[:, 1], xyz[:, 2])
    features: list[dict[str, Any]] = []
    for p, la, lo in zip(plants, lat, lon):
        props: dict[str, Any] = {
            "plant_id": p.plant_id,
            "x": round(p.x, 4),
            "y": round(p.y, 4),
            "radius_m": round(p.radius_m, 4),
            "height_m": round(p.height_m, 4),
            "z_ground": round(p.z_ground, 4),
            "n_points": p.n_points,
            "row": p.row,
            "cone_base_radius_m": round(p.cone.base_radius_m, 4),
            "cone_inclination_deg": round(p.cone.inclination_deg, 2),
            "cone_apex_depth_m": _finite(round(p.cone.apex_depth_m, 4)),
        }
        if dates is not None:
            props["first_seen"], props["last_seen"] = _seen(dates, p.plant_id)
        features.append(
            {
                "type": "Feature",
                "id": p.plant_id,
                "geometry": {"type": "Point", "coordinates": [round(float(lo), 9), round(float(la), 9)]},
                "properties": props,
            }
        )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"type": "FeatureCollection", "features": features}, indent=1) + "\n")
