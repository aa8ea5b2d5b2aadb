"""SfmConfig: pycolmap option structs wrapped and validated; calibration -> COLMAP camera mapping."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from pipeline.types import Calibration
from stages.sfm import SfmConfig, SfmError
from stages.sfm.config import FORWARD_MOTION_MAPPER_DEFAULTS, build_options
from stages.sfm.features import colmap_camera


def test_defaults_are_valid_and_forward_motion_friendly():
    cfg = SfmConfig()
    opts = build_options("incremental_options", cfg.incremental_options)
    assert opts.mapper.init_max_forward_motion == FORWARD_MOTION_MAPPER_DEFAULTS["mapper"]["init_max_forward_motion"]
    assert cfg.mapper == "incremental" and cfg.refine_intrinsics is None


def test_overrides_merge_over_the_defaults():
    cfg = SfmConfig(incremental_options={"mapper": {"init_min_num_inliers": 50}, "ba_global_max_num_iterations": 20})
    opts = build_options("incremental_options", cfg.incremental_options)
    assert opts.mapper.init_min_num_inliers == 50 and opts.ba_global_max_num_iterations == 20
    assert opts.mapper.init_max_forward_motion == 1.0  # the farmmap default survives a partial override


@pytest.mark.parametrize("key,value,name", [
    ("incremental_options", {"mapper": {"init_min_tri_angel": 4.0}}, "init_min_tri_angel"),
    ("incremental_options", {"min_model_size": "many"}, "min_model_size"),
    ("extraction_options", {"sift": {"max_features": 10}}, "max_features"),
    ("global_options", {"bogus": 1}, "bogus"),
    ("verification_options", {"ransac": {"max_eror": 2.0}}, "max_eror"),
])
def test_unknown_or_bad_pycolmap_option_is_a_config_error_naming_the_key(key, value, name):
    with pytest.raises(ValidationError) as err:
        SfmConfig(**{key: value})
    assert key in str(err.value) and name in str(err.value)


def test_unknown_top_level_key_and_bad_tiles():
    with pytest.raises(ValidationError, match="extra"):
        SfmConfig(exhaustive=True)
    with pytest.raises(ValidationError, match="tile_overlap"):
        SfmConfig(tile_keyframes=10, tile_overlap=10)
    with pytest.raises(ValidationError, match="vocab_tree_path"):
        SfmConfig(vocab_tree_path="/nonexistent/vocab_tree.bin")


def _cal(dist):
    K = np.array([[500.0, 0, 319.5], [0, 502.0, 239.5], [0, 0, 1]])
    return Calibration(640, 480, K, np.asarray(dist, dtype=float))


@pytest.mark.parametrize("dist,model,n", [
    ([], "PINHOLE", 4), ([0.1, -0.05, 0.001, 0.002], "OPENCV", 8), ([0.1, -0.05, 0.001, 0.002, 0.0], "OPENCV", 8),
    ([0.1, -0.05, 0.001, 0.002, 0.01], "FULL_OPENCV", 12), ([0.1, -0.05, 0.001, 0.002, 0.01, 0.1, 0.0, 0.02], "FULL_OPENCV", 12),
])
def test_calibration_maps_to_colmap_models(dist, model, n):
    name, params = colmap_camera(_cal(dist), 640, 480)
    assert name == model and len(params) == n
    assert params[:4] == [500.0, 502.0, 320.0, 240.0]  # OpenCV pixel centres at 0, COLMAP at 0.5
    if model == "FULL_OPENCV" and len(dist) == 5:
        assert params[8:] == [0.01, 0.0, 0.0, 0.0]


def test_refined_square_pixel_calibration_uses_one_focal():
    name, params = colmap_camera(Calibration(640, 480, np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]]),
                                             np.array([0.1, -0.05, 0.0, 0.0])), 640, 480, refine=True)
    assert name == "RADIAL" and params == [500.0, 320.0, 240.0, 0.1, -0.05]
    assert colmap_camera(_cal([0.1, -0.05, 0.0, 0.0]), 640, 480, refine=True)[0] == "OPENCV"  # fx != fy


def test_calibration_scales_with_keyframe_size_and_rejects_other_aspect():
    name, params = colmap_camera(_cal([0.1, 0, 0, 0]), 320, 240)
    assert params[:4] == [250.0, 251.0, 160.0, 120.0]
    with pytest.raises(SfmError, match="aspect"):
        colmap_camera(_cal([]), 640, 360)
    with pytest.raises(SfmError, match="distortion"):
        colmap_camera(_cal([0.1, 0.2, 0.3]), 640, 480)
