"""Config of L-PC localisation against the G-PC (stages.lpc; seed 001 §2.3, §3.2.2, §3.3)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class LpcConfig(BaseModel):
    """Global registration (FPFH + RANSAC, gated by the initial guess when there is one), ICP, verification."""

    model_config = ConfigDict(extra="forbid")

    max_range_m: float = Field(
        12.0, gt=0,
        description="L-PC points farther than this horizontally from the local origin are left out before "
        "registration, and the G-PC is cropped to the same disc around the guess (grown by the gate and "
        "crop_margin_m): a 30 m spinning-lidar sweep would otherwise pull in the whole field (FPFH over millions of "
        "G-PC points, minutes per query), and its far rings are the sparsest and noisiest part.",
    )
    voxel_m: float = Field(
        0.03, gt=0, description="The L-PC is down-sampled to this voxel (open3d voxel_down_sample) before the ICP."
    )
    normal_radius_m: float = Field(
        0.06, gt=0, description="Radius of the hybrid KD-tree search for the L-PC normals (point-to-plane ICP)."
    )
    feature_voxel_m: float = Field(
        0.08,
        gt=0,
        description="Keypoints of the global registration: both clouds voxel down-sampled to this (seed 001 §3.2.2 "
        "extracts key points; a voxel grid gives evenly spread ones).",
    )
    fpfh_radius_m: float = Field(
        0.3, gt=0, description="Radius of the FPFH descriptors (open3d compute_fpfh_feature), about 4 keypoint voxels."
    )
    fpfh_normal_radius_m: float = Field(0.16, gt=0, description="Normal radius of the keypoint clouds for FPFH.")
    ransac_distance_m: float = Field(
        0.12, gt=0, description="RANSAC inlier distance of the feature matches (1.5 keypoint voxels)."
    )
    ransac_iterations: int = Field(200_000, ge=1, description="RANSAC iterations (open3d RANSACConvergenceCriteria).")
    ransac_confidence: float = Field(0.999, gt=0, lt=1, description="RANSAC early-stop confidence.")
    seed: int = Field(0, description="Seed of open3d's random generator, so a localisation is repeatable.")
    gate_radius_m: float = Field(
        0.5,
        gt=0,
        description="With an initial guess (GNSS, odometry), a feature match is kept only if it moves the keypoint by "
        "less than this from where the guess puts it, and the final pose must lie within this (horizontally) of the "
        "guess. Must be below the row spacing: repeating rows make anything further ambiguous (ARCHITECTURE.md).",
    )
    gate_yaw_deg: float = Field(
        10.0, gt=0, description="The final pose's heading must lie within this of the initial guess's."
    )
    crop_margin_m: float = Field(
        0.3, ge=0, description="The G-PC is cropped to the guessed L-PC footprint grown by the gate and this margin."
    )
    icp_method: Literal["point_to_plane", "gicp"] = Field(
        "point_to_plane",
        description="Fine registration: open3d registration_icp with point-to-plane estimation (G-PC normals) or "
        "registration_generalized_icp.",
    )
    icp_distances_m: list[float] = Field(
        [0.2, 0.1, 0.05],
        min_length=1,
        description="Coarse-to-fine ICP: one run per max correspondence distance, each from the previous result. "
        "It stops at 5 cm: a single sweep's few points above the soil are all that fixes the pose along the row, "
        "and a finer last run (1.5 cm) drops those still a few cm off, so the along-row error stays (full demo "
        "dates 2018-05-04 / 06-15 / 07-08, median / max mm: 11.4 / 50.0, 7.3 / 28.4, 6.1 / 19.3 with "
        "[0.15, 0.06, 0.03, 0.015]; 9.7 / 41.3, 6.9 / 26.3, 5.3 / 20.2 with these).",
    )
    icp_iterations: int = Field(60, ge=1, description="ICP iterations per distance (ICPConvergenceCriteria).")
    surface_radius_m: float = Field(
        0.1,
        ge=0,
        description="The ICP registers on the G-PC's surface, not its points (the verification still judges against "
        "the points as measured): each G-PC point is moved along its normal onto the mean of its nearest "
        "surface_neighbours within this radius "
        "(register.smooth_surface; 0: the raw points). Each G-PC point carries about 4 mm of noise along its "
        "normal, so the nearest point's plane jumps by millimetres from one point to the next, and on bare soil, "
        "whose gentle relief is all that fixes the pose along the ground, those jumps made local minima 5-15 mm "
        "from the truth that the ICP settled in, each start in its own (2018-05-04 S14 and S15). On the surface the "
        "ICP ends at one answer from every start (docs/design.md, 'The L-PC on the G-PC's surface').",
    )
    surface_neighbours: int = Field(
        64, ge=2, description="At most this many nearest G-PC points, within surface_radius_m, make a point's surface."
    )
    structure_height_m: float = Field(
        0.05,
        ge=0,
        description="L-PC points this far above the G-PC's ground model are structure (plants, posts): their fit "
        "decides between rows, since the ground of a neighbouring row fits as well as the true one.",
    )
    verify_distance_m: float = Field(
        0.02, gt=0, description="A point is an inlier of the verification when a G-PC point lies within this."
    )
    min_fitness: float = Field(0.8, gt=0, le=1, description="Verification: inlier fraction of all L-PC points.")
    min_structure_fitness: float = Field(
        0.7, gt=0, le=1, description="Verification: inlier fraction of the L-PC structure points."
    )
    min_structure_points: int = Field(
        200,
        ge=0,
        description="Below this many structure points (a stretch of bare soil) the answer counts as verified on the "
        "ground alone: flagged in the reason, with structure_fitness NaN, and not tracked as the L-PC grows.",
    )
    structure_test_min_points: int = Field(
        20,
        ge=1,
        description="The structure test applies from this many structure points, fewer than min_structure_points. "
        "2018-05-04 S02, one sweep with 31 structure points: an answer 505 mm off fitted the soil (fitness 0.92) "
        "but only 3 % of its structure points. The right answers of the bare-soil stations' single sweeps "
        "(22-32 structure points) fit 86-100 % of theirs.",
    )
    max_rmse_m: float = Field(
        0.01, gt=0, description="Verification: RMSE of the inliers' point-to-plane residuals (about 3x the range noise)."
    )
