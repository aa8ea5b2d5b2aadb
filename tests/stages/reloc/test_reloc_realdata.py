"""Relocalisation on real video: a 40-keyframe map of the GoPro MAX walk (GPS -> ENU), 15 held-out frames between
keyframes as queries, a frame of another video and synthetic junk as negatives.

The fixtures live here, not in a conftest.py: other test folders import helpers with `from conftest import ...`,
which breaks when a second conftest module is loaded alongside theirs.
"""

from __future__ import annotations

import numpy as np
import pycolmap
import pytest
from reloc_walk import FAST_SIFT, KARMA, WALK, WalkMap, build_walk, decode, interpolated_pose

from stages.reloc import (RelocConfig, RelocIndex, RelocResult, Relocalizer, build_reloc_index, config_for_map,
                          load_index, localize_image, run_reloc_index, save_index, yaw_deg)

pytestmark = [pytest.mark.slow, pytest.mark.realdata]


@pytest.fixture(scope="module")
def walk(tmp_path_factory: pytest.TempPathFactory) -> WalkMap:
    """40-keyframe SfM map of the walk (ENU, metric) + 15 held-out frames (~30 s on 2 cores)."""
    if not (WALK / "max-heromode.mp4").is_file():
        pytest.skip(f"real data {WALK} is absent (shared/data not mounted)")
    pycolmap.logging.minloglevel = 2
    walk = build_walk(tmp_path_factory.mktemp("reloc_walk"))
    assert walk.run.georeg.georegistered and walk.reconstruction.num_reg_images() >= 38
    return walk


@pytest.fixture(scope="module")
def reloc_config(walk: WalkMap) -> RelocConfig:
    """Defaults, with the keyframe SIFT settings the walk map was built with."""
    config = config_for_map(walk.sfm_config)
    assert config.extraction_options == FAST_SIFT
    return config


@pytest.fixture(scope="module")
def walk_index(walk: WalkMap, reloc_config: RelocConfig) -> RelocIndex:
    """Index of the walk map from its SfM database's features (the adapter's path)."""
    run = run_reloc_index(walk.reconstruction, walk.image_dir, reloc_config, walk.database_path)
    print("reloc index report", run.report)
    assert run.report["source"] == "database" and run.report["keyframes"] == walk.reconstruction.num_reg_images()
    return run.index


def _errors(walk: WalkMap, results: dict[int, RelocResult]) -> tuple[list[float], list[float]]:
    """Position (m) and yaw (deg) errors of the successful queries against the keyframe-interpolated poses."""
    pos, yaw = [], []
    for i, r in results.items():
        truth = interpolated_pose(walk.reconstruction, walk.times, i, walk.query_times[i])
        if r.position is not None and r.yaw_deg is not None and truth is not None:
            pos.append(float(np.linalg.norm(r.position - truth[:3, 3])))
            yaw.append(abs((r.yaw_deg - yaw_deg(truth[:3, :3]) + 180.0) % 360.0 - 180.0))
    return pos, yaw


def _crop_640(walk_camera: pycolmap.Camera) -> pycolmap.Camera:
    """The map camera cut to its central 640 x 480 (the robot's resolution): same focal, cx moved by 104 px."""
    cam = pycolmap.Camera.create_from_model_name(1, walk_camera.model_name, 1.0, 640, 480)
    params = [float(p) for p in walk_camera.params]
    params[1] -= 104.0
    cam.params = params
    return cam


def test_held_out_frames_are_localised(walk: WalkMap, walk_index: RelocIndex, reloc_config: RelocConfig) -> None:
    loc = Relocalizer(walk_index, reloc_config)
    results = {i: loc.localize(img) for i, img in walk.queries.items()}
    pos, yaw = _errors(walk, results)
    ok = [r.ok for r in results.values()]
    ms = [r.timings_ms["total"] for r in results.values()]
    print(f"walk 848x480: {sum(ok)}/{len(ok)} localised, inliers median {np.median([r.inliers for r in results.values()]):.0f}, "
          f"position error median {np.median(pos) * 100:.1f} cm max {np.max(pos) * 100:.1f} cm, yaw error median "
          f"{np.median(yaw):.2f} max {np.max(yaw):.2f} deg, {np.median(ms):.0f} ms/query (p50; see bench_latency.py)")
    assert np.mean(ok) >= 0.9, [r.reason for r in results.values() if not r.ok]
    assert np.median(pos) < 0.1 and np.max(pos) < 0.3
    assert np.median(yaw) < 1.0 and np.max(yaw) < 3.0
    for r in results.values():
        assert r.ok == (r.T_world_cam is not None) and r.inliers >= reloc_config.min_inliers or not r.ok


