"""Outputs: the sfm/ COLMAP model, keyframe poses and keyframes.csv rows; reading the keyframes folder."""

from __future__ import annotations

import numpy as np
import pycolmap
import pytest
from conftest import camera_axes, model_from_enu

from stages.sfm import SfmError, keyframe_poses, keyframe_rows, read_keyframes, write_model
from stages.sfm.io import KEYFRAMES_CSV_HEADER, MODEL_FILES
from stages.sfm.sim3 import Similarity


def _rec():
    centres = np.array([[0.0, 0.0, 1.0], [1.0, 0.5, 1.1], [2.0, 1.5, 1.0]])
    rots = np.array([camera_axes(np.array(h)) for h in ([1, 0, 0], [1, 1, 0], [0, 1, 0])])
    return model_from_enu(centres, rots, Similarity.identity()), centres, rots


def test_keyframe_poses_are_camera_to_world():
    rec, centres, rots = _rec()
    poses = keyframe_poses(rec)
    assert [p.name for p in poses] == ["000000.png", "000001.png", "000002.png"]
    for p, c, R in zip(poses, centres, rots):
        np.testing.assert_allclose(p.centre, c, atol=1e-12)
        np.testing.assert_allclose(p.R_world_cam, R, atol=1e-12)


def test_keyframe_rows_follow_map_format(tmp_path):
    rec, centres, rots = _rec()
    rows = keyframe_rows(rec, {"000000.png": 0.0, "000001.png": 0.5, "000002.png": 1.0}, "2018-05-04")
    assert len(KEYFRAMES_CSV_HEADER) == len(rows[0]) == 10
    for row, c, R in zip(rows, centres, rots):
        assert row[2] == "2018-05-04"
        np.testing.assert_allclose([float(v) for v in row[3:6]], c, atol=1e-4)
        qw, qx, qy, qz = (float(v) for v in row[6:10])
        assert qw >= 0
        R_back = pycolmap.Rotation3d(np.array([qx, qy, qz, qw])).matrix()  # pycolmap takes [x, y, z, w]
        np.testing.assert_allclose(R_back, R, atol=1e-6)


def test_write_model_writes_the_sfm_folder(tmp_path):
    rec, _, _ = _rec()
    files = write_model(rec, tmp_path / "sfm")
    assert sorted(f.name for f in files) == sorted(MODEL_FILES)
    back = pycolmap.Reconstruction(tmp_path / "sfm")
    assert back.num_reg_images() == 3


def test_read_keyframes(tmp_path):
    (tmp_path / "images").mkdir()
    for n in ("000010.png", "000002.png"):
        (tmp_path / "images" / n).write_bytes(b"")
    (tmp_path / "keyframes.csv").write_text("image,frame,t,sharpness,parallax_px\n000010.png,10,0.333,50,20\n"
                                            "000002.png,2,0.066,40,0\n")
    kf = read_keyframes(tmp_path)
    assert kf.names == ["000002.png", "000010.png"] and kf.times["000010.png"] == pytest.approx(0.333)
    (tmp_path / "images" / "000002.png").unlink()
    with pytest.raises(SfmError, match="missing"):
        read_keyframes(tmp_path)
    with pytest.raises(SfmError, match="no keyframes.csv"):
        read_keyframes(tmp_path / "nowhere")
