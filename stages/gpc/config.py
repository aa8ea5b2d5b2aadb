"""Config of the general point cloud stage (stages.gpc; seed 001 §2.3, §3.2.1).

Defaults are for a ground robot's lidar survey of a vegetable field (points a
centimetre or less apart, plants 10-60 cm wide on raised beds). The airborne
ISPRS samples need the SMRF paper's own values instead:
`GpcConfig(ground_cell_m=1.0, ground_window_m=18.0, ground_slope=0.15,
ground_threshold_m=0.5, ground_scale=1.25)` (Pingel et al. 2013, PDAL defaults).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

SEED_KEPT_FRACTION: float = 524_313 / 2_361_060  # 0.222: seed 001 §3.2.2, Fig. 8 (the "22 %" down-sample)


class GpcConfig(BaseModel):
    """Down-sampling, outlier removal, SMRF ground split and normals of the G-PC."""

    model_config = ConfigDict(extra="forbid")

    voxel_size_m: float = Field(
        0.0235,
        gt=0,
        description="Edge of the open3d voxel grid (voxel_down_sample keeps one averaged point per occupied voxel). "
        "0.0235 m keeps 22 % of the points of the test field (1 cm raw spacing on the ground), the seed's 22 % "
        "(2,361,060 -> 524,313 points); the kept fraction is measured and reported on every run.",
    )
    target_kept_fraction: float | None = Field(
        None,
        gt=0,
        le=1,
        description="If set, voxel_size_m is ignored and the voxel edge is found by bisection so that this fraction "
        f"of the points is kept (e.g. {SEED_KEPT_FRACTION:.4f} for the seed's 22 %); useful when the density varies.",
    )
    outlier_method: Literal["statistical", "radius", "none"] = Field(
        "radius",
        description="Local-density outlier removal (seed 001 §2.3): open3d remove_radius_outlier (fewer than "
        "outlier_min_points within outlier_radius_m) or remove_statistical_outlier (mean k-NN distance beyond "
        "mean + std_ratio * std of the whole cloud). On the test field the radius filter removes 1310 of 1313 "
        "isolated outliers (0.1 % of the clean points); the statistical one, whose global statistics mix the dense "
        "near side and the sparse far side of the plants, lets 70-106 through.",
    )
    outlier_nb_neighbors: int = Field(20, ge=2, description="k of the statistical outlier filter.")
    outlier_std_ratio: float = Field(
        2.5, gt=0, description="A point is an outlier when its mean k-NN distance exceeds mean + this * std."
    )
    outlier_radius_m: float = Field(0.06, gt=0, description="Radius of the radius outlier filter (about 2.5 voxels).")
    outlier_min_points: int = Field(4, ge=1, description="Neighbours within outlier_radius_m needed to keep a point.")
    ground_cell_m: float = Field(
        0.05, gt=0, description="SMRF raster cell: the minimum surface and the ground model (DEM) use this cell size."
    )
    ground_window_m: float = Field(
        0.5,
        gt=0,
        description="Largest opening radius of the progressive morphological filter; objects narrower than twice "
        "this are removed (plants up to 1 m wide, touching pairs across the row included).",
    )
    ground_slope: float = Field(
        0.15,
        gt=0,
        description="SMRF slope tolerance (rise over run): a cell dropping more than slope * radius at an opening "
        "step is an object (SMRF's 15 %). Steeper terrain is kept as long as the opening lowers it gradually (raised beds with "
        "65 % flanks pass); domed plants whose rim sits a few cm up need it this low.",
    )
    ground_threshold_m: float = Field(
        0.025, gt=0, description="SMRF elevation threshold: a point within this of the DEM (plus the slope term) is ground."
    )
    ground_scale: float = Field(
        1.25,
        ge=0,
        description="SMRF slope scaling: the threshold grows by this times the local DEM slope (rise/run) times "
        "the cell, i.e. the height change across this many cells (the paper's 1.25 with its 1 m cells).",
    )
    ground_low_outlier_slope: float = Field(
        5.0,
        gt=0,
        description="Low outliers (below-ground returns): cells of the inverted minimum surface that a 1-cell opening "
        "lowers by more than this * cell, as in SMRF (500 %); their points are never ground.",
    )
    normal_radius_m: float = Field(
        0.06, gt=0, description="Radius of the hybrid KD-tree search of open3d estimate_normals (seed 001 §2.3.1)."
    )
    normal_max_nn: int = Field(30, ge=3, description="At most this many neighbours per normal (hybrid KD-tree search).")
    sensors: list[str] = Field(
        default_factory=list,
        description="The sensors (rig.yaml names) whose sweeps build the G-PC; empty: every lidar. The trajectory "
        "keeps its own sensors whatever this says. One lidar kind alone on the demo rig: [lidar_top] (the 3-D "
        "lidar) or [lidar_left, lidar_centre, lidar_right] (the 2-D scanners); also a way round a failed sensor.",
    )
    view_sectors: bool = Field(
        True,
        description="Keep, for each G-PC point, the view azimuth sectors it was seen from (ground.npz 'sides', a "
        "bit per 22.5 deg: build.view_sectors): the plants stage learns from them how far a plant's centre leans "
        "towards the side it was seen from, and corrects the plants seen from one side only "
        "(PlantsConfig.lean_correction).",
    )
