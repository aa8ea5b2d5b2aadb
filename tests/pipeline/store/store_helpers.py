"""Builders for map-store tests: staging folders with known content, manifest fields, grids.

Also the child-process entry points of the kill and concurrency tests (they
run in multiprocessing 'forkserver' children, which import this module).
"""

from __future__ import annotations

import base64
import json
import os
import sys
import time
import zlib
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))  # the repo root, for forkserver children

from pipeline.store import MapStore, StoreLocked  # noqa: E402
from pipeline.store import files as store_files  # noqa: E402


def manifest_fields(tag: str = "t", dates: tuple[str, ...] = ("2018-05-04",)) -> dict[str, Any]:
    """Valid manifest fields; `tag` lands in code_version and metrics so a version can be traced."""
    return {"dates": list(dates), "origin": {"lat": 43.0731, "lon": -89.5322, "alt": 270.0},
            "utm_epsg": 32616, "config_sha256": "0" * 64, "code_version": f"0.1.0+{tag}",
            "metrics": {"tag": tag}}


def grid_json(cells: np.ndarray, origin: tuple[float, float] = (0.0, 0.0), size: float = 0.3) -> str:
    """A grid/occupancy_<size>.json text for (rows, cols) 0/1 cells."""
    packed = base64.b64encode(np.packbits(cells.astype(np.uint8).ravel()).tobytes()).decode()
    return json.dumps({"cell_size_m": size, "rows": int(cells.shape[0]), "cols": int(cells.shape[1]),
                       "origin_xy": list(origin), "col_axis": [1.0, 0.0], "row_axis": [0.0, 1.0],
                       "accessible": packed})


def plants_csv(plants: dict[str, tuple[float, float, float, float]]) -> str:
    """plants.csv text from {plant_id: (x, y, radius_m, height_m)}."""
    lines = ["plant_id,x,y,radius_m,height_m,first_seen,last_seen"]
    lines += [f"{pid},{x},{y},{r},{h},2018-05-04,2018-05-04" for pid, (x, y, r, h) in plants.items()]
    return "\n".join(lines) + "\n"


def staging_content(tag: str, n_files: int = 4, file_bytes: int = 2048) -> dict[str, bytes]:
    """The files of a small version whose every byte depends on `tag` (so versions never coincide)."""
    rng = np.random.default_rng(zlib.crc32(tag.encode()))
    out = {"plants.csv": plants_csv({"p1": (1.0, 2.0, 0.2, 0.5)}).encode(),
           "metrics.json": json.dumps({"tag": tag}).encode(),
           "grid/occupancy_30cm.json": grid_json(rng.integers(0, 2, (6, 9))).encode()}
    for i in range(n_files):
        out[f"tiles/node{i % 2}/blob{i}.bin"] = tag.encode() + rng.bytes(file_bytes)
    return out


def write_staging(folder: Path, content: dict[str, bytes]) -> Path:
    """Write {relative path: bytes} under folder; returns folder."""
    for rel, data in content.items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_bytes(data)
    return folder


def child_publish(root: str, field: str, staging: str, tag: str, step_sleep_s: float,
                  wait_s: float, conn: Connection) -> None:
    """Publish from a child process, reporting every step (and the result) through conn."""
    def hook(step: str) -> None:
        conn.send(("step", step, time.monotonic()))
        time.sleep(step_sleep_s)

    store_files.step_hook = hook
    conn.send(("start", os.getpid(), time.monotonic()))
    try:
        name = MapStore(root).publish(field, Path(staging), manifest_fields(tag), wait_s=wait_s)
        conn.send(("done", name, time.monotonic()))
    except StoreLocked as exc:
        conn.send(("locked", str(exc), time.monotonic()))
