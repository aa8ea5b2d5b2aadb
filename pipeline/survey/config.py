"""Thresholds of survey validation (`validate_survey`), composed into the root config."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class ValidateConfig(BaseModel):
    """How strict `validate_survey` is about GNSS, lidar and rig values."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    max_jump_m: float = Field(
        default=100.0,
        gt=0,
        description=(
            "Largest geodesic distance in metres allowed between two consecutive GNSS fixes; "
            "a longer jump is a re-acquisition glitch and an error (see jump_check_max_gap_s)."
        ),
    )
    jump_check_max_gap_s: float = Field(
        default=10.0,
        gt=0,
        description=(
            "The jump check applies to consecutive fixes at most this many seconds apart; across a "
            "longer dropout the platform may have moved far, and only the speed check applies."
        ),
    )
    max_speed_mps: float = Field(
        default=50.0,
        gt=0,
        description="Largest speed in m/s implied by two consecutive GNSS fixes; faster is an error.",
    )
    speed_check_min_distance_m: float = Field(
        default=5.0,
        ge=0,
        description=(
            "Steps shorter than this many metres are never speed errors: at high fix rates the "
            "receiver's noise alone implies large speeds over tiny time steps."
        ),
    )
    max_nan_fraction: float = Field(
        default=0.5,
        ge=0,
        le=1,
        description=(
            "Largest fraction of NaN points in one lidar sweep; organised clouds pad missing returns "
            "with NaN, but a sweep that is mostly NaN is broken. A sweep that is all NaN is always an error."
        ),
    )
    quaternion_norm_tol: float = Field(
        default=1e-3,
        gt=0,
        description="How far |q| of a rig.yaml or ground-truth quaternion may be from 1 (it is then normalised).",
    )
    max_problems_per_file: int = Field(
        default=20,
        ge=1,
        description="Problems reported per file before the rest are summarised in one line.",
    )
