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

import numpy as np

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


def _filter_csv(src: Path, dst: Path, keep) -> int:
    """Copy the rows of a CSV with x, y columns for which keep(x, y) holds; returns how many."""
    import csv

    with open(src, newline="") as fh:
        reader = csv.DictReader(fh)
        rows = [r for r in reader if keep(float(r["x"]), float(r["y"]))]
        header = reader.fieldnames or []
    with open(dst, "w", newline="") as fh:
        writer = csv.DictWriter(fh, header)
        writer.writeheader()
        writer.writerows(rows)
    return len(rows)


def write_edge_tiles(staging: Path, nodes: dict[str, object], frame: object | None) -> dict[str, dict[str, object]]:
    """tiles/<edge-node>/ of the staged version (seed 000's edge nodes): the version's layout cut to each region
    grown by its margin (grids, destinations, keyframes, plants, G-PC), derived from the staged files themselves so
    an extract never disagrees with the map it comes from. Returns what each extract holds."""
    from stages.edge import crop_grid, region_mask
    from stages.grid import cell_centres, cell_of
    from stages.grid import io as grid_io
    from stages.grid.picture import write_png

    report: dict[str, dict[str, object]] = {}
    for name, node in nodes.items():
        poly, margin = [tuple(v) for v in node.polygon], float(node.margin_m)  # type: ignore[attr-defined]
        inside = lambda x, y: bool(region_mask(np.array([[x, y]]), poly, margin)[0])  # noqa: E731
        out = staging / "tiles" / name
        (out / "grid").mkdir(parents=True)
        (out / "edge_node.json").write_text(json.dumps({"polygon": poly, "margin_m": margin}, indent=2))
        held: dict[str, object] = {}
        crops = {}
        for path in sorted((staging / "grid").glob("occupancy_*cm.json")) if (staging / "grid").is_dir() else []:
            crop = crop_grid(grid_io.read_grid_json(path), poly, margin)
            if crop is None:
                continue
            crops[crop.key] = crop
            stem = out / "grid" / path.stem
            grid_io.write_grid_json(crop, stem.with_suffix(".json"))
            if frame is not None:
                grid_io.write_geotiff(crop, stem.with_suffix(".tif"), frame)  # type: ignore[arg-type]
            grid_io.write_ros_map(crop, stem.with_suffix(".pgm"), stem.with_suffix(".yaml"))
            write_png(crop, stem.with_suffix(".png"))
        held["grids"] = {k: int(g.accessible.sum()) for k, g in crops.items()}
        if (staging / "destinations.json").exists():
            full = json.loads((staging / "destinations.json").read_text())
            dest: dict[str, dict[str, object]] = {}
            for key, table in full.items():
                full_grid = grid_io.read_grid_json(staging / "grid" / f"occupancy_{round(float(key) * 100)}cm.json")
                for dname, d in table.items():
                    if key in crops and inside(d["x"], d["y"]):  # its snapped cell, in the extract's indices
                        r, c = cell_of(crops[key], cell_centres(full_grid, np.array([[d["row"], d["col"]]]))[0])
                        dest.setdefault(key, {})[dname] = {**d, "row": r, "col": c}
            (out / "destinations.json").write_text(json.dumps(dest, indent=1, sort_keys=True))
            held["destinations"] = sorted({n for t in dest.values() for n in t})
        for csv_name in ("keyframes.csv", "plants.csv"):
            if (staging / csv_name).exists():
                held[csv_name] = _filter_csv(staging / csv_name, out / csv_name, inside)
        if (staging / "plants.geojson").exists() and (out / "plants.csv").exists():
            import csv

            with open(out / "plants.csv", newline="") as fh:
                ids = {r["plant_id"] for r in csv.DictReader(fh)}
            gj = json.loads((staging / "plants.geojson").read_text())
            gj["features"] = [f for f in gj.get("features", []) if f.get("properties", {}).get("plant_id") in ids]
            (out / "plants.geojson").write_text(json.dumps(gj))
        if (staging / "gpc.ply").exists():
            import open3d as o3d

            pcd = o3d.io.read_point_cloud(str(staging / "gpc.ply"))
            keep = np.flatnonzero(region_mask(np.asarray(pcd.points)[:, :2], poly, margin))
            o3d.io.write_point_cloud(str(out / "gpc.ply"), pcd.select_by_index(keep.tolist()))
            held["gpc_points"] = int(len(keep))
        report[name] = held
    return report


def write_report_html(staging: Path, title: str, query_errors_cm: dict[str, list[float]]) -> int:
    """report.html of the staged version (stages.report): grid and routes between the destinations on the finest
    grid, plants by growth, localisation errors per date; returns the number of figures."""
    import csv
    import itertools

    from stages.grid import io as grid_io
    from stages.grid import shortest_route
    from stages.report import PlantGrowth, ReportInputs, figure_count, render_report

    grids = sorted((staging / "grid").glob("occupancy_*cm.json")) if (staging / "grid").is_dir() else []
    grid = grid_io.read_grid_json(grids[0]) if grids else None  # occupancy_30cm sorts first
    destinations: dict[str, tuple[int, int]] = {}
    routes = []
    if grid is not None and (staging / "destinations.json").exists():
        table = json.loads((staging / "destinations.json").read_text()).get(grid.key, {})
        destinations = {n: (int(d["row"]), int(d["col"])) for n, d in table.items()}
        for a, b in itertools.combinations(sorted(destinations), 2):
            route = shortest_route(grid, destinations[a], destinations[b])
            if route.ok:
                routes.append((a, b, route.cells))
    plants = []
    if (staging / "plants.csv").exists():
        with open(staging / "plants.csv", newline="") as fh:
            for r in csv.DictReader(fh):
                plants.append(PlantGrowth(r["plant_id"], float(r["x"]), float(r["y"]),
                                          ((r["last_seen"], float(r["radius_m"]), float(r["height_m"])),)))
    metrics = json.loads((staging / "metrics.json").read_text()) if (staging / "metrics.json").exists() else {}
    text = render_report(ReportInputs(title, grid, destinations, routes, plants, query_errors_cm, metrics))
    (staging / "report.html").write_text(text)
    return figure_count(text)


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
        edge_tiles = write_edge_tiles(staging, dict(field.edge_nodes), frame) if field.edge_nodes else {}
        date_metrics: dict[str, object] = {}
        if camera_eval is not None:
            date_metrics["camera"] = json.loads((camera_eval.path / "metrics.json").read_text())
        if lidar_eval is not None:
            date_metrics["lidar"] = json.loads((lidar_eval.path / "metrics.json").read_text())
        timings = {r.stage: r.report().get("seconds") for r in (sfm, grid, gpc, plants) if r is not None}
        metrics = {"dates": {ref.date: date_metrics}, "timings_s": timings, "edge_tiles": edge_tiles}
        (staging / "metrics.json").write_text(json.dumps(metrics, indent=2))
        errors = {}
        if camera_eval is not None:
            errors[ref.date] = [q["error_cm"] if q.get("ok") else float("nan")
                                for q in camera_eval.report().get("queries", [])]
        write_report_html(staging, f"farmmap {ref.field}: map of {ref.date}", errors)
        fields = {"dates": [ref.date], "origin": field.origin.model_dump(), "utm_epsg": frame.utm_epsg,
                  "config_sha256": config.sha256(), "code_version": code_version(), "metrics": metrics, "inputs_sha256": inputs_sha256}
        return store.publish(ref.field, staging, fields)
