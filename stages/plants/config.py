"""Config of plant detection (stages.plants; seed 001 §2.2.2, §3.1)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class PlantsConfig(BaseModel):
    """Clustering of the G-PC's non-ground points into plants and the measures of each plant."""

    model_config = ConfigDict(extra="forbid")

    min_height_m: float = Field(
        0.03,
        ge=0,
        description="Non-ground points lower than this above the soil level are ignored (soil clods, the ground "
        "split's residue); the floor of the threshold, which noise_sigmas raises on a noisy soil band.",
    )
    noise_sigmas: float = Field(
        2.5,
        ge=0,
        description="Non-ground points lower than this many soil-noise sigmas above the soil level are soil: the "
        "threshold is max(min_height_m, noise_sigmas * sigma), sigma measured on the soil band's lower half "
        "(detect.soil_model).",
    )
    grow_sigmas: float = Field(
        1.5,
        ge=0,
        description="A detected plant is grown by the non-ground points at least this many soil-noise sigmas above "
        "the soil (its lower leaves, under the detection threshold) chained to it; >= noise_sigmas: no growth.",
    )
    grow_max_m: float = Field(
        0.05, ge=0, description="Growth reaches at most this far outside the detected plant's circle (0: no growth)."
    )
    max_height_m: float = Field(
        1.0,
        gt=0,
        description="Clusters taller than this are not crops (marker posts, walls, trees); the seed's crops stay "
        "under 0.5 m.",
    )
    max_path_distance_m: float = Field(
        3.0,
        gt=0,
        description="Clusters farther than this from the surveyed path are not plants of the map: a row crop is "
        "driven lane by lane, so every plant stands within a row spacing or so of the path, and what lies beyond "
        "is seen only from afar at grazing incidence (a shed's foot, the field's edge).",
    )
    max_ground_slope: float = Field(
        0.7,
        gt=0,
        description="Clusters where the ground model is steeper than this (rise over run; 0.7 = 35 deg) are not "
        "plants: banks (a ditch's), where a lower-envelope ground model cuts through the soil. Raised beds' flanks "
        "are far gentler.",
    )
    soil_cell_m: float = Field(
        0.5,
        gt=0,
        description="Cell of the soil level: the median height over the ground model of all points in the cell "
        "(a DEM that is a lower envelope lies under the noisy soil band). Larger than a plant, so that plants hold "
        "a minority of a cell's points.",
    )
    soil_ring_gap_m: float = Field(
        0.03, ge=0, description="A plant's ground level is the soil in a ring starting this far outside its radius."
    )
    soil_ring_width_m: float = Field(
        0.12, gt=0, description="Width of that ring (points inside other plants are left out)."
    )
    max_height_to_radius: float = Field(
        6.0,
        gt=0,
        description="Clusters taller than this many times their radius are not plants (marker posts, poles, the "
        "ends of walls); a young bean seen only above the soil band measures up to ~3.5.",
    )
    slender_min_height_m: float = Field(
        0.15,
        ge=0,
        description="max_height_to_radius judges only clusters at least this tall: a post or a wall's end stands "
        "tall, while a young plant seen by one lidar kind alone can measure a sliver's radius (2018-05-04, the "
        "3-D lidar alone: 6-7 cm tall beans at 1 cm).",
    )
    cluster_eps_m: float = Field(
        0.05,
        gt=0,
        description="DBSCAN (scikit-learn) neighbourhood radius on the points' xy: points closer than this chain into "
        "one connected group; touching plants end up in one group and are split afterwards.",
    )
    cluster_min_samples: int = Field(5, ge=1, description="DBSCAN min_samples: core points need this many neighbours.")
    merge_spacing_fraction: float = Field(
        0.5,
        ge=0,
        lt=1,
        description="Detected plants closer than this fraction of the median nearest-neighbour distance are one "
        "plant (a lobe split off a large one); 0: only plants whose circles hold each other's centre are merged.",
    )
    merge_lobe_radius_fraction: float = Field(
        0.4,
        ge=0,
        lt=1,
        description="A detected plant whose circle overlaps a neighbour's whose R is more than 1 / this its own is a lobe "
        "of that neighbour, and joins it (2018-07-08 with the 3-D lidar alone: 29 points, R 8.7 cm, 31 cm from a "
        "plant of R 28 cm, whose true R is 34 cm); 0: no such rule. Touching plants of a row are of about one size.",
    )
    merge_lobe_contact_m: float = Field(
        0.1,
        ge=0,
        description="A lobe (merge_lobe_radius_fraction) also joins a neighbour whose circle it does not overlap when "
        "their points come this close (twice cluster_eps_m): a plant seen by one lidar kind alone can measure its R "
        "a few cm short (2018-06-15, the 3-D lidar alone: three leaf fragments of 8-16 points, R 1-2.5 cm, 1-4 cm "
        "outside the circles of the plants they hang from, 0-5.1 cm from their points); 0: circles only.",
    )
    min_plant_points: int = Field(
        7,
        ge=1,
        description="Groups (and final plants) with fewer points above the detection threshold are dropped (a young "
        "plant in a thick soil band shows ~10 at a 2.35 cm voxel; on 2018-05-04 a 6 cm tall one, in a soil band "
        "whose threshold was 5.1 cm, showed 7: missed at 8, and no date gained a false plant at 7).",
    )
    min_plant_radius_m: float = Field(
        0.01,
        gt=0,
        description="A plant's footprint (its points above the detection threshold) must hold a disc of at least "
        "this radius (its distance-transform peak) to seed a plant; min_radius_m judges the grown plant.",
    )
    min_radius_m: float = Field(
        0.005,
        gt=0,
        description="Plants whose measured radius R (after growth, before the voxel's share) is smaller are specks "
        "of noise. A young plant seen by one lidar kind alone can measure 1 cm (2018-05-04: the 3-D lidar sees 6-7 cm "
        "beans 1 m from its path only at their tops); at 2 cm, 21 of its 83 plants were dropped.",
    )
    footprint_cell_m: float = Field(
        0.01, gt=0, description="Raster cell of a group's footprint (its points' xy), on which the plants are counted."
    )
    footprint_closing_m: float = Field(
        0.04,
        ge=0,
        description="Radius of the binary closing that joins the footprint between sparse points (the far side of a "
        "plant seen by a side-looking lidar) before its holes are filled.",
    )
    neck_ratio: float = Field(
        0.8,
        gt=0,
        lt=1,
        description="Two footprint peaks are one plant when the footprint between them stays at least this fraction "
        "as wide (inscribed radius) as at the smaller peak; touching plants have a narrow neck.",
    )
    min_plant_spacing_m: float = Field(
        0.12, gt=0, description="Footprint peaks closer than this are always the same plant (the sowing distance floor)."
    )
    height_seed_spacing_m: float = Field(
        0.25,
        ge=0,
        description="A maximum of the canopy's height at least this far from every other seed is a plant's seed "
        "too (a plant between two larger ones it overlaps has no inscribed-radius peak of its own: "
        "detect._height_peaks); 0: the footprint's peaks alone.",
    )
    height_seed_sigma_m: float = Field(
        0.06, gt=0, description="Gaussian smoothing of the canopy height raster before its maxima are taken."
    )
    split_method: Literal["power", "kmeans"] = Field(
        "power",
        description="How the points of touching plants are shared out once k is known: 'power' = power diagram of "
        "the footprint's peak discs (radical axis), 'kmeans' = the seed's K-means started at the peaks.",
    )
    refine_iterations: int = Field(
        1,
        ge=0,
        description="'power' split: rounds of re-measuring each plant's enclosing circle and re-assigning the points "
        "by the power diagram of those circles.",
    )
    centre_method: Literal["upper", "balanced", "circle", "centroid", "top"] = Field(
        "upper",
        description="Plant centre: 'circle' = centre of the minimum enclosing circle of the points' xy (unbiased by "
        "one-sided sampling, see detect.py), 'centroid' = mean xy of the points (the seed's K-means centroid), "
        "'top' = mean xy of the highest 10 % of the points, 'balanced' = the centroid where the surveyed path "
        "passes on both sides and the row is not seen clearly more from one side (no one-sided sampling to lean "
        "it, while an irregular outline moves the circle's centre), the circle elsewhere and without a path. R is "
        "the enclosing circle's for 'circle' and 'balanced'. 'upper' (the default) = mean xy of the plant's points "
        "at or above the `upper_quantile` of their heights: a plant's upper part (a cabbage's head and inner "
        "leaves, a bean's upper nodes) stands over its stem, while its outer, lower leaves spread and droop "
        "irregularly and move both the circle and the centroid (full demo season, median centre error with the "
        "circle/centroid 'balanced' -> 'upper': see detect.py); R is the enclosing circle's.",
    )
    upper_quantile: float = Field(
        0.5, ge=0, lt=1, description="'upper': the centre is the mean xy of the points at or above this quantile of "
        "the plant's point heights.",
    )
    balanced_reach_m: float = Field(
        2.0, gt=0, description="'balanced': the surveyed path within this of the plant decides its sides."
    )
    balanced_max_resultant: float = Field(
        0.3, ge=0, le=1,
        description="'balanced': the path passes on both sides of the plant when the mean of the unit vectors from "
        "it to those path points is at most this long (a lane on one side only: about 0.6 or more).",
    )
    balanced_max_imbalance: float = Field(
        0.1, ge=0, le=0.5,
        description="'balanced': and the row is not seen clearly more from one side: the median over its plants of "
        "the fraction of a plant's points on one side of its circle centre (across the row) within this of one "
        "half (demo dates' rows: up to 0.1 off; a row seen from one side only: far more).",
    )
    balanced_min_row_plants: int = Field(5, ge=1, description="'balanced': rows of fewer plants keep the circle.")
    lean_correction: bool = Field(
        True,
        description="'upper', with a G-PC that kept its points' view sectors (GpcConfig.view_sectors): correct the lean of "
        "each centre across the row towards the side it was seen from (detect.view_lean). A plant seen from both "
        "sides gets the middle of its two one-sided centres; one seen from one side only (an outer row) is moved "
        "back by the lean the two-sided plants of the same map show (2018-07-08: the outer rows leaned 0.8 and 1.4 cm "
        "towards their lane).",
    )
    lean_min_two_sided: float = Field(
        0.15,
        gt=0,
        le=0.5,
        description="A plant is seen from both sides when at least this share of its upper points was seen from each.",
    )
    lean_min_plants: int = Field(
        5, ge=1, description="Fewer plants seen from both sides than this: no lean is measured and none corrected."
    )
    axis_fallback: bool = Field(
        True,
        description="With lean_correction, where the view sectors show no lean (or the G-PC kept none): measure each "
        "row's lean from the plants' shape instead (detect.axis_lean: each plant's axis of revolution does not "
        "lean towards its viewer). The demo rig's 3-D lidar alone sees the plants only from 4 m or more and its "
        "sides measure none: 2018-06-15 1.16 -> 0.79 cm, 2018-07-08 1.24 -> 0.78 cm.",
    )
    axis_quantile: float = Field(
        0.4, ge=0, lt=1, description="axis_lean: the axis of revolution is fitted to the points at or above this "
        "quantile of the plant's point heights (its upper part: the outer, lower leaves droop irregularly).",
    )
    axis_weight: float = Field(
        0.5, ge=0, le=1, description="axis_lean: the centre is this blend of the axis and the upper centre with its "
        "row's lean taken out (0: that upper centre alone).",
    )
    trim_points: int = Field(
        8,
        ge=0,
        description="Enclosing circle: up to this many points on the circle are peeled off, the one whose removal "
        "shrinks it most first (geometry.trimmed_enclosing_circle): robust to that many stray points.",
    )
    trim_m: float = Field(
        0.0,
        ge=0,
        description="Peeling stops once removing the next point would shrink the circle by no more than this.",
    )
    height_core_fraction: float = Field(
        0.75,
        gt=0,
        le=1,
        description="The plant top is taken among the points within this fraction of R from the centre: the overlap "
        "with a touching neighbour lies outside it, and the neighbour's edge may be taller.",
    )
    top_quantile: float = Field(
        0.995, gt=0.5, le=1, description="Plant top = this quantile of its points' z (robust to a stray point)."
    )
    radius_voxel_fraction: float = Field(
        0.5,
        ge=0,
        le=1,
        description="R is grown by this fraction of the G-PC's voxel: a voxel grid keeps the centroid of the points "
        "in each voxel, so the outermost points of a plant lie inside its outline, up to a voxel (the demo "
        "season, 2.35 cm voxels: R came out 0.9-1.5 cm small on every date, and 2.1 cm with the 3-D lidar alone).",
    )
    radius_quantile: float = Field(
        1.0,
        gt=0.5,
        le=1,
        description="Radius = this quantile of the points' horizontal distance to the centre (1.0: the enveloping "
        "cylinder of the seed, the maximum).",
    )
    min_row_plants: int = Field(
        3,
        ge=0,
        description="Where the map holds at least two rows of this many plants, detections in a row of fewer (a gap "
        "wider than row_gap_m across from every other plant) are not crop plants and are dropped, counted as "
        "n_off_row_dropped (2018-06-15: the soil band's top on a lane, 1 m from either row); 0 or 1: no such rule.",
    )
    row_gap_m: float = Field(
        0.25,
        gt=0,
        description="Ordering: plant centres whose across-row coordinates are separated by a gap wider than this lie "
        "in different rows.",
    )
