"""Keyframes -> SfM model: features, matching, mapper per tile, merge (pycolmap 4.2.1).

`reconstruct` is the stage's work, in three parts that may run in different
processes: `plan` (one COLMAP database for the survey, features and matches
computed once, linear in its length, and the tiles of consecutive keyframes),
`map_plan_tile` (the mapper on one tile: `IncrementalPipelineOptions.image_names`
restricts it) and `finish` (the tiles merged, tiles.py). The caller owns
`work_dir` (database, per-tile models); nothing else is written.

`naive_reconstruction` is the exhaustive-matching baseline for benchmarks only.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pycolmap
from numpy.typing import NDArray

from pipeline.types import Calibration
from stages.sfm.config import SfmConfig
from stages.sfm.errors import SfmError
from stages.sfm.features import extract, match, write_pose_priors
from stages.sfm.mapper import largest_model, map_tile
from stages.sfm.tiles import merge_tiles, split_tiles


@dataclass(eq=False)
class SfmModel:
    """The largest SfM model of a survey (SfM units until georegistered) and how it was made."""

    reconstruction: pycolmap.Reconstruction
    keyframes: list[str]  # every keyframe name given, in capture order
    report: dict[str, object] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def registered(self) -> list[str]:
        """Names of the registered keyframes, in capture order."""
        rec = self.reconstruction
        names = {rec.image(i).name for i in rec.reg_image_ids()}
        return [n for n in self.keyframes if n in names]

    def stats(self) -> dict[str, object]:
        return model_stats(self.reconstruction, len(self.keyframes))


def model_stats(rec: pycolmap.Reconstruction, n_keyframes: int) -> dict[str, object]:
    """Registered fraction, points, mean reprojection error (px), track length: the stage's quality figures."""
    n_reg = rec.num_reg_images()
    return {
        "keyframes": n_keyframes,
        "registered": n_reg,
        "registered_fraction": round(n_reg / n_keyframes, 4) if n_keyframes else 0.0,
        "points": rec.num_points3D(),
        "observations": rec.compute_num_observations(),
        "mean_reprojection_error_px": round(float(rec.compute_mean_reprojection_error()), 4) if n_reg else None,
        "mean_track_length": round(float(rec.compute_mean_track_length()), 3) if rec.num_points3D() else None,
        "cameras": {int(cid): {"model": cam.model_name, "params": [round(float(p), 6) for p in cam.params]}
                    for cid, cam in rec.cameras.items()},
    }


def _check_names(names: Sequence[str], min_keyframes: int) -> list[str]:
    names = list(names)
    if len(set(names)) != len(names):
        raise SfmError("keyframe names are not unique")
    if len(names) < min_keyframes:
        raise SfmError(f"too few keyframes for SfM: {len(names)} < {min_keyframes} (min_model_keyframes)")
    if names != sorted(names):
        raise SfmError("keyframe names must sort in capture order (sequential matching follows name order), "
                       f"e.g. {names[0]!r} ... {names[-1]!r}")
    return names


@dataclass(eq=False)
class SfmPlan:
    """The survey's features and matches in one database, and the tiles the mapper runs on (JSON-able but paths)."""

    database_path: Path
    image_dir: Path
    names: list[str]  # every keyframe given, capture order
    tiles: list[list[str]]  # consecutive usable keyframes, neighbours overlapping
    refine: bool
    calibrated: bool
    report: dict[str, object]  # matching, pose_priors
    timings: dict[str, float]
    warnings: list[str]

    def to_json(self) -> dict[str, object]:
        return {"names": self.names, "tiles": self.tiles, "refine": self.refine, "calibrated": self.calibrated,
                "report": self.report, "timings": self.timings, "warnings": self.warnings}

    @classmethod
    def from_json(cls, data: Mapping[str, object], database_path: Path, image_dir: Path) -> "SfmPlan":
        return cls(database_path, image_dir, list(data["names"]), [list(t) for t in data["tiles"]],  # type: ignore[arg-type]
                   bool(data["refine"]), bool(data["calibrated"]), dict(data["report"]),  # type: ignore[arg-type]
                   dict(data["timings"]), list(data["warnings"]))  # type: ignore[arg-type]


