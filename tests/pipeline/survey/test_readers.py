"""Unit tests of single readers and rules on small hand-made inputs."""

from __future__ import annotations

import datetime as dt
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import survey_builders as b
import survey_media as m
from survey_builders import MakeSurvey
from pydantic import ValidationError

from pipeline.survey import READERS, ValidateConfig, discover_surveys, open_survey, validate_survey
from pipeline.survey.gnss import Fixes, check_fixes
from pipeline.survey.gpx import read_gpx
from pipeline.survey.nmea import read_nmea
from pipeline.survey.problems import Problems
from pipeline.survey.rosmsgs import decode_pointcloud2


def _field(name: str, offset: int, datatype: int) -> SimpleNamespace:
    return SimpleNamespace(name=name, offset=offset, datatype=datatype, count=1)


def _cloud(rec: np.ndarray, fields: list[SimpleNamespace], big: bool, width: int, height: int, row_pad: int = 0) -> SimpleNamespace:
    step = rec.dtype.itemsize
    rows = rec.reshape(height, width)
    data = b"".join(r.tobytes() + b"\x00" * row_pad for r in rows)
    return SimpleNamespace(fields=fields, is_bigendian=big, point_step=step, row_step=width * step + row_pad,
                           width=width, height=height, data=np.frombuffer(data, np.uint8))


def test_pointcloud2_big_endian_float64_row_padding_and_float_time() -> None:
    dtype = np.dtype({"names": ["x", "y", "z", "time"], "formats": [">f8", ">f8", ">f8", ">f4"], "offsets": [0, 8, 16, 28], "itemsize": 32})
    rec = np.zeros(6, dtype)
    rec["x"], rec["y"], rec["z"] = np.arange(6), np.arange(6) * 2, np.arange(6) * 3
    rec["time"] = np.linspace(-0.05, 0.05, 6)  # Velodyne: float seconds relative to the stamp
    rec["x"][4] = np.nan
    fields = [_field("x", 0, 8), _field("y", 8, 8), _field("z", 16, 8), _field("time", 28, 7)]
    d = decode_pointcloud2(_cloud(rec, fields, True, width=3, height=2, row_pad=8), t=100.0)
    assert d.n_raw == 6 and d.n_nan == 1
    np.testing.assert_allclose(d.points_xyz[:, 1], [0, 2, 4, 6, 10])
    assert d.point_dt is not None
    np.testing.assert_allclose(d.point_dt, np.delete(np.linspace(-0.05, 0.05, 6), 4), rtol=1e-6)


def test_pointcloud2_absolute_timestamp_field_becomes_relative() -> None:
    dtype = np.dtype({"names": ["x", "y", "z", "timestamp"], "formats": ["<f4", "<f4", "<f4", "<f8"], "offsets": [0, 4, 8, 16], "itemsize": 24})
    rec = np.zeros(4, dtype)
    rec["timestamp"] = 1717243200.0 + np.array([0.0, 0.01, 0.02, 0.03])  # Hesai: absolute seconds
    fields = [_field("x", 0, 7), _field("y", 4, 7), _field("z", 8, 7), _field("timestamp", 16, 8)]
    d = decode_pointcloud2(_cloud(rec, fields, False, width=4, height=1), t=1717243200.0)
    assert d.point_dt is not None
    np.testing.assert_allclose(d.point_dt, [0.0, 0.01, 0.02, 0.03], atol=1e-6)


def test_pointcloud2_without_z_is_an_error() -> None:
    rec = np.zeros(2, np.dtype([("x", "<f4"), ("y", "<f4")]))
    with pytest.raises(ValueError, match="no field z"):
        decode_pointcloud2(_cloud(rec, [_field("x", 0, 7), _field("y", 4, 7)], False, 2, 1), 0.0)


