"""SIFT features and matching into a COLMAP database (pycolmap 4.2.1).

Follows COLMAP's own sequence of calls (hloc `reconstruction.py` does the same):
`pycolmap.extract_features` with one shared camera (CameraMode.SINGLE) on the CPU,
then `pycolmap.match_sequential` over the keyframes in capture order and, for
loop closures, `pycolmap.match_spatial` on GNSS pose priors in ENU (written with
`Database.write_pose_prior`) or vocabulary-tree loop detection inside the
sequential matcher. Never exhaustive: cost grows linearly with the survey
(ARCHITECTURE "Scale"); loop pairs are held to `loop_min_num_inliers` because
crop rows repeat.

Intrinsics from a calibration (OpenCV conventions) map to COLMAP models as:
no coefficients -> PINHOLE; k1 k2 p1 p2 -> OPENCV; k1 k2 p1 p2 k3 -> OPENCV when
k3 == 0, else FULL_OPENCV (k4 = k5 = k6 = 0); 8 coefficients (rational) ->
FULL_OPENCV; when the intrinsics are refined and the pixels square with no
tangential terms, RADIAL (one focal). COLMAP puts pixel centres at +0.5 (OpenCV
at 0), so cx, cy gain 0.5; keyframes of another size but the same aspect ratio
scale K.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pycolmap
from numpy.typing import NDArray
from PIL import Image

from pipeline.types import Calibration
from stages.sfm.config import SfmConfig, build_options
from stages.sfm.errors import SfmError


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) of an image file, read from its header."""
    try:
        with Image.open(path) as im:
            return int(im.size[0]), int(im.size[1])
    except (OSError, ValueError) as exc:
        raise SfmError(f"{path}: cannot read keyframe image ({exc})") from None


def colmap_camera(calibration: Calibration, width: int, height: int, refine: bool = False) -> tuple[str, list[float]]:
    """COLMAP camera model name and params for an OpenCV calibration, at keyframe size width x height.

    With `refine` and square pixels (fx == fy to 1e-3) and no tangential or
    higher terms, the single-focal RADIAL model (f, cx, cy, k1, k2) is used:
    refining fx and fy apart is ill-posed on short surveys (3 photos gave
    fx/fy = 1.46 with PINHOLE).
    """
    sx, sy = width / calibration.width, height / calibration.height
    if abs(sx - sy) > 1e-3 * max(sx, sy):
        raise SfmError(f"keyframes are {width}x{height} but the calibration is {calibration.width}x{calibration.height}: "
                       "different aspect ratio, K cannot be scaled")
    fx, fy = calibration.fx * sx, calibration.fy * sy
    cx, cy = (calibration.cx + 0.5) * sx, (calibration.cy + 0.5) * sy  # COLMAP: pixel centres at +0.5
    d = [float(v) for v in np.asarray(calibration.dist, dtype=np.float64).ravel()]
    if refine and abs(fx - fy) <= 1e-3 * fx and not any(d[2:]):
        return "RADIAL", [0.5 * (fx + fy), cx, cy, *(d + [0.0, 0.0])[:2]]
    if not d or not any(d):
        return "PINHOLE", [fx, fy, cx, cy]
    if len(d) == 4 or (len(d) == 5 and d[4] == 0.0):
        return "OPENCV", [fx, fy, cx, cy, *d[:4]]
    if len(d) == 5:
        return "FULL_OPENCV", [fx, fy, cx, cy, *d, 0.0, 0.0, 0.0]
    if len(d) == 8:
        return "FULL_OPENCV", [fx, fy, cx, cy, *d]
    raise SfmError(f"calibration has {len(d)} distortion coefficients: expected 0, 4, 5 or 8 (OpenCV order)")


