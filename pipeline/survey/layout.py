"""Where things are in a survey folder (SURVEY_FORMAT.md), and which format each file is.

`find_layout` only looks at names; it reports the structural problems (missing
READY, survey.yaml, rig.yaml, calibration, timestamp tables) and tells the
readers which format name of the registry (`pipeline.survey.registry`) each
source has.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.survey.problems import Problems

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv")
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
CLOUD_FORMATS = {".pcd": "pcd", ".ply": "ply", ".las": "las", ".laz": "laz"}
QUERY_CLOUD_FORMATS = {".pcd": "pcd", ".ply": "ply"}
GNSS_SUFFIX_FORMATS = {".nmea": "nmea", ".gpx": "gpx"}
GNSS_TRACK_CSV = "track.csv"
ROSBAG2_STORAGE = (".db3", ".mcap")


@dataclass
class CameraLayout:
    dir: Path
    calibration: Path
    format: str  # "video" | "image-folder"
    videos: list[tuple[Path, Path]] = field(default_factory=list)  # (video, its csv), in name order
    frames_dir: Path | None = None
    frames_csv: Path | None = None


@dataclass
class LidarLayout:
    dir: Path
    bags: list[tuple[str, Path]] = field(default_factory=list)  # ("rosbag1" | "rosbag2", path)
    sweeps_dir: Path | None = None
    sweeps_csv: Path | None = None


@dataclass
class SurveyLayout:
    root: Path
    survey_yaml: Path
    rig_yaml: Path
    ready: Path
    camera: CameraLayout | None = None
    gnss_dir: Path | None = None
    gnss_files: list[tuple[str, Path]] = field(default_factory=list)  # (format, path)
    lidar: LidarLayout | None = None
    odometry: Path | None = None
    ground_truth: Path | None = None
    queries: Path | None = None


def index_csv(parent: Path, folder: str, name: str) -> Path:
    """`parent/name`, or `parent/folder/name` when only that exists (both places are seen in the wild)."""
    beside = parent / name
    inside = parent / folder / name
    return inside if inside.exists() and not beside.exists() else beside


def _visible(path: Path) -> list[Path]:
    return sorted(p for p in path.iterdir() if not p.name.startswith("."))


def _camera(root: Path, problems: Problems) -> CameraLayout | None:
    cam = root / "camera"
    if not cam.is_dir():
        return None
    calibration = cam / "calibration.yaml"
    if not calibration.exists():
        problems.add(calibration, None, "missing file: camera/ needs calibration.yaml")
    videos = [p for p in _visible(cam) if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES]
    frames_dir = cam / "frames"
    if videos and frames_dir.is_dir():
        problems.add(cam, None, "camera/ has both a video and frames/: keep one")
    if videos:
        pairs = [(video, video.with_suffix(".csv")) for video in videos]  # a missing csv: the reader says so
        return CameraLayout(dir=cam, calibration=calibration, format="video", videos=pairs)
    if frames_dir.is_dir():
        frames_csv = index_csv(cam, "frames", "frames.csv")
        if not frames_csv.exists():
            problems.add(frames_csv, None, "missing file: frames/ needs frames.csv (header file,t)")
        return CameraLayout(cam, calibration, "image-folder", frames_dir=frames_dir, frames_csv=frames_csv)
    problems.add(cam, None, f"camera/ has no video ({'|'.join(VIDEO_SUFFIXES)}) and no frames/ folder")
    return None


def _gnss(root: Path, problems: Problems) -> tuple[Path | None, list[tuple[str, Path]]]:
    gnss = root / "gnss"
    if not gnss.is_dir():
        return None, []
    files: list[tuple[str, Path]] = []
    for p in _visible(gnss):
        if p.name == GNSS_TRACK_CSV:
            files.append(("track-csv", p))
        elif p.suffix.lower() in GNSS_SUFFIX_FORMATS:
            files.append((GNSS_SUFFIX_FORMATS[p.suffix.lower()], p))
        else:
            problems.add(p, None, "unrecognised file in gnss/ (expected *.nmea, *.gpx or track.csv)")
    if not files:
        problems.add(gnss, None, "gnss/ has no *.nmea, *.gpx or track.csv")
    return gnss, files


def _lidar(root: Path, problems: Problems) -> LidarLayout | None:
    lidar = root / "lidar"
    if not lidar.is_dir():
        return None
    out = LidarLayout(dir=lidar)
    for p in _visible(lidar):
        if p.is_file() and p.suffix.lower() == ".bag":
            out.bags.append(("rosbag1", p))
        elif p.is_dir() and p.name != "sweeps":
            if (p / "metadata.yaml").exists():
                out.bags.append(("rosbag2", p))
            elif any(q.suffix in ROSBAG2_STORAGE for q in p.iterdir()):
                problems.add(p / "metadata.yaml", None, "missing file: a ROS 2 bag folder needs metadata.yaml")
    sweeps = lidar / "sweeps"
    if sweeps.is_dir():
        out.sweeps_dir = sweeps
        out.sweeps_csv = index_csv(lidar, "sweeps", "sweeps.csv")
        if not out.sweeps_csv.exists():
            problems.add(out.sweeps_csv, None, "missing file: lidar/sweeps/ needs sweeps.csv (header t,file[,sensor])")
    if not out.bags and out.sweeps_dir is None:
        problems.add(lidar, None, "lidar/ has no *.bag, no ROS 2 bag folder and no sweeps/")
    return out


def find_layout(root: Path, problems: Problems) -> SurveyLayout:
    """The layout of the survey folder `root`; structural problems go to `problems`."""
    layout = SurveyLayout(root=root, survey_yaml=root / "survey.yaml", rig_yaml=root / "rig.yaml", ready=root / "READY")
    if not root.is_dir():
        problems.add(root, None, "not a folder")
        return layout
    if not layout.ready.exists():
        problems.add(layout.ready, None, "incomplete survey: READY is missing (the uploader writes it last)")
    if not layout.survey_yaml.exists():
        problems.add(layout.survey_yaml, None, "missing file: every survey needs survey.yaml")
    if not layout.rig_yaml.exists():
        problems.add(layout.rig_yaml, None, "missing file: every survey needs rig.yaml")
    layout.camera = _camera(root, problems)
    layout.gnss_dir, layout.gnss_files = _gnss(root, problems)
    layout.lidar = _lidar(root, problems)
    if not (root / "camera").is_dir() and not (root / "lidar").is_dir():
        problems.add(root, None, "survey has neither camera/ nor lidar/")
    for name, attr in (("odometry.csv", "odometry"), ("ground_truth", "ground_truth"), ("queries", "queries")):
        if (root / name).exists():
            setattr(layout, attr, root / name)
    return layout


def parse_date(name: str) -> dt.date | None:
    """The date of a folder named YYYY-MM-DD, else None."""
    if len(name) != 10:
        return None
    try:
        return dt.date.fromisoformat(name)
    except ValueError:
        return None


def discover_surveys(root: Path) -> list[tuple[str, dt.date, Path, bool]]:
    """(field, date, path, ready) of every `<root>/<field>/<YYYY-MM-DD>/` folder, sorted."""
    found: list[tuple[str, dt.date, Path, bool]] = []
    if not root.is_dir():
        return found
    for field_dir in _visible(root):
        if not field_dir.is_dir():
            continue
        for date_dir in _visible(field_dir):
            date = parse_date(date_dir.name)
            if date is not None and date_dir.is_dir():
                found.append((field_dir.name, date, date_dir, (date_dir / "READY").exists()))
    return sorted(found, key=lambda x: (x[0], x[1]))
