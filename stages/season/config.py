"""Config of the seasonal merge (stages.season; issue 5 items 2-3): registration, pose graph, plant tracks."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

Kernel = Literal["cauchy", "huber", "tukey", "none"]


class RegistrationConfig(BaseModel):
    """Cross-date registration of plant centres (and static structure points) by a yaw x translation vote, then ICP."""

    model_config = ConfigDict(extra="forbid")

    max_offset_m: float = Field(
        7.0, gt=0,
        description="Largest horizontal offset searched between two dates' frames: each date carries its own GNSS "
                    "bias (standard GNSS up to ~3 m), so two dates can differ by the sum of two biases.",
    )
    max_yaw_rad: float = Field(
        0.05, ge=0,
        description="Largest yaw searched between two dates' frames (georegistration heading error).",
    )
    vote_cell_m: float = Field(
        0.05, gt=0,
        description="Translation histogram cell of the vote; the yaw step is chosen so that a half step moves the "
                    "farthest plant by half a cell.",
    )
    max_yaw_steps: int = Field(
        201, ge=1, description="Cap on the yaw steps of the vote (bounds the cost of big fields).",
    )
    max_vote_points: int = Field(
        1500, ge=10,
        description="The new date's points that vote are a seeded subset of at most this many (cost linear in it).",
    )
    candidates: int = Field(
        8, ge=2,
        description="Distinct vote peaks refined by ICP; the best and the runner-up decide ambiguity.",
    )
    distinct_m: float = Field(
        0.10, gt=0,
        description="Two alignments are distinct when they place the new points this far apart (RMS); it must be "
                    "below the plant spacing so a one-plant shift along the row counts as an alternative.",
    )
    inlier_m: float = Field(
        0.02, gt=0,
        description="A plant pair is an inlier when its centres lie this close after alignment (mutual nearest "
                    "neighbours); centres are measured to ~1 cm and do not move as plants grow.",
    )
    icp_iterations: int = Field(30, ge=1, description="ICP iterations at most per refined candidate.")
    icp_kernel_m: float = Field(
        0.01, gt=0, description="Cauchy width of the ICP weights on pair distances (robust refinement).",
    )
    structure_weight: float = Field(
        1.0, ge=0,
        description="Weight of a static structure point (a post) against one plant centre in the vote, the score and "
                    "the fit. Posts' centres agree between two full demo dates to 1-3 cm, as plant centres do: at 5 the "
                    "six posts outweighed the 51 plant pairs (consistency 2.24 -> 2.36 cm), at 1 it is 2.22 cm. "
                    "A periodic row is still decided by posts: the ambiguity test counts structure pairs "
                    "(min_structure_margin), whatever their weight.",
    )
    min_points: int = Field(6, ge=3, description="Either date with fewer plant centres than this is refused.")
    min_inliers: int = Field(8, ge=3, description="Refused when the best alignment has fewer inliers.")
    min_inlier_fraction: float = Field(
        0.3, gt=0, le=1,
        description="Refused when the inliers are fewer than this part of the smaller set (plants die and are "
                    "replanted, but most survive between two dates).",
    )
    max_ambiguity_ratio: float = Field(
        0.6, gt=0, lt=1,
        description="Refused as ambiguous when the best distinct alternative matches at least this part of the "
                    "best's plants (a periodic row shifted by one plant matches almost as many as the truth).",
    )
    min_structure_margin: int = Field(
        2, ge=1,
        description="An ambiguous plant alignment is still accepted when the best matches this many more static "
                    "structure points than the runner-up (the structure tells a periodic row's shifts apart).",
    )
    max_rms_m: float = Field(0.03, gt=0, description="Refused when the inliers' RMS distance exceeds this.")
    min_tilt_spread_m: float = Field(
        0.5, gt=0,
        description="With 3-D centres, roll and pitch are fitted only when the inliers spread at least this much "
                    "(1-sigma) along their minor horizontal axis; a single row gives only the height offset.",
    )
    sigma_floor_m: float = Field(
        0.002, gt=0,
        description="Added (in quadrature) to the fit's translation sigma: correlated errors the residuals miss.",
    )
    sigma_floor_rad: float = Field(1e-4, gt=0, description="Added (in quadrature) to the fit's rotation sigmas.")
    unobserved_sigma_m: float = Field(
        10.0, gt=0, description="Sigma of z when the centres are 2-D (the registration says nothing about it).",
    )
    unobserved_sigma_rad: float = Field(
        1.0, gt=0, description="Sigma of roll and pitch when the centres are 2-D or collinear.",
    )


class PoseGraphConfig(BaseModel):
    """The seasonal gtsam pose graph: keyframes, odometry between-factors, GNSS priors, cross-date factors, LM."""

    model_config = ConfigDict(extra="forbid")

    keyframe_spacing_m: float = Field(
        1.0, gt=0, description="A date's trajectory is subsampled to a pose every this many metres travelled.",
    )
    keyframe_yaw_rad: float = Field(
        0.2, gt=0, description="... or whenever the heading turned this much (headland turns keep their shape).",
    )
    odometry_sigma_m: float = Field(0.005, gt=0, description="Translation sigma of a keyframe increment, floor.")
    odometry_sigma_per_m: float = Field(
        0.005, ge=0, description="Translation sigma added per metre of the increment (the date's own drift).",
    )
    odometry_sigma_rad: float = Field(5e-4, gt=0, description="Heading sigma of a keyframe increment, floor.")
    odometry_sigma_rad_per_m: float = Field(2e-4, ge=0, description="Heading sigma added per metre of the increment.")
    odometry_sigma_z_m: float = Field(0.01, gt=0, description="Vertical sigma of a keyframe increment.")
    odometry_sigma_roll_pitch_rad: float = Field(0.002, gt=0, description="Roll and pitch sigma of an increment.")
    gnss_max_dt_s: float = Field(
        0.5, gt=0, description="A keyframe takes the fix nearest in time within this; keyframes without one get none.",
    )
    gnss_effective_fixes: int = Field(
        10, ge=1,
        description="A date's GNSS bias is correlated along its survey: its fixes together weigh as this many "
                    "independent ones (each sigma scaled by sqrt(n_fixes / this)), so a long date does not pull the "
                    "common frame more than a short one and the marginals stay honest.",
    )
    gnss_kernel: Kernel = Field(
        "huber", description="Robust kernel on GNSS priors: convex, since every date starts a bias away from the mean.",
    )
    gnss_kernel_k: float = Field(1.345, gt=0, description="GNSS kernel width in sigmas.")
    cross_kernel: Kernel = Field(
        "cauchy", description="Robust kernel on cross-date factors: redescending, so a wrong match loses its pull.",
    )
    cross_kernel_k: float = Field(3.0, gt=0, description="Cross-date kernel width in sigmas.")
    outlier_sigmas: float = Field(
        5.0, gt=0,
        description="A cross-date factor whose final Mahalanobis residual exceeds this is reported as outlier.",
    )
    consensus_m: float = Field(
        0.10, gt=0,
        description="Initial guess of a date: the candidate (earlier date's pose composed with a cross-date "
                    "constraint) agreeing within this with the most others, so an outlier does not seed LM.",
    )
    level_sigma_rad: float = Field(
        0.1, gt=0, description="Weak prior holding each date's first keyframe level about its own roll and pitch.",
    )
    gauge_sigma_m: float = Field(
        0.1, gt=0,
        description="Without any GNSS, the first date's first keyframe is held at its own pose this tightly.",
    )
    gauge_sigma_rad: float = Field(0.01, gt=0, description="... and its heading this tightly (radians).")
    max_iterations: int = Field(100, ge=1, description="Levenberg-Marquardt iterations at most.")
    relative_error_tol: float = Field(
        1e-10, gt=0, description="Levenberg-Marquardt relative error decrease that stops it.",
    )


class TrackConfig(BaseModel):
    """Plant identity across dates: gated assignment of corrected centres to the season's plants."""

    model_config = ConfigDict(extra="forbid")

    max_match_m: float = Field(
        0.10, gt=0,
        description="A centre further than this from every plant of the season is a new plant (centres do not move; "
                    "plants stand 0.3 m apart or more).",
    )
    min_radius_ratio: float = Field(
        0.5, gt=0, lt=1,
        description="A match whose radius is below this part of the plant's last radius is a replant in the same "
                    "spot: the old plant is retired and the new one gets a new id (plants grow, seedlings are small).",
    )
    id_prefix: str = Field(
        "p", min_length=1, description="Plant ids are this prefix and a 4+ digit number, never reused.",
    )


