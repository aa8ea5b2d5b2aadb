"""Real public data (../shared/data, see its README.md) arranged as surveys and read through the readers.

- opensfm_berlin: 3 phone photos with EXIF GPS -> image-folder survey, EXIF GNSS.
- gopro_max_walk_gps: 848x480 h264 video + GPS5 track -> video survey with gnss/track.csv.
- pcl_test_clouds: PCL's organised PCDs padded with NaN -> the PCD reader and loose sweeps.
- husky_gps_imu_odom_bag/test1.bag: a real ROS 1 bag -> NavSatFix as GNSS.
"""

from __future__ import annotations

import csv
import datetime as dt
import json
import os
from pathlib import Path

import numpy as np
import pytest
import survey_builders as b

from pipeline.survey import ValidateConfig, open_survey, validate_survey
from pipeline.survey.bags import BagFile, BagLidar
from pipeline.survey.gnss import check_fixes
from pipeline.survey.problems import Problems
from pipeline.survey.registry import CLOUD_READERS

DATA = Path(os.environ.get("FARMMAP_SHARED_DATA", Path(__file__).resolve().parents[3] / ".." / "shared" / "data"))
pytestmark = [
    pytest.mark.realdata,
    pytest.mark.skipif(not DATA.is_dir(), reason=f"shared real data not found at {DATA} (set FARMMAP_SHARED_DATA)"),
]


def _folder(root: Path, field: str, date: str, rig: dict[str, object]) -> Path:
    survey = root / field / date
    survey.mkdir(parents=True)
    b.write_yaml(survey / "survey.yaml", {"field": field, "date": dt.date.fromisoformat(date), "platform": "handheld"})
    b.write_yaml(survey / "rig.yaml", rig)
    (survey / "READY").touch()
    return survey


def _capture_time(image: Path) -> float | None:
    """Mapillary's MAPCaptureTime from the EXIF ImageDescription (the photos have no DateTimeOriginal)."""
    from PIL import Image

    with Image.open(image) as im:
        desc = im.getexif().get(0x010E)
    try:
        stamp = json.loads(desc)["MAPCaptureTime"]  # "2014_05_26_12_56_02_384"
    except (TypeError, ValueError, KeyError):
        return None
    when = dt.datetime.strptime(stamp[:19], "%Y_%m_%d_%H_%M_%S").replace(tzinfo=dt.timezone.utc)
    return when.timestamp() + int(stamp[20:]) / 1000.0


@pytest.fixture
def berlin_survey(tmp_path: Path) -> Path:
    src = DATA / "opensfm_berlin" / "images"
    survey = _folder(tmp_path, "berlin", "2014-05-26", {"sensors": {"camera": {"frame": "camera", "rpy_deg": [-90, 0, -90]}}})
    frames = survey / "camera" / "frames"
    frames.mkdir(parents=True)
    rows = []
    for i, image in enumerate(sorted(src.glob("*.jpg"))):
        (frames / image.name).symlink_to(image)
        t = _capture_time(image)
        rows.append((image.name, float(i) if t is None else t))
    b.write_csv(survey / "camera" / "frames.csv", "file,t", rows)
    # no calibration ships: iPhone 4S, EXIF FocalLengthIn35mmFilm = 35 mm -> f = 35 / 36 * 3264 px
    f = 35.0 / 36.0 * 3264
    b.write_calibration(survey / "camera" / "calibration.yaml", "plain", 3264, 2448, [f, 0, 1632.0, 0, f, 1224.0, 0, 0, 1], [0.0, 0.0, 0.0, 0.0])
    return survey


@pytest.fixture
def gopro_survey(tmp_path: Path) -> Path:
    src = DATA / "gopro_max_walk_gps"
    survey = _folder(tmp_path, "carlsbad-walk", "2020-01-01", {"sensors": {"camera": {"frame": "camera", "rpy_deg": [-90, 0, -90]}}})
    cam = survey / "camera"
    cam.mkdir()
    (cam / "walk.mp4").symlink_to(src / "max-heromode.mp4")
    b.write_csv(cam / "walk.csv", "frame,t", [(i, i * 1001 / 30000) for i in range(315)])  # 29.97 fps
    # hero mode is about 90 deg horizontal: f = 424 / tan(45 deg)
    b.write_calibration(cam / "calibration.yaml", "plain", 848, 480, [424.0, 0, 424.0, 0, 424.0, 240.0, 0, 0, 1], [0.0, 0.0, 0.0, 0.0])
    # gps5_derived.csv: a comment line, then t_s,lat_deg,lon_deg,alt_m_wgs84_ellipsoid?,speed2d_mps,speed3d_mps
    lines = [ln for ln in (src / "gps5_derived.csv").read_text().splitlines() if not ln.startswith("#")]
    rows = [(float(r[0]), float(r[1]), float(r[2]), float(r[3])) for r in list(csv.reader(lines))[1:]]
    (survey / "gnss").mkdir()
    b.write_csv(survey / "gnss" / "track.csv", "t,lat,lon,alt", rows)
    return survey


