"""SMRF ground split on the real ISPRS filter-test samples (../shared/data/isprs_terrain_ground_gt).

Reference: each `sampXX-utm-ground.pcd` holds the bare-earth points of
`sampXX-utm.pcd`; a point is ground when the same coordinates appear in the
ground cloud (KD-tree, < 1 mm).

float32 pitfalls: the PCDs store UTM coordinates (E ~ 5.1e5, N ~ 5.4e6) in
float32, whose spacing at 5.4e6 is 0.5 m: the northings are already
quantised (the data are as they are), and any arithmetic done in float32
would round again. open3d widens to float64 on reading, which is exact;
then ONE float64 centre (that of the all-points cloud) is subtracted from
BOTH clouds before any distance maths. Never centre each cloud on its own
mean (the two means differ, so identical points no longer coincide), never
compute the mean in float32 (accumulated rounding of metres), and never
square raw UTM coordinates (|x|^2 ~ 3e13 leaves ~4 mm of float64 resolution
in expanded-distance formulas such as |a|^2 + |b|^2 - 2ab).

The bound: with one parameter set for all samples (the SMRF paper's / PDAL's
defaults: 1 m cells, 18 m window, 15 % slope, 0.5 m + 1.25 x slope), good
filters of the ISPRS comparison (Sithole & Vosselman 2004) leave ~5-10 % type
I/II errors on the hard urban and steep samples (11, 23). We assert a mean
precision and recall of at least 0.93 over samples 11-31 and at least 0.88
for each, a few points under what this implementation measures, so a library
change that costs a little accuracy is tolerated but a broken filter is not.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial import cKDTree

from stages.gpc import GpcConfig, split_ground

DATA = Path(os.environ.get("FARMMAP_SHARED_DATA", Path(__file__).resolve().parents[4] / "shared" / "data"))
ISPRS = DATA / "isprs_terrain_ground_gt"
SAMPLES = ("11", "12", "21", "22", "23", "24", "31")
AIRBORNE = GpcConfig(ground_cell_m=1.0, ground_window_m=18.0, ground_slope=0.15, ground_threshold_m=0.5, ground_scale=1.25)
pytestmark = [
    pytest.mark.realdata,
    pytest.mark.skipif(not ISPRS.is_dir(), reason=f"ISPRS samples not found at {ISPRS} (set FARMMAP_SHARED_DATA)"),
]


def _read(path: Path) -> np.ndarray:
    return np.asarray(o3d.io.read_point_cloud(path).points, dtype=np.float64)  # float32 -> float64: exact


def precision_recall(sample: str) -> tuple[float, float, int]:
    every = _read(ISPRS / f"samp{sample}-utm.pcd")
    ground = _read(ISPRS / f"samp{sample}-utm-ground.pcd")
    centre = every.mean(axis=0)  # float64, shared by both clouds
    every, ground = every - centre, ground - centre
    d, _ = cKDTree(ground).query(every, distance_upper_bound=1e-3)
    truth = np.isfinite(d)
    pred, _, _ = split_ground(every, AIRBORNE)
    tp = int((pred & truth).sum())
    return tp / int(pred.sum()), tp / int(truth.sum()), len(every)


def test_isprs_ground_precision_recall() -> None:
    rows = [(s, *precision_recall(s)) for s in SAMPLES]
    print("\nISPRS ground split (SMRF, airborne config)")
    for s, p, r, n in rows:
        print(f"  samp{s}: {n:6d} points  precision {p:.3f}  recall {r:.3f}")
    mp, mr = float(np.mean([p for _, p, _, _ in rows])), float(np.mean([r for _, _, r, _ in rows]))
    print(f"  mean: precision {mp:.3f}  recall {mr:.3f}")
    assert mp >= 0.93 and mr >= 0.93
    assert all(p >= 0.88 and r >= 0.88 for _, p, r, _ in rows)
