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
from collections.abc import Callable
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.artefacts import StageResult
from pipeline.config import FarmmapConfig
from pipeline.errors import InputError
from pipeline.steps.common import SurveyRef, field_of, read_csv, write_csv
from pipeline.steps.season_eval import season_localisation, season_lpc, season_rmse, season_truth
from pipeline.store import MapStore
from pipeline.runlog import event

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


def _moved_camera_rows(rows: list[dict[str, str]],
                       move: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]
                       ) -> list[tuple[object, ...]]:
    """keyframes.csv rows (camera-to-world) with their poses carried by move(poses (N, 4, 4), times (N,))."""
    from scipy.spatial.transform import Rotation

    if not rows:
        return []
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :3] = Rotation.from_quat([[float(r[k]) for k in ("qx", "qy", "qz", "qw")] for r in rows]).as_matrix()
    T[:, :3, 3] = [[float(r[k]) for k in ("x", "y", "z")] for r in rows]
    T = move(T, np.array([float(r["t"]) for r in rows]))
    out: list[tuple[object, ...]] = []
    for r, Tk in zip(rows, T):
        x, y, z, w = Rotation.from_matrix(Tk[:3, :3]).as_quat()
        if w < 0:
            x, y, z, w = -x, -y, -z, -w
        c = Tk[:3, 3]
        out.append((r["image"], r["t"], r["date"], f"{c[0]:.4f}", f"{c[1]:.4f}", f"{c[2]:.4f}",
                    f"{w:.8f}", f"{x:.8f}", f"{y:.8f}", f"{z:.8f}"))
    return out


def _warped_index(index: Any, times: dict[str, float], merged: Any, date: str, earlier: bool) -> Any:
    """A relocalisation index (stages.reloc.RelocIndex) of the date moved by the merge (Merged.index_moves): its
    keyframe centres at their times, each 3-D point by the keyframes that observe it. times: keyframe name -> t."""
    from stages.reloc import moved_index
    from stages.season.geometry import apply

    missing = [n for n in index.names if n not in times]
    if missing:
        raise InputError(f"{date}: keyframes.csv has no time for {len(missing)} keyframes of its relocalisation index "
                         f"(first: {missing[0]})")
    t = np.array([times[n] for n in index.names])
    observer, point = index.observations()
    centres_T, points_T = merged.index_moves(date, t, observer, point, len(index.points_xyz), earlier)
    return moved_index(index, apply(centres_T, index.centres), apply(points_T, index.points_xyz))


def _write_grids(grids: dict[str, Any], folder: Path, frame: Any, destinations: Any = None, full: bool = True) -> None:
    """occupancy_<size>.json (+ GeoTIFF, ROS map, PNG when full) of each grid into folder."""
    from stages.grid import io as grid_io
    from stages.grid.picture import write_png

    folder.mkdir(parents=True, exist_ok=True)
    for grid in grids.values():
        stem = folder / f"occupancy_{round(grid.cell_size_m * 100)}cm"
        grid_io.write_grid_json(grid, stem.with_suffix(".json"))
        if full:
            grid_io.write_geotiff(grid, stem.with_suffix(".tif"), frame)
            grid_io.write_ros_map(grid, stem.with_suffix(".pgm"), stem.with_suffix(".yaml"))
            write_png(grid, stem.with_suffix(".png"), destinations=destinations)


