"""Config of the lidar trajectory stage (stages.trajectory).

kiss-icp's own options are passed through untouched under `kiss_icp`
(CONVENTIONS.md §8) and validated by building `kiss_icp.config.KISSConfig`
from them; only what kiss-icp has no notion of (degeneracy, fusion,
pushbroom assembly) is declared here.
"""

from __future__ import annotations

from typing import Any, Literal

from kiss_icp.config import KISSConfig
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator
from pydantic_settings import PydanticBaseSettingsSource

from pipeline.errors import ConfigError

Kernel = Literal["cauchy", "huber", "tukey", "none"]


class _KissConfigFromDict(KISSConfig):
    """KISSConfig built from the given dict only: kiss-icp's `KISS_ICP_*` environment variables are not read,
    so a run is reproducible from the resolved config alone."""

    @classmethod
    def settings_customise_sources(cls, settings_cls: type, init_settings: PydanticBaseSettingsSource,
                                   **_: PydanticBaseSettingsSource) -> tuple[PydanticBaseSettingsSource, ...]:
        return (init_settings,)


def _unknown_keys(data: dict[str, Any], model: type[BaseModel], prefix: str = "") -> list[str]:
    """Dotted keys of data that model (and its nested models) does not declare; pydantic ignores them silently."""
    out: list[str] = []
    for key, value in data.items():
        info = model.model_fields.get(key)
        if info is None:
            out.append(prefix + str(key))
            continue
        sub = info.annotation
        if isinstance(value, dict) and isinstance(sub, type) and issubclass(sub, BaseModel):
            out.extend(_unknown_keys(value, sub, f"{prefix}{key}."))
    return out


def kiss_config(options: dict[str, Any]) -> KISSConfig:
    """kiss-icp's KISSConfig from the pass-through options, with the defaults kiss-icp's `load_config` derives.

    Raises ConfigError naming the key for an unknown key or a bad value.
    """
    unknown = _unknown_keys(options, KISSConfig)
    if unknown:
        known = ", ".join(f"{k}.{f}" for k, v in KISSConfig.model_fields.items() if isinstance(v.annotation, type)
                          and issubclass(v.annotation, BaseModel) for f in v.annotation.model_fields)
        raise ConfigError(f"trajectory.kiss_icp: unknown kiss-icp key {unknown[0]!r} (kiss-icp 1.3 knows: {known})")
    try:
        cfg = _KissConfigFromDict(**options)
    except ValidationError as exc:  # name the first key
        errs = exc.errors()
        loc = ".".join(str(p) for p in errs[0]["loc"])
        raise ConfigError(f"trajectory.kiss_icp.{loc}: {errs[0]['msg']}") from None
    if cfg.data.max_range <= cfg.data.min_range:  # kiss-icp's load_config only warns and resets min_range
        raise ConfigError(f"trajectory.kiss_icp.data: max_range {cfg.data.max_range} <= min_range {cfg.data.min_range}")
    if cfg.mapping.voxel_size is None:  # kiss-icp's load_config: one hundredth of the range
        cfg.mapping.voxel_size = float(cfg.data.max_range / 100.0)
    return cfg


