"""The SfM stage on real data (/work/shared/data): a GoPro walk with GPS, Berlin photos with GCPs, a drone without GNSS."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pycolmap
import pytest
from conftest import FAST_SIFT, centres_by_name, real_data, video_keyframes
from PIL import Image

from pipeline.geodesy import LocalFrame
from pipeline.types import Calibration
from stages.sfm import (Keyframes, SfmConfig, keyframe_rows, merge_tiles, naive_reconstruction, run_sfm, split_tiles,
                        write_model)
from stages.sfm.io import MODEL_FILES
from stages.sfm.mapper import map_tile
from stages.sfm.sim3 import umeyama

pytestmark = [pytest.mark.slow, pytest.mark.realdata]
pycolmap.logging.minloglevel = 2


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    """GoPro MAX walk, every 8th frame (40 keyframes), GPS5 at 18 Hz: one run of the stage."""
    src = real_data("gopro_max_walk_gps")
    root = tmp_path_factory.mktemp("walk")
    times = video_keyframes(src / "max-heromode.mp4", root / "images", step=8)
    gps = np.genfromtxt(src / "gps5_derived.csv", delimiter=",", skip_header=2)  # t_s, lat, lon, alt, speed2d, speed3d
    frame = LocalFrame(gps[0, 1], gps[0, 2], gps[0, 3])
    enu = np.column_stack(frame.to_enu(gps[:, 1], gps[:, 2], gps[:, 3]))
    # no calibration for this GoPro MAX hero mode: guess f = 0.8 * width (wide lens) and refine it
    config = SfmConfig(focal_length_factor=0.8, refine_intrinsics=True, extraction_options=FAST_SIFT,
                       sequential_overlap=8, spatial_max_num_neighbors=10)
    t0 = time.perf_counter()
    run = run_sfm(Keyframes(root / "images", sorted(times), times), root / "work", config,
                  gnss_t=gps[:, 0], gnss_enu=enu, gnss_sigma=1.5)  # DOP ~1.5: phone-grade GPS
    seconds = time.perf_counter() - t0
    print("walk report", json.dumps(run.report(), default=str))
    return run, root, times, gps, enu, config, seconds


def test_walk_registers_and_georegisters(walk, tmp_path):
    run, root, times, gps, enu, config, seconds = walk
    stats, geo = run.model.stats(), run.georeg
    print(f"walk: {stats['registered']}/{stats['keyframes']} registered, {stats['points']} points, "
          f"{stats['mean_reprojection_error_px']} px, track {stats['mean_track_length']}, GNSS residual median "
          f"{geo.residual_median_m:.3f} m rms {geo.residual_rms_m:.3f} max {geo.residual_max_m:.3f}, scale "
          f"{geo.scale:.4f}, inliers {geo.inlier_fraction:.2f}, level prior {geo.level_prior_used}, {seconds:.1f} s")
    assert stats["registered_fraction"] >= 0.95
    assert geo.georegistered and geo.metric
    assert geo.residual_median_m <= 3.0
    assert geo.inlier_fraction >= 0.9
    assert run.model.report["matching"]["loop_closure"] == "gnss_spatial"
    # a straight sidewalk: GNSS cannot fix the roll about it, the level prior must, and the cameras look along the walk
    assert geo.level_prior_used
    walk_dir = enu[-1] - enu[0]
    walk_dir /= np.linalg.norm(walk_dir)
    rec = run.model.reconstruction
    for image_id in rec.reg_image_ids():
        R_wc = rec.image(image_id).cam_from_world().rotation.matrix().T
        assert abs(R_wc[2, 0]) < np.sin(np.radians(10))  # image x axis level
        assert R_wc[2, 1] < 0  # image y axis points down
    forward = np.mean([rec.image(i).cam_from_world().rotation.matrix()[2] for i in rec.reg_image_ids()], axis=0)
    assert forward[:2] @ walk_dir[:2] / np.linalg.norm(forward[:2]) > np.cos(np.radians(30))
    # outputs: the sfm/ model and the keyframes.csv rows, in ENU
    files = write_model(rec, tmp_path / "sfm")
    assert sorted(p.name for p in files) == sorted(MODEL_FILES)
    assert pycolmap.Reconstruction(tmp_path / "sfm").num_reg_images() == stats["registered"]
    rows = keyframe_rows(rec, times, "2020-01-11")
    assert len(rows) == stats["registered"]
    q = np.array([[float(v) for v in r[6:10]] for r in rows])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
    xyz = np.array([[float(v) for v in r[3:6]] for r in rows])
    assert np.abs(xyz[:, :2]).max() < 30.0  # within the 11 x 7 m walk plus GPS noise, metres from the first fix


def test_walk_tiles_merge_like_one_model(walk, tmp_path):
    """Tiles of <= 20 keyframes sharing 6, mapped separately on the walk's database and merged by Sim3."""
    run, root, times, gps, enu, config, _ = walk
    names = run.model.registered
    cfg = config.model_copy(update={"tile_keyframes": 20, "tile_overlap": 6})
    tiles = split_tiles(names, cfg.tile_keyframes, cfg.tile_overlap)
    assert len(tiles) >= 3
    t0 = time.perf_counter()
    models = [map_tile(root / "work" / "database.db", root / "images", t, tmp_path / f"t{k}", cfg, True)[0]
              for k, t in enumerate(tiles)]
    merged, report = merge_tiles(models, tiles, root / "work" / "database.db", root / "images", tmp_path / "m", cfg, True)
    seconds = time.perf_counter() - t0
    assert merged is not None and report["components"] == 1
    assert merged.num_reg_images() >= 0.95 * len(names)
    one, many = centres_by_name(run.model.reconstruction), centres_by_name(merged)
    common = sorted(set(one) & set(many))
    src, dst = np.array([many[n] for n in common]), np.array([one[n] for n in common])
    T = umeyama(src, dst)
    err = np.linalg.norm(T.apply(src) - dst, axis=1)
    length = np.linalg.norm(np.diff(dst, axis=0), axis=1).sum()
    print(f"walk tiles {[len(t) for t in tiles]}: merged {merged.num_reg_images()}/{len(names)}, "
          f"{merged.num_points3D()} points, {merged.compute_mean_reprojection_error():.3f} px, centre RMS vs one model "
          f"{np.sqrt((err**2).mean()):.3f} m over a {length:.1f} m walk, merges {report['merges']}, {seconds:.1f} s")
    assert np.sqrt((err**2).mean()) < 0.02 * length
    assert merged.compute_mean_reprojection_error() < 1.5


