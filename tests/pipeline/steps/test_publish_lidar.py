"""A version holds the date's lidar map when it has been built (issue 4): map_version finds the lidar results in the
work area by the lidar steps' keys (pipeline.steps.lidar.built_lidar) and publish_step puts them in the version.

The date's stage results are made directly, small and with known contents, as the steps write them: a camera map
of eight keyframes over textured ground (a pycolmap model, its SIFT database, keyframes.csv, 30/60 cm grids), GNSS
fixes, and a lidar map (fused trajectory, a G-PC built by stages.gpc from a synthetic field, plants, the lidar
metrics), so that nothing here runs the simulator, SfM or the lidar stages, and the test takes seconds.
"""

from __future__ import annotations

import zlib  # noqa: F401  (before pycolmap: stages/sfm/__init__.py says why)
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import dagster as dg
import numpy as np
import pycolmap
import pytest

from pipeline import geodesy, load_map
from pipeline.artefacts import StageResult, WorkArea, stage_key, write_report
from pipeline.config import FarmmapConfig, load_config
from pipeline.field import FieldConfig, Origin
from pipeline.steps import SurveyRef
from pipeline.steps.common import write_csv
from pipeline.steps.lidar import TRAJECTORY_HEADER, built_lidar, gpc_key, lidar_eval_key, plants_key, trajectory_key
from pipeline.store import MapStore
from workflows.assets import map_version
from workflows.resources import FarmmapResource

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "stages" / "gpc"))  # the synthetic field of the G-PC tests

import farm_field  # noqa: E402

FIELD, DATE = "demo", "2018-05-04"
ORIGIN = Origin(lat=43.0607, lon=-89.5315, alt=290.0)
LIDAR_FILES = {"gpc.ply", "gpc.laz", "plants.csv", "plants.geojson"}
PLANTS = [(f"p{i + 1:04d}", 2.0 + 1.5 * i, 1.0 + 2.0 * (i % 2), 0.2 + 0.02 * i, 0.3 + 0.03 * i) for i in range(6)]
METRIC_KEYS = ("plant_precision", "plant_recall", "plant_f1", "centre_error_median_cm", "radius_error_median_cm",
               "height_error_median_cm")


@dataclass(frozen=True)
class _Plant:  # what evaluate_plants reads of a plant
    plant_id: str
    x: float
    y: float
    radius_m: float
    height_m: float


def _result(work: WorkArea, stage: str, key: str, write, report: dict | None = None) -> StageResult:
    started = time.perf_counter()
    with work.writing(stage, key, None) as out:
        write(out)
        write_report(out, report or {}, started)
    result = work.result(stage, key)
    assert result is not None
    return result


def _camera_axes(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """R_world_cam (3, 3) of an OpenCV camera (x right, y down, z forward) heading yaw_deg, pitched down pitch_deg."""
    h = np.array([math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg)), 0.0])
    right = np.cross(h, [0.0, 0.0, 1.0])
    R = np.column_stack([right, np.cross(h, right), h])
    return pycolmap.Rotation3d(right * math.radians(-pitch_deg)).matrix() @ R


