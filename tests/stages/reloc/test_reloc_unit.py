"""Relocalisation on seeded synthetic maps with known answers: config, yaw, retrieval, matching + pose, index files."""

from __future__ import annotations

import numpy as np
import pycolmap
import pytest
from pydantic import ValidationError
from reloc_synthetic import camera, level_camera, scene

from pipeline.errors import InputError
from pipeline.types import Calibration
from stages.reloc import (RelocConfig, RelocError, Relocalizer, load_index, localize_features_in_order, moved_index,
                          query_camera, save_index, yaw_deg)
from stages.reloc.retrieval import retrieve, thumbnail, vlad


def test_config_forbids_unknown_keys_and_bad_pycolmap_options() -> None:
    with pytest.raises(ValidationError):
        RelocConfig(num_retreived=3)  # type: ignore[call-arg]
    with pytest.raises(ValidationError, match="estimation_options"):
        RelocConfig(estimation_options={"ransac": {"max_eror": 4.0}})
    with pytest.raises(ValidationError, match="query_extraction_options"):
        RelocConfig(query_extraction_options={"sift": {"first_octav": 1}})
    cfg = RelocConfig(max_error_px=4.0, random_seed=7, extraction_options={"sift": {"peak_threshold": 0.004}})
    estimation, _ = cfg.pose_options()
    assert estimation.ransac.max_error == 4.0 and estimation.ransac.random_seed == 7
    query = cfg.sift_options(query=True)  # query overrides merge over the keyframes' options
    assert query.sift.first_octave == 1 and query.sift.peak_threshold == pytest.approx(0.004)
    assert query.sift.max_num_features == cfg.query_max_num_features and not query.use_gpu
    for name, field in RelocConfig.model_fields.items():
        assert field.description, f"RelocConfig.{name} is undocumented"


@pytest.mark.parametrize("heading, expected", [(0.0, 0.0), (90.0, 90.0), (180.0, 180.0), (-45.0, -45.0), (135.0, 135.0)])
def test_yaw_is_ccw_from_east_of_the_optical_axis(heading: float, expected: float) -> None:
    assert yaw_deg(level_camera(heading, pitch_deg=-20.0)) == pytest.approx(expected, abs=1e-9)


def test_vlad_and_thumbnail_are_unit_and_retrieval_honours_the_prior() -> None:
    rng = np.random.default_rng(0)
    vocabulary = rng.random((4, 128)).astype(np.float32)
    v = vlad(rng.integers(0, 120, (50, 128)).astype(np.uint8), vocabulary)
    assert v.shape == (4 * 128,) and np.linalg.norm(v) == pytest.approx(1.0, abs=1e-5)
    assert not vlad(np.zeros((0, 128), np.uint8), vocabulary).any()
    t = thumbnail(rng.integers(0, 255, (48, 64)).astype(np.uint8), (16, 12))
    assert t.shape == (16 * 12 + 128,) and np.linalg.norm(t) == pytest.approx(1.0, abs=1e-5)
    keyframes = np.eye(4, dtype=np.float32)
    centres = np.array([[0.0, 0, 0], [5, 0, 0], [10, 0, 0], [15, 0, 0]])
    order, scores = retrieve(keyframes[3], keyframes, centres, k=2)
    assert order[0] == 3 and scores[0] == pytest.approx(1.0)
    order, _ = retrieve(keyframes[3], keyframes, centres, k=2, prior_xy=np.array([1.0, 0.0]), radius_m=6.0)
    assert set(order) == {0, 1}  # the best-looking keyframe is 14 m from the prior: out
    order, _ = retrieve(keyframes[3], keyframes, centres, k=2, prior_xy=np.array([50.0, 0.0]), radius_m=6.0)
    assert len(order) == 0


