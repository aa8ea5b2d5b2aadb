"""SfM stage: keyframes -> metric, georegistered COLMAP model with pycolmap 4.2.1 (issue 3 items 2-3).

features.py (SIFT, sequential + GNSS-spatial / vocab-tree matching), mapper.py
(incremental or global mapper, initial pair by baseline), tiles.py (tiles and
their Sim3 merge), reconstruct.py (the stage function), sim3.py (robust Sim3),
georegister.py (GNSS Sim3, odometry scale), drift.py (scale drift
corrected with odometry), io.py (sfm/ model, keyframes.csv),
run.py (the adapter a workflow calls).

pycolmap 4.2.1's _core exports its own (zlib-ng) deflate/inflate symbols; if it
is the first to load the system libz, libz binds to them and every later PNG
or zlib write in the process (cv2.imwrite, PIL, zlib.compress) aborts with
"free(): invalid pointer". Loading Python's zlib first avoids it, so this
package imports zlib before anything imports pycolmap.
"""

import zlib  # noqa: F401  (must precede pycolmap: see above)

from stages.sfm.config import SfmConfig
from stages.sfm.drift import correct_scale_drift
from stages.sfm.errors import SfmError
from stages.sfm.georegister import GeoregResult, georegister, not_georegistered, odometry_scale
from stages.sfm.io import Keyframes, KeyframePose, keyframe_poses, keyframe_rows, read_keyframes, write_model
from stages.sfm.reconstruct import SfmModel, SfmPlan, model_stats, naive_reconstruction, reconstruct
from stages.sfm.run import SfmRun, keyframe_priors, run_sfm, scale_and_georegister
from stages.sfm.sim3 import RobustFit, Similarity, robust_sim3, umeyama
from stages.sfm.tiles import merge_tiles, split_tiles

__all__ = [
    "GeoregResult", "KeyframePose", "Keyframes", "RobustFit", "SfmConfig", "SfmError", "SfmModel", "SfmRun",
    "Similarity", "correct_scale_drift", "georegister", "keyframe_poses", "keyframe_rows", "merge_tiles", "model_stats",
    "keyframe_priors", "naive_reconstruction", "not_georegistered", "odometry_scale", "read_keyframes", "reconstruct",
    "robust_sim3", "run_sfm", "scale_and_georegister", "SfmPlan", "split_tiles", "umeyama", "write_model",
]