def extract(database_path: Path, image_dir: Path, names: Sequence[str], config: SfmConfig,
            calibration: Calibration | None = None, refine: bool = False) -> dict[str, int]:
    """SIFT on the CPU for `names` (files in image_dir) into a new database; returns keypoints per keyframe name."""
    for stale in (database_path, database_path.with_name(database_path.name + "-wal"),
                  database_path.with_name(database_path.name + "-shm")):
        stale.unlink(missing_ok=True)  # features of another run would be mixed in
    reader = pycolmap.ImageReaderOptions()
    if calibration is not None:
        w, h = image_size(image_dir / names[0])
        model, params = colmap_camera(calibration, w, h, refine)
        reader.camera_model = model
        reader.camera_params = ",".join(f"{p:.12g}" for p in params)
    else:
        reader.camera_model = config.camera_model_uncalibrated
        if config.focal_length_factor is not None:
            reader.default_focal_length_factor = config.focal_length_factor
    extraction = build_options("extraction_options", config.extraction_options)
    extraction.num_threads = config.threads
    extraction.use_gpu = False
    extraction.sift.max_num_features = config.max_num_features
    if config.max_image_size_px is not None:
        extraction.max_image_size = config.max_image_size_px
    try:
        pycolmap.extract_features(database_path, image_dir, image_names=list(names), camera_mode=pycolmap.CameraMode.SINGLE,
                                  reader_options=reader, extraction_options=extraction, device=pycolmap.Device.cpu)
    except Exception as exc:  # pycolmap raises RuntimeError/ValueError from C++ checks
        raise SfmError(f"{image_dir}: SIFT extraction failed ({exc})") from None
    with pycolmap.Database.open(database_path) as db:
        counts = {im.name: db.num_keypoints_for_image(im.image_id) for im in db.read_all_images()}
    missing = [n for n in names if n not in counts]
    if missing:
        raise SfmError(f"{image_dir}: {len(missing)} keyframes could not be read (e.g. {missing[0]})")
    return counts


def write_pose_priors(database_path: Path, positions_enu: Mapping[str, NDArray[np.float64]],
                      sigma_m: Mapping[str, float]) -> int:
    """GNSS positions (ENU, metres; name -> (3,)) as CARTESIAN pose priors of the database's images."""
    n = 0
    with pycolmap.Database.open(database_path) as db:
        for im in db.read_all_images():
            p = positions_enu.get(im.name)
            if p is None or not np.all(np.isfinite(p)):
                continue
            s2 = float(sigma_m.get(im.name, 1.0)) ** 2
            prior = pycolmap.PosePrior(position=np.asarray(p, dtype=np.float64).reshape(3, 1),
                                       position_covariance=np.eye(3) * s2,
                                       coordinate_system=pycolmap.PosePriorCoordinateSystem.CARTESIAN)
            prior.corr_data_id = im.data_id
            db.write_pose_prior(prior)
            n += 1
    return n


def match(database_path: Path, config: SfmConfig, spatial: bool) -> dict[str, object]:
    """Sequential matching (+ vocab-tree loops if configured) and, if `spatial`, GNSS-spatial loop matching.

    Returns what was done, for the report. Pairs already matched are skipped by
    pycolmap, so the spatial pass only adds loop pairs.
    """
    matching = build_options("matching_options", config.matching_options)
    matching.num_threads = config.threads
    matching.use_gpu = False
    verification = build_options("verification_options", config.verification_options)
    verification.ransac.num_threads = 1
    verification.ransac.random_seed = config.random_seed
    pairing = pycolmap.SequentialPairingOptions(overlap=config.sequential_overlap,
                                                quadratic_overlap=config.quadratic_overlap,
                                                num_threads=config.threads)
    loops = "none"
    if config.vocab_tree_path is not None:
        pairing.loop_detection = True
        pairing.vocab_tree_path = config.vocab_tree_path
        pairing.loop_detection_period = config.loop_detection_period
        pairing.loop_detection_num_images = config.loop_detection_num_images
        loops = "vocab_tree"
    try:
        pycolmap.match_sequential(database_path, matching_options=matching, pairing_options=pairing,
                                  verification_options=verification, device=pycolmap.Device.cpu)
        if spatial:
            loop_verification = build_options("verification_options", config.verification_options)
            loop_verification.min_num_inliers = max(config.loop_min_num_inliers, loop_verification.min_num_inliers)
            loop_verification.ransac.random_seed = config.random_seed
            spatial_pairing = pycolmap.SpatialPairingOptions(max_distance=config.spatial_max_distance_m,
                                                             max_num_neighbors=config.spatial_max_num_neighbors,
                                                             ignore_z=config.spatial_ignore_z, num_threads=config.threads)
            pycolmap.match_spatial(database_path, matching_options=matching, pairing_options=spatial_pairing,
                                   verification_options=loop_verification, device=pycolmap.Device.cpu)
            loops = "gnss_spatial" if loops == "none" else loops + "+gnss_spatial"
    except Exception as exc:
        raise SfmError(f"{database_path}: feature matching failed ({exc})") from None
    with pycolmap.Database.open(database_path) as db:
        return {"loop_closure": loops, "matched_pairs": db.num_matched_image_pairs(),
                "verified_pairs": db.num_verified_image_pairs()}