def _camera_map(work: WorkArea, ingest: StageResult) -> tuple[StageResult, StageResult, StageResult]:
    """keyframes, sfm and grid results of eight keyframes 0.5 m apart heading east over ground points."""
    import cv2

    from stages.grid import OccupancyGrid
    from stages.grid import io as grid_io
    from stages.sfm import keyframe_rows, write_model
    from stages.sfm.io import KEYFRAMES_CSV_HEADER

    rng = np.random.default_rng(3)
    xyz = rng.uniform([0.0, -2.0, 0.0], [14.0, 4.0, 0.05], (4000, 3))
    desc = rng.gamma(0.5, 1.0, (len(xyz), 128))
    desc = np.clip(np.round(desc / np.linalg.norm(desc, axis=1, keepdims=True) * 512), 0, 255).astype(np.uint8)
    cam = pycolmap.Camera.create_from_model_name(1, "PINHOLE", 500.0, 640, 480)
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(cam)
    names, times, seen_by = [], {}, {}
    keypoints, descriptors = [], []
    for k in range(8):
        centre, R = np.array([2.0 + 0.5 * k, 1.0, 1.0]), _camera_axes(0.0, 30.0)
        p_cam = (xyz - centre) @ R
        front = p_cam[:, 2] > 0.5
        uv = np.asarray(cam.img_from_cam(np.where(front[:, None], p_cam, [0.0, 0.0, 1.0])))
        seen = np.flatnonzero(front & (uv[:, 0] >= 0) & (uv[:, 0] < 640) & (uv[:, 1] >= 0) & (uv[:, 1] < 480))
        name = f"{k:06d}.png"
        image = pycolmap.Image(name=name, points2D=pycolmap.Point2DList([pycolmap.Point2D(uv[i]) for i in seen]),
                               camera_id=1, image_id=k + 1)
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(pycolmap.Rotation3d(R.T), -R.T @ centre))
        for idx, i in enumerate(seen):
            seen_by.setdefault(int(i), []).append((k + 1, idx))
        names.append(name)
        times[name] = 0.5 * k
        keypoints.append(uv[seen].astype(np.float32))
        descriptors.append(desc[seen])
    for i, track_elements in seen_by.items():
        if len(track_elements) >= 2:
            track = pycolmap.Track()
            for image_id, idx in track_elements:
                track.add_element(image_id, idx)
            rec.add_point3D(xyz[i], track)

    def keyframes_files(out: Path) -> None:
        (out / "images").mkdir()
        for name in names:
            cv2.imwrite(str(out / "images" / name), rng.integers(0, 255, (480, 640), dtype=np.uint8))
        write_csv(out / "keyframes.csv", ["image", "t"], [(n, f"{times[n]:.6f}") for n in names])

    def sfm_files(out: Path) -> None:
        write_model(rec, out / "sfm")
        write_csv(out / "keyframes.csv", list(KEYFRAMES_CSV_HEADER), keyframe_rows(rec, times, DATE))
        (out / "colmap").mkdir()
        with pycolmap.Database.open(out / "colmap" / "database.db") as db:
            db.write_camera(cam, use_camera_id=True)
            for k, name in enumerate(names):
                db.write_image(pycolmap.Image(name=name, camera_id=1, image_id=k + 1), use_image_id=True)
                db.write_keypoints(k + 1, keypoints[k])
                db.write_descriptors(k + 1, pycolmap.FeatureDescriptors(pycolmap.FeatureExtractorType.SIFT, descriptors[k]))

    def grid_files(out: Path) -> None:
        (out / "grid").mkdir()
        for size in (0.3, 0.6):
            rows, cols = round(6.0 / size), round(14.0 / size)
            grid = OccupancyGrid(size, rows, cols, np.array([0.0, -2.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0]),
                                 np.ones((rows, cols), dtype=bool))
            grid_io.write_grid_json(grid, out / "grid" / f"occupancy_{round(size * 100)}cm.json")

    keyframes = _result(work, "keyframes", stage_key("keyframes", None, {"ingest": ingest.ref}), keyframes_files,
                        {"keyframes": len(names)})
    sfm = _result(work, "sfm", stage_key("sfm", None, {"keyframes": keyframes.ref}), sfm_files,
                  {"registered_fraction": 1.0})
    grid = _result(work, "grid", stage_key("grid", None, {"sfm": sfm.ref}), grid_files, {})
    return keyframes, sfm, grid


