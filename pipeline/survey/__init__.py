"""Reading and validating survey folders (../shared/SURVEY_FORMAT.md).

- `validate_survey(path)`: every problem of a folder, one line each, never raises.
- `open_survey(path)`: a `Survey` whose accessors stream frames, GNSS, sweeps,
  odometry, ground truth and queries; raises `SurveyInvalid` when broken.
- `discover_surveys(root)`: the `<field>/<YYYY-MM-DD>/` folders under a root.

The readers are listed, by format name, in `pipeline.survey.registry.READERS`.

Decisions the contract leaves open, made here:
- GNSS source: the files of gnss/ (all of them, merged by time); without
  gnss/, the NavSatFix topic of the lidar bags (rig.yaml `gnss` sensor's
  topic, else the first); without either, the EXIF GPS of an image folder,
  timed by frames.csv. NMEA altitude is ellipsoidal (MSL + geoid separation).
- Sensor names: camera/ is the rig.yaml sensor `camera`; a bag topic's sweeps
  belong to the sensor whose `topic` it is; loose sweeps without `sensor`
  belong to the sensor `lidar`, else the only sensor named `lidar*`.
- `camera.time_offset_s` applies to camera/ frames (and so to EXIF fixes),
  not to queries/ (their times are as written).
- A video's table lists frames 0, 1, 2, ... in order; several videos in
  camera/ are one stream in name order, times increasing across them.
- Sweeps with more than `ValidateConfig.max_nan_fraction` NaN points are
  errors; NaN points of the others are dropped and counted (`Sweep.n_nan`).
"""

from __future__ import annotations

from pipeline.survey.config import ValidateConfig
from pipeline.survey.layout import discover_surveys
from pipeline.survey.model import CameraMeta, LidarMeta, SurveyMeta
from pipeline.survey.problems import Problem, SurveyInvalid
from pipeline.survey.registry import READERS
from pipeline.survey.survey import Survey, open_survey
from pipeline.survey.validate import validate_survey
from pipeline.types import (
    Calibration,
    Frame,
    GnssTrack,
    GroundTruth,
    GtPlant,
    GtQueryPose,
    GtStation,
    Odometry,
    QueryImage,
    QuerySweep,
    Rig,
    SensorMount,
    Sweep,
    Trajectory,
)

__all__ = [
    "READERS",
    "Calibration",
    "CameraMeta",
    "Frame",
    "GnssTrack",
    "GroundTruth",
    "GtPlant",
    "GtQueryPose",
    "GtStation",
    "LidarMeta",
    "Odometry",
    "Problem",
    "QueryImage",
    "QuerySweep",
    "Rig",
    "SensorMount",
    "Survey",
    "SurveyInvalid",
    "SurveyMeta",
    "Sweep",
    "Trajectory",
    "ValidateConfig",
    "discover_surveys",
    "open_survey",
    "validate_survey",
]
