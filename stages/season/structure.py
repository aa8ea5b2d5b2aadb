"""Static structure of a date's G-PC for the cross-date registration: the posts that stand on the field.

Plants grow and move in the wind; posts do not (ARCHITECTURE.md "Hard cases"), and unlike plants on a periodic
row they are not alike at every spacing, so the registration weighs them above plant centres and lets them decide
between shifts of a periodic row (season/register.py). A post is a cluster (DBSCAN, scikit-learn) of G-PC points
between min_height_m and max_height_m above the ground model, narrow enough to be one (minimum enclosing circle,
OpenCV): a shed wall or a hedge in the same height band is far wider. Its centre is that circle's, which does
not move towards the sensor as a centroid of the seen side does; its height is the ground's there.

On the full demo dates 2018-05-04 and 2018-05-15 the six posts of the field were found on both, each 12-13 cm in
radius, and one post's centre agrees between the two dates to 1-3 cm, as plant centres do.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np
from sklearn.cluster import DBSCAN

from stages.season.config import StructureConfig
from stages.season.types import F64


def post_centres(points: F64, ground_height_at: Callable[[F64], F64], config: StructureConfig) -> F64:
    """Centres (S, 3) of the posts among non-ground points (N, 3): x, y and the ground height there."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not len(p):
        return np.zeros((0, 3))
    h = p[:, 2] - ground_height_at(p[:, :2])
    band = p[(h >= config.min_height_m) & (h <= config.max_height_m)]
    if len(band) < config.min_points:
        return np.zeros((0, 3))
    labels = DBSCAN(eps=config.eps_m, min_samples=config.min_points).fit_predict(band[:, :2])
    out = []
    for k in sorted(set(labels.tolist()) - {-1}):
        (cx, cy), r = cv2.minEnclosingCircle(band[labels == k, :2].astype(np.float32))
        if r <= config.max_radius_m:
            out.append((float(cx), float(cy)))
    if not out:
        return np.zeros((0, 3))
    xy = np.array(out)
    return np.column_stack([xy, ground_height_at(xy)])