def _ingest(work: WorkArea) -> StageResult:
    def files(out: Path) -> None:
        field = FieldConfig(field=FIELD, origin=ORIGIN,
                            edge_nodes={"node-west": {"polygon": [[-6, -6], [7, -6], [7, 12], [-6, 12]], "margin_m": 2.0}})
        (out / "field.json").write_text(field.model_dump_json())
        T_base_cam = np.eye(4)
        T_base_cam[:3, :3], T_base_cam[:3, 3] = _camera_axes(0.0, 30.0), (0.0, 0.0, 1.0)
        (out / "rig.json").write_text(json.dumps({"camera": T_base_cam.tolist(), "gnss": np.eye(4).tolist()}))
        t = np.arange(0.0, 3.6, 0.2)
        rng = np.random.default_rng(4)
        write_csv(out / "gnss_enu.csv", ["t", "x", "y", "z", "h_acc_m"],
                  [(f"{s:.3f}", f"{2.0 + s + rng.normal(0, 0.02):.4f}", f"{1.0 + rng.normal(0, 0.02):.4f}", "0.0", "0.02")
                   for s in t])

    return _result(work, "ingest", stage_key("ingest", None, {"survey": DATE}), files, {"referenced": True})


def _lidar_map(ref: SurveyRef, config: FarmmapConfig, ingest: StageResult, sfm: StageResult,
               fusion: dict | None = None) -> dict[str, StageResult]:
    """trajectory, gpc, plants and lidar_eval results under the keys the lidar steps give them; fusion: the
    trajectory report's fusion block (e.g. the scale it applied to the camera map)."""
    from stages.gpc.io import write_laz, write_ply
    from stages.plants import evaluate_plants

    work = ref.work()

    def trajectory_files(out: Path) -> None:
        write_csv(out / "trajectory.csv", TRAJECTORY_HEADER,
                  [(f"{0.1 * i:.6f}", f"{2.0 + 0.1 * i:.5f}", "1.00000", "0.00000", "1", "0", "0", "0") for i in range(36)])

    trajectory = _result(work, "trajectory", trajectory_key(config, ingest, sfm), trajectory_files,
                         {"n_keys": 36, "fusion": fusion or {}})
    cloud = farm_field.survey_gpc()

    def gpc_files(out: Path) -> None:
        write_ply(cloud, out / "gpc.ply")
        write_laz(cloud, out / "gpc.laz", geodesy.LocalFrame(ORIGIN.lat, ORIGIN.lon, ORIGIN.alt))
        g = cloud.ground
        np.savez_compressed(out / "ground.npz", is_ground=cloud.is_ground, origin_xy=g.origin_xy, cell_m=g.cell_m,
                            dem=g.dem, slope=g.slope)

    gpc = _result(work, "gpc", gpc_key(config, ingest, trajectory), gpc_files, {"n_points": len(cloud)})

    def plants_files(out: Path) -> None:
        write_csv(out / "plants.csv", ["plant_id", "x", "y", "radius_m", "height_m", "first_seen", "last_seen"],
                  [(p, f"{x:.4f}", f"{y:.4f}", f"{r:.4f}", f"{h:.4f}", DATE, DATE) for p, x, y, r, h in PLANTS])

    plants = _result(work, "plants", plants_key(config, ingest, gpc), plants_files, {"date": DATE})

    mapped = [_Plant(*p) for p in PLANTS]
    truth = [_Plant(p, x + 0.01, y - 0.005, r + 0.01, h - 0.02) for p, x, y, r, h in PLANTS]
    figures = evaluate_plants(mapped, truth, 0.1)  # type: ignore[arg-type]  # duck-typed, as lidar_eval_step does
    metrics = {k: figures[k] for k in METRIC_KEYS if k in figures}  # the date's "lidar" block of MAP_FORMAT.md

    def eval_files(out: Path) -> None:
        (out / "metrics.json").write_text(json.dumps(metrics))

    evaluation = _result(work, "lidar_eval", lidar_eval_key(config, trajectory, plants, gpc), eval_files, {})
    return {"trajectory": trajectory, "gpc": gpc, "plants": plants, "lidar_eval": evaluation, "metrics": metrics}