class DegeneracyConfig(BaseModel):
    """Detection of degenerate lidar registrations (ARCHITECTURE.md "Hard cases": flat ground)."""

    model_config = ConfigDict(extra="forbid")

    max_points: int = Field(
        1500, ge=50,
        description="Registered (source) points sampled per frame for the point-to-plane Hessian.",
    )
    map_radius_m: float = Field(
        25.0, gt=0,
        description="Only local-map points this close to the sensor are searched for planes (bounds the cost per "
                    "frame).",
    )
    neighbours: int = Field(
        12, ge=5,
        description="Local-map points whose principal axes give the plane normal at a source point.",
    )
    max_neighbour_distance_m: float = Field(
        1.0, gt=0,
        description="A source point whose k-th map neighbour is farther than this has no reliable plane and is "
                    "left out.",
    )
    coarse_voxel_m: float = Field(
        0.5, gt=0,
        description="Voxel of the thinned map whose neighbourhoods span the rings where the fine one is a line.",
    )
    min_planarity: float = Field(
        0.05, ge=0, lt=1,
        description="A neighbourhood whose middle/largest spread eigenvalue is below this is a line (a ring), has"
                    " no normal and is left out.",
    )
    min_translation_ratio: float = Field(
        0.02, gt=0, lt=1,
        description="Degenerate when the smallest/largest eigenvalue of the translation block of J^T J (sum of n "
                    "n^T) falls below this.",
    )
    min_rotation_ratio: float = Field(
        0.005, gt=0, lt=1,
        description="Degenerate when the smallest/largest eigenvalue of the rotation block (sum of (p x n)(p x "
                    "n)^T) falls below this.",
    )
    window_s: float = Field(
        1.0, gt=0,
        description="Window over which lidar and wheel odometry / GNSS travel are compared.",
    )
    disagreement_m: float = Field(
        0.10, gt=0,
        description="Lidar and reference travel over the window differing by more than this (plus the relative "
                    "part) flag disagreement.",
    )
    disagreement_rel: float = Field(
        0.25, ge=0,
        description="Part of the reference travel added to disagreement_m as tolerance.",
    )
    disagreement_rad: float = Field(
        0.05, gt=0,
        description="Lidar and reference heading changes over the window differing by more than this flag "
                    "disagreement.",
    )


