"""Every variant of SURVEY_FORMAT.md validates clean and reads its known contents."""

from __future__ import annotations

import numpy as np
import pytest
import survey_builders as b
import survey_media as m
from survey_builders import MakeSurvey

from pipeline.survey import open_survey, validate_survey


def test_image_folder_with_exif_gps_and_no_gnss_folder(make_survey: MakeSurvey) -> None:
    path = make_survey(camera="images", gnss=None, lidar=None)
    assert validate_survey(path) == []
    s = open_survey(path)
    assert not s.has_lidar and s.has_camera and s.has_gnss
    np.testing.assert_allclose(s.frame_times(), m.T0 + np.arange(b.N_IMAGES) + b.TIME_OFFSET_S)
    frames = list(s.iter_frames())
    assert [f.name for f in frames] == [f"{i:06d}.jpg" for i in range(b.N_IMAGES)]
    assert frames[0].image.shape == (480, 640, 3)
    g = s.gnss()
    assert g is not None and g.source == "exif" and len(g) == b.N_IMAGES
    expected = np.array([b.image_fix(i) for i in range(b.N_IMAGES)])
    np.testing.assert_allclose(g.lat, expected[:, 0], atol=1e-7)
    np.testing.assert_allclose(g.lon, expected[:, 1], atol=1e-7)
    np.testing.assert_allclose(g.alt, expected[:, 2])
    np.testing.assert_allclose(g.h_acc_m, 3.0)
    np.testing.assert_allclose(g.t, s.frame_times())  # the survey clock of frames.csv, offset applied
    assert list(s.iter_sweeps()) == [] and s.sweep_times() == []


def test_gpx(make_survey: MakeSurvey) -> None:
    path = make_survey(gnss="gpx")
    assert validate_survey(path) == []
    g = open_survey(path).gnss()
    assert g is not None and g.source == "gpx" and len(g) == m.N_FIXES
    np.testing.assert_allclose(g.t, [m.T0 + k / m.GNSS_RATE_HZ for k in range(m.N_FIXES)], atol=1e-3)
    np.testing.assert_allclose(g.lat, [m.fix_lat(k) for k in range(m.N_FIXES)], atol=1e-9)
    np.testing.assert_allclose(g.alt, 266.5)
    assert np.all(np.isnan(g.h_acc_m))


def test_track_csv(make_survey: MakeSurvey) -> None:
    path = make_survey(gnss="track")
    assert validate_survey(path) == []
    g = open_survey(path).gnss()
    assert g is not None and g.source == "track-csv" and len(g) == m.N_FIXES
    np.testing.assert_allclose(g.h_acc_m, 0.5)
    np.testing.assert_allclose(g.lat[-1], m.fix_lat(m.N_FIXES - 1))


@pytest.mark.parametrize("fmt", ["rosbag2", "rosbag2-mcap"])
def test_ros2_bag(make_survey: MakeSurvey, fmt: str) -> None:
    path = make_survey(lidar=fmt)
    assert validate_survey(path) == []
    s = open_survey(path)
    sweeps = list(s.iter_sweeps())
    assert sum(w.kind == "cloud" for w in sweeps) == m.N_CLOUDS
    assert sum(w.kind == "scan" for w in sweeps) == m.N_SCANS
    cloud = next(w for w in sweeps if w.kind == "cloud")
    assert cloud.points_xyz.shape == (m.N_CLOUD_POINTS - m.N_CLOUD_NAN, 3)
    np.testing.assert_allclose(cloud.points_xyz, m.cloud_points(0)[m.N_CLOUD_NAN:], atol=1e-6)
    scan = next(w for w in sweeps if w.kind == "scan")
    np.testing.assert_allclose(scan.points_xyz[-1], [0.0, 2.0, 0.0], atol=1e-6)
    assert [t for t, _ in s.sweep_times()] == pytest.approx([w.t for w in sweeps], abs=1e-9)