def _publish(resource: FarmmapResource, ingest: StageResult, keyframes: StageResult, sfm: StageResult,
             grid: StageResult) -> str | None:
    """The map_version asset, invoked as Dagster runs it for the date's partition."""
    with dg.instance_for_test() as instance:
        instance.add_dynamic_partitions("surveys", [f"{FIELD}/{DATE}"])
        context = dg.build_asset_context(partition_key=f"{FIELD}/{DATE}", resources={"farmmap": resource},
                                         instance=instance)
        return map_version(context, survey_ingested=ingest, keyframes=keyframes, camera_sfm=sfm, mesh_grid=grid,
                           camera_eval=None)


@pytest.fixture
def date(tmp_path: Path):
    config = load_config()
    ref = SurveyRef(FIELD, DATE, tmp_path / "surveys", tmp_path / "work")
    work = ref.work()
    ingest = _ingest(work)
    keyframes, sfm, grid = _camera_map(work, ingest)
    resource = FarmmapResource(surveys_root=str(ref.surveys_root), work_root=str(ref.work_root),
                               store_root=str(tmp_path / "maps"))
    return ref, config, resource, ingest, keyframes, sfm, grid


def test_built_lidar_finds_only_what_was_built(date) -> None:
    ref, config, _, ingest, _, sfm, _ = date
    assert built_lidar(ref, config, ingest, sfm) == (None, None, None)  # nothing built yet, and nothing computed
    assert not any(ref.work().root.glob("trajectory-*"))
    lidar = _lidar_map(ref, config, ingest, sfm)
    assert built_lidar(ref, config, ingest, sfm) == (lidar["plants"], lidar["gpc"], lidar["lidar_eval"])
    # another config of the G-PC is another G-PC: not built, so neither are its plants nor its evaluation
    other = config.model_copy(update={"gpc": config.gpc.model_copy(update={"voxel_size_m": 0.05})})
    assert built_lidar(ref, other, ingest, sfm) == (None, None, None)
    # the trajectory of a camera-less date is another result (the lidar_trajectory asset passes camera_sfm)
    assert built_lidar(ref, config, ingest, None) == (None, None, None)


def test_a_version_holds_the_lidar_map_once_it_is_built(date) -> None:
    ref, config, resource, ingest, keyframes, sfm, grid = date
    # the refresh's camera-only run: nothing of the lidar map is built, the version is published without it
    first = _publish(resource, ingest, keyframes, sfm, grid)
    v1 = load_map(resource.store_root, FIELD, first)
    assert first == "v0001" and not (LIDAR_FILES & set(v1.files))
    assert "lidar" not in v1.read_json("metrics.json")["dates"][DATE]
    assert {"keyframes.csv", "sfm/points3D.bin", "reloc/reloc_index.npz", "grid/occupancy_30cm.json"} <= set(v1.files)

    lidar = _lidar_map(ref, config, ingest, sfm)
    name = _publish(resource, ingest, keyframes, sfm, grid)
    assert name == "v0002"  # the inputs changed (the lidar results): a new version of the date
    version = load_map(resource.store_root, FIELD, name)  # every file's checksum verified
    assert LIDAR_FILES <= set(version.files)  # the manifest lists them, with their sha256
    assert all(len(version.files[f]["sha256"]) == 64 for f in LIDAR_FILES)
    metrics = version.read_json("metrics.json")
    assert metrics["dates"][DATE]["lidar"] == lidar["metrics"]
    assert version.manifest["metrics"]["dates"][DATE]["lidar"] == lidar["metrics"]
    assert metrics["timings_s"].keys() >= {"gpc", "plants"}

    import open3d as o3d

    ply = o3d.io.read_point_cloud(str(version.local_path("gpc.ply")))
    source = o3d.io.read_point_cloud(str(lidar["gpc"].path / "gpc.ply"))
    assert len(ply.points) == len(source.points) and ply.has_normals()
    C = np.asarray(json.loads(version.read_text("season.json"))["corrections"][DATE])
    moved = np.asarray(source.points) @ C[:3, :3].T + C[:3, 3]  # the G-PC moved into the season's frame
    np.testing.assert_allclose(np.asarray(ply.points), moved, atol=1e-5)
    import laspy

    with version.open("gpc.laz") as fh:
        assert laspy.read(fh).header.point_count == len(source.points)
    rows = version.read_text("plants.csv").splitlines()
    assert rows[0] == "plant_id,x,y,radius_m,height_m,first_seen,last_seen" and len(rows) == 1 + len(PLANTS)
    features = version.read_json("plants.geojson")["features"]
    assert len(features) == len(PLANTS) and all(f["properties"]["first_seen"] == DATE for f in features)
    assert "tiles/node-west/gpc.ply" in version.files  # the edge-node extract has its part of the G-PC

    # publishing the same inputs again returns the version already published
    assert _publish(resource, ingest, keyframes, sfm, grid) == name
    assert [v.name for v in MapStore(resource.store_root).versions(FIELD)] == ["v0001", "v0002"]


