"""Config of keyframe selection (stages.keyframes)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class KeyframesConfig(BaseModel):
    """Keyframes are chosen by sharpness and by parallax to the previous keyframe, never by a fixed step."""

    model_config = ConfigDict(extra="forbid")

    analysis_width_px: int = Field(
        320, ge=80, description="Frames are downscaled to this width for the sharpness and flow measures (speed)."
    )
    blur_window: int = Field(
        15, ge=3, description="Number of recent frames whose median sharpness is the reference for blur rejection."
    )
    blur_ratio: float = Field(
        0.6, gt=0, lt=1, description="A frame is blurred when its sharpness is below this fraction of the recent median."
    )
    min_sharpness: float = Field(
        15.0, ge=0, description="Absolute floor of the variance of the Laplacian (analysis scale); below it a frame is blurred or blank."
    )
    min_parallax_px: float = Field(
        18.0, gt=0, description="Median feature displacement (in pixels of a 640 px wide frame) since the previous keyframe that makes a new keyframe."
    )
    min_overlap: float = Field(
        0.6, gt=0, lt=1, description="A new keyframe is taken before the fraction of the previous keyframe's features still tracked drops below this."
    )
    max_features: int = Field(400, ge=20, description="Corners tracked from each keyframe (Shi-Tomasi).")
    min_features: int = Field(
        30, ge=5, description="A frame with fewer trackable corners than this is textureless and is not a keyframe."
    )
    max_gap_s: float | None = Field(
        None, gt=0, description="If set, a sharp frame is taken as keyframe when this many seconds passed since the last one."
    )
