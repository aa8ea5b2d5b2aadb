"""Relocalisation stage: a query image -> its camera pose in the camera map (issue 3 item 6).

Follows hloc's localisation pipeline (retrieval -> local matches -> 2-D/3-D
correspondences -> absolute pose) on pycolmap's CPU SIFT: config (RelocConfig),
features (SIFT from the SfM database or re-extracted; the query's), retrieval
(VLAD / thumbnail global descriptors, GNSS-gated top-k), index (RelocIndex,
build_reloc_index, save_index, load_index), localize (Relocalizer,
localize_image, RelocResult, yaw_deg), run (the adapter a workflow calls:
run_reloc_index, config_for_map).
"""

import zlib  # noqa: F401  (must precede pycolmap: see stages/sfm/__init__.py)

from stages.reloc.config import RelocConfig
from stages.reloc.errors import RelocError
from stages.reloc.index import RelocIndex, build_reloc_index, load_index, moved_index, save_index
from stages.reloc.localize import (Relocalizer, RelocResult, localize_features_in_order, localize_image,
                                  localize_in_order, query_camera, yaw_deg)
from stages.reloc.run import RelocIndexRun, config_for_map, run_reloc_index

__all__ = [
    "RelocConfig", "RelocError", "RelocIndex", "RelocIndexRun", "RelocResult", "Relocalizer", "build_reloc_index",
    "config_for_map", "load_index", "localize_features_in_order", "localize_image", "localize_in_order", "moved_index", "query_camera",
    "run_reloc_index", "save_index", "yaw_deg",
]
