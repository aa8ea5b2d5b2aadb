"""Config of the relocalisation stage (stages.reloc): one model, pycolmap's option structs wrapped.

As in stages.sfm.config (CONVENTIONS §8), pycolmap option structs are passed
through as override dicts and validated by building the struct from them:
`pycolmap.FeatureExtractionOptions` (map and query SIFT),
`pycolmap.AbsolutePoseEstimationOptions` and `pycolmap.AbsolutePoseRefinementOptions`.
"""

from __future__ import annotations

from typing import Any, Literal

import pycolmap
from pydantic import BaseModel, ConfigDict, Field, field_validator

from stages.sfm.config import merge_dicts

OPTION_STRUCTS: dict[str, type] = {
    "extraction_options": pycolmap.FeatureExtractionOptions,
    "query_extraction_options": pycolmap.FeatureExtractionOptions,
    "estimation_options": pycolmap.AbsolutePoseEstimationOptions,
    "refinement_options": pycolmap.AbsolutePoseRefinementOptions,
}


class RelocConfig(BaseModel):
    """Query image -> camera pose in the camera map: retrieval, SIFT 2-D/3-D matches, absolute pose (hloc localize)."""

    model_config = ConfigDict(extra="forbid")

    # --- SIFT (pycolmap.FeatureExtractor on the CPU) ---
    extraction_options: dict[str, Any] = Field(
        default_factory=dict, description="Overrides of pycolmap.FeatureExtractionOptions for the keyframes when the index "
        "re-extracts them (no SfM database): use the SfmConfig.extraction_options the map was built with."
    )
    max_num_features: int = Field(
        default=4096, ge=100, description="SIFT features per keyframe when re-extracting (SfmConfig.max_num_features)."
    )
    query_extraction_options: dict[str, Any] = Field(
        default_factory=lambda: {"sift": {"first_octave": 1}}, description="Overrides of "
        "pycolmap.FeatureExtractionOptions for the query, merged over extraction_options. The default detects on the "
        "half-resolution image: ~5x faster than first_octave 0 at 640x480 (the 6 fps latency budget), about half the "
        "inliers (~100 on the walk benchmark), same accuracy. {} matches the query at the keyframes' settings."
    )
    query_max_num_features: int = Field(default=2048, ge=50, description="SIFT features kept per query image.")
    # --- retrieval ---
    global_descriptor: Literal["vlad", "thumbnail"] = Field(
        default="vlad", description="Keyframe retrieval descriptor. vlad: VLAD over the SIFT descriptors with a vocabulary "
        "fitted on the map (scikit-learn MiniBatchKMeans); thumbnail: normalised grayscale thumbnail + gradient histograms, "
        "as good on same-camera queries but it breaks when the query camera's field of view differs (recall@5 0.5 for "
        "640x480 crops on the walk benchmark, VLAD 1.0)."
    )
    vlad_clusters: int = Field(
        default=32, ge=2, le=256, description="VLAD vocabulary size (descriptor = clusters x 128 floats per keyframe); "
        "on the walk benchmark 8/16/32/64 gave recall@1 0.50/0.80/0.96/0.98 for 640x480 crops of the 848x480 keyframes."
    )
    thumbnail_size_px: tuple[int, int] = Field(
        default=(32, 24), description="Thumbnail descriptor: (width, height) the grayscale image is reduced to."
    )
    num_retrieved: int = Field(
        default=8, ge=1, description="Keyframes retrieved per query and matched (hloc's top-k). 8, not 5: on the full "
        "demo date 2018-06-15 the station at the survey's end (S22) ranked its own keyframes 7th, behind the survey's "
        "start (the same rows from the same side), and was lost at 5 (17 matches); at 8 it has 101 inliers.",
    )
    prior_radius_m: float = Field(
        default=10.0, gt=0, description="With a prior position (GNSS): only keyframes whose centre lies within this "
        "horizontal distance are retrieved, and a pose farther than this from the prior is rejected (repeating rows)."
    )
    # --- matching ---
    ratio: float = Field(
        default=0.8, gt=0, le=1, description="Lowe ratio test: nearest / second nearest descriptor distance, per keyframe."
    )
    # --- absolute pose (pycolmap.estimate_and_refine_absolute_pose) ---
    max_error_px: float = Field(
        default=4.0, gt=0, description="RANSAC reprojection threshold (px), estimation_options.ransac.max_error. 4, not 8 "
        "(until 2026-12-24): at 8 px a few wrong matches 4-8 px off joined the inliers and pulled the refined pose; "
        "2018-05-15 S07 (past the row end, facing the shed across bare soil) was 9.0 mm off the map's keyframes there, "
        "at 4 px 1.2 mm. The other 109 queries of the five demo dates moved by at most 0.5 mm (worst 3.1 -> 2.6 mm)."
    )
    min_inliers: int = Field(default=30, ge=6, description="A pose with fewer 2-D/3-D inliers is rejected (ok False).")
    min_inlier_ratio: float = Field(
        default=0.2, ge=0, le=1, description="A pose whose inliers are a smaller fraction of the matches is rejected."
    )
    estimation_options: dict[str, Any] = Field(
        default_factory=dict, description="Overrides of pycolmap.AbsolutePoseEstimationOptions "
        "(e.g. {'ransac': {'max_num_trials': 2000}}); max_error_px and random_seed are applied over them."
    )
    refinement_options: dict[str, Any] = Field(
        default_factory=dict, description="Overrides of pycolmap.AbsolutePoseRefinementOptions (focal and distortion stay fixed)."
    )
    # --- runtime ---
    num_threads: int = Field(default=2, ge=1, description="Threads for keyframe SIFT extraction (one query image is one thread).")
    blas_threads: int | None = Field(
        default=1, ge=1, description="BLAS threads while a query is localised (threadpoolctl, restored after). 1: on 2 "
        "shared cores, OpenBLAS workers spinning between the small matrix products stole the core SIFT runs on and "
        "doubled the latency (walk benchmark p50 142 -> 66 ms). None: leave the process setting."
    )
    random_seed: int = Field(default=0, ge=0, description="Seed of the VLAD k-means and of pycolmap's RANSAC.")

    @field_validator(*OPTION_STRUCTS)
    @classmethod
    def _valid_pycolmap_options(cls, value: dict[str, Any], info: Any) -> dict[str, Any]:
        try:
            OPTION_STRUCTS[info.field_name](value)
        except (AttributeError, TypeError, ValueError) as exc:
            struct = OPTION_STRUCTS[info.field_name].__name__
            raise ValueError(f"{info.field_name}: not a valid pycolmap.{struct} option ({exc})") from None
        return value

    def sift_options(self, query: bool) -> pycolmap.FeatureExtractionOptions:
        """pycolmap.FeatureExtractionOptions of the keyframes (query False) or of the query (CPU, this many threads)."""
        over = merge_dicts(self.extraction_options, self.query_extraction_options) if query else self.extraction_options
        options = pycolmap.FeatureExtractionOptions(over)
        options.use_gpu = False
        options.num_threads = self.num_threads
        options.sift.max_num_features = self.query_max_num_features if query else self.max_num_features
        return options

    def pose_options(self) -> tuple[pycolmap.AbsolutePoseEstimationOptions, pycolmap.AbsolutePoseRefinementOptions]:
        """The estimation (threshold, seed applied) and refinement options of pycolmap.estimate_and_refine_absolute_pose."""
        estimation = pycolmap.AbsolutePoseEstimationOptions(self.estimation_options)
        estimation.ransac.max_error = self.max_error_px
        estimation.ransac.random_seed = self.random_seed
        refinement = pycolmap.AbsolutePoseRefinementOptions(self.refinement_options)
        return estimation, refinement