class FusionConfig(BaseModel):
    """The gtsam pose graph fusing lidar odometry, wheel odometry and GNSS (noise models, kernels, solver)."""

    model_config = ConfigDict(extra="forbid")

    lidar_sigma_m: float = Field(
        0.005, gt=0,
        description="1-sigma translation error of a lidar odometry increment between two keys.",
    )
    lidar_sigma_rad: float = Field(
        0.001, gt=0,
        description="1-sigma rotation error of a lidar odometry increment between two keys.",
    )
    degenerate_sigma_m: float = Field(
        10.0, gt=0,
        description="Sigma along a degenerate translation direction: the increment says nothing there.",
    )
    degenerate_sigma_rad: float = Field(1.0, gt=0, description="Sigma about a degenerate rotation axis.")
    wheel_sigma_per_m: float = Field(
        0.02, gt=0,
        description="Wheel odometry translation sigma per metre travelled (slip).",
    )
    wheel_sigma_min_m: float = Field(
        0.002, gt=0,
        description="Floor of the wheel odometry translation sigma per key interval.",
    )
    wheel_yaw_sigma_per_m: float = Field(
        0.01, gt=0,
        description="Wheel odometry heading sigma per metre travelled, radians.",
    )
    wheel_yaw_sigma_min_rad: float = Field(
        0.001, gt=0,
        description="Floor of the wheel odometry heading sigma per key interval.",
    )
    wheel_sigma_z_m: float = Field(
        0.05, gt=0,
        description="Loose sigma of z per key interval of the planar wheel odometry lifted to 3-D.",
    )
    wheel_sigma_roll_pitch_rad: float = Field(
        0.02, gt=0,
        description="Loose sigma of roll and pitch per key interval of the planar wheel odometry lifted to 3-D.",
    )
    camera_sigma_m: float = Field(
        0.003, gt=0,
        description="Floor of the translation sigma of a camera-map increment between consecutive keyframes (measured "
                    "on the demo date: 0.3-4 mm per 0.5 s keyframe interval).",
    )
    camera_sigma_per_m: float = Field(
        0.015, ge=0,
        description="Camera-map translation sigma per metre travelled: its metric scale is the wheel odometry's "
                    "(1-2 % off; the demo date's camera map is 1.2 % short).",
    )
    camera_sigma_rad: float = Field(
        0.001, gt=0,
        description="Rotation sigma of a camera-map increment between consecutive keyframes (measured: 0.2-0.7 mrad).",
    )
    camera_anchor: bool = Field(
        True,
        description="With a camera map, its keyframe base_link poses anchor the graph as pose priors and GNSS is left "
                    "out: the camera map is already georegistered by ONE robust Sim3 over all fixes, which a slowly "
                    "varying GNSS bias cannot bend, while per-fix GNSS priors on the lidar graph can (full demo date, "
                    "between-factors + per-fix priors: 21.5 cm RMSE, the camera map itself 1.9 cm). The lidar map then "
                    "shares the camera map's frame. False: camera increments as between-factors and GNSS priors.",
    )
    camera_anchor_max_tilt_deg: float = Field(
        5.0, gt=0, description="camera_anchor only when the camera map stands level: the median tilt of its base_link "
                               "up axis from ENU up at most this (a straight 20 s survey's map came out 82 deg "
                               "tilted); otherwise its increments are used, which a global tilt does not touch.",
    )
    camera_scale_from_lidar: bool = Field(
        True,
        description="camera_anchor: rescale the camera map about its centre by the lidar odometry's travel over the "
                    "same key intervals (sum over the trusted, not inflated, lidar factors): the camera map's metric "
                    "scale is the wheel odometry's, 1-2 % off (demo date: 1.28 % short, 7 cm at the row ends), "
                    "lidar ranges are metric. Used only with trajectory.scale off (the crispness of the lidar map "
                    "measures the scale where kiss-icp's travel is degenerate) and when no scale is given.",
    )
    camera_scale_min_factors: int = Field(
        50, ge=1, description="camera_scale_from_lidar: fewer trusted lidar factors than this leave the scale alone."
    )
    camera_scale_max_change: float = Field(
        0.05, gt=0, description="camera_scale_from_lidar: a lidar scale further than this from 1 is not applied "
                                "(reported, with a warning): it means the lidar odometry is wrong, not the camera map.",
    )
    wheel_scale_from_anchors: bool = Field(
        True,
        description="camera_anchor: scale the wheel odometry's increments to the anchors' travel (the sum of the "
                    "anchors' chords over the sum of the wheels' between the same keyframes, the anchors rescaled "
                    "first). The camera map's metric scale is the wheel odometry's, so once the lidar map rescales the "
                    "anchors (trajectory.scale) the unscaled wheels pull the graph back toward the old scale: about a "
                    "tenth of the correction on the five demo dates (2018-05-04: 1.19 % applied, 0.06 % short after).",
    )
    camera_prior_sigma_m: float = Field(
        0.02, gt=0, description="camera_anchor: translation sigma of a keyframe pose prior (the camera map's keyframe "
                                "RMSE on the demo date: 1.9 cm).",
    )
    camera_prior_sigma_rad: float = Field(
        0.005, gt=0, description="camera_anchor: rotation sigma of a keyframe pose prior.",
    )
    camera_max_gap_s: float = Field(
        2.0, gt=0,
        description="Consecutive keyframes farther apart in time than this get no camera factor (a gap in the map).",
    )
    gnss_sigma_m: float = Field(2.0, gt=0, description="Horizontal 1-sigma of a fix whose accuracy is unknown.")
    gnss_vertical_factor: float = Field(2.0, gt=0, description="Vertical sigma as a multiple of the horizontal one.")
    gnss_max_dt_s: float = Field(
        0.5, gt=0,
        description="A fix is attached to the nearest key within this time; farther fixes are dropped.",
    )
    gnss_kernel: Kernel = Field(
        "cauchy",
        description="Robust kernel on GNSS factors (jumps at re-acquisition, multipath).",
    )
    gnss_kernel_k: float = Field(3.0, gt=0, description="Kernel width in sigmas of the GNSS kernel.")
    gnss_outlier_sigmas: float = Field(
        4.0, gt=0,
        description="A fix whose final residual exceeds this many sigmas is counted as rejected in the report.",
    )
    odometry_kernel: Kernel = Field(
        "huber",
        description="Robust kernel on lidar and wheel odometry factors (wrong matches, slip).",
    )
    odometry_kernel_k: float = Field(1.345, gt=0, description="Kernel width in sigmas of the odometry kernel.")
    prior_sigma_m: float = Field(
        0.1, gt=0,
        description="Sigma of the first key's position when there is no GNSS (the odometry frame is then the "
                    "world).",
    )
    prior_yaw_sigma_rad: float = Field(
        0.01, gt=0,
        description="Sigma of the first key's heading when there is no GNSS (with GNSS the heading is free).",
    )
    prior_roll_pitch_sigma_rad: float = Field(
        0.1, gt=0,
        description="Sigma of the first key's roll and pitch about level.",
    )
    level_sigma_rad: float = Field(
        0.02, ge=0,
        description="Tilt sigma of base_link about level on every key (gtsam AttitudeFactorPose3: body up = ENU up): "
                    "nothing else fixes the absolute roll and pitch (no IMU; relative odometry is blind to them, and a "
                    "standard receiver's slowly drifting altitude tilts a short track by degrees). A field's slope "
                    "and ruts are a few degrees; 0 disables.",
    )
    max_iterations: int = Field(
        100, ge=1,
        description="Levenberg-Marquardt iterations at most (gtsam LevenbergMarquardtParams).",
    )
    relative_error_tol: float = Field(
        1e-7, gt=0,
        description="Levenberg-Marquardt relative error decrease that stops it.",
    )
    marginal_keys: int = Field(
        50, ge=0,
        description="Keys (evenly spread) whose gtsam marginal covariance is summarised in the report; 0 skips "
                    "Marginals.",
    )


