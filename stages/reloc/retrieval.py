"""Global descriptors and keyframe retrieval (hloc's `pairs_from_retrieval` step, without a CNN).

Two compact per-image descriptors, both L2-normalised so that retrieval is a
dot product against the (K, D) matrix of the keyframes:

- VLAD (Jegou et al. 2010) over the image's SIFT descriptors, with a vocabulary
  fitted on the map's descriptors by `sklearn.cluster.MiniBatchKMeans`;
  intra-normalised per cluster and power-normalised (Arandjelovic & Zisserman 2013).
- thumbnail: the grayscale image reduced to a few hundred pixels (`cv2.resize`,
  INTER_AREA), zero-mean unit-variance, plus 8-bin gradient orientation
  histograms on a 4 x 4 grid of cells.

ARCHITECTURE "Hard cases": crop rows repeat, so appearance-only retrieval is
ambiguous; with a prior position (GNSS) only keyframes within a radius are
ranked (`retrieve`).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray
from sklearn.cluster import MiniBatchKMeans  # type: ignore[import-untyped]

SIFT_SCALE = np.float32(1.0 / 512.0)  # COLMAP's uint8 descriptors are unit vectors x 512


def fit_vocabulary(descriptors: NDArray[np.uint8], clusters: int, seed: int) -> NDArray[np.float32]:
    """VLAD vocabulary (C, 128) float32 of SIFT descriptors (N, 128) uint8, in unit-descriptor space."""
    x = descriptors.astype(np.float64) / 512.0  # float64: sklearn's float32 distance path upcasts, ~5x slower
    kmeans = MiniBatchKMeans(n_clusters=min(clusters, len(x)), random_state=seed, n_init=3, batch_size=1024)
    return np.ascontiguousarray(kmeans.fit(x).cluster_centers_, dtype=np.float32)


def vlad(descriptors: NDArray[np.uint8], centroids: NDArray[np.float32]) -> NDArray[np.float32]:
    """VLAD (C * 128,) float32, L2-normalised, of SIFT descriptors (N, 128) uint8 under vocabulary (C, 128)."""
    C = len(centroids)
    out = np.zeros((C, centroids.shape[1]), dtype=np.float32)
    if len(descriptors):
        x = descriptors.astype(np.float32) * SIFT_SCALE
        # nearest centroid by squared distance |c|^2 - 2 x.c (|x|^2 is common to all)
        assign = np.argmin((centroids * centroids).sum(axis=1) - 2.0 * (x @ centroids.T), axis=1)
        for c in np.unique(assign):  # C sums of residuals; np.add.at is several times slower
            members = x[assign == c]
            out[c] = members.sum(axis=0) - len(members) * centroids[c]
        norms = np.linalg.norm(out, axis=1, keepdims=True)
        out = np.divide(out, norms, out=np.zeros_like(out), where=norms > 0)  # intra-normalisation
    flat = np.sign(out) * np.sqrt(np.abs(out))  # power normalisation
    return _unit(flat.ravel())


def thumbnail(gray: NDArray[np.uint8], size: tuple[int, int]) -> NDArray[np.float32]:
    """Thumbnail descriptor (w * h + 128,) float32, L2-normalised, of an (H, W) uint8 image; size = (w, h)."""
    small = cv2.resize(gray, size, interpolation=cv2.INTER_AREA).astype(np.float32)
    z = (small - small.mean()) / max(float(small.std()), 1.0)
    gy, gx = np.gradient(z)
    mag, ang = np.hypot(gx, gy), np.mod(np.arctan2(gy, gx), 2 * np.pi)
    b = np.minimum((ang / (2 * np.pi) * 8).astype(np.int64), 7)
    h, w = z.shape
    cell = (np.arange(h)[:, None] * 4 // h) * 4 + (np.arange(w)[None, :] * 4 // w)  # 4 x 4 grid
    hist = np.zeros(16 * 8, dtype=np.float32)
    np.add.at(hist, (cell * 8 + b).ravel(), mag.ravel())
    return _unit(np.concatenate([_unit(z.ravel()), _unit(np.sqrt(hist))]))


def retrieve(query: NDArray[np.float32], keyframes: NDArray[np.float32], centres: NDArray[np.float64], k: int,
             prior_xy: NDArray[np.float64] | None = None,
             radius_m: float = np.inf) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
    """Indices (k',) of the k keyframes most similar to `query` (D,) among keyframes (K, D), and their scores (k',).

    With prior_xy (2,) only keyframes whose centre (K, 3) lies within radius_m
    horizontally are candidates; k' < k when fewer are (0: none near the prior).
    """
    scores = keyframes @ query
    candidates = np.arange(len(keyframes))
    if prior_xy is not None:
        near = np.linalg.norm(centres[:, :2] - np.asarray(prior_xy, dtype=np.float64)[:2], axis=1) <= radius_m
        candidates = candidates[near]
    order = candidates[np.argsort(-scores[candidates], kind="stable")[:k]]
    return order.astype(np.int64), scores[order]


def _unit(v: NDArray[np.float32]) -> NDArray[np.float32]:
    n = float(np.linalg.norm(v))
    return (v / n).astype(np.float32) if n > 0 else v.astype(np.float32)