def plan(image_dir: Path, names: Sequence[str], work_dir: Path, config: SfmConfig,
         calibration: Calibration | None = None,
         positions_enu: Mapping[str, NDArray[np.float64]] | None = None,
         position_sigma_m: Mapping[str, float] | None = None) -> SfmPlan:
    """Features and matches of the keyframes into work_dir/database.db, and the tiles: everything before the mapper.

    positions_enu (name -> (3,) ENU metres, e.g. GNSS interpolated at each
    keyframe's time) turns on GNSS-spatial loop matching; they do not scale the
    model (georegister does). Raises SfmError when no model can come of it.
    """
    names = _check_names(names, config.min_model_keyframes)
    work_dir.mkdir(parents=True, exist_ok=True)
    database_path = work_dir / "database.db"
    refine = config.refine_intrinsics if config.refine_intrinsics is not None else calibration is None
    timings: dict[str, float] = {}
    warnings: list[str] = []

    t0 = time.perf_counter()
    counts = extract(database_path, image_dir, names, config, calibration, refine)
    usable = [n for n in names if counts[n] >= config.min_keypoints]
    timings["features_s"] = round(time.perf_counter() - t0, 3)
    if len(usable) < config.min_model_keyframes:
        worst = min(names, key=lambda n: counts[n])
        raise SfmError(f"only {len(usable)} of {len(names)} keyframes have >= {config.min_keypoints} SIFT keypoints "
                       f"(e.g. {worst}: {counts[worst]}): blank or textureless images")
    if len(usable) < len(names):
        warnings.append(f"{len(names) - len(usable)} keyframes have < {config.min_keypoints} keypoints and were left out")

    t0 = time.perf_counter()
    n_priors = 0
    if positions_enu:
        n_priors = write_pose_priors(database_path, positions_enu, position_sigma_m or {})
    matching = match(database_path, config, spatial=n_priors > 0)
    timings["matching_s"] = round(time.perf_counter() - t0, 3)
    if matching["loop_closure"] == "none":
        warnings.append("no loop closure: no GNSS positions and no vocab_tree_path (pycolmap cannot fetch one offline)")
    if not matching["verified_pairs"]:
        raise SfmError(f"no keyframe pair passed geometric verification among {len(usable)} keyframes: "
                       "too little texture or overlap")
    tiles = split_tiles(usable, config.tile_keyframes, config.tile_overlap)
    return SfmPlan(database_path, image_dir, names, tiles, refine, calibration is not None,
                   {"matching": matching, "pose_priors": n_priors}, timings, warnings)


def map_plan_tile(sfm_plan: SfmPlan, k: int, out_dir: Path, config: SfmConfig,
                  database_path: Path | None = None) -> tuple[pycolmap.Reconstruction | None, dict[str, object]]:
    """The mapper on tile k of the plan, writing under out_dir: its model (None if none) and its report row.

    Tiles are independent of each other, so they may run in any order or in different processes (each with
    its own copy of the database: `database_path`).
    """
    t0 = time.perf_counter()
    tile = sfm_plan.tiles[k]
    model, info = map_tile(database_path or sfm_plan.database_path, sfm_plan.image_dir, tile, out_dir, config,
                           sfm_plan.refine, sfm_plan.calibrated)
    return model, {"keyframes": len(tile), "registered": model.num_reg_images() if model else 0, **info,
                   "seconds": round(time.perf_counter() - t0, 3)}


