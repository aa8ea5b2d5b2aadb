"""Builds small valid survey folders from scratch (every variant of SURVEY_FORMAT.md).

`build_survey(root, Variant(...))` writes `<root>/<FIELD>/<DATE>/` and returns
it; the constants here and in `survey_media` are the known contents that the
tests compare the readers' output with.
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

import survey_media as m

FIELD = "test-field"
DATE = "2024-06-01"
TIME_OFFSET_S = 0.25
N_FRAMES = 20
N_IMAGES = 5
K = [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]
DIST = [0.01, -0.02, 0.0, 0.0, 0.001]
N_ODOM = 50
MakeSurvey = Callable[..., Path]  # the make_survey fixture: make_survey(**Variant fields) -> survey folder
SWEEP_FILES = ["s0.pcd", "s1.ply", "s2.las", "s3.laz"]
PLANTS = [("p1", 1.0, 2.0, 0.3, 0.5, "maize"), ("p2", 3.0, 2.0, 0.25, 0.45, ""), ("p3", 5.0, 2.1, 0.31, 0.52, "maize")]
STATIONS = [("north", 0.0, 10.0, 0.0), ("south", 0.0, -10.0, 180.0)]


@dataclass(frozen=True)
class Variant:
    camera: str | None = "video"  # "video" | "images" | None
    gnss: str | None = "nmea"  # "nmea" | "gpx" | "track" | None
    lidar: str | None = "rosbag1"  # "rosbag1" | "rosbag2" | "rosbag2-mcap" | "sweeps" | None
    calibration: str = "plain"  # "plain" | "opencv"
    extras: bool = True  # odometry.csv, ground_truth/, queries/


def write_yaml(path: Path, data: object) -> None:
    path.write_text(yaml.safe_dump(data, sort_keys=False))


def write_csv(path: Path, header: str, rows: list[tuple[object, ...]]) -> None:
    lines = [header] + [",".join(_fmt(v) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")


def _fmt(v: object) -> str:
    return repr(v) if isinstance(v, float) else str(v)


def survey_yaml(variant: Variant) -> dict[str, object]:
    data: dict[str, object] = {"field": FIELD, "date": dt.date.fromisoformat(DATE), "platform": "ground-robot-1", "notes": "synthetic test survey",
                               "camera": {"time_offset_s": TIME_OFFSET_S}}
    if variant.lidar and variant.lidar.startswith("rosbag"):
        data["lidar"] = {"topics": [m.CLOUD_TOPIC, m.SCAN_TOPIC]}
    return data


def rig_yaml() -> dict[str, object]:
    return {"sensors": {
        "camera": {"frame": "camera", "translation": [0.4, 0.0, 1.2], "rpy_deg": [-90, 0, -90]},
        "lidar_3d": {"frame": "lidar_3d", "topic": m.CLOUD_TOPIC, "translation": [0.0, 0.0, 1.5]},
        "lidar_2d": {"frame": "lidar_2d", "topic": m.SCAN_TOPIC, "translation": [0.3, 0.0, 0.4], "quaternion": [1.0, 0.0, 0.0, 0.0]},
        "gnss": {"frame": "gnss", "topic": m.FIX_TOPIC, "translation": [0.0, 0.0, 1.8]},
    }}


def write_calibration(path: Path, form: str, width: int = 640, height: int = 480, k: list[float] | None = None, dist: list[float] | None = None) -> None:
    k, dist = k or K, dist or DIST
    if form == "plain":
        write_yaml(path, {"image_width": width, "image_height": height, "camera_matrix": k, "distortion_coefficients": dist})
        return
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", width)
    fs.write("image_height", height)
    rows = 3 if len(k) == 9 else 2
    fs.write("camera_matrix", np.asarray(k, np.float64).reshape(rows, -1))
    fs.write("distortion_coefficients", np.asarray(dist, np.float64).reshape(1, -1))
    fs.release()


def image_fix(i: int) -> tuple[float, float, float]:
    """(lat, lon, alt) in the EXIF of image i: 1 m north per image, 1 s apart."""
    return m.LAT0 + i * 9e-6, m.LON0, 270.0 + i


def _camera(root: Path, variant: Variant) -> None:
    cam = root / "camera"
    cam.mkdir()
    write_calibration(cam / "calibration.yaml", variant.calibration)
    if variant.camera == "video":
        m.write_video(cam / "run.mp4", N_FRAMES)
        write_csv(cam / "run.csv", "frame,t", [(i, t) for i, t in enumerate(m.sequence_times(N_FRAMES))])
    else:
        (cam / "frames").mkdir()
        rows = []
        for i in range(N_IMAGES):
            name = f"{i:06d}.jpg"
            m.write_image(cam / "frames" / name, i, exif=m.exif_gps(*image_fix(i), h_err=3.0))
            rows.append((name, m.T0 + i))
        write_csv(cam / "frames.csv", "file,t", rows)


def _gnss(root: Path, variant: Variant) -> None:
    gnss = root / "gnss"
    gnss.mkdir()
    ts = [m.T0 + k / m.GNSS_RATE_HZ for k in range(m.N_FIXES)]
    if variant.gnss == "nmea":
        m.write_nmea(gnss / "receiver.nmea")
    elif variant.gnss == "gpx":
        write_gpx(gnss / "track.gpx", [(t, m.fix_lat(k), m.LON0, 266.5) for k, t in enumerate(ts)])
    else:
        write_csv(gnss / "track.csv", "t,lat,lon,alt,h_acc_m", [(t, m.fix_lat(k), m.LON0, 266.5, 0.5) for k, t in enumerate(ts)])


def write_gpx(path: Path, points: list[tuple[float | None, float, float, float]]) -> None:
    pts = []
    for t, lat, lon, ele in points:
        time = "" if t is None else f"<time>{dt.datetime.fromtimestamp(t, dt.timezone.utc).isoformat(timespec='milliseconds').replace('+00:00', 'Z')}</time>"
        pts.append(f'      <trkpt lat="{lat:.9f}" lon="{lon:.9f}"><ele>{ele}</ele>{time}</trkpt>')
    path.write_text('<?xml version="1.0" encoding="UTF-8"?>\n<gpx version="1.1" creator="farmmap-tests" xmlns="http://www.topografix.com/GPX/1/1">\n'
                    "  <trk><name>t</name><trkseg>\n" + "\n".join(pts) + "\n  </trkseg></trk>\n</gpx>\n")


def _lidar(root: Path, variant: Variant) -> None:
    lidar = root / "lidar"
    lidar.mkdir()
    if variant.lidar == "rosbag1":
        m.write_bag(lidar / "run.bag", "rosbag1")
    elif variant.lidar in ("rosbag2", "rosbag2-mcap"):
        m.write_bag(lidar / "run", variant.lidar)
    else:
        (lidar / "sweeps").mkdir()
        for i, name in enumerate(SWEEP_FILES):
            m.write_cloud(lidar / "sweeps" / name, m.sweep_points(i))
        write_csv(lidar / "sweeps.csv", "t,file,sensor", [(m.T0 + 0.1 * i, name, "lidar_3d") for i, name in enumerate(SWEEP_FILES)])


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def _extras(root: Path) -> None:
    times = [m.T0 + k / m.GNSS_RATE_HZ for k in range(N_ODOM)]
    write_csv(root / "odometry.csv", "t,x,y,yaw_rad", [(t, 0.2 * k, 0.0, math.pi / 2) for k, t in enumerate(times)])
    gt = root / "ground_truth"
    gt.mkdir()
    write_csv(gt / "trajectory.csv", "t,x,y,z,qw,qx,qy,qz", [(t, 0.0, 0.2 * k, 0.0, *yaw_quat(math.pi / 2)) for k, t in enumerate(times)])
    write_csv(gt / "plants.csv", "plant_id,x,y,radius_m,height_m,species", PLANTS)
    write_csv(gt / "stations.csv", "name,x,y,heading_deg", STATIONS)
    write_csv(gt / "queries.csv", "file,x,y,z,qw,qx,qy,qz", [("images/q0.jpg", 1.0, 2.0, 0.0, *yaw_quat(0.0)), ("sweeps/s0.pcd", 3.0, 4.0, 0.0, *yaw_quat(math.pi))])
    q = root / "queries"
    (q / "images").mkdir(parents=True)
    (q / "sweeps").mkdir()
    for i in range(2):
        m.write_image(q / "images" / f"q{i}.jpg", i, 64, 48)
    write_csv(q / "images.csv", "t,file", [(m.T0 + 1.0, "q0.jpg"), (m.T0 + 2.0, "q1.jpg")])
    m.write_pcd_ascii(q / "sweeps" / "s0.pcd", m.sweep_points(0, 10))
    write_csv(q / "sweeps.csv", "t,file,sensor", [(m.T0 + 1.5, "s0.pcd", "lidar_3d")])


def build_survey(root: Path, variant: Variant = Variant()) -> Path:
    """Write a valid survey of `variant` under `root`; returns `<root>/<FIELD>/<DATE>`."""
    survey = root / FIELD / DATE
    survey.mkdir(parents=True)
    write_yaml(survey / "survey.yaml", survey_yaml(variant))
    write_yaml(survey / "rig.yaml", rig_yaml())
    if variant.camera:
        _camera(survey, variant)
    if variant.gnss:
        _gnss(survey, variant)
    if variant.lidar:
        _lidar(survey, variant)
    if variant.extras:
        _extras(survey)
    (survey / "READY").touch()
    return survey
