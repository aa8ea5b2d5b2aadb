"""`validate_survey`: every problem of a survey folder in one streaming pass, nothing written.

The video is decoded once and every bag message is read once; each source is
checked by the same reader that later serves the data, with a collecting
sink, so validation and reading never disagree. A reader that fails in an
unexpected way becomes one problem naming its file; validation never raises.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

from pipeline.survey.camera import ImageFolderCamera
from pipeline.survey.config import ValidateConfig
from pipeline.survey.exif import read_exif_gnss
from pipeline.survey.gnss import Fixes, check_fixes
from pipeline.survey.layout import SurveyLayout, find_layout, parse_date
from pipeline.survey.model import SurveyMeta, read_calibration, read_rig, read_survey_meta
from pipeline.survey.problems import Problem, Problems
from pipeline.survey.sources import bag_lidar, camera_reader, gnss_file_fixes, sweep_files
from pipeline.survey.truth import read_ground_truth, read_odometry, read_queries
from pipeline.types import Calibration, Rig

CAMERA_SENSOR = "camera"  # the rig.yaml sensor that camera/ is mounted as


def check_names(root: Path, meta: SurveyMeta, survey_yaml: Path, problems: Problems) -> None:
    """survey.yaml `field` must be the parent folder's name and `date` the folder's."""
    absolute = root.resolve()
    if meta.field != absolute.parent.name:
        problems.add(survey_yaml, "key field", f"field '{meta.field}' does not match the parent folder name '{absolute.parent.name}'")
    folder_date = parse_date(absolute.name)
    if folder_date is None:
        problems.add(root, None, f"folder name '{absolute.name}' is not a date YYYY-MM-DD")
    elif meta.date != folder_date:
        problems.add(survey_yaml, "key date", f"date {meta.date} does not match the folder name '{absolute.name}'")


def validate_survey(path: Path, config: ValidateConfig | None = None) -> list[Problem]:
    """Every problem of the survey folder `path`; an empty list when it follows SURVEY_FORMAT.md."""
    config = config or ValidateConfig()
    root = Path(path)
    problems = Problems(config.max_problems_per_file)
    with problems.guard(root, "survey"):
        _validate(root, config, problems)
    return problems.result()


def _validate(root: Path, config: ValidateConfig, problems: Problems) -> None:
    layout = find_layout(root, problems)
    if not root.is_dir():
        return
    meta = read_survey_meta(layout.survey_yaml, problems) if layout.survey_yaml.exists() else None
    if meta is not None:
        check_names(root, meta, layout.survey_yaml, problems)
    rig = read_rig(layout.rig_yaml, problems, config.quaternion_norm_tol) if layout.rig_yaml.exists() else None
    calibration = None
    if layout.camera is not None:
        if rig is not None and CAMERA_SENSOR not in rig:
            problems.add(layout.rig_yaml, "key sensors", f"camera/ is present but rig.yaml has no sensor '{CAMERA_SENSOR}'")
        if layout.camera.calibration.exists():
            with problems.guard(layout.camera.calibration, "calibration"):
                calibration = read_calibration(layout.camera.calibration, problems)
    _camera(layout, meta, calibration, problems)
    gnss_parts = gnss_file_fixes(layout, meta.date if meta else _folder_date(root), problems)
    navsat = _lidar(layout, meta, rig, config, problems, want_fixes=not layout.gnss_files)
    gnss_parts += navsat
    if not layout.gnss_files and not any(len(f) for f in navsat):
        gnss_parts += _exif(layout, meta, problems)
    for fixes in gnss_parts:
        check_fixes(fixes, config, problems)
    _extras(layout, config, problems)


def _folder_date(root: Path) -> dt.date | None:
    return parse_date(root.resolve().name)


def _camera(layout: SurveyLayout, meta: SurveyMeta | None, calibration: Calibration | None, problems: Problems) -> None:
    reader = camera_reader(layout, meta)
    if reader is None or layout.camera is None:
        return
    with problems.guard(layout.camera.dir, "camera"):
        for _ in reader.iter_frames(problems, calibration=calibration, decode=False):
            pass


def _lidar(
    layout: SurveyLayout, meta: SurveyMeta | None, rig: Rig | None, config: ValidateConfig, problems: Problems, want_fixes: bool
) -> list[Fixes]:
    fixes: list[Fixes] = []
    if layout.lidar is None:
        return fixes
    bags = bag_lidar(layout, meta, rig)
    if bags is not None:
        with problems.guard(layout.lidar.dir, "lidar bags"):
            for _ in bags.iter_sweeps(problems, config, fixes if want_fixes else None):
                pass
    elif meta is not None and meta.lidar.topics:
        problems.add(layout.survey_yaml, "key lidar.topics", "lidar.topics is given but lidar/ has no bag")
    files = sweep_files(layout, rig)
    if files is not None:
        with problems.guard(files.csv, "lidar sweeps"):
            for _ in files.iter_sweeps(problems, config):
                pass
    return fixes


def _exif(layout: SurveyLayout, meta: SurveyMeta | None, problems: Problems) -> list[Fixes]:
    reader = camera_reader(layout, meta)
    if not isinstance(reader, ImageFolderCamera):
        return []
    quiet = Problems()  # frames.csv problems were reported by the camera pass
    with problems.guard(reader.frames_dir, "EXIF GPS"):
        return [read_exif_gnss(reader.listing(quiet), problems)]
    return []


def _extras(layout: SurveyLayout, config: ValidateConfig, problems: Problems) -> None:
    if layout.odometry is not None:
        with problems.guard(layout.odometry, "odometry"):
            read_odometry(layout.odometry, problems)
    gt = None
    if layout.ground_truth is not None:
        with problems.guard(layout.ground_truth, "ground truth"):
            gt = read_ground_truth(layout.ground_truth, problems, config.quaternion_norm_tol)
    if layout.queries is not None:
        gt_file = layout.ground_truth / "queries.csv" if layout.ground_truth is not None else None
        with problems.guard(layout.queries, "queries"):
            read_queries(layout.queries, gt, problems, gt_file if gt_file is not None and gt_file.exists() else None)