def test_robot_resolution_crops_and_gnss_prior(walk: WalkMap, walk_index: RelocIndex, reloc_config: RelocConfig) -> None:
    """640 x 480 crops (another field of view than the keyframes) with a GNSS-like prior 1.5 m off."""
    loc = Relocalizer(walk_index, reloc_config)
    cam = _crop_640(walk_index.map_camera())
    rng = np.random.default_rng(1)
    results = {}
    for i, img in walk.queries.items():
        truth = interpolated_pose(walk.reconstruction, walk.times, i, walk.query_times[i])
        assert truth is not None
        prior = truth[:2, 3] + rng.normal(0.0, 1.5 / np.sqrt(2), 2)
        results[i] = loc.localize(np.ascontiguousarray(img[:, 104:744]), cam, prior_xy=prior)
    pos, yaw = _errors(walk, results)
    ok = [r.ok for r in results.values()]
    print(f"walk 640x480 crops + prior: {sum(ok)}/{len(ok)} localised, position error median "
          f"{np.median(pos) * 100:.1f} cm max {np.max(pos) * 100:.1f} cm, yaw error median {np.median(yaw):.2f} deg")
    assert np.mean(ok) >= 0.9, [r.reason for r in results.values() if not r.ok]
    assert np.median(pos) < 0.1 and np.max(pos) < 0.3
    # a prior 40 m away from the walk: nothing to match, never a position
    far = loc.localize(next(iter(walk.queries.values())), prior_xy=walk_index.centres[0, :2] + [40.0, 0.0])
    assert not far.ok and "prior" in far.reason and far.position is None


def test_other_video_and_junk_are_rejected(walk: WalkMap, walk_index: RelocIndex, reloc_config: RelocConfig) -> None:
    loc = Relocalizer(walk_index, reloc_config)
    cam = walk_index.map_camera()
    frames = decode(KARMA / "karma.mp4", {0, 120, 240}) if (KARMA / "karma.mp4").is_file() else {}
    rng = np.random.default_rng(0)
    junk = {"noise": rng.integers(0, 256, (480, 848, 3), dtype=np.uint8), "blank": np.full((480, 848, 3), 128, np.uint8)}
    queries = {f"karma {i}": np.ascontiguousarray(img[:, 3:851]) for i, (_, img) in frames.items()} | junk
    for name, img in queries.items():
        r = loc.localize(img, cam)
        print(f"{name}: ok {r.ok}, {r.reason!r}")
        assert not r.ok and r.reason and r.position is None and r.T_world_cam is None, name
        assert "x" not in r.answer()
    assert loc.localize(junk["blank"], cam).reason.startswith("too few query keypoints")


def test_index_round_trip_and_re_extracted_features(tmp_path, walk: WalkMap, walk_index: RelocIndex,
                                                    reloc_config: RelocConfig) -> None:
    """save/load gives the same answers; an index re-extracted without the database localises as well."""
    save_index(walk_index, tmp_path / "reloc")
    loaded = load_index(tmp_path / "reloc")
    some = dict(list(walk.queries.items())[::3])
    a, b = Relocalizer(walk_index, reloc_config), Relocalizer(loaded, reloc_config)
    for img in some.values():
        ra, rb = a.localize(img), b.localize(img)
        assert ra.ok == rb.ok and ra.inliers == rb.inliers
        if ra.ok:
            np.testing.assert_array_equal(ra.T_world_cam, rb.T_world_cam)
    # the one-off call, with the 3-D points taken from the reconstruction by id: the same answer
    img = next(iter(some.values()))
    one_off = localize_image(img, None, loaded, walk.reconstruction, reloc_config)
    assert one_off.ok and one_off.inliers == a.localize(img).inliers
    extracted = build_reloc_index(walk.reconstruction, walk.image_dir, reloc_config)
    assert extracted.meta["source"] == "extracted"
    assert extracted.meta["descriptors"] >= 0.8 * walk_index.meta["descriptors"]  # re-detected keypoints tie to points2D
    loc = Relocalizer(extracted, reloc_config)
    results = {i: loc.localize(img) for i, img in some.items()}
    pos, _ = _errors(walk, results)
    assert np.mean([r.ok for r in results.values()]) >= 0.8 and np.median(pos) < 0.1
