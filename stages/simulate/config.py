"""The knobs of the synthetic strip-cropping season (`farmmap simulate`).

One pydantic model, every field documented where it is declared
(CONVENTIONS.md §4-5). The defaults give the season of seed 000 (the five
collection dates of its Table II, a ground robot with a forward-down camera)
driven at the 1 km/h of seed 001 §2.2.1 past strips of cabbage and bean rows
(seed 001 §2.4, its Gazebo world), seen by a 16-beam spinning lidar and the
three 2-D pushbroom lidars of seed 001 Table 1.
"""

from __future__ import annotations

import datetime as dt
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

TABLE_II_DATES: list[dt.date] = [
    dt.date(2018, 5, 4),
    dt.date(2018, 5, 15),
    dt.date(2018, 6, 2),
    dt.date(2018, 6, 15),
    dt.date(2018, 7, 8),
]

Vec3 = tuple[float, float, float]


class FieldLayout(BaseModel):
    """What stands on the demo field, in field ENU metres; the same on every date."""

    model_config = ConfigDict(extra="forbid")

    rows: list[Literal["cabbage", "bean"]] = Field(
        ["cabbage", "bean", "cabbage", "bean"],
        min_length=1,
        description="Species of each crop row, south to north (strip cropping: alternating species, seed 001 §2.4).",
    )
    row_start_x_m: float = Field(1.0, description="East coordinate of the first plant of every row.")
    row_length_m: float = Field(10.0, gt=0, description="Length of each row (west to east).")
    first_row_y_m: float = Field(1.0, description="North coordinate of the southernmost row.")
    row_spacing_m: float = Field(
        2.0, gt=0.5, description="Distance between rows; the robot drives the lanes half-way between them."
    )
    plant_spacing_m: float = Field(0.5, gt=0.1, description="Nominal distance between plants along a row.")
    plant_jitter_m: float = Field(0.04, ge=0, description="1-sigma planting position error along and across the row.")
    shed_min_xy: tuple[float, float] = Field((18.0, 2.0), description="South-west corner of the shed (a box).")
    shed_max_xy: tuple[float, float] = Field((22.0, 6.0), description="North-east corner of the shed.")
    shed_height_m: float = Field(2.6, gt=0, description="Height of the shed walls.")
    ditch_y_m: tuple[float, float] = Field((-4.0, -2.8), description="South and north edge of the ditch (runs east-west).")
    ditch_x_m: tuple[float, float] = Field((-8.0, 26.0), description="West and east end of the ditch.")
    ditch_depth_m: float = Field(0.5, gt=0, description="Depth of the ditch below the surrounding ground.")
    posts_xy: list[tuple[float, float]] = Field(
        [(-1.6, 0.2), (-1.6, 7.8), (13.8, 0.2), (13.8, 7.8), (6.0, -1.4), (16.0, 4.0)],
        description="Static marker posts (never change between dates: cross-date anchors).",
    )
    post_height_m: float = Field(1.4, gt=0, description="Height of the marker posts.")