class PushbroomConfig(BaseModel):
    """Assembly of 2-D scans into a cloud by the platform trajectory (seed 001 §2.3, three SICK scanners)."""

    model_config = ConfigDict(extra="forbid")

    chunk_points: int = Field(
        200_000, ge=1000,
        description="Points per yielded chunk: the assembled cloud is streamed.",
    )
    min_range_m: float = Field(0.05, ge=0, description="Returns nearer than this (the platform itself) are dropped.")
    max_range_m: float = Field(
        20.0, gt=0,
        description="Returns farther than this are dropped (a SICK LMS111 reaches 20 m).",
    )
    tolerance_s: float = Field(
        0.0, ge=0,
        description="Points up to this long before/after the trajectory use its end twist; later ones are "
                    "dropped.",
    )
    max_yaw_rate_rad_s: float | None = Field(
        0.15, gt=0,
        description="Sweeps fired while the platform turns faster than this (its heading rate over "
                    "`yaw_rate_window_s`) are left out of the assembled cloud: in a U-turn (~0.3 rad/s) the "
                    "trajectory is least sure of its heading and every point at range moves with it; the lanes see "
                    "the headland too. Demo date: radius error median 2.18 -> 1.43 cm, plants 85 -> 85 with "
                    "83 -> 83 matched. None keeps every sweep.",
    )
    yaw_rate_window_s: float = Field(1.0, gt=0, description="Window of the heading rate of max_yaw_rate_rad_s.")
    min_travel_m: float = Field(
        0.005, ge=0,
        description="A sensor's sweep is left out when the platform has moved less than this since that sensor's "
                    "last sweep kept: standing still, it measures the same surface again and again, and the noise "
                    "piles up into a band a voxel grid keeps in layers (demo date: 3 s at the start, a 'plant' on "
                    "the lane). 0 keeps every sweep.",
    )