def test_nmea_midnight_rollover_and_gga_before_rmc(tmp_path: Path) -> None:
    before = dt.datetime(2024, 6, 1, 23, 59, 59, 800000, tzinfo=dt.timezone.utc).timestamp()
    lines = []
    for k in range(3):  # 23:59:59.8, 00:00:00.0, 00:00:00.2 - GGA of each epoch comes before its RMC
        lines += m.nmea_fix_lines(before + 0.2 * k, m.LAT0, m.LON0)[:2]
    gga_only = [ln for ln in lines if "GGA" in ln]
    (tmp_path / "a.nmea").write_text("\n".join(lines) + "\n")
    (tmp_path / "b.nmea").write_text("\n".join(gga_only) + "\n")
    problems = Problems()
    fixes = read_nmea(tmp_path / "a.nmea", problems)
    assert problems.result() == []
    np.testing.assert_allclose(fixes.t, [before, before + 0.2, before + 0.4], atol=1e-6)
    # without RMC the survey date is the date, advanced where the time of day wraps
    fixes_b = read_nmea(tmp_path / "b.nmea", problems, survey_date=dt.date(2024, 6, 1))
    np.testing.assert_allclose(fixes_b.t, [before, before + 0.2, before + 0.4], atol=1e-6)
    assert read_nmea(tmp_path / "b.nmea", problems).t == []
    assert "no RMC sentence" in problems.result()[-1].message


def test_nmea_missing_checksum_and_no_fix(tmp_path: Path) -> None:
    good = m.nmea_fix_lines(m.T0, m.LAT0, m.LON0)
    bad = good[0].split("*")[0]
    (tmp_path / "a.nmea").write_text("\n".join([*good, bad, m.nmea("GPGGA,120001.00,,,,,0,00,99.9,,M,,M,,")]) + "\n")
    problems = Problems()
    fixes = read_nmea(tmp_path / "a.nmea", problems)
    assert len(fixes) == 1 and fixes.dropped_no_fix == 1
    assert [(p.where, p.message) for p in problems.result()] == [("line 4", "NMEA sentence has no *checksum")]


def test_gpx_namespaces_and_version_1_0(tmp_path: Path) -> None:
    (tmp_path / "a.gpx").write_text(
        '<?xml version="1.0"?>\n<g:gpx xmlns:g="http://www.topografix.com/GPX/1/0" version="1.0">\n'
        '<g:trk><g:trkseg>\n<g:trkpt lat="43.1" lon="-89.5"><g:ele>270</g:ele><g:time>2024-06-01T12:00:00Z</g:time></g:trkpt>\n'
        '<g:trkpt lat="43.10001" lon="-89.5"><g:time>2024-06-01T12:00:01.5Z</g:time></g:trkpt>\n</g:trkseg></g:trk></g:gpx>\n'
    )
    problems = Problems()
    fixes = read_gpx(tmp_path / "a.gpx", problems)
    assert problems.result() == []
    assert fixes.t == [m.T0, m.T0 + 1.5] and fixes.alt[0] == 270.0 and np.isnan(fixes.alt[1])
    assert fixes.where == ["line 4", "line 5"]


def _fixes(t: list[float], lat: list[float]) -> Fixes:
    f = Fixes(Path("x.csv"), "track-csv")
    for i, (ti, la) in enumerate(zip(t, lat)):
        f.append(ti, la, m.LON0, 0.0, float("nan"), f"line {i + 2}")
    return f


def test_jump_across_a_long_dropout_is_checked_by_speed_only() -> None:
    dlat = 150.0 / 111_000.0
    problems = Problems()
    check_fixes(_fixes([0.0, 1.0, 61.0], [m.LAT0, m.LAT0, m.LAT0 + dlat]), ValidateConfig(), problems)  # 150 m in 60 s
    assert problems.result() == []
    check_fixes(_fixes([0.0, 1.0, 2.0], [m.LAT0, m.LAT0, m.LAT0 + dlat]), ValidateConfig(), problems)
    assert [p.where for p in problems.result()] == ["line 4"]
    check_fixes(_fixes([0.0, 2.0, 1.0], [m.LAT0] * 3), ValidateConfig(), problems)
    assert "out of order" in problems.result()[-1].message


def test_several_videos_are_one_stream(valid_survey: Path) -> None:
    cam = valid_survey / "camera"
    m.write_video(cam / "run2.mp4", 5)
    b.write_csv(cam / "run2.csv", "frame,t", [(i, m.T0 + 10 + 0.1 * i) for i in range(5)])
    assert validate_survey(valid_survey) == []
    s = open_survey(valid_survey)
    assert s.frame_times().shape == (b.N_FRAMES + 5,)
    last = list(s.iter_frames([b.N_FRAMES + 4]))
    assert [(f.index, f.name) for f in last] == [(b.N_FRAMES + 4, "run2.mp4:4")]
    b.write_csv(cam / "run2.csv", "frame,t", [(i, m.T0 + 0.1 * i) for i in range(5)])  # overlaps run.mp4
    assert any("is not after the previous file's last" in p.message for p in validate_survey(valid_survey))


