"""Tiles of consecutive keyframes for long surveys, and their merge into one model.

ARCHITECTURE "Scale": a survey is reconstructed in tiles of `tile_keyframes`
consecutive keyframes sharing `tile_overlap` keyframes with the next, so the
mapper's cost stays bounded per tile (and tiles can fan out). All tiles come
from one COLMAP database, so a keyframe has the same image id and keypoints in
every tile. Merging chains the tiles: each tile is brought into the merged
frame by a robust Sim3 (sim3.robust_sim3) between the camera centres of the
keyframes it shares with the merged model, its new keyframes are added with
their transformed poses, and then the points are triangulated anew from the
database with `pycolmap.triangulate_points` (COLMAP's point_triangulator, poses
fixed) so tracks run across tile seams, and one `pycolmap.bundle_adjustment`
refines everything. A tile that cannot be merged (no model, fewer than 3 shared
registered keyframes, no consistent Sim3) starts a new component; the largest
component is kept and the others are reported.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pycolmap
from numpy.typing import NDArray

from stages.sfm.errors import SfmError
from stages.sfm.sim3 import RobustFit, robust_sim3

if TYPE_CHECKING:
    from stages.sfm.config import SfmConfig


def split_tiles(names: Sequence[str], tile_keyframes: int, tile_overlap: int) -> list[list[str]]:
    """Consecutive tiles of at most `tile_keyframes` names, neighbours sharing `tile_overlap`; equal sizes.

    A survey no longer than one tile is one tile.
    """
    n = len(names)
    if n <= tile_keyframes:
        return [list(names)]
    m = math.ceil((n - tile_overlap) / (tile_keyframes - tile_overlap))
    length = math.ceil((n - tile_overlap) / m) + tile_overlap  # <= tile_keyframes
    step = length - tile_overlap
    return [list(names[k * step: min(k * step + length, n)]) for k in range(m)]


def camera_centres(rec: pycolmap.Reconstruction) -> dict[str, NDArray[np.float64]]:
    """Registered image name -> camera centre (3,) in the model's world frame."""
    return {rec.image(i).name: np.asarray(rec.image(i).projection_center(), dtype=np.float64) for i in rec.reg_image_ids()}


def align_by_centres(src: pycolmap.Reconstruction, dst: pycolmap.Reconstruction, max_error: float,
                     seed: int = 0) -> tuple[RobustFit | None, list[str], float]:
    """Robust Sim3 dst <- src from the centres of the keyframes registered in both; threshold relative to their spread."""
    cs, cd = camera_centres(src), camera_centres(dst)
    common = sorted(set(cs) & set(cd))
    if len(common) < 3:
        return None, common, 0.0
    a = np.array([cs[n] for n in common])  # (K, 3)
    b = np.array([cd[n] for n in common])  # (K, 3)
    spread = float(np.sqrt(((b - b.mean(axis=0)) ** 2).sum(axis=1).mean()))
    if spread <= 0:
        return None, common, 0.0
    return robust_sim3(a, b, max_error * spread, seed=seed, min_inliers=3), common, spread


def _add_images(merged: pycolmap.Reconstruction, tile: pycolmap.Reconstruction) -> int:
    """Add the registered images of `tile` (already in merged's frame) that merged lacks, poses only, no points."""
    added = 0
    for image_id in tile.reg_image_ids():
        if merged.exists_image(image_id):
            continue
        image = tile.image(image_id)
        frame = tile.frame(image.frame_id)
        new_frame = pycolmap.Frame()
        new_frame.frame_id = frame.frame_id
        new_frame.rig_id = frame.rig_id
        new_frame.add_data_id(image.data_id)
        new_frame.rig_from_world = frame.rig_from_world
        merged.add_frame(new_frame)
        keypoints = np.array([p.xy for p in image.points2D], dtype=np.float64).reshape(-1, 2)
        new_image = pycolmap.Image(name=image.name, keypoints=keypoints, camera_id=image.camera_id, image_id=image_id)
        new_image.frame_id = frame.frame_id
        merged.add_image(new_image)
        merged.register_frame(frame.frame_id)
        added += 1
    return added


def merge_tiles(models: Sequence[pycolmap.Reconstruction | None], tiles: Sequence[Sequence[str]], database_path: Path,
                image_dir: Path, out_dir: Path, config: SfmConfig,
                refine: bool) -> tuple[pycolmap.Reconstruction | None, dict[str, object]]:
    """Chain the tile models into one (the largest mergeable component); report Sim3s and what was left out."""
    components: list[pycolmap.Reconstruction] = []
    current: pycolmap.Reconstruction | None = None
    merges: list[dict[str, object]] = []
    warnings: list[str] = []
    for k, model in enumerate(models):
        if model is None:
            warnings.append(f"tile {k} ({len(tiles[k])} keyframes) gave no model")
            current = None
            continue
        if current is None:
            current = pycolmap.Reconstruction(model)
            components.append(current)
            continue
        fit, common, spread = align_by_centres(model, current, config.tile_merge_max_error, config.random_seed)
        if fit is None:
            warnings.append(f"tile {k}: {len(common)} shared registered keyframes gave no consistent Sim3; not merged")
            current = pycolmap.Reconstruction(model)
            components.append(current)
            continue
        moved = pycolmap.Reconstruction(model)
        moved.transform(fit.transform.to_pycolmap())
        added = _add_images(current, moved)
        merges.append({"tile": k, "shared": len(common), "inliers": int(fit.inliers.sum()),
                       "scale": float(fit.transform.scale), "added": added,
                       "residual_rms_rel": float(np.sqrt((fit.residuals[fit.inliers] ** 2).mean()) / spread)})
    if not components:
        return None, {"merges": merges, "warnings": warnings}
    best = max(components, key=lambda r: r.num_reg_images())
    if len(components) > 1:
        warnings.append(f"{len(components)} disconnected tile components; kept the largest "
                        f"({best.num_reg_images()} keyframes)")
    out_dir.mkdir(parents=True, exist_ok=True)
    options = pycolmap.IncrementalPipelineOptions(num_threads=config.threads, random_seed=config.random_seed)
    try:
        merged = pycolmap.triangulate_points(best, database_path, image_dir, out_dir, clear_points=True,
                                             options=options, refine_intrinsics=refine)
        if config.tile_merge_bundle_adjustment:
            ba = pycolmap.BundleAdjustmentOptions()
            ba.refine_focal_length = ba.refine_extra_params = refine
            ba.refine_principal_point = False
            ba.ceres.solver_options.num_threads = config.threads
            pycolmap.bundle_adjustment(merged, ba)
        # as COLMAP's mapper does after a global BA: points the merge left far off their observations (a diverged
        # track once gave the merged walk a mean reprojection error of 3e150 px) or badly triangulated are dropped
        filtered = pycolmap.ObservationManager(merged).filter_all_points3D(
            options.mapper.filter_max_reproj_error, options.mapper.filter_min_tri_angle)
    except Exception as exc:
        raise SfmError(f"{out_dir}: retriangulating the merged tiles failed ({exc})") from None
    return merged, {"merges": merges, "components": len(components), "warnings": warnings,
                    "filtered_observations": int(filtered)}