class LanesConfig(BaseModel):
    """Cross-lane consistency (stages.trajectory.lanes): the clouds of neighbouring lanes registered onto each other
    and fed back into the fusion graph as loop closures."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(
        True,
        description="Register each lane's cloud (straight runs between U-turns) onto the other lanes and add the "
                    "corrections to the fusion graph as robust between-factors, then solve again. Demo date "
                    "2018-05-04: the lanes' clouds disagree by 3-5 cm across and 1-3 cm up with the camera-map "
                    "anchors alone (the ground gets two layers, plants double: 812 found against 83).",
    )
    window_s: float = Field(2.0, gt=0, description="Window of the heading rate and speed that find the straight runs.")
    max_yaw_rate_rad_s: float = Field(
        0.03, gt=0, description="A straight run turns slower than this (a U-turn of pi in ~15 s turns at ~0.2).")
    min_speed_m_s: float = Field(0.05, ge=0, description="A straight run moves faster than this.")
    min_length_m: float = Field(3.0, gt=0, description="Straight runs shorter than this are not lanes.")
    chunk_m: float = Field(
        4.0, gt=0,
        description="Each lane is registered in chunks of about this length along the track, so that an error that "
                    "changes along the lane (tilt, drift) gets its own correction.",
    )
    max_range_m: float = Field(
        8.0, gt=0, description="Only points this close to their sensor build the lane clouds (the far ones depend "
                               "most on heading and tilt).")
    voxel_m: float = Field(0.04, gt=0, description="Voxel edge of the lane clouds (open3d voxel_down_sample).")
    max_lane_distance_m: float = Field(
        3.0, gt=0, description="Lanes whose lines lie farther apart than this are not registered onto each other.")
    icp_distances_m: list[float] = Field(
        default_factory=lambda: [0.2, 0.1, 0.05],
        min_length=1,
        description="Point-to-plane ICP correspondence distances, coarse to fine (open3d registration_icp with a "
                    "Tukey loss of the same width); the first also bounds the overlap.",
    )
    icp_iterations: int = Field(20, ge=1, description="ICP iterations per correspondence distance.")
    normal_radius_m: float = Field(0.1, gt=0, description="Radius of the target normals of the point-to-plane ICP.")
    min_overlap_points: int = Field(2000, ge=10, description="A chunk with fewer points in the overlap is not used.")
    min_fitness: float = Field(
        0.3, ge=0, le=1, description="A registration whose open3d fitness (inlier share of the overlap) is below this "
                                     "is not used.")
    max_correction_m: float = Field(0.3, gt=0, description="A correction larger than this is not used (a wrong match).")
    max_correction_rad: float = Field(0.05, gt=0, description="A correction turning more than this is not used.")
    key_step: int = Field(2, ge=1, description="Every key_step-th key of a registered chunk gets a loop closure.")
    factor_sigma_m: float = Field(
        0.005, gt=0,
        description="Translation sigma of a cross-lane loop closure. Well below the camera-map prior's "
                    "(camera_prior_sigma_m): those priors are correlated within a lane and pull it back.",
    )
    factor_sigma_rad: float = Field(0.002, gt=0, description="Rotation sigma of a cross-lane loop closure.")
    kernel: Kernel = Field("huber", description="Robust kernel of the cross-lane loop closures.")
    kernel_k: float = Field(1.345, gt=0, description="Kernel width in sigmas.")
    iterations: int = Field(
        1, ge=1, le=5,
        description="Rounds of lane clouds -> registration -> fusion; each round registers the clouds of the "
                    "previous round's trajectory.",
    )


class GroundRefineConfig(BaseModel):
    """The trajectory's height, roll and pitch refined on the soil the lidars see (stages.trajectory.ground)."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(
        True,
        description="Refine z, roll and pitch of the final trajectory, continuous in time, on the soil every lidar "
                    "sees. Demo date 2018-05-04: the platform's 1-4 Hz shake (no sensor measures it at that rate) "
                    "left 0.29 deg roll/pitch error over 0.5 s, a 23-36 mm soil band and 699 plants found for 83; "
                    "refined, 0.024 deg and 86 for 83.",
    )
    knot_s: float = Field(
        0.025, gt=0,
        description="Knot spacing of the piecewise-linear correction; the refined trajectory is sampled at the knots "
                    "(a 4 Hz shake needs about 10 samples per period for linear interpolation to hold it).",
    )
    cell_m: float = Field(0.1, gt=0, description="Cell of the soil surface (median height per cell).")
    points_per_sweep: int = Field(400, ge=1, description="Points drawn from each 3-D sweep (at random, seeded).")
    points_per_scan: int = Field(40, ge=1, description="Points drawn from each 2-D scan.")
    min_range_m: float = Field(0.3, ge=0, description="Returns nearer than this (the platform) are not used.")
    max_range_m: float = Field(
        12.0, gt=0, description="Returns farther than this are not used (their cells are seen at grazing incidence "
                                "only, and their heights depend most on the heading).")
    max_base_height_m: float = Field(
        0.3, description="Only points at most this high in base_link are used: soil, not walls and roofs.")
    min_cell_points: int = Field(6, ge=1, description="A cell with fewer points gives no soil height.")
    max_cell_mad_m: float = Field(
        0.03, gt=0, description="A cell whose heights spread more than this (median absolute deviation) is not soil: "
                                "a post, a wall, a plant.")
    max_residual_m: float = Field(0.1, gt=0, description="Points farther than this off the soil surface are not used.")
    point_sigma_m: float = Field(0.015, gt=0, description="Height sigma of one point on the soil (range noise).")
    kernel_k: float = Field(1.345, gt=0, description="Huber kernel width in point sigmas.")
    irls_iterations: int = Field(3, ge=1, description="Reweighting rounds of the robust least squares.")
    smooth_sigma_m: float = Field(0.002, gt=0, description="Sigma of the second difference of dz between knots.")
    smooth_sigma_rad: float = Field(
        0.001, gt=0, description="Sigma of the second difference of droll and dpitch between knots (a 0.2 deg shake "
                                 "at 4 Hz has 0.0014 rad at 0.025 s knots).")
    prior_sigma_m: float = Field(0.05, gt=0, description="Sigma of the dz correction itself about 0.")
    prior_sigma_rad: float = Field(
        0.02, gt=0, description="Sigma of the droll and dpitch corrections about 0: holds what the points do not see.")
    max_correction_m: float = Field(0.15, gt=0, description="dz corrections are clipped to this.")
    max_correction_rad: float = Field(0.05, gt=0, description="droll and dpitch corrections are clipped to this.")
    iterations: int = Field(3, ge=1, le=10, description="Rounds of soil surface -> correction.")
    min_points: int = Field(2000, ge=10, description="With fewer usable points the trajectory is left as it is.")