def test_the_camera_map_takes_the_lidar_maps_metric_scale(date) -> None:
    """A lidar trajectory that rescaled its camera anchors (stages.trajectory.scale) made a lidar map at another scale
    than the camera map: the version puts both in one frame, the camera map moved by that similarity first
    (season.json "frames"), the G-PC as it is."""
    ref, config, resource, ingest, keyframes, sfm, grid = date
    s, c = 1.012, np.array([3.0, 1.0, 0.5])
    _lidar_map(ref, config, ingest, sfm, {"camera_scale_applied": s, "camera_scale_centre": c.tolist()})
    version = load_map(resource.store_root, FIELD, _publish(resource, ingest, keyframes, sfm, grid))
    season = version.read_json("season.json")
    S = np.asarray(season["frames"][DATE])
    np.testing.assert_allclose(S[:3, :3], s * np.eye(3), atol=1e-12)
    np.testing.assert_allclose(S[:3, 3], (1 - s) * c, atol=1e-12)
    C = np.asarray(season["corrections"][DATE])  # camera map frame -> common: the rigid correction after S
    rigid = C @ np.linalg.inv(S)
    np.testing.assert_allclose(rigid[:3, :3] @ rigid[:3, :3].T, np.eye(3), atol=1e-9)
    own = {r["image"]: np.array([float(r[k]) for k in ("x", "y", "z")]) for r in _rows(sfm.path / "keyframes.csv")}
    published = {r["image"]: np.array([float(r[k]) for k in ("x", "y", "z")]) for r in _rows(version.local_path("keyframes.csv"))}
    for name, p in own.items():
        np.testing.assert_allclose(published[name], C[:3, :3] @ p + C[:3, 3], atol=2e-4)
    a, b = list(own), list(own)[-1:] + list(own)[:-1]  # the camera map's spacing grew by s
    ratio = [np.linalg.norm(published[x] - published[y]) / np.linalg.norm(own[x] - own[y]) for x, y in zip(a, b) if x != y]
    assert np.allclose(ratio, s, atol=1e-4)
    import open3d as o3d

    ply = np.asarray(o3d.io.read_point_cloud(str(version.local_path("gpc.ply"))).points)
    gpc = next(ref.work().root.glob("gpc-*"))
    source = np.asarray(o3d.io.read_point_cloud(str(gpc / "gpc.ply")).points)
    np.testing.assert_allclose(ply, source @ rigid[:3, :3].T + rigid[:3, 3], atol=1e-5)  # the lidar map: rigid only


def _rows(path: Path) -> list[dict[str, str]]:
    import csv

    return list(csv.DictReader(path.open()))


def test_the_refresh_job_stays_camera_only() -> None:
    from workflows.assets import lidar_assets
    from workflows.definitions import defs

    lidar = {a.key for a in lidar_assets}
    graph = defs.resolve_asset_graph()
    refresh = defs.resolve_job_def("map_survey").asset_layer.selected_asset_keys
    assert map_version.key in refresh and not (lidar & set(refresh))
    assert lidar <= set(defs.resolve_job_def("lidar_survey").asset_layer.selected_asset_keys)
    assert not (lidar & set(graph.get(map_version.key).parent_keys))  # publishing never waits for the lidar map