def test_berlin_photos_with_exif_gps(berlin_survey: Path) -> None:
    assert validate_survey(berlin_survey) == []
    s = open_survey(berlin_survey)
    assert s.calibration is not None and (s.calibration.width, s.calibration.height) == (3264, 2448)
    times = s.frame_times()
    assert times.shape == (3,) and np.all(np.diff(times) > 0)
    frames = list(s.iter_frames([0, 2]))
    assert [f.name for f in frames] == ["01.jpg", "03.jpg"]
    assert frames[0].image.shape == (2448, 3264, 3)
    g = s.gnss()
    assert g is not None and g.source == "exif" and len(g) == 3
    # 01.jpg: 52 deg 31' 8.1" N, 13 deg 24' 1.06" E, 27 m
    assert g.lat[0] == pytest.approx(52 + 31 / 60 + 8.1 / 3600, abs=1e-9)
    assert g.lon[0] == pytest.approx(13 + 24 / 60 + 1.06 / 3600, abs=1e-9)
    np.testing.assert_allclose(g.alt, [27.0, 30.0, 39.0])
    np.testing.assert_allclose(g.t, times)


def test_gopro_video_with_gps_track(gopro_survey: Path) -> None:
    assert validate_survey(gopro_survey) == []  # decodes all 315 frames once
    s = open_survey(gopro_survey)
    assert s.frame_times().shape == (315,)
    frames = list(s.iter_frames([0, 100, 314]))
    assert [f.index for f in frames] == [0, 100, 314]
    assert all(f.image.shape == (480, 848, 3) for f in frames)
    assert frames[1].t == pytest.approx(100 * 1001 / 30000)
    g = s.gnss()
    assert g is not None and g.source == "track-csv" and len(g) == 191
    assert 33.12666 < g.lat.min() < g.lat.max() < 33.12678
    assert -117.32735 < g.lon.min() < g.lon.max() < -117.32726
    assert np.all(np.isnan(g.h_acc_m))


def test_pcl_organised_pcds_with_nan() -> None:
    folder = DATA / "pcl_test_clouds"
    bun = CLOUD_READERS["pcd"](folder / "bun0.pcd")  # ASCII, 397 points
    assert bun.shape == (397, 3) and np.all(np.isfinite(bun))
    organised = CLOUD_READERS["pcd"](folder / "frame_20121214T142255.814212.pcd")  # binary_compressed 640x480
    assert organised.shape == (640 * 480, 3)
    nan_fraction = np.mean(~np.all(np.isfinite(organised), axis=1))
    assert 0.05 < nan_fraction < 0.5


def test_pcl_clouds_as_loose_sweeps(tmp_path: Path) -> None:
    survey = _folder(tmp_path, "lab", "2012-12-14", {"sensors": {"lidar": {"frame": "kinect"}}})
    sweeps = survey / "lidar" / "sweeps"
    sweeps.mkdir(parents=True)
    names = ["frame_20121214T142255.814212.pcd", "frame_20121214T142256.068683.pcd", "table_scene_mug_stereo_textured.pcd"]
    for name in names:
        (sweeps / name).symlink_to(DATA / "pcl_test_clouds" / name)
    b.write_csv(survey / "lidar" / "sweeps.csv", "t,file", [(1355495375.8 + i, n) for i, n in enumerate(names)])
    assert validate_survey(survey) == []
    out = list(open_survey(survey).iter_sweeps())
    assert [w.sensor for w in out] == ["lidar"] * 3  # the rig's only lidar is the default sensor
    for w, name in zip(out, names):
        raw = CLOUD_READERS["pcd"](sweeps / name)
        assert w.points_xyz.shape[0] == int(np.all(np.isfinite(raw), axis=1).sum()) < raw.shape[0]
        assert np.all(np.isfinite(w.points_xyz))
    strict = ValidateConfig(max_nan_fraction=0.2)  # the mug scene is 32 % NaN
    problems = validate_survey(survey, strict)
    assert [p.file.name for p in problems] == ["table_scene_mug_stereo_textured.pcd"]


def test_husky_bag_navsatfix() -> None:
    bag = DATA / "husky_gps_imu_odom_bag" / "test1.bag"
    lidar = BagLidar([BagFile("rosbag1", bag)], None, None, Path("survey.yaml"), Path("rig.yaml"))
    problems = Problems()
    (fixes,) = lidar.read_fixes(problems)
    assert problems.result() == []
    assert len(fixes) + fixes.dropped_no_fix == 989
    lat, lon = np.asarray(fixes.lat), np.asarray(fixes.lon)
    assert 42.3757 < lat.min() < lat.max() < 42.3772
    assert -71.1479 < lon.min() < lon.max() < -71.1470
    assert np.all(np.diff(fixes.t) > 0)
    check_fixes(fixes, ValidateConfig(), problems)
    assert problems.result() == []


def test_husky_bag_as_lidar_folder_is_gnss_only(tmp_path: Path) -> None:
    survey = _folder(tmp_path, "husky", "2015-05-21", {"sensors": {"gnss": {"frame": "gps", "topic": "/fix"}}})
    (survey / "lidar").mkdir()
    (survey / "lidar" / "test1.bag").symlink_to(DATA / "husky_gps_imu_odom_bag" / "test1.bag")
    problems = validate_survey(survey)
    assert [p.message for p in problems] == ["no sensor_msgs/PointCloud2 or LaserScan topic in the lidar bags"]
    g = open_survey(survey, validate=False).gnss()
    assert g is not None and g.source == "navsatfix" and len(g) > 900
