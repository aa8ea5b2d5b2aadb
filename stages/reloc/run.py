"""Thin adapter (CONVENTIONS §3): the SfM result -> relocalisation index and its report; the config that matches it."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pycolmap

from stages.reloc.config import RelocConfig
from stages.reloc.index import RelocIndex, build_reloc_index
from stages.sfm.config import SfmConfig


@dataclass(eq=False)
class RelocIndexRun:
    index: RelocIndex
    report: dict[str, Any]


def config_for_map(sfm_config: SfmConfig, **overrides: Any) -> RelocConfig:
    """RelocConfig whose keyframe SIFT settings are those the map was built with (SfmConfig), plus `overrides`.

    Only needed when the index re-extracts keyframe features (no SfM database); that path assumes the map was
    extracted at full resolution (SfmConfig.max_image_size_px None), as its keypoints are tied to points2D by position.
    """
    return RelocConfig(**{"extraction_options": sfm_config.extraction_options,
                          "max_num_features": sfm_config.max_num_features, **overrides})


def run_reloc_index(reconstruction: pycolmap.Reconstruction, image_dir: Path, config: RelocConfig,
                    database_path: Path | None = None) -> RelocIndexRun:
    """build_reloc_index, timed, with the counts a map version reports (metrics.json / Dagster metadata)."""
    t0 = time.perf_counter()
    index = build_reloc_index(reconstruction, image_dir, config, database_path)
    report = {**index.meta, "global_descriptor": index.global_kind,
              "global_descriptor_dims": int(index.global_descriptors.shape[1]),
              "descriptors_per_keyframe_median": int(sorted(index.offsets[1:] - index.offsets[:-1])[len(index.names) // 2]),
              "build_s": round(time.perf_counter() - t0, 3)}
    return RelocIndexRun(index, report)
