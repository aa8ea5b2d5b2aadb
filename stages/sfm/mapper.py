"""The mapper on one tile of keyframes: pycolmap.incremental_mapping or pycolmap.global_mapping.

Initial pair (ARCHITECTURE "Hard cases", forward motion): COLMAP's own search
starts from the most-matched images, which along a row are neighbours with
almost no baseline, and its default gates (init_max_forward_motion 0.95,
init_min_tri_angle 16 deg) reject every forward pair; farmmap opens them
(config.FORWARD_MOTION_MAPPER_DEFAULTS). With a calibration and
`init_pair_by_baseline`, the well-matched pairs with the largest median
triangulation angle (= baseline / depth, from
`pycolmap.estimate_calibrated_two_view_geometry`) are handed to the mapper
(`init_image_id1/2`) one after the other; COLMAP's own search is the fallback.
The model registering the most keyframes is kept.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pycolmap
from numpy.typing import NDArray

from stages.sfm.config import SfmConfig, build_options
from stages.sfm.errors import SfmError

GOOD_TILE_FRACTION = 0.8  # a tile model registering less than this tries the next initial pair


def initial_pairs(database_path: Path, names: Sequence[str], min_inliers: int, min_angle_deg: float,
                  limit: int) -> list[tuple[int, int, float]]:
    """Widest-baseline initial pairs among `names`: (image_id1, image_id2, median triangulation angle deg), widest first.

    Candidates are verified pairs with >= min_inliers inliers whose calibrated
    two-view geometry (pycolmap.estimate_calibrated_two_view_geometry) has a
    median triangulation angle >= min_angle_deg, the gate COLMAP applies to an
    initial pair. The angle is baseline / depth, so ranking by it picks the
    widest baseline. It needs a trusted focal length: with a guessed one a
    turn's rotation masquerades as baseline (seen on the GoPro walk), so the
    caller only uses this with a calibration.
    """
    with pycolmap.Database.open(database_path) as db:
        images = {im.image_id: im for im in db.read_all_images()}
        cameras = {c.camera_id: c for c in db.read_all_cameras()}
        wanted = set(names)
        tile = {i for i, im in images.items() if im.name in wanted}
        pair_ids, geometries = db.read_two_view_geometries()
        keypoints: dict[int, NDArray[np.float64]] = {}
        scored: list[tuple[int, int, float]] = []
        options = pycolmap.TwoViewGeometryOptions(compute_relative_pose=True)
        options.ransac.random_seed = 0
        usable = (pycolmap.TwoViewGeometryConfiguration.CALIBRATED, pycolmap.TwoViewGeometryConfiguration.UNCALIBRATED)
        for pair_id, geometry in zip(pair_ids, geometries):
            a, b = pycolmap.pair_id_to_image_pair(pair_id)
            if a not in tile or b not in tile or geometry.config not in usable or len(geometry.inlier_matches) < min_inliers:
                continue
            for i in (a, b):
                if i not in keypoints:
                    keypoints[i] = db.read_keypoints(i)[:, :2].astype(np.float64)
            two_view = pycolmap.estimate_calibrated_two_view_geometry(
                cameras[images[a].camera_id], keypoints[a], cameras[images[b].camera_id], keypoints[b],
                geometry.inlier_matches, options)
            angle = float(np.degrees(two_view.tri_angle))
            if (two_view.config == pycolmap.TwoViewGeometryConfiguration.CALIBRATED and angle >= min_angle_deg
                    and len(two_view.inlier_matches) >= min_inliers):
                scored.append((int(a), int(b), angle))
    scored.sort(key=lambda p: -p[2])
    return scored[:limit]


def largest_model(models: Mapping[int, pycolmap.Reconstruction]) -> pycolmap.Reconstruction | None:
    return max(models.values(), key=lambda r: r.num_reg_images(), default=None)


def _incremental(database_path: Path, image_dir: Path, names: list[str], out_dir: Path, config: SfmConfig,
                 refine: bool, calibrated: bool) -> tuple[pycolmap.Reconstruction | None, dict[str, object]]:
    """pycolmap.incremental_mapping on one tile; the largest model and how its initial pair was found."""
    options = build_options("incremental_options", config.incremental_options)
    options.num_threads = config.threads
    options.random_seed = config.random_seed
    options.image_names = names
    options.min_model_size = min(options.min_model_size, len(names))
    options.ba_refine_focal_length = refine
    options.ba_refine_extra_params = refine
    options.mapper.abs_pose_refine_focal_length = refine
    options.mapper.abs_pose_refine_extra_params = refine
    min_tri = options.mapper.init_min_tri_angle
    multiple_models, init_num_trials = options.multiple_models, options.init_num_trials
    tries: list[tuple[int, int, float] | None] = []
    if options.is_initial_pair_provided():  # given in incremental_options: COLMAP re-uses it for every model
        options.multiple_models, options.init_num_trials = False, 1
    elif config.init_pair_by_baseline and calibrated:
        tries.extend(initial_pairs(database_path, names, options.mapper.init_min_num_inliers,
                                   options.mapper.init_min_tri_angle, config.init_pair_trials))
    tries.append(None)  # COLMAP's own search (or the pair given in incremental_options)
    best: pycolmap.Reconstruction | None = None
    info: dict[str, object] = {"init_pair": None}
    attempts: list[dict[str, object]] = []
    for k, pair in enumerate(tries):
        if pair is not None:
            # a provided pair is re-used by every model and trial: one model, one trial
            options.init_image_id1, options.init_image_id2 = pair[0], pair[1]
            options.mapper.init_min_tri_angle = min(min_tri, 0.95 * pair[2])
            options.multiple_models, options.init_num_trials = False, 1
        elif len(tries) > 1:
            options.init_image_id1 = options.init_image_id2 = -1
            options.mapper.init_min_tri_angle = min_tri
            options.multiple_models, options.init_num_trials = multiple_models, init_num_trials
        run_dir = out_dir / f"try{k}"
        run_dir.mkdir(parents=True, exist_ok=True)
        try:
            model = largest_model(pycolmap.incremental_mapping(database_path, image_dir, run_dir, options=options))
        except Exception as exc:
            raise SfmError(f"{out_dir}: pycolmap.incremental_mapping failed ({exc})") from None
        attempts.append({"pair": list(pair[:2]) if pair else "colmap",
                         "registered": model.num_reg_images() if model is not None else 0})
        if model is not None and (best is None or model.num_reg_images() > best.num_reg_images()):
            best = model
            info = {"init_pair": list(pair[:2]) if pair else "colmap",
                    "init_tri_angle_deg": round(pair[2], 3) if pair else None}
        if best is not None and best.num_reg_images() >= GOOD_TILE_FRACTION * len(names):
            break
    info["attempts"] = attempts
    return best, info


def _global(database_path: Path, image_dir: Path, names: list[str], out_dir: Path, config: SfmConfig,
            refine: bool) -> tuple[pycolmap.Reconstruction | None, dict[str, object]]:
    """pycolmap.global_mapping (GLOMAP: rotation averaging + global positioning) on one tile."""
    if not hasattr(pycolmap, "global_mapping"):
        raise SfmError(f"mapper: 'global' needs pycolmap.global_mapping, absent in pycolmap {pycolmap.__version__}")
    options = build_options("global_options", config.global_options)
    options.num_threads = config.threads
    options.random_seed = config.random_seed
    options.image_names = names
    options.min_model_size = min(options.min_model_size, len(names))
    options.mapper.global_positioning.use_gpu = False
    options.mapper.bundle_adjustment.ceres.use_gpu = False
    options.mapper.bundle_adjustment.refine_focal_length = refine
    options.mapper.bundle_adjustment.refine_extra_params = refine
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        return largest_model(pycolmap.global_mapping(database_path, image_dir, out_dir, options)), {"init_pair": None}
    except Exception as exc:
        raise SfmError(f"{out_dir}: pycolmap.global_mapping failed ({exc})") from None


def map_tile(database_path: Path, image_dir: Path, names: list[str], out_dir: Path, config: SfmConfig, refine: bool,
             calibrated: bool = False) -> tuple[pycolmap.Reconstruction | None, dict[str, object]]:
    """The configured mapper on the keyframes `names` of the database: the largest model (None if none)."""
    if config.mapper == "global":
        return _global(database_path, image_dir, names, out_dir, config, refine)
    return _incremental(database_path, image_dir, names, out_dir, config, refine, calibrated)