class StructureSampleConfig(BaseModel):
    """The structure a lidar map is judged on (scale.py, structure.py): a subsample of every sweep and scan, the
    points standing above the soil."""

    model_config = ConfigDict(extra="forbid")

    points_per_sweep: int = Field(3000, ge=1, description="Points drawn from each 3-D sweep (at random, seeded).")
    points_per_scan: int = Field(100, ge=1, description="Points drawn from each 2-D scan.")
    min_range_m: float = Field(0.3, ge=0, description="Returns nearer than this (the platform) are not used.")
    max_range_m: float = Field(12.0, gt=0, description="Returns farther than this are not used.")
    max_base_height_m: float = Field(
        5.0, description="Only points at most this high in base_link are used (a roof adds nothing).")
    soil_cell_m: float = Field(0.25, gt=0, description="Cell of the soil height (a low percentile of its points).")
    soil_percentile: float = Field(20.0, gt=0, lt=100, description="The soil height of a cell: this percentile.")
    structure_height_m: float = Field(
        0.04, ge=0, description="Points at least this far above the soil are structure (plants, posts): the soil "
                                "and the beds run along the travel and do not blur with the scale.")


class StructureRefineConfig(StructureSampleConfig):
    """Horizontal position and heading refined on the structure the lidars see from several places (structure.py)."""

    enabled: bool = Field(
        True,
        description="Refine x, y and heading of the final trajectory on the plants and posts seen again and again "
                    "(after the ground refinement). 2018-05-04, same camera map: heading error 0.179 -> 0.152 deg "
                    "RMS, L-PC median 13.1 -> 11.1 mm (docs/design.md).",
    )
    knot_s: float = Field(1.0, gt=0, description="Knot spacing of the piecewise-linear correction (s).")
    points_per_sweep: int = Field(1000, ge=1, description="Points drawn from each 3-D sweep (at random, seeded).")
    neighbours: int = Field(12, ge=4, description="Neighbours of a point's plane (and, with nearest pairing, searched for its pair).")
    max_pair_m: float = Field(0.05, gt=0, description="A point's pair is at most this far from it.")
    pairing: Literal["tangential", "nearest"] = Field(
        "tangential",
        description="A point's pair: of the `pair_candidates` nearest points seen min_dt_s apart, the one nearest to "
                    "the line along its normal (tangential), or the nearest in 3-D (nearest, biased toward the "
                    "point's own side of the noise: 2018-05-04, heading 0.067 -> 0.057 deg RMS where tangential "
                    "gives 0.036; structure.py).",
    )
    pair_candidates: int = Field(64, ge=1, description="Candidates of a tangential pair (nearest in 3-D within reach).")
    min_dt_s: float = Field(
        1.0, gt=0, description="A point's pair was seen at least this long before or after it (one sweep's points "
                               "share its error).")
    max_normal_z: float = Field(
        0.8, gt=0, le=1, description="Points whose plane is flatter than this (|n_z| above it) are left out.")
    max_pairs: int = Field(300_000, ge=100, description="At most this many pairs per iteration (drawn at random).")
    point_sigma_m: float = Field(0.01, gt=0, description="Sigma of a pair's point-to-plane residual.")
    kernel_k: float = Field(1.345, gt=0, description="Huber kernel width in point sigmas.")
    irls_iterations: int = Field(3, ge=1, description="Reweighting rounds of the robust least squares.")
    smooth_sigma_m: float = Field(0.001, gt=0, description="Sigma of the second difference of dx, dy between knots.")
    smooth_sigma_rad: float = Field(0.0003, gt=0, description="Sigma of the second difference of dyaw between knots.")
    prior_sigma_m: float = Field(0.02, gt=0, description="Sigma of the dx, dy correction itself about 0.")
    prior_sigma_rad: float = Field(0.005, gt=0, description="Sigma of the dyaw correction itself about 0.")
    max_correction_m: float = Field(0.1, gt=0, description="dx, dy corrections are clipped to this.")
    max_correction_rad: float = Field(0.02, gt=0, description="dyaw corrections are clipped to this.")
    iterations: int = Field(4, ge=1, le=10, description="Rounds of pairing -> correction.")
    coarse_scale: float = Field(
        3.0, ge=1, description="The first round pairs within this many times max_pair_m, with as many times "
                               "point_sigma_m; the reach shrinks geometrically to max_pair_m by the last round.")
    min_pairs: int = Field(2000, ge=10, description="With fewer usable pairs the trajectory is left as it is.")


