"""Config of the mn-scaled mesh occupancy grid stage (stages.grid; seed 000 §III.B-C)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class GridConfig(BaseModel):
    """Ground plane, grid axes, path rasterisation and extent of the mesh grid.

    The cell sizes themselves come from the field config (`FieldConfig.cell_sizes_m`).
    """

    model_config = ConfigDict(extra="forbid")

    plane_ransac_iterations: int = Field(
        200, ge=1, description="RANSAC trials (3-point planes) for the ground plane fit to the keyframe positions."
    )
    plane_inlier_m: float = Field(
        0.10,
        gt=0,
        description="A keyframe is a plane inlier when its distance to the plane is below this; keyframes are "
        "captured at a near-constant height (seed 000 §III.B assumption 2), so this is the height jitter.",
    )
    plane_seed: int = Field(0, description="Seed of the RANSAC sampler, so a rebuild gives the same plane.")
    plane_min_spread_m: float = Field(
        1.0,
        ge=0,
        description="When the keyframes spread less than this across their main direction (one straight lane), "
        "the plane's tilt is unobservable and the ENU up is used as the normal.",
    )
    max_tilt_deg: float = Field(
        20.0,
        gt=0,
        le=90,
        description="A fitted ground normal further than this from ENU up is refused (poses not gravity aligned).",
    )
    col_axis_azimuth_deg: float | None = Field(
        None,
        description="Azimuth of col_axis, degrees clockwise from ENU north (true north at the field origin). "
        "None: the principal direction of travel (distance-weighted PCA of the headings, folded modulo 180 deg).",
    )
    max_bridge_m: float = Field(
        3.0,
        gt=0,
        description="Consecutive keyframes further apart than this are not joined (a relocalisation jump or a "
        "break in the survey); only their own cells become accessible.",
    )
    max_bridge_s: float | None = Field(
        None, gt=0, description="If set, consecutive keyframes further apart in time than this are not joined either."
    )
    robot_half_width_m: float = Field(
        0.0,
        ge=0,
        description="Cells whose centre lies within this of the centre of a crossed cell become accessible too "
        "(0: the seed's rule, only cells the path crosses).",
    )
    margin_m: float = Field(
        1.0, ge=0, description="Inaccessible border kept around the path's bounding box (in grid axes), metres."
    )
    origin_step_m: float = Field(
        1.2,
        gt=0,
        description="origin_xy is snapped down to a multiple of this along both grid axes, so grids whose cell "
        "sizes divide it (0.3 and 0.6 m) share cell boundaries: a 0.6 m cell is exactly 2x2 0.3 m cells.",
    )