def test_synthetic_query_is_localised_exactly() -> None:
    s = scene()
    loc = Relocalizer(s.index, RelocConfig(min_inliers=30))
    R, c = level_camera(80.0, pitch_deg=-3.0), np.array([1.7, 0.4, 1.1])
    xy, desc = s.query(R, c)
    r = loc.localize_features(xy, desc, camera())
    assert r.ok, r.reason
    assert r.position is not None and r.yaw_deg is not None and r.T_world_cam is not None
    assert np.linalg.norm(r.position - c) < 0.02
    assert abs(r.yaw_deg - 80.0) < 0.2
    np.testing.assert_allclose(r.T_world_cam[:3, :3], R, atol=5e-3)
    assert r.inliers >= 100 and r.matches >= r.inliers
    assert set(r.timings_ms) >= {"retrieval", "matching", "pose", "total"}
    answer = r.answer()
    assert answer["ok"] and answer["x"] == pytest.approx(c[0], abs=0.02) and "reason" not in answer


def test_synthetic_failures_carry_a_reason_and_no_pose() -> None:
    s = scene()
    cfg = RelocConfig(min_inliers=30)
    loc = Relocalizer(s.index, cfg)
    R, c = level_camera(90.0), np.array([2.0, 0.0, 1.0])
    few = loc.localize_features(*s.query(R, c, n_outliers=300, max_points=12), camera())
    assert not few.ok and few.T_world_cam is None and few.position is None and few.yaw_deg is None
    assert few.reason.startswith("too few matches") or few.reason.startswith("pose rejected")
    assert few.answer() == {"ok": False, "reason": few.reason, "inliers": few.inliers}
    outliers_only = loc.localize_features(*s.query(R, c, n_outliers=400, max_points=0), camera())
    assert not outliers_only.ok and outliers_only.reason
    nothing = loc.localize_features(np.zeros((3, 2)), np.zeros((3, 128), np.uint8), camera())
    assert not nothing.ok and nothing.reason.startswith("too few query keypoints")
    strict = Relocalizer(s.index, cfg.model_copy(update={"min_inliers": 5000})).localize_features(*s.query(R, c), camera())
    assert not strict.ok and "< 5000" in strict.reason


def test_synthetic_prior_gates_retrieval_and_pose() -> None:
    s = scene()
    loc = Relocalizer(s.index, RelocConfig(prior_radius_m=3.0))
    R, c = level_camera(90.0), np.array([2.2, 0.1, 1.0])
    xy, desc = s.query(R, c)
    near = loc.localize_features(xy, desc, camera(), prior_xy=c[:2] + [0.5, -0.5])
    assert near.ok and np.linalg.norm(near.position - c) < 0.02
    far = loc.localize_features(xy, desc, camera(), prior_xy=np.array([40.0, 0.0]))
    assert not far.ok and "no keyframe within 3.0 m of the prior" in far.reason
    # a prior 2.5 m off but within the radius: the keyframes near it see the same points, the pose is accepted
    off = loc.localize_features(xy, desc, camera(), prior_xy=c[:2] + [0.0, 2.5])
    assert off.ok and np.linalg.norm(off.position - c) < 0.02
    # 2.1 m off with a 2 m radius: keyframes 0 and 1 are retrieved, they give the true pose, which is out of the gate
    wrong_row = Relocalizer(s.index, RelocConfig(prior_radius_m=2.0)).localize_features(
        xy, desc, camera(), prior_xy=c[:2] + [-1.5, 1.5])
    assert not wrong_row.ok and "from the prior" in wrong_row.reason


def test_index_round_trip_gives_the_same_answer(tmp_path) -> None:
    s = scene(seed=3)
    cfg = RelocConfig()
    xy, desc = s.query(level_camera(100.0), np.array([1.2, -0.5, 0.9]))
    before = Relocalizer(s.index, cfg).localize_features(xy, desc, camera())
    path = save_index(s.index, tmp_path / "reloc")
    assert path.name == "reloc_index.npz"
    loaded = load_index(tmp_path / "reloc")
    after = Relocalizer(loaded, cfg).localize_features(xy, desc, camera())
    assert before.ok and after.ok
    np.testing.assert_array_equal(before.T_world_cam, after.T_world_cam)
    assert before.inliers == after.inliers and before.retrieved == after.retrieved
    assert loaded.names == s.index.names and loaded.camera == s.index.camera
    with pytest.raises(RelocError, match="no relocalisation index"):
        load_index(tmp_path / "absent")
    (tmp_path / "junk").mkdir()
    np.savez(tmp_path / "junk" / "reloc_index.npz", header=np.array("{}"))
    with pytest.raises(InputError, match="not a relocalisation index"):
        load_index(tmp_path / "junk")


