"""Publish the date's map as a new immutable version of the map store (MAP_FORMAT.md).

Until the seasonal merge exists (issue 5), a version holds the maps of the one
date just built: its grids, destinations, COLMAP model, keyframes, relocalisation
index, G-PC and plants, with metrics.json, and rig.json (the sensor mounts, so
that a localisation answer is the robot's base_link and not the camera). The
blocking accuracy checks run before this step, so a map that misses its
thresholds is never published. The manifest carries `inputs_sha256`, the hash of
the stage results and config the version is built from: a rerun with nothing
changed returns the version already published instead of a duplicate.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import tempfile
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from pipeline.artefacts import StageResult
from pipeline.config import FarmmapConfig
from pipeline.steps.common import SurveyRef, field_of
from pipeline.store import MapStore

PROJECT_ROOT = Path(__file__).resolve().parents[2]


def code_version() -> str:
    """The package version plus the git commit, e.g. 0.1.0+g1a2b3c4."""
    try:
        base = version("farmmap")
    except PackageNotFoundError:  # pragma: no cover - run from a source tree
        base = "0.0.0"
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=PROJECT_ROOT, capture_output=True,
                             text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        sha = ""
    return f"{base}+g{sha}" if sha else base


def _copy(result: StageResult | None, names: list[str], staging: Path) -> None:
    if result is None:
        return
    for name in names:
        src = result.path / name
        if src.is_dir():
            shutil.copytree(src, staging / name)
        elif src.exists():
            shutil.copy2(src, staging / name)


def publish_step(ref: SurveyRef, config: FarmmapConfig, store_root: str, ingest: StageResult,
                 keyframes: StageResult | None, sfm: StageResult | None, grid: StageResult | None, camera_eval: StageResult | None,
                 plants: StageResult | None, gpc: StageResult | None, lidar_eval: StageResult | None) -> str | None:
    """Stage the date's files, write metrics.json and publish them; returns the version name (None: nothing to publish)."""
    from stages.reloc import run_reloc_index, save_index

    field = field_of(ingest)
    if field.origin is None or not field.referenced or (grid is None and gpc is None):
        return None
    from pipeline import geodesy

    frame = geodesy.LocalFrame(field.origin.lat, field.origin.lon, field.origin.alt)
    built_from = {r.stage: r.ref for r in (ingest, keyframes, sfm, grid, camera_eval, plants, gpc, lidar_eval) if r is not None}
    inputs_sha256 = hashlib.sha256(json.dumps({"results": built_from, "config": config.sha256()},
                                              sort_keys=True).encode()).hexdigest()
    store = MapStore(store_root)
    latest = store.latest(ref.field)
    if latest is not None and any(v.name == latest and v.inputs_sha256 == inputs_sha256 for v in store.versions(ref.field)):
        return latest  # nothing changed since LATEST was published (the store checks again under its lock)
    with tempfile.TemporaryDirectory(prefix="farmmap-publish-") as tmp:
        staging = Path(tmp)
        _copy(ingest, ["rig.json"], staging)
        _copy(grid, ["grid", "destinations.json"], staging)
        _copy(sfm, ["sfm", "keyframes.csv"], staging)
        _copy(gpc, ["gpc.ply", "gpc.laz"], staging)
        _copy(plants, ["plants.csv", "plants.geojson"], staging)
        if sfm is not None and keyframes is not None:
            import pycolmap

            rec = pycolmap.Reconstruction(str(sfm.path / "sfm"))
            index = run_reloc_index(rec, keyframes.path / "images", config.reloc, sfm.path / "colmap" / "database.db")
            save_index(index.index, staging / "reloc")
        date_metrics: dict[str, object] = {}
        if camera_eval is not None:
            date_metrics["camera"] = json.loads((camera_eval.path / "metrics.json").read_text())
        if lidar_eval is not None:
            date_metrics["lidar"] = json.loads((lidar_eval.path / "metrics.json").read_text())
        timings = {r.stage: r.report().get("seconds") for r in (sfm, grid, gpc, plants) if r is not None}
        metrics = {"dates": {ref.date: date_metrics}, "timings_s": timings}
        (staging / "metrics.json").write_text(json.dumps(metrics, indent=2))
        fields = {"dates": [ref.date], "origin": field.origin.model_dump(), "utm_epsg": frame.utm_epsg,
                  "config_sha256": config.sha256(), "code_version": code_version(), "metrics": metrics, "inputs_sha256": inputs_sha256}
        return store.publish(ref.field, staging, fields)
