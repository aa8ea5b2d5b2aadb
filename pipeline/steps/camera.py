"""Camera-map steps: SfM (metric, georegistered) and the mesh grid (see pipeline.steps)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline import geodesy
from pipeline.artefacts import StageResult, stage_key, write_report
from pipeline.config import FarmmapConfig
from pipeline.steps.common import SurveyRef, field_of, read_csv, write_csv
from pipeline.survey import open_survey

def grid_name(cell_size_m: float) -> str:
    """occupancy_30cm, occupancy_60cm (MAP_FORMAT.md)."""
    return f"occupancy_{round(cell_size_m * 100)}cm"


def _rig(ingest: StageResult) -> dict[str, NDArray[np.float64]]:
    return {k: np.asarray(v, float) for k, v in json.loads((ingest.path / "rig.json").read_text()).items()}



def _gnss_inputs(config: FarmmapConfig, ingest: StageResult) -> dict[str, NDArray[np.float64]]:
    """GNSS in field ENU (gnss_t, gnss_enu, gnss_sigma), or nothing: what the matching priors take."""
    if not (ingest.path / "gnss_enu.csv").exists():
        return {}
    rows = read_csv(ingest.path / "gnss_enu.csv")
    h_acc = np.array([float(r["h_acc_m"]) for r in rows])
    return dict(gnss_t=np.array([float(r["t"]) for r in rows]),
                gnss_enu=np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows]),
                gnss_sigma=np.where(np.isfinite(h_acc), h_acc, config.sfm.gnss_default_sigma_m))


def _sfm_inputs(ref: SurveyRef, config: FarmmapConfig, ingest: StageResult) -> dict[str, object]:
    """GNSS, odometry and the rig's lever arms: what scaling and georegistration take."""
    inputs: dict[str, object] = dict(_gnss_inputs(config, ingest))
    rig = _rig(ingest)
    if "camera" in rig:  # base_link origin in the camera frame: odometry distances are base_link distances
        inputs["base_in_cam"] = np.linalg.inv(rig["camera"])[:3, 3]
        if "gnss" in rig and "gnss_t" in inputs:  # antenna in the camera frame: the GNSS lever arm
            inputs["lever_arm_cam"] = (np.linalg.inv(rig["camera"]) @ rig["gnss"][:, 3])[:3]
    odo = open_survey(ref.path, config.validate_, validate=False).odometry()
    if odo is not None:  # metric scale, with GNSS too (config.sfm.scale_source): GNSS bias distorts a free Sim3 scale
        steps = np.hypot(np.diff(odo.x), np.diff(odo.y))
        inputs.update(odom_t=np.asarray(odo.t), odom_distance_m=np.concatenate([[0.0], np.cumsum(steps)]),
                      odom_xy=np.column_stack([odo.x, odo.y]))
    return inputs


def _plan_of(plan: StageResult, keyframes: StageResult) -> "SfmPlan":
    from stages.sfm import SfmPlan
    from stages.sfm.io import read_keyframes

    return SfmPlan.from_json(json.loads((plan.path / "plan.json").read_text()), plan.path / "colmap" / "database.db",
                             read_keyframes(keyframes.path).image_dir)


def sfm_plan_step(ref: SurveyRef, config: FarmmapConfig, ingest: StageResult,
                  keyframes: StageResult | None) -> StageResult | None:
    """Features and matches of the keyframes (one database, GNSS-spatial loop pairs) and the mapper's tiles."""
    from stages.sfm import keyframe_priors, read_keyframes
    from stages.sfm.reconstruct import plan

    if keyframes is None:
        return None
    work = ref.work()
    key = stage_key("sfm_plan", config.sfm, {"ingest": ingest.ref, "keyframes": keyframes.ref})
    if (done := work.cached("sfm_plan", key)) is not None:
        return done
    started = time.perf_counter()
    kf = read_keyframes(keyframes.path)
    positions, sigmas = keyframe_priors(kf, config.sfm, **_gnss_inputs(config, ingest))
    calibration = open_survey(ref.path, config.validate_, validate=False).calibration
    with work.writing("sfm_plan", key, config.sfm) as out:
        sfm_plan = plan(kf.image_dir, kf.names, out / "colmap", config.sfm, calibration, positions, sigmas)
        (out / "plan.json").write_text(json.dumps(sfm_plan.to_json(), indent=1, default=str))
        write_report(out, {"keyframes": len(sfm_plan.names), "tiles": len(sfm_plan.tiles),
                           "tile_keyframes": [len(t) for t in sfm_plan.tiles], **sfm_plan.report,
                           "timings_s": sfm_plan.timings, "warnings": sfm_plan.warnings}, started)
    return work.result("sfm_plan", key)