def _stage_merged(staging: Path, merged: Any, ref: SurveyRef, field: Any, frame: Any, config: FarmmapConfig,
                  keyframes: StageResult, sfm: StageResult, grid: StageResult | None) -> None:
    """The merged season in the common frame: this date's camera map and grids moved by its correction, its
    relocalisation index and keyframes by its warp (stages.season.warp: bent as the season graph bent its
    keyframes); every earlier date's index and keyframes from where the parent put them to where this merge does,
    its grids (dates/<date>/grid) by the change of its correction; season.json and posegraph.g2o."""
    import pycolmap

    from pipeline.steps.camera import load_grids
    from pipeline.steps.season import season_json
    from stages.grid import destinations_json, destinations_table, moved_grid
    from stages.grid import io as grid_io
    from pipeline.localize import reloc_indices
    from stages.reloc import load_index, run_reloc_index, save_index
    from stages.season import write_posegraph
    from stages.season.geometry import split_similarity
    from stages.sfm import keyframe_rows, write_model
    from stages.sfm.io import KEYFRAMES_CSV_HEADER
    from stages.sfm.sim3 import Similarity

    C = merged.corrections[ref.date]
    rec = pycolmap.Reconstruction(str(sfm.path / "sfm"))  # the date's own frame: index and keyframes from it
    index = run_reloc_index(rec, keyframes.path / "images", config.reloc, sfm.path / "colmap" / "database.db").index
    times = {r["image"]: float(r["t"]) for r in read_csv(sfm.path / "keyframes.csv")}
    save_index(_warped_index(index, times, merged, ref.date, earlier=False), staging / "reloc")
    own = [dict(zip(KEYFRAMES_CSV_HEADER, map(str, r))) for r in keyframe_rows(rec, times, ref.date)]
    rows = _moved_camera_rows(own, lambda T, t: merged.poses_to_common(ref.date, T, t))
    rec.transform(Similarity(*split_similarity(C)).to_pycolmap())  # C: the date's scale, then its correction
    write_model(rec, staging / "sfm")
    parent = merged.parent
    old: list[dict[str, str]] = []
    if parent is not None and "keyframes.csv" in parent.files:
        import csv
        import io

        old = [r for r in csv.DictReader(io.StringIO(parent.read_text("keyframes.csv"))) if r["date"] != ref.date]
        for date in sorted({r["date"] for r in old}):
            rows += _moved_camera_rows([r for r in old if r["date"] == date],
                                       lambda T, t, d=date: merged.moved_poses(d, T, t))
    if parent is not None:  # every earlier date's index stays, under dates/<date>/reloc, moved on by this merge
        for date, rel in reloc_indices(parent.files, parent.dates):
            old_times = {r["image"]: float(r["t"]) for r in old if r["date"] == date}
            moved = _warped_index(load_index(parent.local_path(rel).parent), old_times, merged, date, earlier=True)
            save_index(moved, staging / "dates" / date / "reloc")
    write_csv(staging / "keyframes.csv", list(KEYFRAMES_CSV_HEADER), sorted(rows, key=lambda r: (r[2], float(r[1]))))
    if grid is not None:
        grids = {k: moved_grid(g, C) for k, g in load_grids(grid).items()}
        table = destinations_table({g.cell_size_m: g for g in grids.values()}, field, frame)
        _write_grids(grids, staging / "grid", frame, table)
        grid_io.write_destinations_json(destinations_json(table), staging / "destinations.json")
        _write_grids(grids, staging / "dates" / ref.date / "grid", frame, full=False)
    if parent is not None:
        for date in sorted({rel.split("/")[1] for rel in parent.files if rel.startswith("dates/")} - {ref.date}):
            delta = merged.corrections[date] @ np.linalg.inv(merged.previous_corrections[date])
            old_grids = {}
            for rel in sorted(parent.files):
                if rel.startswith(f"dates/{date}/grid/") and rel.endswith(".json"):
                    g = moved_grid(grid_io.grid_from_json(parent.read_json(rel), source=rel), delta)
                    old_grids[g.key] = g
            _write_grids(old_grids, staging / "dates" / date / "grid", frame, full=False)
    (staging / "season.json").write_text(json.dumps(season_json(merged)))
    write_posegraph(merged.result, staging / "posegraph.g2o")


def _season_plants(staging: Path, merged: Any, frame: Any) -> None:
    """plants.csv and plants.geojson of the season: stable ids, the latest measures, first and last seen."""
    rows = [(p.plant_id, f"{p.x:.4f}", f"{p.y:.4f}", f"{p.radius_m:.4f}", f"{p.height_m:.4f}", p.first_seen, p.last_seen)
            for p in merged.result.plants if p.status != "replaced"]
    if not rows:
        return
    write_csv(staging / "plants.csv", ["plant_id", "x", "y", "radius_m", "height_m", "first_seen", "last_seen"], rows)
    lat, lon, _ = frame.to_geodetic(np.array([float(r[1]) for r in rows]), np.array([float(r[2]) for r in rows]),
                                    np.zeros(len(rows)))
    growth = {p.plant_id: [list(g) for g in p.growth] for p in merged.result.plants}
    features = [{"type": "Feature", "geometry": {"type": "Point", "coordinates": [float(lo), float(la)]},
                 "properties": {"plant_id": r[0], "radius_m": float(r[3]), "height_m": float(r[4]), "first_seen": r[5],
                                "last_seen": r[6], "growth": growth[r[0]]}} for r, la, lo in zip(rows, lat, lon)]
    (staging / "plants.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": features}))