def test_query_camera_from_calibration_camera_or_map() -> None:
    s = scene()
    K = np.array([[1000.0, 0, 639.5], [0, 1000.0, 479.5], [0, 0, 1]])
    cam = query_camera(Calibration(1280, 960, K, np.zeros(4)), s.index, 640, 480)  # scaled to the query's size
    assert cam.model_name == "PINHOLE" and cam.params[0] == pytest.approx(500.0) and cam.params[2] == pytest.approx(320.0)
    assert query_camera(None, s.index, 640, 480).params.tolist() == s.index.camera["params"]
    with pytest.raises(RelocError, match="848x480"):
        query_camera(None, s.index, 848, 480)
    with pytest.raises(RelocError, match="uint8"):
        Relocalizer(s.index, RelocConfig()).localize(np.zeros((480, 640, 3), np.float32))
    with pytest.raises(RelocError, match="thumbnail"):
        Relocalizer(s.index, RelocConfig(global_descriptor="thumbnail"))
    moved = s.index.points_xyz + [0.0, 0.0, 1.0]  # points given apart from the index: the pose follows them
    xy, desc = s.query(level_camera(90.0), np.array([2.0, 0.0, 1.0]))
    r = Relocalizer(s.index, RelocConfig(), points=moved).localize_features(xy, desc, camera())
    assert r.ok and r.position is not None and r.position[2] == pytest.approx(2.0, abs=0.02)
    with pytest.raises(RelocError, match="shape"):
        Relocalizer(s.index, RelocConfig(), points=moved[:10])
    with pytest.raises(RelocError, match="lacks"):
        Relocalizer(s.index, RelocConfig(), points=pycolmap.Reconstruction())


def test_a_moved_index_answers_in_the_moved_frame() -> None:
    s = scene(seed=2)
    a = np.radians(30.0)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = [12.0, -3.0, 0.5]
    xy, desc = s.query(level_camera(95.0), np.array([2.3, 0.2, 1.0]))
    before = Relocalizer(s.index, RelocConfig()).localize_features(xy, desc, camera())
    moved = moved_index(s.index, s.index.centres @ T[:3, :3].T + T[:3, 3], s.index.points_xyz @ T[:3, :3].T + T[:3, 3])
    after = Relocalizer(moved, RelocConfig()).localize_features(xy, desc, camera())
    assert before.ok and after.ok
    np.testing.assert_allclose(after.T_world_cam, T @ before.T_world_cam, atol=1e-6)
    np.testing.assert_allclose(moved.centres, s.index.centres @ T[:3, :3].T + T[:3, 3])
    np.testing.assert_array_equal(moved.descriptors, s.index.descriptors)


def test_a_season_query_is_answered_by_the_first_date_that_localises_it() -> None:
    newest, older = scene(seed=4), scene(seed=5)  # unrelated points and descriptors: two dates' different looks
    relocs = [("2018-06-02", Relocalizer(newest.index, RelocConfig())), ("2018-05-04", Relocalizer(older.index, RelocConfig()))]
    R, c = level_camera(90.0), np.array([1.5, 0.3, 1.0])
    date, r = localize_features_in_order(relocs, *older.query(R, c), camera())  # only the older date sees it
    assert date == "2018-05-04" and r.ok and np.linalg.norm(r.position - c) < 0.02
    date, r = localize_features_in_order(relocs, *newest.query(R, c), camera())  # the newest is tried first
    assert date == "2018-06-02" and r.ok

    def lazily():  # as pipeline.localize passes them: an earlier date's index is loaded only when needed
        yield relocs[0]
        raise AssertionError("an index was loaded that the query did not need")

    assert localize_features_in_order(lazily(), *newest.query(R, c), camera())[0] == "2018-06-02"
    rng = np.random.default_rng(0)
    junk = (rng.uniform([0, 0], [640, 480], (300, 2)), rng.integers(0, 255, (300, 128)).astype(np.uint8))
    date, r = localize_features_in_order(relocs, *junk, camera())
    assert date is None and not r.ok and r.position is None
    assert "2018-06-02: " in r.reason and "; 2018-05-04: " in r.reason
    with pytest.raises(RelocError, match="no relocalisation index"):
        localize_features_in_order([], *junk, camera())
