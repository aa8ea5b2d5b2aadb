"""The general point cloud (G-PC) of seed 001 §2.3: down-sampling, outliers, SMRF ground split, normals.

Modules: config (GpcConfig), ground (SMRF ground split, GroundModel), build
(Gpc, build_gpc), evaluate (ground precision/recall, reference matching), io
(PLY, LAZ in UTM, picture; the artefact layer calls them).
"""

from stages.gpc.build import (
    N_SECTORS,
    Gpc,
    build_gpc,
    estimate_up_normals,
    view_sectors,
    voxel_down_sample_sides,
    voxel_for_fraction,
)
from stages.gpc.config import SEED_KEPT_FRACTION, GpcConfig
from stages.gpc.ground import GroundModel, split_ground

__all__ = [
    "N_SECTORS",
    "SEED_KEPT_FRACTION",
    "Gpc",
    "GpcConfig",
    "GroundModel",
    "build_gpc",
    "estimate_up_normals",
    "split_ground",
    "view_sectors",
    "voxel_down_sample_sides",
    "voxel_for_fraction",
]