def finish(sfm_plan: SfmPlan, models: Sequence[pycolmap.Reconstruction | None], tile_reports: Sequence[dict[str, object]],
           work_dir: Path, config: SfmConfig) -> SfmModel:
    """The tiles' models merged (work_dir/merged) into the survey's largest model. Raises SfmError when none."""
    names, timings, warnings = sfm_plan.names, dict(sfm_plan.timings), list(sfm_plan.warnings)
    n_usable = len({n for tile in sfm_plan.tiles for n in tile})
    timings["mapping_s"] = round(sum(float(r.get("seconds", 0.0)) for r in tile_reports), 3)  # type: ignore[arg-type]
    if all(m is None for m in models):
        raise SfmError(f"no initial pair found among {n_usable} keyframes: too little parallax/texture "
                       f"(static camera, or pure rotation)")
    report: dict[str, object] = {**sfm_plan.report, "tiles": list(tile_reports)}
    if len(models) == 1:
        rec = models[0]
    else:
        t0 = time.perf_counter()
        rec, merge_report = merge_tiles(models, sfm_plan.tiles, sfm_plan.database_path, sfm_plan.image_dir,
                                        work_dir / "merged", config, sfm_plan.refine)
        timings["merge_s"] = round(time.perf_counter() - t0, 3)
        report["merge"] = merge_report
        warnings.extend(merge_report.get("warnings", []))  # type: ignore[arg-type]
    if rec is None or rec.num_reg_images() < config.min_model_keyframes:
        n_reg = rec.num_reg_images() if rec is not None else 0
        raise SfmError(f"the largest model registers only {n_reg} of {len(names)} keyframes "
                       f"(< min_model_keyframes {config.min_model_keyframes}): too little parallax/texture")
    result = SfmModel(rec, names, report, warnings)
    frac = rec.num_reg_images() / len(names)
    if frac < 0.9:
        warnings.append(f"only {rec.num_reg_images()} of {len(names)} keyframes registered ({frac:.0%})")
    report["timings_s"] = timings
    report["stats"] = result.stats()
    return result


def reconstruct(image_dir: Path, names: Sequence[str], work_dir: Path, config: SfmConfig,
                calibration: Calibration | None = None,
                positions_enu: Mapping[str, NDArray[np.float64]] | None = None,
                position_sigma_m: Mapping[str, float] | None = None) -> SfmModel:
    """SfM of the keyframes `names` (files in image_dir, capture order) -> the largest model, in SfM units.

    plan, then the mapper on each tile in turn (work_dir/tiles/<k>), then finish; the Dagster asset runs the
    same three as separate steps, the tiles fanned out. Raises SfmError when there is no model.
    """
    sfm_plan = plan(image_dir, names, work_dir, config, calibration, positions_enu, position_sigma_m)
    mapped = [map_plan_tile(sfm_plan, k, work_dir / "tiles" / f"{k:03d}", config) for k in range(len(sfm_plan.tiles))]
    return finish(sfm_plan, [m for m, _ in mapped], [r for _, r in mapped], work_dir, config)


def naive_reconstruction(image_dir: Path, names: Sequence[str], work_dir: Path, config: SfmConfig,
                         calibration: Calibration | None = None) -> SfmModel:
    """Benchmark baseline only: exhaustive matching + pycolmap's default incremental mapper. Quadratic in keyframes."""
    names = _check_names(names, 2)
    work_dir.mkdir(parents=True, exist_ok=True)
    database_path = work_dir / "database.db"
    t0 = time.perf_counter()
    extract(database_path, image_dir, names, config, calibration)
    matching = pycolmap.FeatureMatchingOptions(num_threads=config.threads, use_gpu=False)
    pycolmap.match_exhaustive(database_path, matching_options=matching, device=pycolmap.Device.cpu)
    options = pycolmap.IncrementalPipelineOptions(num_threads=config.threads, random_seed=config.random_seed)
    options.min_model_size = min(options.min_model_size, len(names))
    out = work_dir / "sparse"
    out.mkdir(exist_ok=True)
    rec = largest_model(pycolmap.incremental_mapping(database_path, image_dir, out, options=options))
    if rec is None:
        raise SfmError(f"naive_reconstruction: no model from {len(names)} keyframes")
    model = SfmModel(rec, names, {"timings_s": {"total_s": round(time.perf_counter() - t0, 3)}})
    model.report["stats"] = model.stats()
    return model
