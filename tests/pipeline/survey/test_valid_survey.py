"""The standard synthetic survey validates clean, and every reader returns its known contents."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import survey_builders as b
import survey_media as m

from pipeline.survey import Survey, SurveyInvalid, open_survey, validate_survey


@pytest.fixture
def survey(valid_survey: Path) -> Survey:
    return open_survey(valid_survey)


def test_validates_with_no_problems(valid_survey: Path) -> None:
    assert validate_survey(valid_survey) == []


def test_validation_writes_nothing(valid_survey: Path) -> None:
    before = sorted((p, p.stat().st_mtime_ns) for p in valid_survey.rglob("*"))
    validate_survey(valid_survey)
    assert sorted((p, p.stat().st_mtime_ns) for p in valid_survey.rglob("*")) == before


def test_meta(survey: Survey) -> None:
    assert survey.field == b.FIELD
    assert survey.date.isoformat() == b.DATE
    assert survey.meta.camera.time_offset_s == b.TIME_OFFSET_S
    assert survey.meta.lidar.topics == [m.CLOUD_TOPIC, m.SCAN_TOPIC]
    assert survey.has_camera and survey.has_lidar and survey.has_gnss


def test_calibration(survey: Survey) -> None:
    cal = survey.calibration
    assert cal is not None
    assert (cal.width, cal.height) == (640, 480)
    np.testing.assert_array_equal(cal.K, np.reshape(b.K, (3, 3)))
    np.testing.assert_array_equal(cal.dist, b.DIST)


def test_rig_rpy_maps_optical_z_to_base_x(survey: Survey) -> None:
    T = survey.rig["camera"].T_base_sensor
    np.testing.assert_allclose(T[:3, :3] @ [0, 0, 1], [1, 0, 0], atol=1e-12)  # optical z forward -> base x
    np.testing.assert_allclose(T[:3, :3] @ [1, 0, 0], [0, -1, 0], atol=1e-12)  # optical x right -> base -y
    np.testing.assert_allclose(T[:3, :3] @ [0, 1, 0], [0, 0, -1], atol=1e-12)  # optical y down -> base -z
    np.testing.assert_allclose(T[:3, 3], [0.4, 0.0, 1.2])
    np.testing.assert_allclose(survey.rig["lidar_2d"].T_base_sensor[:3, :3], np.eye(3))
    np.testing.assert_allclose(survey.rig["gnss"].T_base_sensor, [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1.8], [0, 0, 0, 1]])
    assert survey.rig.by_topic(m.CLOUD_TOPIC) == "lidar_3d"


def test_frame_times_have_the_offset(survey: Survey) -> None:
    t = survey.frame_times()
    assert t.shape == (b.N_FRAMES,)
    np.testing.assert_allclose(t, np.asarray(m.sequence_times(b.N_FRAMES)) + b.TIME_OFFSET_S)


def test_frames_decode_streaming(survey: Survey) -> None:
    frames = list(survey.iter_frames())
    assert [f.index for f in frames] == list(range(b.N_FRAMES))
    np.testing.assert_allclose([f.t for f in frames], survey.frame_times())
    f = frames[3]
    assert f.image.shape == (480, 640, 3) and f.image.dtype == np.uint8
    assert f.name == "run.mp4:3"
    # the moving red bar is where the writer put it (lossy codec: compare coarsely)
    expected = m.frame_image(3).astype(np.int16)
    assert np.mean(np.abs(f.image.astype(np.int16) - expected)) < 8.0


def test_iter_frames_with_indices(survey: Survey) -> None:
    picked = list(survey.iter_frames([7, 2, 2, 15]))
    assert [f.index for f in picked] == [2, 7, 15]
    with pytest.raises(SurveyInvalid, match="frame 20 asked for, but the camera has 20 frames"):
        list(survey.iter_frames([20]))


def test_gnss_from_nmea(survey: Survey) -> None:
    g = survey.gnss()
    assert g is not None and g.source == "nmea"
    assert len(g) == m.N_FIXES  # the "no fix" epoch is dropped
    np.testing.assert_allclose(g.t, [m.T0 + k / m.GNSS_RATE_HZ for k in range(m.N_FIXES)], atol=1e-6)
    np.testing.assert_allclose(g.lat, [m.fix_lat(k) for k in range(m.N_FIXES)], atol=1e-8)
    np.testing.assert_allclose(g.lon, m.LON0, atol=1e-8)
    np.testing.assert_allclose(g.alt, m.ALT_MSL + m.GEOID_SEP)  # ellipsoidal: MSL + geoid separation
    np.testing.assert_allclose(g.h_acc_m, 0.5)  # from GST


def test_sweeps(survey: Survey) -> None:
    sweeps = list(survey.iter_sweeps())
    clouds = [s for s in sweeps if s.kind == "cloud"]
    scans = [s for s in sweeps if s.kind == "scan"]
    assert len(clouds) == m.N_CLOUDS and len(scans) == m.N_SCANS
    assert [s.t for s in sweeps] == sorted(s.t for s in sweeps)
    c = clouds[2]
    assert c.sensor == "lidar_3d"
    assert c.points_xyz.shape == (m.N_CLOUD_POINTS - m.N_CLOUD_NAN, 3)
    np.testing.assert_allclose(c.points_xyz, m.cloud_points(2)[m.N_CLOUD_NAN:], atol=1e-6)
    assert c.point_dt is not None
    np.testing.assert_allclose(c.point_dt, np.arange(m.N_CLOUD_NAN, m.N_CLOUD_POINTS) * 1e-3)
    assert c.t == pytest.approx(m.T0 + 0.2, abs=1e-6)


def test_laserscan_geometry(survey: Survey) -> None:
    scan = next(s for s in survey.iter_sweeps() if s.kind == "scan")
    assert scan.sensor == "lidar_2d"
    assert scan.points_xyz.shape == (m.N_BEAMS - 3, 3)  # inf, under range_min and over range_max dropped
    np.testing.assert_allclose(scan.points_xyz[-1], [0.0, 2.0, 0.0], atol=1e-6)  # 2 m at +90 deg
    np.testing.assert_allclose(scan.points_xyz[87], [2.0, 0.0, 0.0], atol=1e-6)  # beam 90: straight ahead
    assert np.all(scan.points_xyz[:, 2] == 0.0)
    assert scan.point_dt is not None
    assert scan.point_dt[-1] == pytest.approx(180 * 1e-4, rel=1e-5)


def test_sweep_times_match_sweeps_without_decoding(survey: Survey) -> None:
    times = survey.sweep_times()
    sweeps = list(survey.iter_sweeps())
    assert len(times) == len(sweeps)
    for (t, sensor), s in zip(times, sweeps):
        assert t == pytest.approx(s.t, abs=1e-9) and sensor == s.sensor


def test_odometry(survey: Survey) -> None:
    odo = survey.odometry()
    assert odo is not None
    assert odo.t.shape == (b.N_ODOM,)
    np.testing.assert_allclose(odo.x, 0.2 * np.arange(b.N_ODOM))
    np.testing.assert_allclose(odo.yaw, math.pi / 2)


def test_ground_truth(survey: Survey) -> None:
    gt = survey.ground_truth()
    assert gt is not None and gt.trajectory is not None
    assert gt.trajectory.T_world_base.shape == (b.N_ODOM, 4, 4)
    T = gt.trajectory.T_world_base[5]
    np.testing.assert_allclose(T[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)  # yaw 90 deg
    np.testing.assert_allclose(T[:3, 3], [0.0, 1.0, 0.0])
    assert [p.plant_id for p in gt.plants] == ["p1", "p2", "p3"]
    assert gt.plants[1].species is None and gt.plants[0].species == "maize"
    assert gt.plants[2].radius_m == pytest.approx(0.31)
    assert [(s.name, s.heading_deg) for s in gt.stations] == [("north", 0.0), ("south", 180.0)]
    assert [q.file for q in gt.queries] == ["images/q0.jpg", "sweeps/s0.pcd"]


def test_queries(survey: Survey) -> None:
    images = survey.query_images()
    assert [p.path.name for p in images] == ["q0.jpg", "q1.jpg"]
    assert images[0].T_world_base is not None and images[1].T_world_base is None
    np.testing.assert_allclose(images[0].T_world_base[:3, 3], [1.0, 2.0, 0.0])
    assert images[0].t == pytest.approx(m.T0 + 1.0)  # no camera offset on queries
    sweeps = survey.query_sweeps()
    assert len(sweeps) == 1 and sweeps[0].sensor == "lidar_3d" and sweeps[0].path.is_file()
    assert sweeps[0].T_world_base is not None
    np.testing.assert_allclose(sweeps[0].T_world_base[:3, :3] @ [1, 0, 0], [-1, 0, 0], atol=1e-12)
