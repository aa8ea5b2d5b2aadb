"""The survey folder follows SURVEY_FORMAT.md: files, headers, NMEA, video, bag, READY last."""

from __future__ import annotations

import re
from pathlib import Path

import av
import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

import stages.simulate.survey as survey_mod
from sim_io import DATES, read_pcd, short_config, table

FILES = [
    "survey.yaml", "rig.yaml", "odometry.csv", "READY",
    "camera/calibration.yaml", "camera/front.mp4", "camera/front.csv",
    "gnss/receiver.nmea", "lidar/sensors.bag",
    "ground_truth/trajectory.csv", "ground_truth/plants.csv", "ground_truth/stations.csv",
    "ground_truth/queries.csv", "queries/images.csv", "queries/sweeps.csv",
]
HEADERS = {
    "odometry.csv": "t,x,y,yaw_rad", "camera/front.csv": "frame,t",
    "ground_truth/trajectory.csv": "t,x,y,z,qw,qx,qy,qz",
    "ground_truth/plants.csv": "plant_id,x,y,radius_m,height_m,species",
    "ground_truth/stations.csv": "name,x,y,heading_deg", "ground_truth/queries.csv": "file,x,y,z,qw,qx,qy,qz",
    "queries/images.csv": "t,file", "queries/sweeps.csv": "t,file,sensor",
}


def test_folder_layout(season: list[Path]) -> None:
    for folder, date in zip(season, DATES):
        assert folder.name == date.isoformat() and folder.parent.name == "demo"
        for rel in FILES:
            assert (folder / rel).is_file(), rel
        for rel, head in HEADERS.items():
            assert (folder / rel).read_text().splitlines()[0] == head, rel
        meta = yaml.safe_load((folder / "survey.yaml").read_text())
        assert meta["field"] == "demo" and str(meta["date"]) == date.isoformat()
        assert meta["camera"]["time_offset_s"] == 0.0
        assert meta["lidar"]["topics"] == ["/lidar/top/points", "/lidar/left/scan", "/lidar/centre/scan",
                                           "/lidar/right/scan"]
    # nothing half-written is left beside the surveys
    assert sorted(p.name for p in season[0].parent.iterdir()) == [d.isoformat() for d in DATES]


def test_rig_and_calibration(survey: Path) -> None:
    sensors = yaml.safe_load((survey / "rig.yaml").read_text())["sensors"]
    assert set(sensors) == {"camera", "lidar_top", "lidar_left", "lidar_centre", "lidar_right", "gnss"}
    assert sensors["lidar_left"]["topic"] == "/lidar/left/scan"
    cal = yaml.safe_load((survey / "camera" / "calibration.yaml").read_text())
    cfg = short_config()
    assert (cal["image_width"], cal["image_height"]) == (640, 480)
    assert cal["camera_matrix"][0] == cfg.camera_focal_px and cal["distortion_coefficients"] == cfg.camera_distortion


def test_ready_written_last(survey: Path) -> None:
    ready = (survey / "READY").stat().st_mtime_ns
    others = [p.stat().st_mtime_ns for p in survey.rglob("*") if p.is_file() and p.name != "READY"]
    assert (survey / "READY").stat().st_size == 0 and ready >= max(others)