def test_navsatfix_is_the_gnss_source_without_gnss_folder(make_survey: MakeSurvey) -> None:
    path = make_survey(gnss=None)
    assert validate_survey(path) == []
    g = open_survey(path).gnss()
    assert g is not None and g.source == "navsatfix" and len(g) == m.N_NAVSAT
    ks = [int(i * m.GNSS_RATE_HZ / 2) for i in range(m.N_NAVSAT)]
    np.testing.assert_allclose(g.lat, [m.fix_lat(k) for k in ks])
    np.testing.assert_allclose(g.t, [m.T0 + k / m.GNSS_RATE_HZ for k in ks], atol=1e-6)
    np.testing.assert_allclose(g.h_acc_m, 0.5)  # sqrt of the 0.25 m^2 covariance


def test_loose_sweeps_pcd_ply_las_laz(make_survey: MakeSurvey) -> None:
    path = make_survey(gnss=None, lidar="sweeps")
    assert validate_survey(path) == []
    s = open_survey(path)
    sweeps = list(s.iter_sweeps())
    assert len(sweeps) == len(b.SWEEP_FILES)
    for i, sw in enumerate(sweeps):
        assert sw.sensor == "lidar_3d" and sw.kind == "cloud" and sw.point_dt is None
        np.testing.assert_allclose(sw.points_xyz, m.sweep_points(i), atol=1e-6)
        assert sw.t == pytest.approx(m.T0 + 0.1 * i)
    assert s.sweep_times() == [(sw.t, "lidar_3d") for sw in sweeps]
    assert s.gnss() is None and not s.has_gnss


def test_opencv_filestorage_calibration(make_survey: MakeSurvey) -> None:
    path = make_survey(calibration="opencv")
    assert "!!opencv-matrix" in (path / "camera" / "calibration.yaml").read_text()
    assert validate_survey(path) == []
    cal = open_survey(path).calibration
    assert cal is not None and (cal.width, cal.height) == (640, 480)
    np.testing.assert_allclose(cal.K, np.reshape(b.K, (3, 3)))
    np.testing.assert_allclose(cal.dist, b.DIST)


OPENCV4_CALIBRATION = """%YAML:1.0
---
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 4
   dt: d
   data: [ 0.1, -0.05, 0.001, 0.002 ]
"""


def test_opencv4_style_calibration(valid_survey) -> None:  # noqa: ANN001
    (valid_survey / "camera" / "calibration.yaml").write_text(OPENCV4_CALIBRATION)
    assert validate_survey(valid_survey) == []
    cal = open_survey(valid_survey).calibration
    assert cal is not None
    np.testing.assert_allclose(cal.dist, [0.1, -0.05, 0.001, 0.002])


def test_ros_camera_info_calibration(valid_survey) -> None:  # noqa: ANN001
    b.write_yaml(valid_survey / "camera" / "calibration.yaml", {
        "image_width": 640, "image_height": 480, "camera_name": "cam", "distortion_model": "plumb_bob",
        "camera_matrix": {"rows": 3, "cols": 3, "data": b.K}, "distortion_coefficients": {"rows": 1, "cols": 5, "data": b.DIST},
    })
    assert validate_survey(valid_survey) == []


def test_lidar_only_survey(make_survey: MakeSurvey) -> None:
    path = make_survey(camera=None)
    assert validate_survey(path) == []
    s = open_survey(path)
    assert not s.has_camera and s.calibration is None
    assert s.frame_times().shape == (0,) and list(s.iter_frames()) == []


def test_default_topics_are_every_cloud_and_scan(valid_survey) -> None:  # noqa: ANN001
    data = b.survey_yaml(b.Variant())
    del data["lidar"]
    b.write_yaml(valid_survey / "survey.yaml", data)
    assert validate_survey(valid_survey) == []
    kinds = {w.kind for w in open_survey(valid_survey).iter_sweeps()}
    assert kinds == {"cloud", "scan"}