def version_figures(store_root: str, field: str, version: str, date: str) -> dict[str, Any]:
    """The season's figures of `date` in a published version (the merge section of its metrics.json), for the
    map_version asset's Dagster metadata: the trajectory RMSE, the plant centres' consistency, Table IV of the date's
    queries in the merged map and its L-PC errors there. A figure the version does not hold is absent."""
    store = MapStore(store_root)
    merge = json.loads(store.fs.cat_file(f"{store.version_path(field, version)}/metrics.json")).get("merge", {})
    out: dict[str, Any] = {}
    if (rmse := merge.get("trajectory_rmse_cm", {}).get(date)) is not None:
        out["trajectory_rmse_cm"] = rmse
    if (consistency := merge.get("plant_centre_consistency_rms_cm")) is not None:
        out["plant_centre_consistency_rms_cm"] = consistency
    localisation = merge.get("localisation", {}).get(date, {})
    for size, cells in localisation.get("cells", {}).items():
        out.update({f"localisation.{size}.{k}": cells[k] for k in ("success_rate", "rmse_cm", "orientation_accuracy")
                    if k in cells})
    out.update({f"localisation.position_error_{k}_cm": v for k, v in localisation.get("position_error_cm", {}).items()})
    lpc = merge.get("lpc", {}).get(date, {})
    out.update({f"lpc.{k}": lpc[k] for k in ("success_rate", "lpc_error_median_mm", "lpc_error_max_mm") if k in lpc})
    return out


