"""The metric scale of a trajectory measured by the crispness of the lidar map it builds.

Why: with a camera map, the lidar trajectory is anchored on its keyframes
(fusion.camera_anchor), and the camera map's metric scale is the wheel
odometry's: 0.1-1.1 % off on the demo season (lidar trajectory against the
truth, Sim3 fit: 0.9887, 0.9895, 0.9992, 0.9976, 1.0093). kiss-icp's travel
cannot fix it there: on a flat field its registration is degenerate along the
rows (fusion.camera_scale_from_lidar: 4.3, refused). Lidar ranges are metric,
though, and a plant is seen by the spinning lidar from up to 12 m behind to
12 m ahead: placed by a trajectory scaled by s about any centre c, the point
seen from base_link position p lands at x + (s - 1) (p - c), so the plant is
smeared along the travel by |s - 1| times the span it was seen over (1 % of
24 m: 24 cm). The right scale is the one at which the map is crispest.

How: a subsample of every sweep's and scan's points (ground.sample_points) is
placed by the trajectory; points at least `structure_height_m` above the soil
(a low percentile per `soil_cell_m` cell) are kept (the soil and the beds run
along the travel and hardly blur); for a trial scale s each is moved to
x + (s - 1) (p - c), linear in s, and the occupied `voxel_m` voxels are
counted (two grid offsets averaged). The count is searched over
1 +- max_change at `coarse_step`, then at `fine_step` around its minimum, and a
parabola through the three lowest neighbours gives the scale. A curve flatter
than `min_contrast` at 1 % from the minimum (bare soil, no plants or posts)
leaves the scale alone, as does a minimum on the edge of the search.

Measured on the demo season's cached trajectories: 2018-05-04's minimum lies
at 1.0110 where the truth says 1 / 0.98868 = 1.0114 (the count rises 12 % at
1.0), 2018-07-08's at 0.9912 for 0.9908. Range noise biases it a little: in the
test scene (1 cm noise, 8 m lanes) the truth comes out 0.9989, noise-free
1.0000; the smear that noise hides near the minimum leaves the curve flat there.
Cost: one pass over the sweeps (points_per_sweep per sweep, 32 bytes a point)
and about 60 unique counts of the structure points.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.types import Rig, Sweep
from stages.trajectory.config import ScaleConfig
from stages.trajectory.ground import sample_points
from stages.trajectory.pushbroom import TimedPoses

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ScaleEstimate:
    """The scale to apply to the trajectory's positions (about any centre), or None when the map cannot tell."""

    scale: float | None
    report: dict[str, Any] = field(default_factory=dict)


def structure_mask(xyz: F64, cell_m: float, percentile: float, height_m: float) -> NDArray[np.bool_]:
    """Points (N, 3) at least height_m above their cell's soil (the `percentile` of the cell's heights)."""
    ij = np.floor(xyz[:, :2] / cell_m).astype(np.int64)
    _, inv = np.unique(ij, axis=0, return_inverse=True)
    inv = inv.ravel()
    order = np.lexsort((xyz[:, 2], inv))
    starts = np.r_[0, np.flatnonzero(np.diff(inv[order])) + 1]
    counts = np.diff(np.r_[starts, len(order)])
    soil = xyz[order[starts + (counts * percentile / 100.0).astype(np.int64)], 2]
    return xyz[:, 2] - soil[inv] >= height_m


def occupancy(x: F64, offset: F64, scale: float, voxel_m: float) -> float:
    """Occupied voxels of the points x + (scale - 1) offset (N, 3), averaged over two grid offsets (half a voxel)."""
    y = (x + (scale - 1.0) * offset) / voxel_m
    n = 0
    for shift in (0.0, 0.5):
        v = np.floor(y + shift).astype(np.int64)
        v -= v.min(axis=0)
        span = v.max(axis=0) + 1
        n += len(np.unique((v[:, 0] * span[1] + v[:, 1]) * span[2] + v[:, 2]))
    return n / 2.0


def _parabola_min(s: F64, f: F64) -> float:
    """Vertex of the parabola through three equally spaced samples (s (3,), f (3,)), within their span."""
    den = f[0] - 2 * f[1] + f[2]
    if den <= 0:
        return float(s[1])
    return float(np.clip(s[1] + 0.5 * (s[1] - s[0]) * (f[0] - f[2]) / den, s[0], s[2]))


def crisp_scale(sweeps: Iterable[Sweep], trajectory: TimedPoses, rig: Rig, config: ScaleConfig,
                max_change: float, seed: int = 0) -> ScaleEstimate:
    """The scale s (about any centre) at which the trajectory's lidar map is crispest, searched in 1 +- max_change.

    sweeps: time-ordered Sweeps of any lidar of the rig. The estimate is None, with the reason in the report, when
    there is too little structure, the occupancy curve is too flat, or its minimum is on the edge of the search.
    """
    started = time.perf_counter()
    t, v32, p32, counts = sample_points(sweeps, trajectory, rig, min_range_m=config.min_range_m,
                                        max_range_m=config.max_range_m, max_base_height_m=config.max_base_height_m,
                                        points_per_sweep=config.points_per_sweep, points_per_scan=config.points_per_scan,
                                        rng=np.random.default_rng(seed))
    report: dict[str, Any] = {**counts, "max_change": max_change}
    p = p32.astype(np.float64)
    x = p + v32.astype(np.float64)
    del t, v32, p32
    keep = structure_mask(x, config.soil_cell_m, config.soil_percentile, config.structure_height_m) if len(x) else \
        np.zeros(0, bool)
    report["n_structure"] = n_s = int(keep.sum())

    def done(scale: float | None, reason: str = "") -> ScaleEstimate:
        report.update(applied=scale is not None, scale=scale, elapsed_s=round(time.perf_counter() - started, 3))
        if reason:
            report["reason"] = reason
        return ScaleEstimate(scale, report)

    if n_s < config.min_structure_points:
        return done(None, f"{n_s} structure points (min_structure_points {config.min_structure_points})")
    x, offset = x[keep], p[keep] - p[keep].mean(axis=0)
    del p, keep

    def occupancy_of(s: float) -> float:
        return occupancy(x, offset, s, config.voxel_m)
    coarse = 1.0 + np.arange(-max_change, max_change + config.coarse_step / 2, config.coarse_step)
    f_coarse = np.array([occupancy_of(s) for s in coarse])
    report["coarse"] = [[round(float(s), 5), float(f)] for s, f in zip(coarse, f_coarse)]
    k = int(np.argmin(f_coarse))
    if k in (0, len(coarse) - 1):
        return done(None, f"crispest at the edge of the search ({coarse[k]:.4f})")
    fine = coarse[k] + np.arange(-config.coarse_step, config.coarse_step + config.fine_step / 2, config.fine_step)
    f_fine = np.array([occupancy_of(s) for s in fine])
    j = int(np.clip(np.argmin(f_fine), 1, len(fine) - 2))
    best = _parabola_min(fine[j - 1:j + 2], f_fine[j - 1:j + 2])
    f_best = occupancy_of(best)
    away = [occupancy_of(best + d) for d in (-0.01, 0.01)]
    contrast = float(min(away) / f_best - 1.0)
    report.update(contrast=round(contrast, 4), occupancy_min=f_best)
    if contrast < config.min_contrast:
        return done(None, f"occupancy 1 % away only {contrast * 100:.1f} % above the minimum "
                          f"(min_contrast {config.min_contrast * 100:.1f} %)")
    return done(best)
