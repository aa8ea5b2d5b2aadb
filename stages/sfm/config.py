"""Config of the SfM stage (stages.sfm): one model, pycolmap's own option structs wrapped.

CONVENTIONS.md §8: pycolmap's option structs are passed through as dicts, not
re-declared. Each `*_options` dict is validated by building the pycolmap struct
from it (`pycolmap.IncrementalPipelineOptions(d)` and so on), so an unknown or
mistyped option is a config error naming the key. The dicts are *overrides*:
farmmap's defaults (`FORWARD_MOTION_MAPPER_DEFAULTS`, chosen for ground robots
driving along rows) are merged under them, pycolmap's defaults under those.
Settings this stage derives itself (threads, intrinsics refinement, image
subsets, initial pair) are applied after the overrides.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import pycolmap
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

# ARCHITECTURE "Hard cases": driving along a row is forward motion with little
# parallax. COLMAP's defaults reject every initial pair whose baseline lies
# within 18 deg of the optical axis (init_max_forward_motion 0.95) and ask for a
# 16 deg median triangulation angle; along a row neither ever holds, and what is
# left are bogus pairs (turns, homographies). The initial pair is picked by
# baseline instead (reconstruct.py), so these two gates are opened.
FORWARD_MOTION_MAPPER_DEFAULTS: dict[str, Any] = {
    "mapper": {"init_max_forward_motion": 1.0, "init_min_tri_angle": 4.0},
    # Global bundle adjustment when the model has grown by 50 % (COLMAP: 10 %). Local BA refines every new image
    # anyway; at 10 % the global BAs made mapping grow as n^1.4-1.6 (a 160 s survey took 440 s). At 50 %, with
    # 201 and 399 keyframes (80 s and 160 s surveys): 124 s and 240 s (slope 0.96 wall, 1.02 CPU), keyframe
    # RMSE 0.54 and 1.64 cm (the 405-keyframe demo date had 1.9 cm at 10 %).
    "ba_global_frames_ratio": 1.5,
    "ba_global_points_ratio": 1.5,
}

OPTION_STRUCTS: dict[str, type] = {
    "extraction_options": pycolmap.FeatureExtractionOptions,
    "matching_options": pycolmap.FeatureMatchingOptions,
    "verification_options": pycolmap.TwoViewGeometryOptions,
    "incremental_options": pycolmap.IncrementalPipelineOptions,
    "global_options": pycolmap.GlobalPipelineOptions,
}


def merge_dicts(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """Recursive dict merge: `over` wins, nested dicts are merged key by key."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge_dicts(out[key], value)
        else:
            out[key] = value
    return out


def build_options(kind: str, overrides: dict[str, Any]) -> Any:
    """The pycolmap struct of `kind` (a key of OPTION_STRUCTS) with `overrides` applied."""
    struct = OPTION_STRUCTS[kind]
    base = FORWARD_MOTION_MAPPER_DEFAULTS if kind == "incremental_options" else {}
    return struct(merge_dicts(base, overrides))


