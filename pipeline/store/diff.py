"""What changed between two map versions: files, plants, grid cells.

Files are compared by their manifest sha256. Plants (plants.csv, MAP_FORMAT.md)
are matched by plant_id. Grids (grid/occupancy_<size>.json) are compared cell
by cell only when shape, cell size, origin and axes agree; otherwise they are
reported as not comparable (a re-gridded field is not a cell-wise change).
"""

from __future__ import annotations

import base64
import csv
import io
import re
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.store.errors import StoreError
from pipeline.store.loader import MapVersion

PLANTS = "plants.csv"
GRID_RE = re.compile(r"^grid/occupancy_([^/]+)\.json$")
_PLANT_COLUMNS = ("plant_id", "x", "y", "radius_m", "height_m")
_GEOMETRY_KEYS = ("cell_size_m", "origin_xy", "col_axis", "row_axis")


def _plants(v: MapVersion) -> dict[str, dict[str, float]]:
    reader = csv.DictReader(io.StringIO(v.read_text(PLANTS)))
    if missing := [c for c in _PLANT_COLUMNS if c not in (reader.fieldnames or [])]:
        raise StoreError(f"{v.path}/{PLANTS}: missing columns {missing}")
    rows = list(reader)
    try:
        return {r["plant_id"]: {k: float(r[k]) for k in _PLANT_COLUMNS[1:]} for r in rows}
    except (TypeError, ValueError) as exc:
        raise StoreError(f"{v.path}/{PLANTS}: a number does not parse ({exc})") from exc


def diff_plants(a: MapVersion, b: MapVersion, tol: float = 1e-9) -> dict[str, Any]:
    """Plants added, removed, and grown (radius or height larger in b) between two versions."""
    pa, pb = _plants(a), _plants(b)
    grown = []
    for pid in sorted(pa.keys() & pb.keys()):
        d_r, d_h = pb[pid]["radius_m"] - pa[pid]["radius_m"], pb[pid]["height_m"] - pa[pid]["height_m"]
        if d_r > tol or d_h > tol:
            grown.append({"plant_id": pid, "radius_m_delta": round(d_r, 6), "height_m_delta": round(d_h, 6)})
    return {"added": sorted(pb.keys() - pa.keys()), "removed": sorted(pa.keys() - pb.keys()),
            "grown": grown, "common": len(pa.keys() & pb.keys())}


def _cells(grid: dict[str, Any], where: str) -> NDArray[np.uint8]:
    """The (rows, cols) 0/1 cells of a grid JSON (base64 of np.packbits of row-major uint8)."""
    rows, cols = int(grid["rows"]), int(grid["cols"])
    raw = np.frombuffer(base64.b64decode(grid["accessible"], validate=True), dtype=np.uint8)
    if raw.size != (rows * cols + 7) // 8:
        raise StoreError(f"{where}: accessible holds {raw.size} bytes for a {rows} x {cols} grid")
    return np.unpackbits(raw, count=rows * cols).reshape(rows, cols)


def diff_grid(a: MapVersion, b: MapVersion, rel: str) -> dict[str, Any]:
    """Cells changed in one grid file present in both versions, or why the grids are not comparable."""
    ga, gb = a.read_json(rel), b.read_json(rel)
    for g, v in ((ga, a), (gb, b)):
        if missing := [k for k in ("rows", "cols", "accessible", *_GEOMETRY_KEYS) if k not in g]:
            raise StoreError(f"{v.path}/{rel}: missing keys {missing}")
    if (ga["rows"], ga["cols"]) != (gb["rows"], gb["cols"]):
        return {"comparable": False,
                "reason": f"grids not comparable: {ga['rows']}x{ga['cols']} vs {gb['rows']}x{gb['cols']} cells"}
    for key in _GEOMETRY_KEYS:
        if not np.allclose(np.asarray(ga[key], float), np.asarray(gb[key], float), rtol=0.0, atol=1e-9):
            return {"comparable": False, "reason": f"grids not comparable: {key} differs"}
    ca, cb = _cells(ga, f"{a.path}/{rel}"), _cells(gb, f"{b.path}/{rel}")
    return {"comparable": True, "cells": int(ca.size), "cells_changed": int(np.count_nonzero(ca != cb)),
            "became_accessible": int(np.count_nonzero((ca == 0) & (cb == 1))),
            "became_blocked": int(np.count_nonzero((ca == 1) & (cb == 0)))}


def diff_versions(a: MapVersion, b: MapVersion) -> dict[str, Any]:
    """{from, to, files: {added, removed, changed, unchanged}, plants?, grids?} from a to b."""
    fa, fb = a.files, b.files
    common = sorted(fa.keys() & fb.keys())
    out: dict[str, Any] = {
        "from": a.name, "to": b.name,
        "files": {"added": sorted(fb.keys() - fa.keys()), "removed": sorted(fa.keys() - fb.keys()),
                  "changed": [f for f in common if fa[f]["sha256"] != fb[f]["sha256"]],
                  "unchanged": sum(fa[f]["sha256"] == fb[f]["sha256"] for f in common)},
    }
    if PLANTS in fa and PLANTS in fb:
        out["plants"] = diff_plants(a, b)
    grids = {}
    for rel in common:
        if m := GRID_RE.match(rel):
            grids[m.group(1)] = diff_grid(a, b, rel)
    if grids:
        out["grids"] = grids
    return out