def publish_step(ref: SurveyRef, config: FarmmapConfig, store_root: str, ingest: StageResult,
                 keyframes: StageResult | None, sfm: StageResult | None, grid: StageResult | None, camera_eval: StageResult | None,
                 plants: StageResult | None, gpc: StageResult | None, lidar_eval: StageResult | None) -> str | None:
    """Merge the date into the season of the version it extends, stage the merged map, write metrics.json and
    report.html, and publish; returns the version name (None: nothing to publish)."""
    from pipeline.steps.season import base_version, merge_date

    field = field_of(ingest)
    if field.origin is None or not field.referenced or grid is None or sfm is None or keyframes is None:
        missing = [n for n, r in (("grid", grid), ("sfm", sfm), ("keyframes", keyframes)) if r is None]
        event("publish_skipped", date=ref.date, reason=("the field has no georeferenced origin" if not missing
                                                        else f"no {', '.join(missing)} result"))
        return None
    from pipeline import geodesy

    frame = geodesy.LocalFrame(field.origin.lat, field.origin.lon, field.origin.alt)
    store = MapStore(store_root)
    parent = base_version(store, ref.field, ref.date)
    built_from = {r.stage: r.ref for r in (ingest, keyframes, sfm, grid, camera_eval, plants, gpc, lidar_eval) if r is not None}
    inputs_sha256 = hashlib.sha256(json.dumps({"results": built_from, "config": config.sha256(),
                                               "parent": parent.name if parent else None}, sort_keys=True).encode()).hexdigest()
    latest = store.latest(ref.field)
    if latest is not None and any(v.name == latest and v.inputs_sha256 == inputs_sha256 for v in store.versions(ref.field)):
        event("publish_skipped", date=ref.date, version=latest, reason=f"nothing changed since {latest}")
        return latest  # nothing changed since LATEST was published (the store checks again under its lock)
    from pipeline.steps.lidar import load_gpc

    cloud = load_gpc(gpc) if gpc is not None else None  # the merge takes its posts, the version its points
    lidar_frame, lidar_trajectory = None, None
    if gpc is not None:  # the lidar map took the camera map at the lidar's metric scale: both share that frame
        from functools import partial

        from pipeline.steps.lidar import camera_to_lidar, lidar_positions

        lidar_frame = camera_to_lidar(ref, config, ingest, sfm)
        lidar_trajectory = partial(lidar_positions, ref, config, ingest, sfm)  # places the lidar map in the season
    merged = merge_date(store, ref.field, ref.date, config, ingest, keyframes, sfm, plants, cloud, lidar_frame,
                        lidar_trajectory)
    with tempfile.TemporaryDirectory(prefix="farmmap-publish-") as tmp:
        staging = Path(tmp)
        _copy(ingest, ["rig.json"], staging)
        _stage_merged(staging, merged, ref, field, frame, config, keyframes, sfm, grid)
        if cloud is not None:  # this date's G-PC, moved into the common frame
            from dataclasses import replace

            from stages.gpc.io import write_laz, write_ply

            from stages.season.geometry import split_similarity

            C = merged.result.lidar_corrections[ref.date]  # the lidar map's own frame (stages.season.merge)
            R = split_similarity(C)[1]
            cloud = replace(cloud, points=cloud.points @ C[:3, :3].T + C[:3, 3], normals=cloud.normals @ R.T)
            write_ply(cloud, staging / "gpc.ply")
            write_laz(cloud, staging / "gpc.laz", frame)
        elif merged.parent is not None:  # no lidar map this date: the season's G-PC so far stays in the version
            for name in ("gpc.ply", "gpc.laz"):
                if merged.parent.has(name):
                    (staging / name).write_bytes(merged.parent.read_bytes(name))
        _season_plants(staging, merged, frame)
        edge_tiles = write_edge_tiles(staging, dict(field.edge_nodes), frame) if field.edge_nodes else {}
        date_metrics: dict[str, object] = {}
        if camera_eval is not None:
            date_metrics["camera"] = json.loads((camera_eval.path / "metrics.json").read_text())
            date_metrics["camera"]["query_errors_cm"] = [q["error_cm"] for q in camera_eval.report().get("queries", [])]
        if lidar_eval is not None:
            date_metrics["lidar"] = json.loads((lidar_eval.path / "metrics.json").read_text())
        season_parent = merged.parent
        parent_metrics = (season_parent.read_json("metrics.json")
                          if season_parent is not None and "metrics.json" in season_parent.files else {})
        earlier = dict(parent_metrics.get("dates", {}))
        earlier.pop(ref.date, None)
        timings = {r.stage: r.report().get("seconds") for r in (sfm, grid, gpc, plants) if r is not None}
        report = merged.report
        merge = {"parent": report["parent"], "visual": report["visual"], "registrations": [
                     {k: (v if not isinstance(v, float) or np.isfinite(v) else None) for k, v in r.items()}
                     for r in report.get("registrations", [])],
                 "posts": report.get("posts"), "scales": report.get("scales"),
                 "lidar_scales": {d: float(np.asarray(F)[0, 0]) / float(report.get("scales", {}).get(d, 1.0))
                                  for d, F in report.get("frames", {}).items()}, "n_plants": report.get("n_plants"),
                 "n_cross_outliers": report.get("n_cross_outliers"),
                 "corrections": {d: v["correction"] for d, v in report["dates"].items()},
                 "placed_by": {d: v["placed_by"] for d, v in report["dates"].items()}}
        truths = season_truth(staging, ref, config)
        if rmse := season_rmse(truths):
            merge["trajectory_rmse_cm"] = rmse
        if localisation := season_localisation(staging, ref.date, truths, config):
            merge["localisation"] = localisation
        lpc = {d: v for d, v in parent_metrics.get("merge", {}).get("lpc", {}).items() if d != ref.date}  # as the
        # version each earlier date published judged it (that version holds its G-PC)
        if cloud is not None and (newest := season_lpc(staging, ref.date, truths, ingest, config)):
            lpc[ref.date] = newest
        if lpc:
            merge["lpc"] = dict(sorted(lpc.items()))
        if np.isfinite(report.get("plant_centre_consistency_rms_m") or np.nan):  # absent without plants on two dates
            merge["plant_centre_consistency_rms_cm"] = report["plant_centre_consistency_rms_m"] * 100.0
        metrics = {"dates": {**earlier, ref.date: date_metrics}, "merge": merge,
                   "timings_s": {**timings, "merge": report.get("elapsed_s")}, "edge_tiles": edge_tiles}
        (staging / "metrics.json").write_text(json.dumps(metrics, indent=2, default=float))
        merged_errors = {d: v["query_errors_cm"] for d, v in merge.get("localisation", {}).items()}
        errors = {d: [e if e is not None else float("nan")  # in the merged version where judged, else the date's own
                      for e in merged_errors.get(d, m.get("camera", {}).get("query_errors_cm", []))]
                  for d, m in metrics["dates"].items()}
        dates = sorted(metrics["dates"])
        write_report_html(staging, f"farmmap {ref.field}: season map {dates[0]} .. {dates[-1]}", errors)
        fields = {"dates": dates, "origin": field.origin.model_dump(), "utm_epsg": frame.utm_epsg,
                  "config_sha256": config.sha256(), "code_version": code_version(), "metrics": metrics,
                  "inputs_sha256": inputs_sha256}
        version = store.publish(ref.field, staging, fields, parent=parent.name if parent else None)
    event("version_published", date=ref.date, version=version, parent=parent.name if parent else None,
          folder=store.version_path(ref.field, version))
    return version