class VisualConfig(BaseModel):
    """Cross-date constraints from the new date's keyframes relocalised in the previous map (season/visual.py)."""

    model_config = ConfigDict(extra="forbid")

    max_keyframes: int = Field(
        40, ge=3, description="At most this many of the new date's keyframes, spread evenly, are relocalised.",
    )
    min_pairs: int = Field(6, ge=3, description="Fewer relocalised keyframes agreeing on one transform: no constraint.")
    inlier_threshold_m: float = Field(
        0.10, gt=0, description="RANSAC inlier distance of a relocalised camera centre to the fitted transform.",
    )
    max_scale_error: float = Field(
        0.03, gt=0, description="Both maps are metric: a fitted scale further than this from one refuses the constraint.",
    )
    min_sigma_m: float = Field(
        0.02, gt=0, description="Floor of the constraint's translation sigma (relocalisation errors of one survey are "
                                "correlated, so the pairs are not counted as independent).",
    )
    per_keyframe: bool = Field(
        True, description="One constraint per agreeing keyframe (season/visual.py visual_constraints) instead of one "
                          "rigid transform put at the keyframes' centre: the date's correction is fitted on ties "
                          "spread along the survey (2018-05-04 answered from 2018-05-15's keyframes: query error "
                          "median 0.82 -> 0.55 cm, max 2.28 -> 1.89 cm, 30 cm success 0.909 -> 1.0).",
    )
    per_keyframe_sigma_m: float = Field(
        0.02, gt=0, description="Translation sigma of one keyframe's constraint (its relocalisation error; 5 mm "
                                "gave the same figures).")
    per_keyframe_sigma_rad: float = Field(
        0.005, gt=0, description="Rotation sigma of one keyframe's constraint (its relocalisation error).")


