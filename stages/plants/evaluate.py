"""Plant detection against surveyed plants (seed 001 §3.1's "incidence"; MAP_FORMAT.md metrics.json lidar keys).

Detections and ground-truth plants are paired one-to-one by the Hungarian
assignment on centre distance (scipy.optimize.linear_sum_assignment); a pair
counts only within `match_radius_m`. Errors are medians over the pairs, in cm:
centre distance, |radius - radius_true|, |height - height_true|. Figures that
cannot be computed (no pair) are absent, never zero.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from pipeline.types import GtPlant
from stages.plants.detect import Plant


def match_plants(
    detected: Sequence[Plant], ground_truth: Sequence[GtPlant], match_radius_m: float
) -> list[tuple[int, int, float]]:
    """Pairs (detected index, truth index, centre distance m) of the optimal one-to-one assignment."""
    if not detected or not ground_truth:
        return []
    a = np.array([[p.x, p.y] for p in detected])  # (D, 2)
    b = np.array([[g.x, g.y] for g in ground_truth])  # (T, 2)
    dist = np.linalg.norm(a[:, None, :] - b[None], axis=2)  # (D, T)
    big = 1e6 + dist.max()
    rows, cols = linear_sum_assignment(np.where(dist <= match_radius_m, dist, big))
    return [(int(i), int(j), float(dist[i, j])) for i, j in zip(rows, cols) if dist[i, j] <= match_radius_m]


def evaluate_plants(
    detected: Sequence[Plant], ground_truth: Sequence[GtPlant], match_radius_m: float
) -> dict[str, Any]:
    """plant_precision, plant_recall, plant_f1 and the median centre/radius/height errors (cm) of the pairs."""
    pairs = match_plants(detected, ground_truth, match_radius_m)
    n = len(pairs)
    out: dict[str, Any] = {"n_detected": len(detected), "n_truth": len(ground_truth), "n_matched": n}
    if detected:
        out["plant_precision"] = n / len(detected)
    if ground_truth:
        out["plant_recall"] = n / len(ground_truth)
    if "plant_precision" in out and "plant_recall" in out:
        p, r = out["plant_precision"], out["plant_recall"]
        out["plant_f1"] = 0.0 if p + r == 0 else 2 * p * r / (p + r)
    if n:
        centre = np.array([d for _, _, d in pairs]) * 100
        radius = np.array([abs(detected[i].radius_m - ground_truth[j].radius_m) for i, j, _ in pairs]) * 100
        height = np.array([abs(detected[i].height_m - ground_truth[j].height_m) for i, j, _ in pairs]) * 100
        out.update(
            {
                "centre_error_median_cm": float(np.median(centre)),
                "centre_error_max_cm": float(centre.max()),
                "radius_error_median_cm": float(np.median(radius)),
                "radius_error_max_cm": float(radius.max()),
                "height_error_median_cm": float(np.median(height)),
                "height_error_max_cm": float(height.max()),
            }
        )
    return out
