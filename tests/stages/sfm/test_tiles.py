"""Tiles: splitting, and the Sim3 merge of tile models on a synthetic COLMAP database (pycolmap.synthesize_dataset)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pycolmap
import pytest
from conftest import centres_by_name

from stages.sfm import SfmConfig, merge_tiles, split_tiles
from stages.sfm.mapper import map_tile
from stages.sfm.sim3 import umeyama
from stages.sfm.tiles import align_by_centres


@pytest.mark.parametrize("n,size,overlap", [(10, 300, 30), (300, 300, 30), (301, 300, 30), (1000, 300, 30), (57, 20, 6)])
def test_split_tiles_cover_with_overlap(n, size, overlap):
    names = [f"{i:06d}.png" for i in range(n)]
    tiles = split_tiles(names, size, overlap)
    assert tiles[0][0] == names[0] and tiles[-1][-1] == names[-1]
    assert all(len(t) <= size for t in tiles)
    for a, b in zip(tiles, tiles[1:]):
        assert a[-overlap:] == b[:overlap]  # consecutive tiles share exactly `overlap` keyframes
    assert sorted(set(sum(tiles, []))) == names
    if n <= size:
        assert tiles == [names]
    else:
        assert max(map(len, tiles)) - min(map(len, tiles)) <= 1 + overlap // 2


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory) -> tuple[Path, pycolmap.Reconstruction]:
    """A synthetic survey: 24 keyframes of one camera, 400 points, matches and verified geometries in a database."""
    pycolmap.set_random_seed(0)
    folder = tmp_path_factory.mktemp("synthetic_sfm")
    options = pycolmap.SyntheticDatasetOptions(num_rigs=1, num_cameras_per_rig=1, num_frames_per_rig=24,
                                               num_points3D=400, match_config=pycolmap.SyntheticDatasetMatchConfig.EXHAUSTIVE)
    with pycolmap.Database.open(folder / "database.db") as db:
        truth = pycolmap.synthesize_dataset(options, db)
    return folder, truth


def test_merge_tiles_recovers_the_whole_survey(synthetic, tmp_path):
    folder, truth = synthetic
    names = sorted(truth.image(i).name for i in truth.reg_image_ids())
    config = SfmConfig(tile_keyframes=14, tile_overlap=6, incremental_options={"extract_colors": False})
    tiles = split_tiles(names, config.tile_keyframes, config.tile_overlap)
    assert [len(t) for t in tiles] == [12, 12, 12]
    models = [map_tile(folder / "database.db", folder, t, tmp_path / f"tile{k}", config, refine=False)[0]
              for k, t in enumerate(tiles)]
    assert all(m is not None and m.num_reg_images() == len(t) for m, t in zip(models, tiles))
    # each tile is in its own gauge: the merge must find the Sim3 between them from the 6 shared keyframes
    fit, common, _ = align_by_centres(models[1], models[0], config.tile_merge_max_error)
    assert fit is not None and len(common) == 6 and fit.inliers.all()
    merged, report = merge_tiles(models, tiles, folder / "database.db", folder, tmp_path / "merged", config, False)
    assert merged is not None and merged.num_reg_images() == 24
    assert report["components"] == 1 and [m["shared"] for m in report["merges"]] == [6, 6]
    assert merged.num_points3D() > 300  # retriangulated across the seam
    assert merged.compute_mean_reprojection_error() < 1e-3  # noise-free synthetic observations
    got, want = centres_by_name(merged), centres_by_name(truth)
    src = np.array([got[n] for n in names])
    dst = np.array([want[n] for n in names])
    T = umeyama(src, dst)
    err = np.linalg.norm(T.apply(src) - dst, axis=1)
    spread = np.sqrt(((dst - dst.mean(0)) ** 2).sum(1).mean())
    assert err.max() < 1e-4 * spread  # the merged survey is the truth up to one similarity


def test_unmergeable_tile_is_reported_not_forced(synthetic, tmp_path):
    folder, truth = synthetic
    names = sorted(truth.image(i).name for i in truth.reg_image_ids())
    config = SfmConfig(tile_keyframes=12, tile_overlap=3, incremental_options={"extract_colors": False})
    a = map_tile(folder / "database.db", folder, names[:12], tmp_path / "a", config, refine=False)[0]
    b = map_tile(folder / "database.db", folder, names[14:], tmp_path / "b", config, refine=False)[0]  # no shared keyframes
    merged, report = merge_tiles([a, b], [names[:12], names[14:]], folder / "database.db", folder, tmp_path / "m", config, False)
    assert merged is not None and merged.num_reg_images() == 12
    assert report["components"] == 2 and any("no consistent Sim3" in w for w in report["warnings"])


def test_global_mapper_on_the_synthetic_survey(synthetic, tmp_path):
    """mapper: global runs pycolmap.global_mapping (GLOMAP) through the same tile interface."""
    folder, truth = synthetic
    names = sorted(truth.image(i).name for i in truth.reg_image_ids())
    config = SfmConfig(mapper="global")
    model, info = map_tile(folder / "database.db", folder, names, tmp_path / "g", config, refine=False)
    assert model is not None and model.num_reg_images() == 24 and info["init_pair"] is None
    got, want = centres_by_name(model), centres_by_name(truth)
    src, dst = np.array([got[n] for n in names]), np.array([want[n] for n in names])
    T = umeyama(src, dst)
    assert np.abs(T.apply(src) - dst).max() < 1e-3 * np.abs(dst).max()