@pytest.mark.parametrize("lidar", ["rosbag1", "rosbag2", "rosbag2-mcap"])
def test_validation_writes_nothing_to_bags(make_survey: MakeSurvey, lidar: str) -> None:
    path = make_survey(lidar=lidar)
    before = sorted((p, p.stat().st_mtime_ns, p.stat().st_size) for p in path.rglob("*"))
    assert validate_survey(path) == []
    list(open_survey(path).iter_sweeps())
    assert sorted((p, p.stat().st_mtime_ns, p.stat().st_size) for p in path.rglob("*")) == before


def test_discover_surveys(tmp_path: Path, valid_survey: Path) -> None:
    root = tmp_path / "surveys"
    shutil.copytree(valid_survey, root / b.FIELD / b.DATE)
    (root / b.FIELD / "2024-06-09").mkdir()  # not READY yet
    (root / b.FIELD / "notes").mkdir()  # not a date: ignored
    (root / "other" / "2023-05-01").mkdir(parents=True)
    assert discover_surveys(root) == [
        ("other", dt.date(2023, 5, 1), root / "other" / "2023-05-01", False),
        (b.FIELD, dt.date(2024, 6, 1), root / b.FIELD / b.DATE, True),
        (b.FIELD, dt.date(2024, 6, 9), root / b.FIELD / "2024-06-09", False),
    ]
    assert discover_surveys(tmp_path / "absent") == []


def test_validate_config_is_strict_and_documented() -> None:
    with pytest.raises(ValidationError):
        ValidateConfig(max_jump_n=5)  # type: ignore[call-arg]
    with pytest.raises(ValidationError):
        ValidateConfig(max_nan_fraction=2.0)
    assert all(f.description for f in ValidateConfig.model_fields.values())
    assert ValidateConfig().max_jump_m == 100.0


def test_registry_is_explicit() -> None:
    assert set(READERS) == {"video", "image-folder", "rosbag1", "rosbag2", "pcd", "ply", "las", "laz", "nmea", "gpx", "track-csv", "exif"}


def test_rig_defaults_and_principal_point(valid_survey: Path) -> None:
    b.write_yaml(valid_survey / "rig.yaml", {"sensors": {"camera": {"translation": [0, 0, 1]}, "lidar_3d": {"topic": m.CLOUD_TOPIC}, "lidar_2d": {"topic": m.SCAN_TOPIC}}})
    s = open_survey(valid_survey)
    assert s.rig["camera"].frame == "camera" and s.rig["lidar_3d"].topic == m.CLOUD_TOPIC
    np.testing.assert_allclose(s.rig["lidar_3d"].T_base_sensor, np.eye(4))
    b.write_calibration(valid_survey / "camera" / "calibration.yaml", "plain", k=[500.0, 0, 900.0, 0, 500.0, 240.0, 0, 0, 1])
    assert any("principal point" in p.message for p in validate_survey(valid_survey))


def test_topic_without_rig_sensor(valid_survey: Path) -> None:
    rig = b.rig_yaml()
    del rig["sensors"]["lidar_2d"]  # type: ignore[attr-defined]
    b.write_yaml(valid_survey / "rig.yaml", rig)
    problems = validate_survey(valid_survey)
    assert [(p.file.name, p.where) for p in problems] == [("rig.yaml", f"topic {m.SCAN_TOPIC}")]


def test_gnss_counts_no_fix_epochs(valid_survey: Path) -> None:
    g = open_survey(valid_survey).gnss()
    assert g is not None and g.n_no_fix == 1


def test_sweeps_count_dropped_nan_points(valid_survey: Path) -> None:
    clouds = [s for s in open_survey(valid_survey).iter_sweeps() if s.kind == "cloud"]
    assert {s.n_nan for s in clouds} == {m.N_CLOUD_NAN}