class ScaleConfig(StructureSampleConfig):
    """The camera map's metric scale measured by the lidar map's crispness (stages.trajectory.scale)."""

    enabled: bool = Field(
        True,
        description="When the trajectory is anchored on the camera map, rescale the anchors by the scale at which "
                    "the lidar points above the soil are crispest (fewest occupied voxels). The camera map's metric "
                    "scale is the wheel odometry's (demo season: 0.1-1.1 % off), and a plant seen by the spinning "
                    "lidar from 12 m behind and 12 m ahead is smeared along the travel by that fraction of 24 m. "
                    "Off: the kiss-icp travel of fusion.camera_scale_from_lidar (degenerate on a flat field).",
    )
    voxel_m: float = Field(0.02, gt=0, description="Voxel of the occupancy count (averaged over two grid offsets).")
    coarse_step: float = Field(0.0025, gt=0, description="Step of the scale search over 1 +- fusion.camera_scale_max_change.")
    fine_step: float = Field(0.00025, gt=0, description="Step of the refinement around the coarse minimum (then a parabola).")
    min_contrast: float = Field(
        0.02, ge=0, description="The occupancy 1 % of scale away from the minimum must exceed the minimum's by at "
                                "least this fraction; a flatter curve (too little structure) leaves the scale alone.")
    min_structure_points: int = Field(20_000, ge=1, description="With fewer structure points the scale is left alone.")
    across: bool = Field(
        True,
        description="Then stretch the finished trajectory across the lanes by the scale at which its lidar map is "
                    "crispest there (stages.trajectory.scale.crisp_lanes): the camera map's lane spacing is off on "
                    "its own (2018-05-04: lanes 1 and 3 17 mm too close after every refinement; found 1.0031), "
                    "which the along-track smear of the first search cannot see. The camera map moves into the "
                    "lidar map's frame by the first (similarity) scale alone.",
    )
    bend: bool = Field(
        True,
        description="Then bend the finished trajectory by the curvature along the lanes at which its lidar map is "
                    "crispest (crisp_lanes): a map bent as a whole, its heading turning steadily along every lane "
                    "(2018-05-04: 0.017 deg/m, the camera map's), is consistent with itself at short range, which "
                    "is all the lane registration and the structure refinement compare, but not across a plant "
                    "seen from 12 m ahead and from beside it.",
    )
    lanes_rounds: int = Field(
        2, ge=1, le=4, description="Rounds of the across and bend searches, each on the map the other corrected (a "
                                   "bend alone misleads the first across search: 0.9965 in the test scene).")
    bend_length_m: float = Field(
        10.0, gt=0, description="The bend is searched as (scale - 1) / bend_length_m rad/m: with the scale search's "
                                "steps, +-max_change / bend_length_m (0.005 rad/m) at 2.5e-5 rad/m.",
    )