def _exif(path: Path) -> tuple[float, tuple[float, float, float]]:
    """35 mm equivalent focal length and (lat, lon, alt) from a photo's EXIF."""
    with Image.open(path) as im:
        exif = im.getexif()
        f35 = float(exif.get_ifd(0x8769)[0xA405])
        g = exif.get_ifd(0x8825)
    dms = lambda v: float(v[0]) + float(v[1]) / 60 + float(v[2]) / 3600  # noqa: E731
    lat = dms(g[2]) * (-1 if g[1] == "S" else 1)
    lon = dms(g[4]) * (-1 if g[3] == "W" else 1)
    return f35, (lat, lon, float(g[6]))


def test_berlin_photos_and_gcp_residuals(tmp_path):
    src = real_data("opensfm_berlin")
    photos = sorted((src / "images").glob("*.jpg"))
    (tmp_path / "images").mkdir()
    W, H = 1600, 1200  # downscaled from 3264 x 2448 for speed
    fixes = []
    for p in photos:
        with Image.open(p) as im:
            im.resize((W, H), Image.Resampling.LANCZOS).save(tmp_path / "images" / p.name, quality=95)
        f35, fix = _exif(p)
        fixes.append(fix)
    # 35 mm equivalent focal is defined on the 43.27 mm diagonal of the 36 x 24 mm frame
    f_px = f35 * np.hypot(W, H) / np.hypot(36.0, 24.0)
    K = np.array([[f_px, 0, (W - 1) / 2], [0, f_px, (H - 1) / 2], [0, 0, 1]])
    calibration = Calibration(W, H, K, np.zeros(4))
    lat, lon, alt = np.array(fixes).T
    frame = LocalFrame(lat[0], lon[0], alt[0])
    gnss_enu = np.column_stack(frame.to_enu(lat, lon, alt))
    names = [p.name for p in photos]
    times = {n: float(i) for i, n in enumerate(names)}  # one EXIF fix per photo, at the photo's time
    config = SfmConfig(refine_intrinsics=True, max_num_features=4096, extraction_options=FAST_SIFT)
    run = run_sfm(Keyframes(tmp_path / "images", names, times), tmp_path / "work", config, calibration,
                  gnss_t=np.arange(3.0), gnss_enu=gnss_enu, gnss_sigma=5.0)  # GPSDOP 5: phone GPS
    rec, geo = run.model.reconstruction, run.georeg
    assert rec.num_reg_images() == 3
    assert geo.georegistered
    # GCPs: triangulate each from its observations (OpenSfM normalised coordinates, scaled to our 1600 px images)
    gcps = json.loads((src / "ground_control_points.json").read_text())["points"]
    by_name = {rec.image(i).name: rec.image(i) for i in rec.reg_image_ids()}
    residuals = {}
    for gcp in gcps:
        obs = [o for o in gcp["observations"] if o["shot_id"] in by_name]
        if "position" not in gcp or len(obs) < 2:
            continue  # unknown position, or seen once: cannot be checked
        rays, poses = [], []
        for o in obs[:2]:
            image = by_name[o["shot_id"]]
            x = o["projection"][0] * max(W, H) + W / 2  # COLMAP pixel frame (centre of first pixel at 0.5)
            y = o["projection"][1] * max(W, H) + H / 2
            rays.append(image.camera.cam_from_img(np.array([[x, y]]))[0])
            poses.append(image.cam_from_world().matrix())
        X = pycolmap.triangulate_point(poses[0], poses[1], rays[0].reshape(2, 1), rays[1].reshape(2, 1))
        pos = gcp["position"]
        truth = np.array(frame.to_enu(pos["latitude"], pos["longitude"], pos["altitude"])).ravel()
        d = np.asarray(X).ravel() - truth
        residuals[gcp["id"]] = (float(np.linalg.norm(d[:2])), float(d[2]))
    print(f"berlin: 3/3 registered, {rec.num_points3D()} points, {rec.compute_mean_reprojection_error():.3f} px, "
          f"camera GNSS residual median {geo.residual_median_m:.2f} m, scale {geo.scale:.3f} (1-sigma "
          f"{geo.scale_rel_std:.0%}), rotation std {geo.rotation_std_deg:.1f} deg, level prior {geo.level_prior_used}, "
          f"focal {rec.cameras[1].params[:2]} (EXIF {f_px:.0f}); GCP (horizontal m, vertical m): {residuals}")
    assert residuals, "GCP 0 is seen in 02.jpg and 03.jpg and has a position"
    # Phone GPS (sigma ~5 m per photo, altitudes 27-39 m for photos taken at street level) fixes the Sim3 from
    # only 3 centres: a GCP tens of metres away may be off by the centre error plus the lever of a few degrees
    # of rotation error. 25 m horizontal is ~3 sigma of the 3-D error; the vertical datum of the GPS altitude
    # (EXIF, above sea level) and of the GCP altitude differ, so the vertical is reported, not bounded.
    for horizontal, vertical in residuals.values():
        assert np.isfinite(horizontal) and np.isfinite(vertical)
        assert horizontal < 25.0