class StructureConfig(BaseModel):
    """Static structure of a date's G-PC for the cross-date registration (season/structure.py): thin upright things."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(True, description="Give the registration the posts found in each date's G-PC.")
    min_height_m: float = Field(
        0.7, gt=0, description="Points at least this high above the ground model (above the tallest crops).",
    )
    max_height_m: float = Field(2.0, gt=0, description="... and at most this high.")
    eps_m: float = Field(0.15, gt=0, description="DBSCAN neighbourhood of those points, horizontally.")
    min_points: int = Field(10, ge=3, description="DBSCAN core size; smaller clusters are noise.")
    max_radius_m: float = Field(
        0.3, gt=0, description="A cluster whose minimum enclosing circle is wider is a wall or a tree, not a post.",
    )


class SeasonConfig(BaseModel):
    """The seasonal merge: cross-date registration, the gtsam season graph and plant tracks."""

    model_config = ConfigDict(extra="forbid")

    register_against: int | None = Field(
        None, ge=1,
        description="A new date is registered to this many of the latest earlier dates (None: all of them; a "
                    "season has 5-10 dates and every pair is one more check on the others).",
    )
    registration: RegistrationConfig = Field(default_factory=RegistrationConfig, description="Cross-date registration.")
    graph: PoseGraphConfig = Field(default_factory=PoseGraphConfig, description="The season pose graph.")
    tracks: TrackConfig = Field(default_factory=TrackConfig, description="Plant ids across dates.")
    visual: VisualConfig = Field(default_factory=VisualConfig, description="Cross-date constraints from relocalisation.")
    structure: StructureConfig = Field(default_factory=StructureConfig, description="Posts of the G-PC as anchors.")
    warp: bool = Field(
        True,
        description="A date's relocalisation index and keyframes enter the merged map bent as the season graph bent "
                    "its keyframes (stages.season.warp: each keyframe by the graph's correction at its time, each "
                    "3-D point by its observers'); False: moved by the date's rigid correction alone. Three demo "
                    "dates (2018-05-04, 05-15, 07-08): merged-map query error max 6.54 / 2.10 / 0.24 cm rigid, "
                    "0.62 / 0.43 / 0.19 cm warped. Grids, the G-PC and plants move rigidly.",
    )
