"""A corpus of broken surveys, each one mutation of a valid one, and the one-line problem each gets."""

from __future__ import annotations

import re
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import survey_builders as b
import survey_media as m
import yaml
from survey_builders import MakeSurvey

from pipeline.survey import Problem, SurveyInvalid, open_survey, validate_survey


@dataclass(frozen=True)
class Broken:
    id: str
    mutate: Callable[[Path], None]
    file: str  # expected Problem.file, relative to the survey folder ("." for the folder)
    pattern: str  # regex the message must match (re.search)
    where: str | None = None  # regex for Problem.where, when the rule knows the line/frame
    variant: dict[str, object] = field(default_factory=dict)


def edit_yaml(rel: str, change: Callable[[dict], None]) -> Callable[[Path], None]:
    def mutate(s: Path) -> None:
        data = yaml.safe_load((s / rel).read_text())
        change(data)
        (s / rel).write_text(yaml.safe_dump(data))
    return mutate


def edit_lines(rel: str, change: Callable[[list[str]], list[str]]) -> Callable[[Path], None]:
    def mutate(s: Path) -> None:
        lines = (s / rel).read_text().splitlines()
        (s / rel).write_text("\n".join(change(lines)) + "\n")
    return mutate


def truncate_video(s: Path) -> None:
    video = s / "camera" / "run.mp4"
    m.write_video(video, b.N_FRAMES, faststart=True)  # index first, so a cut file still opens
    data = video.read_bytes()
    video.write_bytes(data[: len(data) // 2])


def swap_rows(i: int, j: int) -> Callable[[list[str]], list[str]]:
    def change(lines: list[str]) -> list[str]:
        lines[i], lines[j] = lines[j], lines[i]
        return lines
    return change


def swap_times(i: int, j: int) -> Callable[[list[str]], list[str]]:
    """Swap the t values (last column) of lines i and j, keeping the rest of each row."""
    def change(lines: list[str]) -> list[str]:
        a, b_ = lines[i].rsplit(",", 1), lines[j].rsplit(",", 1)
        lines[i], lines[j] = f"{a[0]},{b_[1]}", f"{b_[0]},{a[1]}"
        return lines
    return change


def corrupt_checksum(lines: list[str]) -> list[str]:
    lines[6] = lines[6][:-2] + ("00" if not lines[6].endswith("00") else "11")
    return lines


def rig_sensor(name: str, **changes: object) -> Callable[[Path], None]:
    def change(data: dict) -> None:
        data["sensors"][name].update(changes)
    return edit_yaml("rig.yaml", change)


def set_key(path: list[str], value: object) -> Callable[[dict], None]:
    def change(data: dict) -> None:
        d = data
        for k in path[:-1]:
            d = d.setdefault(k, {})
        d[path[-1]] = value
    return change


def calibration(**kwargs: object) -> Callable[[Path], None]:
    def mutate(s: Path) -> None:
        b.write_calibration(s / "camera" / "calibration.yaml", "plain", **kwargs)  # type: ignore[arg-type]
    return mutate


def remove(rel: str) -> Callable[[Path], None]:
    def mutate(s: Path) -> None:
        p = s / rel
        shutil.rmtree(p) if p.is_dir() else p.unlink()
    return mutate


def remove_all(*rels: str) -> Callable[[Path], None]:
    def mutate(s: Path) -> None:
        for rel in rels:
            remove(rel)(s)
    return mutate


def bag(**kwargs: object) -> Callable[[Path], None]:
    def mutate(s: Path) -> None:
        (s / "lidar" / "run.bag").unlink()
        m.write_bag(s / "lidar" / "run.bag", "rosbag1", **kwargs)  # type: ignore[arg-type]
    return mutate


def replace_gnss(name: str, write: Callable[[Path], None]) -> Callable[[Path], None]:
    def mutate(s: Path) -> None:
        shutil.rmtree(s / "gnss")
        (s / "gnss").mkdir()
        write(s / "gnss" / name)
    return mutate


def gpx_without_time(path: Path) -> None:
    pts = [(m.T0 + k, m.fix_lat(k), m.LON0, 266.5) for k in range(5)]
    pts[3] = (None, pts[3][1], pts[3][2], pts[3][3])
    b.write_gpx(path, pts)


def track_bad_latitude(path: Path) -> None:
    rows = [(m.T0 + k, m.fix_lat(k), m.LON0, 266.5) for k in range(5)]
    rows[2] = (m.T0 + 2, 95.0, m.LON0, 266.5)
    b.write_csv(path, "t,lat,lon,alt", rows)


def nmea_jump(path: Path) -> None:
    m.write_nmea(path, jump_at=20, jump_m=150.0)


def nmea_speed(path: Path) -> None:
    m.write_nmea(path, jump_at=20, jump_m=60.0)  # 60 m in 0.2 s: under max_jump_m, 300 m/s


CASES = [
    Broken("truncated-video", truncate_video, "camera/run.mp4", r"truncated|decoding stopped", r"frame \d+"),
    Broken("frames-without-timestamps", edit_lines("camera/run.csv", lambda ls: ls[:16]), "camera/run.csv",
           r"run\.mp4 has 20 frames but run\.csv has timestamps for 15", r"frame 15"),
    Broken("timestamps-out-of-order", edit_lines("camera/run.csv", swap_times(5, 6)), "camera/run.csv",
           r"t=1717243200\.4 is not after 1717243200\.5 of line 6: out of order", r"line 7"),
    Broken("nmea-checksum", edit_lines("gnss/receiver.nmea", corrupt_checksum), "gnss/receiver.nmea", r"checksum error", r"line 7"),
    Broken("gnss-jump", replace_gnss("receiver.nmea", nmea_jump), "gnss/receiver.nmea", r"GNSS jump of 1[45]\d\.\d m", r"line 61"),
    Broken("gnss-speed", replace_gnss("receiver.nmea", nmea_speed), "gnss/receiver.nmea", r"GNSS speed \d+\.\d m/s .* over max_speed_mps", r"line 61"),
    Broken("empty-bag", bag(empty=True), "lidar/run.bag", r"empty bag"),
    Broken("topic-of-wrong-type", edit_yaml("survey.yaml", set_key(["lidar", "topics"], [m.CLOUD_TOPIC, m.IMU_TOPIC])), "lidar/run.bag",
           r"topic /imu is sensor_msgs/msg/Imu, not sensor_msgs/PointCloud2 or LaserScan", r"topic /imu"),
    Broken("selected-topic-missing", edit_yaml("survey.yaml", set_key(["lidar", "topics"], ["/nope"])), "survey.yaml",
           r"topic /nope is not in the lidar bags", r"key lidar\.topics"),
    Broken("all-nan-points", bag(nan_cloud=3), "lidar/run.bag", r"all 100 points of the sweep are NaN", r"topic /lidar/points message 3"),
    Broken("mostly-nan-points", bag(nan_cloud=4, nan_fraction=0.7), "lidar/run.bag", r"70 of 100 points are NaN", r"topic /lidar/points message 4"),
    Broken("calibration-8-values", calibration(k=b.K[:8]), "camera/calibration.yaml", r"camera_matrix has 8 values, expected 9", r"key camera_matrix"),
    Broken("distortion-count", calibration(dist=[0.1] * 6), "camera/calibration.yaml", r"distortion_coefficients has 6 values, expected 4, 5 or 8"),
    Broken("field-mismatch", edit_yaml("survey.yaml", set_key(["field"], "other-field")), "survey.yaml",
           r"field 'other-field' does not match the parent folder name 'test-field'", r"key field"),
    Broken("date-mismatch", edit_yaml("survey.yaml", set_key(["date"], "2024-06-02")), "survey.yaml",
           r"date 2024-06-02 does not match the folder name '2024-06-01'", r"key date"),
    Broken("missing-ready", remove("READY"), "READY", r"incomplete survey"),
    Broken("missing-survey-yaml", remove("survey.yaml"), "survey.yaml", r"missing file"),
    Broken("missing-rig-yaml", remove("rig.yaml"), "rig.yaml", r"missing file"),
    Broken("unknown-key-survey-yaml", edit_yaml("survey.yaml", set_key(["colour"], "red")), "survey.yaml",
           r"unknown key 'colour' in survey\.yaml", r"key colour"),
    Broken("unknown-nested-key", edit_yaml("survey.yaml", set_key(["camera", "time_ofset_s"], 1.0)), "survey.yaml",
           r"unknown key 'time_ofset_s'", r"key camera\.time_ofset_s"),
    Broken("camera-without-calibration", remove("camera/calibration.yaml"), "camera/calibration.yaml", r"camera/ needs calibration\.yaml"),
    Broken("listed-image-missing", remove("camera/frames/000002.jpg"), "camera/frames.csv", r"image 000002\.jpg is listed but .* does not exist", r"line 4",
           {"camera": "images", "gnss": None, "lidar": None}),
    Broken("image-not-listed", edit_lines("camera/frames.csv", lambda ls: ls[:-1]), "camera/frames/000004.jpg", r"not listed in frames\.csv", None,
           {"camera": "images", "gnss": None, "lidar": None}),
    Broken("neither-camera-nor-lidar", remove_all("camera", "lidar"), ".", r"neither camera/ nor lidar/"),
    Broken("rig-quaternion-not-unit", rig_sensor("lidar_2d", quaternion=[1.0, 0.2, 0.0, 0.0]), "rig.yaml", r"quaternion .* is not unit",
           r"key sensors\.lidar_2d\.quaternion"),
    Broken("rig-quaternion-wrong-length", rig_sensor("lidar_2d", quaternion=[1.0, 0.0, 0.0]), "rig.yaml", r"quaternion has 3 values, expected 4"),
    Broken("rig-quaternion-and-rpy", rig_sensor("lidar_2d", rpy_deg=[0, 0, 0]), "rig.yaml", r"gives both quaternion and rpy_deg", r"key sensors\.lidar_2d"),
    Broken("gpx-without-time", replace_gnss("track.gpx", gpx_without_time), "gnss/track.gpx", r"trkpt has no <time>", r"line 7"),
    Broken("track-csv-bad-latitude", replace_gnss("track.csv", track_bad_latitude), "gnss/track.csv", r"latitude 95\.0 is outside \[-90, 90\]", r"line 4"),
    Broken("sweeps-csv-missing-file", remove("lidar/sweeps/s2.las"), "lidar/sweeps.csv", r"sweep file s2\.las is listed but .* does not exist", r"line 4",
           {"gnss": None, "lidar": "sweeps"}),
    Broken("sweeps-csv-out-of-order", edit_lines("lidar/sweeps.csv", swap_rows(2, 3)), "lidar/sweeps.csv", r"t=.* is not after .*: out of order", r"line 4",
           {"gnss": None, "lidar": "sweeps"}),
    Broken("video-size-vs-calibration", calibration(width=320, height=240, k=[250.0, 0, 160.0, 0, 250.0, 120.0, 0, 0, 1]), "camera/run.mp4",
           r"video is 640x480 but calibration\.yaml says 320x240", r"frame 0"),
    Broken("unreadable-yaml", lambda s: (s / "survey.yaml").write_text("field: [unclosed\ndate: 2024-06-01\n"), "survey.yaml", r"unreadable YAML", r"line \d+"),
    Broken("video-without-csv", remove("camera/run.csv"), "camera/run.csv", r"video run\.mp4 needs run\.csv"),
    Broken("rig-without-camera-sensor", edit_yaml("rig.yaml", lambda d: d["sensors"].pop("camera")), "rig.yaml",
           r"camera/ is present but rig\.yaml has no sensor 'camera'", r"key sensors"),
    Broken("rig-unknown-key", rig_sensor("gnss", rotation=[0, 0, 0]), "rig.yaml", r"unknown key 'rotation' in rig\.yaml"),
    Broken("gt-trajectory-bad-quaternion", edit_lines("ground_truth/trajectory.csv", lambda ls: ls[:3] + [ls[3].rsplit(",", 4)[0] + ",0.5,0,0,0.5"] + ls[4:]),
           "ground_truth/trajectory.csv", r"quaternion .* is not unit", r"line 4"),
    Broken("odometry-bad-value", edit_lines("odometry.csv", lambda ls: ls[:5] + ["1717243201.0,abc,0,0"] + ls[6:]), "odometry.csv",
           r"column 'x': 'abc' is not a valid float", r"line 6"),
]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_broken_survey_is_reported(make_survey: MakeSurvey, case: Broken) -> None:
    survey = make_survey(**case.variant)
    case.mutate(survey)
    problems = validate_survey(survey)
    expected_file = (survey / case.file) if case.file != "." else survey
    matching = [p for p in problems if p.file == expected_file and re.search(case.pattern, p.message)]
    assert matching, f"no problem on {case.file} matching {case.pattern!r}; got:\n" + "\n".join(map(str, problems))
    if case.where is not None:
        assert any(p.where is not None and re.fullmatch(case.where, p.where) for p in matching), [p.where for p in matching]
    for p in problems:
        line = str(p)
        assert "\n" not in line and line.startswith(str(p.file))


def test_corpus_is_large_and_distinct() -> None:
    assert len(CASES) >= 22
    assert len({c.id for c in CASES}) == len(CASES)


def test_open_survey_raises_with_problems(make_survey: MakeSurvey) -> None:
    survey = make_survey()
    (survey / "READY").unlink()
    with pytest.raises(SurveyInvalid) as info:
        open_survey(survey)
    assert any("incomplete survey" in p.message for p in info.value.problems)
    assert "incomplete survey" in str(info.value)


def test_reader_raises_at_first_problem_without_validation(make_survey: MakeSurvey) -> None:
    survey = make_survey()
    edit_lines("camera/run.csv", lambda ls: ls[:11])(survey)
    s = open_survey(survey, validate=False)
    with pytest.raises(SurveyInvalid, match=r"run\.csv:frame 10: frame 10 of run\.mp4 has no timestamp"):
        for _ in s.iter_frames():
            pass


def test_problem_str() -> None:
    assert str(Problem(Path("a/b.csv"), "line 12", "bad")) == "a/b.csv:line 12: bad"
    assert str(Problem(Path("a/READY"), None, "missing")) == "a/READY: missing"


def test_problems_are_capped_per_file(make_survey: MakeSurvey) -> None:
    survey = make_survey()
    lines = (survey / "odometry.csv").read_text().splitlines()
    (survey / "odometry.csv").write_text("\n".join([lines[0]] + ["x,1,2,3"] * 40) + "\n")
    problems = [p for p in validate_survey(survey) if p.file.name == "odometry.csv"]
    assert len(problems) == 21 and problems[-1].message == "... and 20 more problem(s) in this file"


def test_validate_never_raises_on_garbage(tmp_path: Path) -> None:
    folder = tmp_path / "f" / "2024-01-01"
    (folder / "camera" / "frames").mkdir(parents=True)
    (folder / "lidar" / "sweeps").mkdir(parents=True)
    (folder / "gnss").mkdir()
    (folder / "survey.yaml").write_text("- a list\n")
    (folder / "rig.yaml").write_text("sensors: 3\n")
    (folder / "camera" / "calibration.yaml").write_text("%YAML:1.0\nimage_width: [\n")
    (folder / "camera" / "frames.csv").write_bytes(b"\xff\xfe\x00")
    (folder / "lidar" / "x.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(100))
    (folder / "lidar" / "sweeps.csv").write_text("t,file\n1,a.pcd\n")
    (folder / "gnss" / "a.nmea").write_bytes(np.arange(256, dtype=np.uint8).tobytes())
    problems = validate_survey(folder)
    assert problems and all(isinstance(p, Problem) for p in problems)
    assert not validate_survey(tmp_path / "nope") == []
