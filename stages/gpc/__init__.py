"""The general point cloud (G-PC) of seed 001 §2.3: down-sampling, outliers, SMRF ground split, normals.

Modules: config (GpcConfig), ground (SMRF ground split, GroundModel), build
(Gpc, build_gpc), evaluate (ground precision/recall, reference matching), io
(PLY, LAZ in UTM, picture; the artefact layer calls them).
"""

from stages.gpc.build import Gpc, build_gpc, estimate_up_normals, voxel_for_fraction
from stages.gpc.config import SEED_KEPT_FRACTION, GpcConfig
from stages.gpc.ground import GroundModel, split_ground

__all__ = [
    "SEED_KEPT_FRACTION",
    "Gpc",
    "GpcConfig",
    "GroundModel",
    "build_gpc",
    "estimate_up_normals",
    "split_ground",
    "voxel_for_fraction",
]