def test_berlin_naive_baseline(tmp_path):
    """naive_reconstruction (exhaustive matching, pycolmap defaults) is the benchmark's baseline, not the stage."""
    src = real_data("opensfm_berlin")
    (tmp_path / "images").mkdir()
    for p in sorted((src / "images").glob("*.jpg")):
        with Image.open(p) as im:
            im.resize((640, 480), Image.Resampling.LANCZOS).save(tmp_path / "images" / p.name, quality=95)
    model = naive_reconstruction(tmp_path / "images", ["01.jpg", "02.jpg", "03.jpg"], tmp_path / "work",
                                 SfmConfig(max_num_features=2048))
    assert model.reconstruction.num_reg_images() == 3


def test_karma_drone_without_gnss_is_not_metric(tmp_path):
    src = real_data("gopro_karma_drone")
    times = video_keyframes(src / "karma.mp4", tmp_path / "images", step=10, limit=12)
    # one thread: pycolmap's multithreaded matching and mapping are not deterministic, and on this hard drone
    # video a different order once registered only 6 of the 12 images (CI, 2 busy cores)
    config = SfmConfig(extraction_options=FAST_SIFT, sequential_overlap=5, num_threads=1)
    t0 = time.perf_counter()
    run = run_sfm(Keyframes(tmp_path / "images", sorted(times), times), tmp_path / "work", config)
    stats, geo = run.model.stats(), run.georeg
    print(f"karma: {stats['registered']}/{stats['keyframes']} registered, {stats['points']} points, "
          f"{stats['mean_reprojection_error_px']} px, {time.perf_counter() - t0:.1f} s; warnings {run.report()['warnings']}")
    assert stats["registered_fraction"] >= 0.8
    assert not geo.georegistered and not geo.metric and geo.scale is None
    assert any("not metric" in w for w in geo.warnings)
    assert any("no loop closure" in w for w in run.model.warnings)