class SimulateConfig(BaseModel):
    """Settings of the synthetic season; same seed and settings give the same bytes."""

    model_config = ConfigDict(extra="forbid")

    # --- season and clock -------------------------------------------------
    seed: int = Field(0, ge=0, description="Seed of every random stream (plants, light, noise, dropouts).")
    dates: list[dt.date] = Field(
        default_factory=lambda: list(TABLE_II_DATES),
        min_length=1,
        description="Collection dates; the default is seed 000 Table II (2018-05-04 ... 2018-07-08).",
    )
    start_time_local: dt.time = Field(dt.time(10, 0, 0), description="Local clock time the survey starts.")
    utc_offset_hours: float = Field(-5.0, description="Local time minus UTC (Madison in summer, CDT: -5).")
    platform: str = Field("sim-ground-robot", description="survey.yaml `platform`.")
    workers: int = Field(
        2, ge=0, le=64, description="Processes that render frames and cast lidar in parallel (0: all in this "
        "process). The output bytes do not depend on it."
    )
    layout: FieldLayout = Field(default_factory=FieldLayout, description="Rows, shed, ditch and posts of the field.")

    # --- plants -----------------------------------------------------------
    cabbage_planting_date: dt.date = Field(dt.date(2018, 4, 24), description="Transplanting date of the cabbages.")
    bean_planting_date: dt.date = Field(dt.date(2018, 4, 28), description="Transplanting date of the beans.")
    plant_death_rate_per_day: float = Field(
        0.0015, ge=0, description="Chance per day that a plant dies (it is missing from later dates)."
    )
    replant_after_days: tuple[int, int] = Field(
        (6, 20), description="A dead plant's spot is replanted (new plant id) this many days later (uniform range)."
    )
    replant_fraction: float = Field(0.7, ge=0, le=1, description="Fraction of dead plants that get replanted.")

    # --- path -------------------------------------------------------------
    speed_mps: float = Field(0.278, gt=0.05, le=2.0, description="Cruise speed (1 km/h = 0.278 m/s, seed 001 §2.2.1).")
    turn_ramp_m: float = Field(
        0.5, ge=0, description="Curvature ramps in and out of the U-turns (smooth turns; the turn radius is "
        "about half the row spacing, 1 m by default)."
    )
    start_still_s: float = Field(1.0, ge=0, description="The robot stands still this long before it drives off.")
    lane_overrun_m: float = Field(1.0, ge=0, description="How far past the row ends the lanes run before a turn.")
    duration_s: float | None = Field(
        None, gt=1.0, description="Stop driving after this many seconds (tests: a SHORT survey); None: the whole path."
    )
    pose_rate_hz: float = Field(100.0, ge=10, description="Rate of the ground-truth trajectory.")

    # --- camera -----------------------------------------------------------
    camera_fps: float = Field(
        6.0, gt=0, le=30, description="Video frame rate. Frames are ray cast on the CPU (~0.1-0.15 CPU-s each): a "
        "default date is ~950 frames, about 1.5 minutes on 2 cores."
    )
    image_width: int = Field(640, ge=64, description="Image width, pixels.")
    image_height: int = Field(480, ge=48, description="Image height, pixels.")
    camera_focal_px: float = Field(460.0, gt=10, description="Focal length fx = fy in pixels (~70 deg horizontal FOV).")
    camera_principal_offset_px: tuple[float, float] = Field(
        (-1.6, 3.1), description="Principal point minus the image centre (cx - W/2, cy - H/2), pixels."
    )
    camera_distortion: list[float] = Field(
        [-0.12, 0.045, 0.0006, -0.0004, -0.006],
        description="Brown distortion [k1, k2, p1, p2, k3] written to calibration.yaml AND rendered into the images.",
    )
    camera_translation: Vec3 = Field((0.4, 0.0, 1.0), description="Camera position in base_link, metres.")
    camera_pitch_down_deg: float = Field(27.0, ge=0, le=89, description="Camera tilt below the horizon.")
    body_shake_deg: float = Field(
        0.15, ge=0, description="Amplitude of the platform's roll/pitch shake on rough ground while driving "
        "(it is in the ground-truth trajectory; every sensor sees it)."
    )
    exposure_s: float = Field(
        0.008, ge=0, description="Exposure time (1/125 s in daylight); a frame is smeared along its image motion "
        "over it when that is longer than 2 px (0: never)."
    )
    motion_blur_fraction: float = Field(
        0.1, ge=0, le=1, description="Fraction of frames exposed for blur_exposure_s instead (visibly blurred)."
    )
    blur_exposure_s: float = Field(0.12, ge=0, description="Exposure of the blurred frames (an auto-exposure hiccup).")
    video_codec: Literal["h264", "mpeg4"] = Field("h264", description="Encoder (PyAV): libx264 or mpeg4, yuv420p.")
    video_crf: int = Field(18, ge=0, le=51, description="libx264 constant rate factor (lower: larger, sharper).")

    # --- GNSS -------------------------------------------------------------
    gnss_rate_hz: float = Field(5.0, ge=1, le=20, description="GGA/RMC output rate.")
    gnss_noise: Literal["rtk", "standard"] | float = Field(
        "rtk",
        description="'rtk' (2 cm white), 'standard' (~1.5 m slowly varying bias + 0.3 m white) or a number: "
        "1-sigma horizontal noise per axis in metres (white).",
    )
    gnss_bias_tau_s: float = Field(120.0, gt=0, description="Correlation time of the 'standard' GNSS bias.")
    gnss_dropouts: int = Field(2, ge=0, description="Number of GNSS outages per survey.")
    gnss_dropout_s: float = Field(3.0, gt=0, description="Length of each outage; half of them write no-fix lines, half no lines.")
    gnss_rtk_float_s: float = Field(
        4.0, ge=0, description="After an outage an RTK receiver reports RTK float (~0.25 m) this long before fixing."
    )
    gnss_translation: Vec3 = Field((0.0, 0.0, 1.6), description="GNSS antenna position in base_link.")

    # --- lidar ------------------------------------------------------------
    lidar_top_translation: Vec3 = Field((0.1, 0.0, 1.45), description="Spinning lidar position in base_link.")
    lidar_top_rate_hz: float = Field(10.0, gt=0, description="Spin rate: one PointCloud2 per revolution.")
    lidar_top_beams: int = Field(16, ge=1, description="Beams of the spinning lidar, evenly spread over its FOV.")
    lidar_top_fov_deg: tuple[float, float] = Field((-15.0, 15.0), description="Lowest and highest beam elevation.")
    lidar_top_h_res_deg: float = Field(
        1.0, gt=0.05, description="Azimuth step (a VLP-16 has 0.2 deg). At 1 deg a revolution keeps ~2.4k points "
        "(16 B each) and a default date's bag is ~88 MB, a fifth of it the 2-D scans."
    )
    lidar_range_max_m: float = Field(30.0, gt=1, description="Returns beyond this are dropped (no hit).")
    lidar_range_noise_m: float = Field(0.015, ge=0, description="1-sigma range noise of every lidar.")
    pushbroom_rate_hz: float = Field(25.0, gt=0, description="Scan rate of the three 2-D lidars (SICK LMS1xx: 25 Hz).")
    pushbroom_res_deg: float = Field(0.5, gt=0.05, description="Angular step of the 2-D lidars.")
    pushbroom_fov_deg: float = Field(100.0, gt=1, le=270, description="Field of view of each 2-D lidar, centred on its x axis.")
    pushbroom_height_m: float = Field(1.3, gt=0.2, description="Height of the 2-D lidars above base_link.")
    pushbroom_side_offset_m: float = Field(0.4, ge=0, description="Lateral offset of the left and right 2-D lidars.")
    pushbroom_side_tilt_deg: float = Field(
        25.0, ge=0, le=80, description="Outward tilt of the left/right 2-D lidars towards the neighbouring rows."
    )

    # --- wheel odometry ---------------------------------------------------
    odometry_rate_hz: float = Field(50.0, gt=0, description="Rate of odometry.csv.")
    odometry_scale_sigma: float = Field(0.015, ge=0, description="1-sigma of the wheel-radius scale error (per date).")
    odometry_yaw_rw_deg_per_sqrt_s: float = Field(
        0.05, ge=0, description="Yaw-rate bias random walk (gyro/wheel slip drift), deg/s per sqrt(s)."
    )
    odometry_yaw_scale_sigma: float = Field(0.01, ge=0, description="1-sigma of the yaw-rate scale error (track width).")

    # --- stations and queries ---------------------------------------------
    station_spacing_m: float = Field(2.0, gt=0.2, description="Stations along the path every this many metres (seed 000 Fig. 10).")
    query_lateral_sigma_m: float = Field(0.06, ge=0, description="1-sigma lateral offset of a query pose from the path.")
    query_yaw_sigma_deg: float = Field(3.0, ge=0, description="1-sigma yaw offset of a query pose from the path.")
    query_sequence_sweeps: int = Field(
        8, ge=1,
        description="Lidar sweeps per station: the query pose's own, then one after each query_sequence_step_m "
        "forward along the query heading (stop and go: each sweep is taken standing), so the L-PC can be "
        "accumulated as the platform moves (seed 001 §3.3, Fig. 10). Files <station>.pcd, <station>_1.pcd, ...",
    )
    query_sequence_step_m: float = Field(0.2, gt=0, description="Distance between the sweeps of a query sequence.")

    @field_validator("camera_distortion")
    @classmethod
    def _dist_len(cls, v: list[float]) -> list[float]:
        if len(v) not in (4, 5):
            raise ValueError("camera_distortion needs 4 or 5 values [k1, k2, p1, p2(, k3)]")
        return v

    @model_validator(mode="after")
    def _check(self) -> SimulateConfig:
        if len(set(self.dates)) != len(self.dates):
            raise ValueError("dates must be distinct")
        if self.replant_after_days[0] > self.replant_after_days[1]:
            raise ValueError("replant_after_days must be (low, high) with low <= high")
        return self

    def gnss_sigma_m(self) -> tuple[float, float]:
        """(bias sigma, white sigma) of the horizontal GNSS error per axis, metres."""
        if self.gnss_noise == "rtk":
            return 0.0, 0.02
        if self.gnss_noise == "standard":
            return 1.5, 0.3
        return 0.0, float(self.gnss_noise)
