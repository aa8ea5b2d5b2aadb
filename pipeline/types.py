"""Typed data shared by the stages (design.md: `pipeline.types`).

Pure: numpy, dataclasses and pydantic only, no I/O. Every pose is a 4x4
float64 homogeneous matrix `T_a_b` mapping points in frame b into frame a;
quaternions are `[qw, qx, qy, qz]`; timestamps are float seconds on the survey
clock with `camera.time_offset_s` already applied.

Sections are owned by different parts of the code; add new types under a new
heading rather than inside someone else's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

# ---------------------------------------------------------------------------
# Survey inputs (written by pipeline.survey; SURVEY_FORMAT.md)
# ---------------------------------------------------------------------------

SweepKind = Literal["cloud", "scan"]


@dataclass(frozen=True, eq=False)
class Calibration:
    """OpenCV pinhole + Brown distortion of the survey camera (camera/calibration.yaml)."""

    width: int
    height: int
    K: NDArray[np.float64]  # (3, 3)
    dist: NDArray[np.float64]  # (k,) k in {4, 5, 8}, OpenCV order k1 k2 p1 p2 [k3 [k4 k5 k6]]

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])


@dataclass(frozen=True, eq=False)
class SensorMount:
    """One sensor of rig.yaml: its frame name, its bag topic and its pose in base_link."""

    frame: str
    topic: str | None
    T_base_sensor: NDArray[np.float64]  # (4, 4) sensor -> base_link


@dataclass(frozen=True, eq=False)
class Rig:
    """The sensor mounts of the platform, by sensor name (the keys of rig.yaml `sensors`)."""

    sensors: dict[str, SensorMount]

    def __getitem__(self, name: str) -> SensorMount:
        return self.sensors[name]

    def __contains__(self, name: object) -> bool:
        return name in self.sensors

    def by_topic(self, topic: str) -> str | None:
        """Name of the sensor whose `topic` is `topic`, or None."""
        for name, mount in self.sensors.items():
            if mount.topic == topic:
                return name
        return None


@dataclass(frozen=True, eq=False)
class Frame:
    """One camera frame, decoded."""

    index: int  # 0-based over the whole camera stream of the survey
    t: float  # survey clock, time offset applied
    name: str  # image file name, or "<video file>:<frame index in that video>"
    image: NDArray[np.uint8]  # (H, W, 3) RGB


@dataclass(frozen=True, eq=False)
class GnssTrack:
    """GNSS fixes in WGS84, time ordered."""

    t: NDArray[np.float64]  # (N,)
    lat: NDArray[np.float64]  # (N,) degrees
    lon: NDArray[np.float64]  # (N,) degrees
    alt: NDArray[np.float64]  # (N,) metres; ellipsoidal from NMEA (MSL + geoid separation) and NavSatFix, as written for GPX/CSV/EXIF; NaN where unknown
    h_acc_m: NDArray[np.float64]  # (N,) 1-sigma horizontal accuracy in metres per axis, NaN where unknown
    source: str  # reader format(s): "nmea", "gpx", "track-csv", "exif", "navsatfix"
    n_no_fix: int = 0  # epochs the receiver marked "no fix" (GGA quality 0, NavSatFix status -1, images without GPS), dropped

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True, eq=False)
class Sweep:
    """One lidar sweep (a PointCloud2 message, a LaserScan or a loose cloud file)."""

    t: float  # survey clock (header stamp)
    sensor: str  # rig.yaml sensor name
    kind: SweepKind
    points_xyz: NDArray[np.float64]  # (N, 3) in the sensor frame, NaN points dropped
    point_dt: NDArray[np.float64] | None  # (N,) seconds relative to t, None when unknown
    n_nan: int = 0  # NaN points the reader dropped from this sweep


@dataclass(frozen=True, eq=False)
class Odometry:
    """Wheel odometry in its own local frame (odometry.csv)."""

    t: NDArray[np.float64]  # (N,)
    x: NDArray[np.float64]  # (N,) metres
    y: NDArray[np.float64]  # (N,) metres
    yaw: NDArray[np.float64]  # (N,) radians


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Timed poses of base_link in a world frame."""

    t: NDArray[np.float64]  # (N,)
    T_world_base: NDArray[np.float64]  # (N, 4, 4)

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class GtPlant:
    """A surveyed plant (ground_truth/plants.csv), field ENU metres."""

    plant_id: str
    x: float
    y: float
    radius_m: float
    height_m: float
    species: str | None = None


@dataclass(frozen=True)
class GtStation:
    """A surveyed test station (ground_truth/stations.csv), field ENU metres."""

    name: str
    x: float
    y: float
    heading_deg: float


@dataclass(frozen=True, eq=False)
class GtQueryPose:
    """True base_link pose of one file of queries/ (ground_truth/queries.csv)."""

    file: str  # as written in queries.csv
    T_world_base: NDArray[np.float64]  # (4, 4)


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """ground_truth/ of a survey: evaluation only, never used to build a map."""

    trajectory: Trajectory | None
    plants: list[GtPlant] = field(default_factory=list)
    stations: list[GtStation] = field(default_factory=list)
    queries: list[GtQueryPose] = field(default_factory=list)


@dataclass(frozen=True, eq=False)
class QueryImage:
    """A localisation test image of queries/images/."""

    t: float  # as in images.csv (camera.time_offset_s is not applied to queries)
    path: Path
    T_world_base: NDArray[np.float64] | None  # (4, 4) true pose when queries.csv has it


@dataclass(frozen=True, eq=False)
class QuerySweep:
    """A localisation test sweep of queries/sweeps/."""

    t: float
    path: Path
    sensor: str | None  # sweeps.csv `sensor`, None when not given
    T_world_base: NDArray[np.float64] | None  # (4, 4) true pose when queries.csv has it