class SfmConfig(BaseModel):
    """Keyframes -> metric, georegistered SfM with pycolmap (features, sequential+loop matching, mapper, tiles, GNSS)."""

    model_config = ConfigDict(extra="forbid")

    # --- features (pycolmap.extract_features, SIFT on the CPU) ---
    max_num_features: int = Field(
        default=4096, ge=100, description="SIFT features per keyframe (4096 suits 640x480; sets extraction_options.sift.max_num_features)."
    )
    max_image_size_px: int | None = Field(
        default=None, ge=200, description="If set, features are extracted on keyframes downscaled to this longer side; "
        "keypoints are rescaled to full resolution by pycolmap, so the camera stays at full resolution."
    )
    camera_model_uncalibrated: Literal["SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV"] = Field(
        default="SIMPLE_RADIAL", description="COLMAP camera model when no calibration is given (one shared camera, always refined)."
    )
    focal_length_factor: float | None = Field(
        default=None, gt=0.1, lt=10.0, description="Without calibration: initial focal = factor * max(width, height) px, an initial "
        "guess that the mapper estimates (not a prior). None: EXIF focal if the images carry it, else COLMAP's 1.2."
    )
    refine_intrinsics: bool | None = Field(
        default=None, description="Refine focal length and distortion in bundle adjustment. None: False when a calibration is "
        "given (it is trusted), True without one. The principal point is never refined."
    )
    min_keypoints: int = Field(
        default=100, ge=10, description="A keyframe with fewer SIFT keypoints is blank or textureless (reported, not matched)."
    )
    # --- matching (pycolmap.match_sequential / match_spatial / vocab tree loop detection) ---
    sequential_overlap: int = Field(
        default=10, ge=1, description="Each keyframe is matched to this many following keyframes (name order = capture order)."
    )
    quadratic_overlap: bool = Field(
        default=False, description="Also match keyframes at quadratic index steps 2^k (COLMAP's quadratic_overlap)."
    )
    spatial_max_distance_m: float = Field(
        default=10.0, gt=0, description="GNSS loop closure: keyframes whose GNSS positions (ENU) are closer than this are matched."
    )
    spatial_max_num_neighbors: int = Field(
        default=20, ge=1, description="GNSS loop closure: at most this many nearest keyframes are matched to each keyframe."
    )
    spatial_ignore_z: bool = Field(default=True, description="GNSS loop closure: horizontal distance only (GNSS heights are noisy).")
    loop_min_num_inliers: int = Field(
        default=30, ge=15, description="Loop-closure pairs (spatial / vocab tree) need this many verified inliers: crop rows "
        "repeat, so loop pairs are held to a stricter bar than sequential ones."
    )
    vocab_tree_path: Path | None = Field(
        default=None, description="COLMAP vocabulary tree file for visual loop detection when there is no GNSS. pycolmap cannot "
        "download one offline; without it (and without GNSS) matching is sequential only."
    )
    loop_detection_period: int = Field(default=10, ge=1, description="Vocab-tree loop detection runs on every N-th keyframe.")
    loop_detection_num_images: int = Field(
        default=30, ge=1, description="Vocab-tree loop detection: most similar keyframes retrieved per query."
    )
    # --- mapper (pycolmap.incremental_mapping / global_mapping) ---
    mapper: Literal["incremental", "global"] = Field(
        default="incremental", description="incremental: COLMAP's mapper; global: GLOMAP (pycolmap.global_mapping)."
    )
    init_pair_by_baseline: bool = Field(
        default=True, description="Incremental mapper, with a calibration: hand it the well-matched pairs that pass COLMAP's "
        "initial-pair gates, widest baseline (median triangulation angle) first, instead of COLMAP's most-matches "
        "search, which stays the fallback. Without calibration the angles are not trusted and COLMAP searches."
    )
    init_pair_trials: int = Field(default=3, ge=1, description="Initial pairs tried (widest baseline first) before COLMAP's own search.")
    min_model_keyframes: int = Field(
        default=3, ge=2, description="A model with fewer registered keyframes is no model (SfmError)."
    )
    extraction_options: dict[str, Any] = Field(
        default_factory=dict, description="Overrides of pycolmap.FeatureExtractionOptions (e.g. {'sift': {'peak_threshold': 0.004}})."
    )
    matching_options: dict[str, Any] = Field(
        default_factory=dict, description="Overrides of pycolmap.FeatureMatchingOptions (e.g. {'sift': {'max_ratio': 0.8}})."
    )
    verification_options: dict[str, Any] = Field(
        default_factory=dict, description="Overrides of pycolmap.TwoViewGeometryOptions for sequential pairs."
    )
    incremental_options: dict[str, Any] = Field(
        default_factory=dict, description="Overrides of pycolmap.IncrementalPipelineOptions, merged over "
        "FORWARD_MOTION_MAPPER_DEFAULTS (e.g. {'mapper': {'init_min_tri_angle': 8.0}})."
    )
    global_options: dict[str, Any] = Field(
        default_factory=dict, description="Overrides of pycolmap.GlobalPipelineOptions (mapper: global)."
    )
    # --- tiles ---
    tile_keyframes: int = Field(
        default=600, ge=4, description="Long surveys are reconstructed in tiles of this many consecutive keyframes. "
        "Each seam costs accuracy (demo date, 405 keyframes: two tiles of 218 gave keyframe RMSE 3.9 cm with a 7 cm "
        "step at the seam, one tile 1.9 cm, and one tile was faster: 312 s mapping vs 240 s + 81 s merge), so a tile "
        "is as long as the mapper's cost allows."
    )
    tile_overlap: int = Field(
        default=30, ge=3, description="Keyframes shared by consecutive tiles; their camera centres give the merging Sim3."
    )
    tile_merge_max_error: float = Field(
        default=0.05, gt=0, description="Merge Sim3 inlier threshold, as a fraction of the shared centres' RMS spread."
    )
    tile_merge_bundle_adjustment: bool = Field(
        default=True, description="After merging tiles, retriangulate from the database and run one global bundle adjustment."
    )
    # --- georegistration ---
    gnss_inlier_sigmas: float = Field(
        default=4.0, gt=0, description="A keyframe is a georegistration inlier when its 3-D residual is below this many GNSS "
        "sigmas (per-axis sigma; 4 keeps 99.9 % of Gaussian 3-D errors, GNSS jumps of metres are rejected)."
    )
    gnss_default_sigma_m: float = Field(
        default=2.5, gt=0, description="GNSS 1-sigma (m) used where the receiver reports none (NaN)."
    )
    gnss_max_gap_s: float = Field(
        default=1.0, gt=0, description="A keyframe farther than this in time from a GNSS fix gets no GNSS position (dropouts)."
    )
    scale_source: Literal["auto", "gnss", "odometry"] = Field(
        default="auto", description="Where the georegistered model's metric scale comes from. gnss: the free Sim3 scale to "
        "GNSS. odometry: wheel-odometry distances between keyframes (GNSS then fits rotation and translation only). auto: "
        "odometry when the survey has it, else GNSS. A slowly varying GNSS bias is correlated along the track, and a free "
        "scale absorbs it (e.g. 19 % on the 15 m demo field with standard GNSS), while odometry is metric to ~1 %."
    )
    drift_correction: bool = Field(
        default=True, description="With wheel odometry: correct the SfM model's scale drift along the track (stages.sfm.drift): "
        "the local odometry / SfM distance ratio over a window of keyframes, relative to the global one, rescales the steps "
        "between keyframes and the points with them."
    )
    drift_window_keyframes: int = Field(
        default=40, ge=3, description="Drift correction: keyframe segments in the moving window of the local scale."
    )
    drift_max_correction: float = Field(
        default=0.15, gt=0, lt=0.5, description="Drift correction: the local correction factor is clipped to 1 +- this."
    )
    georeg_ransac_iterations: int = Field(default=500, ge=10, description="RANSAC minimal-set trials of the robust Sim3.")
    georeg_min_inliers: int = Field(
        default=3, ge=3, description="Fewer georegistration inliers than this: not georegistered (warning, model unscaled)."
    )
    level_prior: Literal["auto", "always", "never"] = Field(
        default="auto", description="Fix the rotation about the worst-determined axis so the cameras' x axes are level (ground "
        "robot, no roll). auto: when GNSS alone leaves it uncertain (e.g. a straight row: centres on a line)."
    )
    max_rotation_uncertainty_deg: float = Field(
        default=2.0, gt=0, description="level_prior auto: used when GNSS leaves a rotation axis more uncertain than this (1 sigma)."
    )
    max_level_disagreement_deg: float = Field(
        default=5.0, gt=0, description="level_prior auto: also used when the GNSS fit tilts the cameras' up (no roll, "
        "level travel) more than this from ENU up: slowly wandering GNSS height bias tilts small fields far beyond "
        "the white-noise rotation uncertainty, while fields are rarely sloped this much."
    )
    # --- runtime ---
    num_threads: int = Field(default=2, ge=1, description="Threads for pycolmap extraction, matching and bundle "
                             "adjustment when not `deterministic`.")
    deterministic: bool = Field(
        default=True,
        description="Run pycolmap on one thread, so that one survey gives one camera map. With threads, extraction "
        "numbers the images in the order they finish (neighbouring keyframes swapped ids between two runs) and "
        "matching and mapping are not deterministic either: the same survey gave camera maps whose lidar maps "
        "localised the L-PC at 5.1 / 15.5 and 6.6 / 18.6 mm (2018-05-04). Cost on the quick preset's survey: "
        "sfm_plan 9.9 -> 14.1 s, the map 25 -> 29 s.",
    )
    random_seed: int = Field(default=0, ge=0, description="Seed of pycolmap's RANSAC and of the georegistration RANSAC.")

    @property
    def threads(self) -> int:
        """Threads for pycolmap's extraction, matching, mapping and bundle adjustment: 1 when `deterministic`."""
        return 1 if self.deterministic else self.num_threads

    @field_validator(*OPTION_STRUCTS)
    @classmethod
    def _valid_pycolmap_options(cls, value: dict[str, Any], info: Any) -> dict[str, Any]:
        try:
            build_options(info.field_name, value)
        except (AttributeError, TypeError, ValueError) as exc:
            struct = OPTION_STRUCTS[info.field_name].__name__
            raise ValueError(f"{info.field_name}: not a valid pycolmap.{struct} option ({exc})") from None
        return value

    @model_validator(mode="after")
    def _tiles_overlap(self) -> SfmConfig:
        if self.tile_overlap >= self.tile_keyframes:
            raise ValueError(f"tile_overlap ({self.tile_overlap}) must be smaller than tile_keyframes ({self.tile_keyframes})")
        if self.vocab_tree_path is not None and not self.vocab_tree_path.is_file():
            raise ValueError(f"vocab_tree_path: {self.vocab_tree_path} is not a file")
        return self