def sfm_tile_step(ref: SurveyRef, config: FarmmapConfig, plan: StageResult, keyframes: StageResult,
                  tile: int) -> StageResult:
    """The mapper on one tile of the plan, on its own copy of the database (tiles may run on different workers)."""
    import shutil

    from stages.sfm import write_model
    from stages.sfm.reconstruct import map_plan_tile

    work = ref.work()
    key = stage_key("sfm_tile", config.sfm, {"plan": plan.ref, "tile": tile})
    if (done := work.cached("sfm_tile", key)) is not None:
        return done
    started = time.perf_counter()
    sfm_plan = _plan_of(plan, keyframes)
    with work.writing("sfm_tile", key, config.sfm) as out:
        database = out / "database.db"
        shutil.copyfile(sfm_plan.database_path, database)
        model, info = map_plan_tile(sfm_plan, tile, out / "mapper", config.sfm, database_path=database)
        database.unlink()  # the mapper's own copy: the plan keeps the database
        shutil.rmtree(out / "mapper", ignore_errors=True)  # its tries; the largest model is written below
        if model is not None:
            write_model(model, out / "model")
        write_report(out, {"tile": tile, "model": model is not None, "info": info}, started)
    result = work.result("sfm_tile", key)
    assert result is not None
    return result


def sfm_pending_tiles(ref: SurveyRef, config: FarmmapConfig, ingest: StageResult,
                      keyframes: StageResult | None) -> tuple[StageResult | None, list[int]]:
    """The plan and the tiles its mapper still has to run: none when the SfM result is built or there is no camera."""
    if keyframes is None:
        return None, []
    key = stage_key("sfm", config.sfm, {"ingest": ingest.ref, "keyframes": keyframes.ref})
    if ref.work().result("sfm", key) is not None:
        return None, []
    plan = sfm_plan_step(ref, config, ingest, keyframes)
    assert plan is not None
    return plan, list(range(int(plan.report()["tiles"])))


def sfm_step(ref: SurveyRef, config: FarmmapConfig, ingest: StageResult, keyframes: StageResult | None,
             tiles: list[StageResult] | None = None) -> StageResult | None:
    """Keyframes -> SfM with pycolmap, georegistered to GNSS in field ENU (or scaled by odometry, or flagged).

    sfm_plan_step, sfm_tile_step per tile (here in turn, unless `tiles` brings them: the Dagster asset fans them
    out), then the tiles merged and georegistered. Every tile model is read back from its result, so the map is
    the same wherever the tiles ran.
    """
    import shutil

    import pycolmap

    from stages.sfm import keyframe_rows, read_keyframes, scale_and_georegister, write_model
    from stages.sfm.io import KEYFRAMES_CSV_HEADER
    from stages.sfm.reconstruct import finish

    if keyframes is None:
        return None
    work = ref.work()
    key = stage_key("sfm", config.sfm, {"ingest": ingest.ref, "keyframes": keyframes.ref})
    if (done := work.cached("sfm", key)) is not None:
        return done
    started = time.perf_counter()
    plan = sfm_plan_step(ref, config, ingest, keyframes)
    assert plan is not None
    sfm_plan = _plan_of(plan, keyframes)
    if tiles is None:
        tiles = [sfm_tile_step(ref, config, plan, keyframes, k) for k in range(len(sfm_plan.tiles))]
    reports = sorted(((r, r.report()) for r in tiles), key=lambda pair: int(pair[1]["tile"]))
    if [int(rep["tile"]) for _, rep in reports] != list(range(len(sfm_plan.tiles))):
        raise RuntimeError(f"sfm of {ref.date}: tiles {[rep['tile'] for _, rep in reports]} do not cover the plan's "
                           f"{len(sfm_plan.tiles)}")
    tiles = [r for r, _ in reports]
    models = [pycolmap.Reconstruction(str(r.path / "model")) if rep["model"] else None for r, rep in reports]
    kf = read_keyframes(keyframes.path)
    with work.writing("sfm", key, config.sfm) as out:
        (out / "colmap").mkdir()
        shutil.copyfile(sfm_plan.database_path, out / "colmap" / "database.db")  # the relocaliser's features
        sfm_plan.database_path = out / "colmap" / "database.db"
        model = finish(sfm_plan, models, [rep["info"] for _, rep in reports], out / "colmap", config.sfm)
        run = scale_and_georegister(model, kf, config.sfm, **_sfm_inputs(ref, config, ingest))  # type: ignore[arg-type]
        write_model(run.model.reconstruction, out / "sfm")
        write_csv(out / "keyframes.csv", list(KEYFRAMES_CSV_HEADER),
                  keyframe_rows(run.model.reconstruction, kf.times, ref.date))
        report = run.report()
        report["registered_fraction"] = round(len(run.model.registered) / max(len(kf.names), 1), 4)
        report["keyframes_in"] = len(kf.names)
        report["plan"], report["tile_results"] = plan.ref, [r.ref for r in tiles]
        write_report(out, report, started)
    return work.result("sfm", key)


