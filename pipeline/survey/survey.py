"""`Survey`, the read side of one survey folder, and `open_survey`.

Accessors stream: frames and sweeps are decoded one at a time. They read with
a raising sink, so a survey opened with `validate=False` that turns out to be
broken raises `SurveyInvalid` naming the file and line at the first problem.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterable, Iterator
from functools import cached_property
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline.survey.camera import ImageFolderCamera, VideoCamera
from pipeline.survey.config import ValidateConfig
from pipeline.survey.exif import read_exif_gnss
from pipeline.survey.gnss import to_track
from pipeline.survey.layout import SurveyLayout, find_layout
from pipeline.survey.model import SurveyMeta, read_calibration, read_rig, read_survey_meta
from pipeline.survey.problems import Problems, RaisingProblems, SurveyInvalid
from pipeline.survey.sources import bag_lidar, camera_reader, gnss_file_fixes, sweep_files
from pipeline.survey.truth import read_ground_truth, read_odometry, read_queries
from pipeline.survey.validate import validate_survey
from pipeline.types import Calibration, Frame, GnssTrack, GroundTruth, Odometry, QueryImage, QuerySweep, Rig, Sweep


class Survey:
    """One survey folder `<surveys_root>/<field>/<YYYY-MM-DD>/`, opened for reading."""

    def __init__(
        self, path: Path, layout: SurveyLayout, meta: SurveyMeta, rig: Rig, calibration: Calibration | None, config: ValidateConfig
    ) -> None:
        self.path = path
        self.layout = layout
        self.meta = meta
        self.rig = rig
        self.calibration = calibration
        self.config = config
        self.field: str = meta.field
        self.date: dt.date = meta.date

    def __repr__(self) -> str:
        return f"Survey({self.field!r}, {self.date.isoformat()}, {str(self.path)!r})"

    @staticmethod
    def _sink() -> Problems:
        return RaisingProblems()

    @property
    def has_camera(self) -> bool:
        return self.layout.camera is not None

    @property
    def has_lidar(self) -> bool:
        return self.layout.lidar is not None

    @property
    def has_gnss(self) -> bool:
        """A GNSS source exists: gnss/, a NavSatFix topic, or EXIF GPS in an image folder."""
        return self.gnss() is not None

    @cached_property
    def _camera(self) -> VideoCamera | ImageFolderCamera | None:
        return camera_reader(self.layout, self.meta)

    def frame_times(self) -> NDArray[np.float64]:
        """(N,) timestamp of every frame, camera.time_offset_s applied; empty without camera."""
        if self._camera is None:
            return np.zeros(0, dtype=np.float64)
        return self._camera.times(self._sink())

    def iter_frames(self, indices: Iterable[int] | None = None) -> Iterator[Frame]:
        """The frames (all, or those of `indices`, in index order), decoded one at a time."""
        if self._camera is None:
            return iter(())
        return self._camera.iter_frames(self._sink(), indices=indices, calibration=self.calibration)

    def gnss(self) -> GnssTrack | None:
        """The GNSS track: gnss/ files, else the bags' NavSatFix, else the images' EXIF GPS."""
        return self._gnss

    @cached_property
    def _gnss(self) -> GnssTrack | None:
        sink = self._sink()
        if self.layout.gnss_files:
            return to_track(gnss_file_fixes(self.layout, self.date, sink))
        bags = bag_lidar(self.layout, self.meta, self.rig)
        if bags is not None:
            track = to_track(bags.read_fixes(sink))
            if track is not None:
                return track
        if isinstance(self._camera, ImageFolderCamera):
            return to_track([read_exif_gnss(self._camera.listing(sink), sink)])
        return None

    def iter_sweeps(self) -> Iterator[Sweep]:
        """Every lidar sweep: the bags' (in bag-time order), then the loose sweep files'."""
        sink = self._sink()
        bags = bag_lidar(self.layout, self.meta, self.rig)
        if bags is not None:
            yield from bags.iter_sweeps(sink, self.config)
        files = sweep_files(self.layout, self.rig)
        if files is not None:
            yield from files.iter_sweeps(sink, self.config)

    def sweep_times(self) -> list[tuple[float, str]]:
        """(t, sensor) of every sweep, in `iter_sweeps` order, without decoding points."""
        sink = self._sink()
        out: list[tuple[float, str]] = []
        bags = bag_lidar(self.layout, self.meta, self.rig)
        if bags is not None:
            out += bags.sweep_times(sink)
        files = sweep_files(self.layout, self.rig)
        if files is not None:
            out += files.sweep_times(sink)
        return out

    def odometry(self) -> Odometry | None:
        return read_odometry(self.layout.odometry, self._sink()) if self.layout.odometry is not None else None

    def ground_truth(self) -> GroundTruth | None:
        """ground_truth/: for evaluation only, never for building a map."""
        return self._ground_truth

    @cached_property
    def _ground_truth(self) -> GroundTruth | None:
        if self.layout.ground_truth is None:
            return None
        return read_ground_truth(self.layout.ground_truth, self._sink(), self.config.quaternion_norm_tol)

    @cached_property
    def _queries(self) -> tuple[list[QueryImage], list[QuerySweep]]:
        if self.layout.queries is None:
            return [], []
        return read_queries(self.layout.queries, self._ground_truth, self._sink())

    def query_images(self) -> list[QueryImage]:
        return list(self._queries[0])

    def query_sweeps(self) -> list[QuerySweep]:
        return list(self._queries[1])


def open_survey(path: Path, config: ValidateConfig | None = None, validate: bool = True) -> Survey:
    """Open the survey folder `path`; raises `SurveyInvalid` (with `.problems`) when it is broken."""
    config = config or ValidateConfig()
    root = Path(path)
    if validate:
        problems = validate_survey(root, config)
        if problems:
            raise SurveyInvalid(problems, root)
    layout = find_layout(root, Problems())  # structure was validated, or the caller chose not to
    sink = RaisingProblems()
    try:
        meta = read_survey_meta(layout.survey_yaml, sink)
        rig = read_rig(layout.rig_yaml, sink, config.quaternion_norm_tol)
        calibration = read_calibration(layout.camera.calibration, sink) if layout.camera is not None else None
    except SurveyInvalid as exc:
        raise SurveyInvalid(exc.problems, root) from None
    assert meta is not None and rig is not None  # a raising sink never lets None through
    return Survey(root, layout, meta, rig, calibration, config)
