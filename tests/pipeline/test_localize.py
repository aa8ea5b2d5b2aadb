"""The localisation answer is the robot's base_link, from the version's rig (pipeline.localize.answer_pose)."""

from __future__ import annotations

import numpy as np

from pipeline.localize import answer_pose, reloc_indices


def _rz(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


def test_base_link_from_a_tilted_forward_camera():
    # the demo rig: camera 0.4 m ahead and 1.0 m above base_link, looking forward and 27 deg down
    tilt = np.radians(27.0)
    R_base_cam = np.array([[0, -np.sin(tilt), np.cos(tilt)], [-1, 0, 0], [0, -np.cos(tilt), -np.sin(tilt)]])
    T_base_cam = np.eye(4)
    T_base_cam[:3, :3], T_base_cam[:3, 3] = R_base_cam, (0.4, 0.0, 1.0)
    T_world_base = np.eye(4)
    T_world_base[:3, :3], T_world_base[:3, 3] = _rz(120.0), (5.0, -2.0, 0.1)
    T_world_cam = T_world_base @ T_base_cam
    T, frame, yaw = answer_pose(T_world_cam, {"camera": T_base_cam.tolist(), "gnss": np.eye(4).tolist()})
    assert frame == "base_link"
    np.testing.assert_allclose(T, T_world_base, atol=1e-12)
    assert abs(yaw - 120.0) < 1e-9
    # the camera centre is 0.4 m ahead along the heading and 1 m up: what the old answer gave
    np.testing.assert_allclose(T_world_cam[:3, 3] - T[:3, 3], [0.4 * np.cos(np.radians(120)), 0.4 * np.sin(np.radians(120)), 1.0],
                               atol=1e-12)


def test_without_a_camera_mount_the_answer_says_camera():
    T_world_cam = np.eye(4)
    T_world_cam[:3, :3] = _rz(30.0) @ np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0.0]])  # optical z along base x
    for rig in (None, {"gnss": np.eye(4).tolist()}):
        T, frame, yaw = answer_pose(T_world_cam, rig)
        assert frame == "camera" and T is T_world_cam
        assert abs(yaw - 30.0) < 1e-9


def test_a_season_version_is_searched_newest_date_first():
    files = ["reloc/reloc_index.npz", "dates/2018-05-04/reloc/reloc_index.npz", "dates/2018-06-02/reloc/reloc_index.npz",
             "dates/2018-05-15/grid/occupancy_30cm.json"]  # 2018-05-15 has no index (e.g. published before indices were kept)
    dates = ["2018-05-04", "2018-05-15", "2018-06-02", "2018-06-15"]
    assert reloc_indices(files, dates) == [("2018-06-15", "reloc/reloc_index.npz"),
                                           ("2018-06-02", "dates/2018-06-02/reloc/reloc_index.npz"),
                                           ("2018-05-04", "dates/2018-05-04/reloc/reloc_index.npz")]
    assert reloc_indices(files[1:], dates) == [("2018-06-02", "dates/2018-06-02/reloc/reloc_index.npz"),
                                               ("2018-05-04", "dates/2018-05-04/reloc/reloc_index.npz")]
    assert reloc_indices([], dates) == [] and reloc_indices(files, []) == []
