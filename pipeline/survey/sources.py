"""The readers of one survey's sources, picked from the registry by the layout's format names.

Shared by `validate_survey` and `Survey`, so that validation checks exactly
what the readers later read.
"""

from __future__ import annotations

import datetime as dt

from pipeline.survey.bags import BagLidar
from pipeline.survey.camera import ImageFolderCamera, VideoCamera
from pipeline.survey.clouds import SweepFiles
from pipeline.survey.gnss import Fixes
from pipeline.survey.layout import CLOUD_FORMATS, SurveyLayout
from pipeline.survey.model import SurveyMeta
from pipeline.survey.problems import Problems
from pipeline.survey.registry import BAG_READERS, CAMERA_READERS, CLOUD_READERS, GNSS_FILE_READERS
from pipeline.types import Rig


def camera_reader(layout: SurveyLayout, meta: SurveyMeta | None) -> VideoCamera | ImageFolderCamera | None:
    cam = layout.camera
    if cam is None or (cam.format == "image-folder" and (cam.frames_csv is None or not cam.frames_csv.exists())):
        return None
    offset = meta.camera.time_offset_s if meta is not None else 0.0
    return CAMERA_READERS[cam.format](cam, offset)


def bag_lidar(layout: SurveyLayout, meta: SurveyMeta | None, rig: Rig | None) -> BagLidar | None:
    if layout.lidar is None or not layout.lidar.bags:
        return None
    bags = [BAG_READERS[fmt](fmt, path) for fmt, path in layout.lidar.bags]
    topics = meta.lidar.topics if meta is not None else None
    return BagLidar(bags, topics, rig, layout.survey_yaml, layout.rig_yaml)


def sweep_files(layout: SurveyLayout, rig: Rig | None) -> SweepFiles | None:
    lidar = layout.lidar
    if lidar is None or lidar.sweeps_dir is None or lidar.sweeps_csv is None or not lidar.sweeps_csv.exists():
        return None
    return SweepFiles(lidar.sweeps_csv, lidar.sweeps_dir, CLOUD_READERS, CLOUD_FORMATS, rig, layout.rig_yaml)


def gnss_file_fixes(layout: SurveyLayout, date: dt.date | None, problems: Problems) -> list[Fixes]:
    """The fixes of every file of gnss/, in name order."""
    out = []
    for fmt, path in layout.gnss_files:
        with problems.guard(path, f"{fmt} GNSS file"):
            out.append(GNSS_FILE_READERS[fmt](path, problems, date))
    return out