def test_failed_survey_is_not_left_behind(tmp_path: Path, field, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(*args: object, **kwargs: object) -> None:
        raise RuntimeError("disk full")

    monkeypatch.setattr(survey_mod, "nmea_log", broken)
    with pytest.raises(RuntimeError):
        survey_mod.simulate_survey(field, short_config(), DATES[0], tmp_path)
    assert list((tmp_path / "demo").iterdir()) == []


def test_nmea_checksums_and_sentences(survey: Path) -> None:
    lines = (survey / "gnss" / "receiver.nmea").read_bytes().split(b"\r\n")
    assert lines[-1] == b""
    kinds = set()
    for line in lines[:-1]:
        m = re.fullmatch(rb"\$([^*]+)\*([0-9A-F]{2})", line)
        assert m, line
        c = 0
        for ch in m.group(1):
            c ^= ch
        assert f"{c:02X}".encode() == m.group(2), line
        kinds.add(m.group(1)[:5])
        if m.group(1).startswith(b"GPRMC"):
            assert m.group(1).split(b",")[9] == b"040518"
    assert kinds == {b"GPGGA", b"GPRMC", b"GPGST"}
    gga = [ln for ln in lines if ln.startswith(b"$GPGGA")]
    assert any(ln.split(b",")[6] == b"0" for ln in gga), "an outage logs no-fix lines"


def test_video_frames_match_csv(survey: Path) -> None:
    rows = table(survey / "camera" / "front.csv")
    with av.open(str(survey / "camera" / "front.mp4")) as c:
        stream = c.streams.video[0]
        assert stream.codec_context.name == "h264" and stream.codec_context.pix_fmt == "yuv420p"
        n = sum(1 for _ in c.decode(video=0))
    assert n == len(rows["frame"]) == 16  # 2 fps over 8 s
    assert rows["frame"] == [str(i) for i in range(n)]
    t = np.array(rows["t"], float)
    assert np.all(np.diff(t) > 0) and t[0] == 1525446000.0  # 2018-05-04 10:00 CDT


def test_bag_messages_read_back(survey: Path) -> None:
    counts: dict[str, int] = {}
    with AnyReader([survey / "lidar" / "sensors.bag"], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        assert types == {"/lidar/top/points": "sensor_msgs/msg/PointCloud2",
                         **{f"/lidar/{s}/scan": "sensor_msgs/msg/LaserScan" for s in ("left", "centre", "right")}}
        for con, stamp, raw in r.messages():
            msg = r.deserialize(raw, con.msgtype)
            counts[con.topic] = counts.get(con.topic, 0) + 1
            assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == stamp
            if con.msgtype.endswith("PointCloud2"):
                assert [(f.name, f.offset, f.datatype) for f in msg.fields] == [
                    ("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("t", 12, 7)]
                pts = np.frombuffer(msg.data, "<f4").reshape(-1, 4)
                assert msg.header.frame_id == "lidar_top" and len(pts) > 1000
                assert pts[:, 3].min() >= 0 and pts[:, 3].max() < 0.1
                assert np.all(np.linalg.norm(pts[:, :3], axis=1) <= 30.5)
            else:
                n = round((msg.angle_max - msg.angle_min) / msg.angle_increment) + 1
                assert len(msg.ranges) == len(msg.intensities) == n
                assert msg.header.frame_id == f"lidar_{con.topic.split('/')[2]}"
    # 10 Hz revolutions and 25 Hz scans over the 8 s survey
    assert 78 <= counts["/lidar/top/points"] <= 80 and 195 <= counts["/lidar/centre/scan"] <= 200


def test_queries(survey: Path) -> None:
    images, sweeps = table(survey / "queries" / "images.csv"), table(survey / "queries" / "sweeps.csv")
    truth = table(survey / "ground_truth" / "queries.csv")
    assert len(images["file"]) == 2 and set(truth["file"]) == set(images["file"]) | set(sweeps["file"])
    for f in sweeps["file"]:
        assert len(read_pcd(survey / "queries" / f)) > 1000
    stations = table(survey / "ground_truth" / "stations.csv")
    assert [float(h) for h in stations["heading_deg"]] == [0.0, 0.0]  # the first lane runs east


def test_query_sequences_creep_forward(survey: Path) -> None:
    """Each station's query sweep is followed by query_sequence_sweeps - 1 more, query_sequence_step_m apart along
    its heading (stop and go), listed after it in time order with their true poses."""
    cfg = short_config()
    sweeps = table(survey / "queries" / "sweeps.csv")
    truth = table(survey / "ground_truth" / "queries.csv")
    pose = {f: np.array([float(truth[c][i]) for c in ("x", "y", "z", "qw", "qz")]) for i, f in enumerate(truth["file"])}
    for name in ("S01", "S02"):
        files = [f"sweeps/{name}.pcd"] + [f"sweeps/{name}_{k}.pcd" for k in range(1, cfg.query_sequence_sweeps)]
        first = sweeps["file"].index(files[0])
        assert sweeps["file"][first:first + len(files)] == files
        t = [float(v) for v in sweeps["t"][first:first + len(files)]]
        assert all(b > a for a, b in zip(t, t[1:]))
        p = np.array([pose[f] for f in files])
        yaw = 2 * np.arctan2(p[0, 4], p[0, 3])
        steps = np.diff(p[:, :2], axis=0)
        assert np.allclose(np.linalg.norm(steps, axis=1), cfg.query_sequence_step_m, atol=1e-4)
        assert np.allclose(steps @ [np.cos(yaw), np.sin(yaw)], cfg.query_sequence_step_m, atol=1e-3)


def test_validates_with_no_problems(season: list[Path]) -> None:
    from pipeline.survey import validate_survey as validate
    for folder in season:
        assert [str(p) for p in validate(folder)] == []
