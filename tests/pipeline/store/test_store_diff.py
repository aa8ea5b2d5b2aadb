"""diff_versions on small hand-made versions: files, plants, grid cells."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from store_helpers import grid_json, manifest_fields, plants_csv, write_staging

from pipeline.store import MapStore, diff_versions, load_map


def _version(store: MapStore, tmp_path: Path, tag: str, content: dict[str, str]) -> str:
    folder = write_staging(tmp_path / tag, {k: v.encode() for k, v in content.items()})
    return store.publish("demo", folder, manifest_fields(tag))


def test_plants_grid_cells_and_files(store: MapStore, tmp_path: Path) -> None:
    cells = np.zeros((4, 5), np.uint8)
    cells[1, 1:4] = 1
    later = cells.copy()
    later[1, 1] = 0  # blocked by a grown plant
    later[3, 0] = later[3, 4] = 1
    a = _version(store, tmp_path, "a", {
        "plants.csv": plants_csv({"p1": (1.0, 1.0, 0.2, 0.5), "p2": (2.0, 1.0, 0.2, 0.5), "p3": (3.0, 1.0, 0.3, 0.6)}),
        "grid/occupancy_30cm.json": grid_json(cells),
        "grid/occupancy_60cm.json": grid_json(np.ones((2, 3), np.uint8), size=0.6),
        "report.html": "<html>a</html>", "old.txt": "gone"})
    b = _version(store, tmp_path, "b", {
        "plants.csv": plants_csv({"p1": (1.0, 1.0, 0.25, 0.5), "p3": (3.0, 1.0, 0.3, 0.9), "p4": (4.0, 1.0, 0.1, 0.2)}),
        "grid/occupancy_30cm.json": grid_json(later),
        "grid/occupancy_60cm.json": grid_json(np.ones((3, 3), np.uint8), size=0.6),
        "report.html": "<html>a</html>", "new.txt": "here"})
    d = diff_versions(load_map(store, "demo", a), load_map(store, "demo", b))
    assert (d["from"], d["to"]) == ("v0001", "v0002")
    assert d["files"] == {"added": ["new.txt"], "removed": ["old.txt"], "unchanged": 1,
                          "changed": ["grid/occupancy_30cm.json", "grid/occupancy_60cm.json", "plants.csv"]}
    assert d["plants"]["added"] == ["p4"] and d["plants"]["removed"] == ["p2"] and d["plants"]["common"] == 2
    grown = {g["plant_id"]: g for g in d["plants"]["grown"]}
    assert set(grown) == {"p1", "p3"}
    assert grown["p1"]["radius_m_delta"] == 0.05 and grown["p3"]["height_m_delta"] == 0.3
    g30 = d["grids"]["30cm"]
    assert g30 == {"comparable": True, "cells": 20, "cells_changed": 3, "became_accessible": 2, "became_blocked": 1}
    assert d["grids"]["60cm"]["comparable"] is False
    assert d["grids"]["60cm"]["reason"].startswith("grids not comparable")
    same = diff_versions(load_map(store, "demo", b), load_map(store, "demo", b))
    assert same["grids"]["30cm"]["cells_changed"] == 0 and same["plants"]["grown"] == []


def test_moved_origin_is_not_comparable_and_no_plants_no_section(store: MapStore, tmp_path: Path) -> None:
    cells = np.ones((3, 3), np.uint8)
    a = _version(store, tmp_path, "a", {"grid/occupancy_30cm.json": grid_json(cells)})
    b = _version(store, tmp_path, "b", {"grid/occupancy_30cm.json": grid_json(cells, origin=(0.5, 0.0)),
                                        "plants.csv": plants_csv({})})
    d = diff_versions(load_map(store, "demo", a), load_map(store, "demo", b))
    assert d["grids"]["30cm"] == {"comparable": False, "reason": "grids not comparable: origin_xy differs"}
    assert "plants" not in d and d["files"]["added"] == ["plants.csv"]
    assert json.dumps(d)  # plain JSON, for reports