def camera_keyframes(path: Path) -> tuple[list[dict[str, str]], NDArray[np.float64], NDArray[np.float64]]:
    """A keyframes.csv (MAP_FORMAT.md, camera-to-world) in time order: its rows, times (N,) and poses (N, 4, 4)."""
    from scipy.spatial.transform import Rotation

    rows = sorted(read_csv(path), key=lambda r: float(r["t"]))
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    if rows:
        T[:, :3, :3] = Rotation.from_quat([[float(r[k]) for k in ("qx", "qy", "qz", "qw")] for r in rows]).as_matrix()
        T[:, :3, 3] = [[float(r[k]) for k in ("x", "y", "z")] for r in rows]
    return rows, np.array([float(r["t"]) for r in rows]), T


def _camera_poses(sfm: StageResult) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Camera centres (N, 3), camera-to-world rotations (N, 3, 3) and times (N,) of the camera map, in time order."""
    _, t, T = camera_keyframes(sfm.path / "keyframes.csv")
    return T[:, :3, 3], T[:, :3, :3], t


def grid_step(ref: SurveyRef, config: FarmmapConfig, ingest: StageResult, sfm: StageResult | None) -> StageResult | None:
    """Keyframe poses -> the mn-scaled mesh grids (30/60 cm), directions and destinations, with their files."""
    from stages import grid as grid_stage
    from stages.grid import io as grid_io
    from stages.grid.picture import write_png

    if sfm is None:
        return None
    work = ref.work()
    key = stage_key("grid", config.grid, {"sfm": sfm.ref, "ingest": ingest.ref})
    if (done := work.cached("grid", key)) is not None:
        return done
    started = time.perf_counter()
    field = field_of(ingest)
    positions, rotations, times = _camera_poses(sfm)
    rig = _rig(ingest)
    base = None
    if "camera" in rig:  # the path is where base_link went: camera centre minus the rotated mount offset
        T_base_cam = rig["camera"]
        R_world_base = rotations @ T_base_cam[:3, :3].T  # (N, 3, 3)
        base = positions - R_world_base @ T_base_cam[:3, 3]
    mesh = grid_stage.build_mesh_map(positions, rotations, times, config.grid, field.cell_sizes_m, base)
    frame = geodesy.LocalFrame(field.origin.lat, field.origin.lon, field.origin.alt) if field.origin else None
    table = grid_stage.destinations_table(mesh.grids, field, frame)
    with work.writing("grid", key, config.grid) as out:
        (out / "grid").mkdir()
        for size, grid in mesh.grids.items():
            stem = out / "grid" / grid_name(size)
            grid_io.write_grid_json(grid, stem.with_suffix(".json"))
            if frame is not None and field.referenced:
                grid_io.write_geotiff(grid, stem.with_suffix(".tif"), frame)
            grid_io.write_ros_map(grid, stem.with_suffix(".pgm"), stem.with_suffix(".yaml"))
            write_png(grid, stem.with_suffix(".png"), destinations=table)
        grid_io.write_destinations_json(grid_stage.destinations_json(table), out / "destinations.json")
        np.save(out / "directions.npy", mesh.directions)
        write_report(out, {**mesh.report, "destinations": len(table)}, started)
    return work.result("grid", key)


def load_grids(grid: StageResult) -> dict[str, object]:
    """The grids of a grid result, by size key ("0.3")."""
    from stages.grid import io as grid_io

    out: dict[str, object] = {}
    for path in sorted((grid.path / "grid").glob("occupancy_*cm.json")):
        g = grid_io.read_grid_json(path)
        out[g.key] = g
    return out


def camera_eval_step(ref: SurveyRef, config: FarmmapConfig, ingest: StageResult, keyframes: StageResult | None,
                     sfm: StageResult | None, grid: StageResult | None) -> StageResult | None:
    """Table IV of the date: relocalise each ground-truth query in the camera map, and map accuracy."""
    import cv2
    import pycolmap

    from stages import evaluate
    from stages.reloc import Relocalizer, run_reloc_index

    if sfm is None or grid is None or keyframes is None:
        return None
    survey = open_survey(ref.path, config.validate_, validate=False)
    truth = survey.ground_truth()
    if truth is None or truth.trajectory is None:
        return None
    work = ref.work()
    ev = config.evaluate
    key = stage_key("camera_eval", {"reloc": config.reloc.model_dump(mode="json"), "query_frame": ev.query_frame,
                                    "local_sigma_m": ev.local_sigma_m, "direction_tie_deg": ev.direction_tie_deg,
                                    "cell_tie_mm": ev.cell_tie_mm},
                     {"sfm": sfm.ref, "grid": grid.ref})
    if (done := work.cached("camera_eval", key)) is not None:
        return done
    started = time.perf_counter()
    T_base_cam = _rig(ingest)["camera"]
    positions, rotations, times = _camera_poses(sfm)
    T_cam = np.tile(np.eye(4), (len(times), 1, 1))
    T_cam[:, :3, :3], T_cam[:, :3, 3] = rotations, positions
    kf_base = evaluate.base_from_camera(T_cam, T_base_cam)[:, :3, 3]
    gt_xyz = np.asarray(truth.trajectory.T_world_base)[:, :3, 3]
    kf_true = evaluate.interpolate_positions(times, np.asarray(truth.trajectory.t), gt_xyz)
    global_to_map, report = evaluate.map_alignment(kf_base, kf_true)
    local_to_map = evaluate.LocalTruthToMap(global_to_map, kf_true, kf_base, ev.local_sigma_m)
    truth_to_map = local_to_map if ev.query_frame == "local" else global_to_map
    rec = pycolmap.Reconstruction(str(sfm.path / "sfm"))
    index = run_reloc_index(rec, keyframes.path / "images", config.reloc, sfm.path / "colmap" / "database.db")
    reloc = Relocalizer(index.index, config.reloc, rec)
    outcomes, latency = [], []
    for q in truth.queries:
        path = survey.path / "queries" / q.file
        if path.suffix.lower() not in (".png", ".jpg", ".jpeg"):
            continue
        image = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
        answer = reloc.localize(image, survey.calibration)
        latency.append(answer.timings_ms.get("total", np.nan))
        outcomes.append(evaluate.QueryOutcome(q.file, answer.T_world_cam if answer.ok else None, np.asarray(q.T_world_base)))
    grids = load_grids(grid)
    cells = evaluate.evaluate_queries(outcomes, grids, truth_to_map, T_base_cam, ev.direction_tie_deg, ev.cell_tie_mm)
    errors = evaluate.position_errors_cm(outcomes, truth_to_map, T_base_cam)
    errors_global = evaluate.position_errors_cm(outcomes, global_to_map, T_base_cam)
    sfm_report = sfm.report()
    metrics = {"registered_fraction": sfm_report.get("registered_fraction"),
               "keyframe_rmse_cm": round(report["keyframe_rmse_cm"], 2), "query_frame": ev.query_frame, "cells": cells,
               "cells_global": evaluate.evaluate_queries(outcomes, grids, global_to_map, T_base_cam, ev.direction_tie_deg,
                                                         ev.cell_tie_mm),
               "position_error_cm": {k: round(v, 2) for k, v in evaluate.error_summary_cm(errors).items()},
               "position_error_global_cm": {k: round(v, 2) for k, v in evaluate.error_summary_cm(errors_global).items()},
               "gnss_residual_median_m": sfm_report.get("georegistration", {}).get("residual_median_m")}
    per_query = [{"query": q.name, "ok": bool(np.isfinite(e)), "error_cm": round(float(e), 2) if np.isfinite(e) else None,
                  "error_global_cm": round(float(g), 2) if np.isfinite(g) else None}
                 for q, e, g in zip(outcomes, errors, errors_global)]
    with work.writing("camera_eval", key, config.reloc) as out:
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
        write_report(out, {**metrics, "alignment": report, "reloc_index": index.report, "queries": per_query,
                           "reloc_p50_ms": float(np.nanpercentile(latency, 50)) if latency else None,
                           "reloc_p95_ms": float(np.nanpercentile(latency, 95)) if latency else None}, started)
    return work.result("camera_eval", key)