class TrajectoryConfig(BaseModel):
    """The lidar trajectory: kiss-icp odometry, degeneracy, fusion with wheel odometry and GNSS, pushbroom assembly."""

    model_config = ConfigDict(extra="forbid")

    kiss_icp: dict[str, Any] = Field(
        default_factory=dict,
        description="kiss-icp 1.3 KISSConfig options passed through (data, mapping, registration, "
                    "adaptive_threshold); validated by building KISSConfig; mapping.voxel_size defaults to "
                    "data.max_range / 100 as in kiss-icp.",
    )
    deskew: Literal["kiss_icp", "farmmap", "none"] = Field(
        "kiss_icp",
        description="kiss_icp: kiss-icp deskews with its last delta (exact when the sweep span is the frame "
                    "period); farmmap: deskew.deskew with the velocity of the last delta over its elapsed time "
                    "(decimated streams); both reference the sweep's last firing time, where the pose is stamped; "
                    "none: points as fired, pose at the sweep time.",
    )
    degeneracy: DegeneracyConfig = Field(
        default_factory=DegeneracyConfig,
        description="Degenerate registration detection.",
    )
    fusion: FusionConfig = Field(default_factory=FusionConfig, description="The gtsam fusion graph.")
    pushbroom: PushbroomConfig = Field(default_factory=PushbroomConfig, description="2-D pushbroom assembly.")
    lanes: LanesConfig = Field(default_factory=LanesConfig, description="Cross-lane consistency of the lidar map.")
    ground_refine: GroundRefineConfig = Field(
        default_factory=GroundRefineConfig, description="Height, roll and pitch refined on the soil the lidars see.")
    structure_refine: StructureRefineConfig = Field(
        default_factory=StructureRefineConfig,
        description="Horizontal position and heading refined on the structure the lidars see from several places.")
    scale: ScaleConfig = Field(
        default_factory=ScaleConfig, description="The camera map's metric scale from the lidar map's crispness.")

    @field_validator("kiss_icp")
    @classmethod
    def _kiss_icp_is_kiss_config(cls, value: dict[str, Any]) -> dict[str, Any]:
        try:
            kiss_config(value)
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        return value
