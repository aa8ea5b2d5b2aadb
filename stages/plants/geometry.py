"""Plant geometry of seed 001 §2.2.2: centre, enveloping cylinder (radius R), height and the inclined cone.

- Minimum enclosing circle (Welzl 1991, randomised incremental, on the convex
  hull's vertices, scipy.spatial.ConvexHull): the smallest vertical cylinder
  holding the plant, i.e. the seed's envelope with the least radius R.
- Cone: the seed inclines the cylinder "inwards towards the soil". Here it is
  the vertical-axis truncated cone through the plant centre whose top circle
  is the cylinder's (radius R at the plant top) and whose bottom circle (radius
  `base_radius_m`, at ground level) is the smallest that still holds the
  plant's points: the tightest inward inclination. `inclination_deg` is the
  angle of its side from the vertical (0: a cylinder) and the apex, where the
  sides meet, lies `apex_depth_m` below the ground (infinite for a cylinder).
- Row order: the row direction is the axial mean of the directions from each
  plant to its nearest neighbour (plants are closer along a row than across),
  which, unlike the principal axis of the centres, still holds for fields wider
  than long; PCA is the fallback for fewer than 3 plants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError, cKDTree


@dataclass(frozen=True)
class Cone:
    """The inclined envelope of a plant (seed 001 §2.2.2, Fig. 4a); see the module docstring."""

    top_radius_m: float  # R, at the plant top
    base_radius_m: float  # at ground level
    height_m: float  # ground to top
    inclination_deg: float  # side from the vertical, inwards towards the soil

    @property
    def apex_depth_m(self) -> float:
        """Depth of the apex below ground (inf for a cylinder)."""
        spread = self.top_radius_m - self.base_radius_m
        return math.inf if spread <= 1e-12 else self.base_radius_m * self.height_m / spread


Circle = tuple[float, float, float]  # centre x, centre y, radius


def _circle2(a: tuple[float, float], b: tuple[float, float]) -> Circle:
    cx, cy = (a[0] + b[0]) / 2, (a[1] + b[1]) / 2
    return cx, cy, math.hypot(a[0] - cx, a[1] - cy)


def _circle3(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> Circle:
    """Circumcircle of a triangle; for (near) collinear points the circle on the farthest pair."""
    bx, by, cx, cy = b[0] - a[0], b[1] - a[1], c[0] - a[0], c[1] - a[1]
    d = 2.0 * (bx * cy - by * cx)
    if abs(d) < 1e-14:
        return max((_circle2(a, b), _circle2(a, c), _circle2(b, c)), key=lambda t: t[2])
    b2, c2 = bx * bx + by * by, cx * cx + cy * cy
    ux, uy = (cy * b2 - by * c2) / d, (bx * c2 - cx * b2) / d
    return a[0] + ux, a[1] + uy, math.hypot(ux, uy)


def min_enclosing_circle(xy: NDArray[np.float64], seed: int = 0) -> tuple[NDArray[np.float64], float]:
    """Centre (2,) and radius of the smallest circle holding the points (M, 2) (Welzl, on hull vertices).

    The randomised incremental form of Welzl's algorithm, in plain floats: a
    hull has tens of vertices, where numpy's per-call cost would dominate.
    """
    pts = np.asarray(xy, dtype=np.float64)
    if len(pts) >= 3:
        try:
            pts = pts[ConvexHull(pts).vertices]
        except QhullError:  # collinear or degenerate: the extreme pair decides
            pass
    p = [(float(a), float(b)) for a, b in pts[np.random.default_rng(seed).permutation(len(pts))]]
    eps = 1e-12

    def inside(q: tuple[float, float], c: Circle) -> bool:
        return math.hypot(q[0] - c[0], q[1] - c[1]) <= c[2] + eps

    c: Circle = (p[0][0], p[0][1], 0.0)
    for i in range(1, len(p)):
        if inside(p[i], c):
            continue
        c = (p[i][0], p[i][1], 0.0)
        for j in range(i):
            if inside(p[j], c):
                continue
            c = _circle2(p[i], p[j])
            for k in range(j):
                if not inside(p[k], c):
                    c = _circle3(p[i], p[j], p[k])
    return np.array([c[0], c[1]]), c[2]


def _outer_layers(xy: NDArray[np.float64], layers: int) -> NDArray[np.int64]:
    """Indices of the points on the first `layers` convex layers (onion peeling): removing fewer than
    `layers` points never lets a point inside them reach the enclosing circle."""
    idx = np.arange(len(xy))
    out: list[NDArray[np.int64]] = []
    for _ in range(layers):
        if len(idx) <= 3:
            out.append(idx)
            break
        try:
            v = ConvexHull(xy[idx]).vertices
        except QhullError:
            out.append(idx)
            break
        out.append(idx[v])
        idx = np.delete(idx, v)
    return np.concatenate(out) if out else idx


def trimmed_enclosing_circle(
    xy: NDArray[np.float64], trim_points: int, trim_m: float = 0.0
) -> tuple[NDArray[np.float64], float]:
    """Minimum enclosing circle with up to `trim_points` points peeled off: (centre (2,), radius).

    At each step the point on the circle whose removal shrinks it most is
    dropped, while that shrinks it by more than trim_m. A stray point (a leaf
    tip, a surviving outlier) defines the circle alone and goes first; on a
    dense outline each peel costs a fraction of the noise, which also offsets
    the enclosing circle's outward bias from the range noise.
    """
    cand = xy[_outer_layers(xy, trim_points + 1)]
    keep = np.ones(len(cand), dtype=bool)
    c, r = min_enclosing_circle(cand)
    for _ in range(trim_points):
        if keep.sum() <= 3:
            break
        idx = np.flatnonzero(keep)
        support = idx[np.abs(np.linalg.norm(cand[idx] - c, axis=1) - r) < 1e-9]
        best: tuple[float, int, NDArray[np.float64]] | None = None
        for s in support:
            keep[s] = False
            cs, rs = min_enclosing_circle(cand[keep])
            keep[s] = True
            if r - rs > trim_m and (best is None or rs < best[0]):
                best = (rs, int(s), cs)
        if best is None:
            break
        r, c = best[0], best[2]
        keep[best[1]] = False
    return c, r


def fit_cone(
    d: NDArray[np.float64],
    h: NDArray[np.float64],
    top_radius: float,
    height: float,
    max_fraction: float = 0.6,
    bins: int = 6,
    quantile: float = 0.98,
    min_points: int = 10,
) -> Cone:
    """Tightest inward-inclined envelope of points at horizontal distance d (M,) and height above ground h (M,).

    The envelope's top circle is the cylinder's (radius R at the plant top);
    a point at height fraction t = h / height needs a base radius of at least
    (d - R t) / (1 - t). The radius profile is taken robustly: the `quantile`
    of d in `bins` slices of t up to `max_fraction`, each slice judged at its
    upper edge (slices with fewer than `min_points` are skipped); the base is
    the largest need, clipped to [0, R]. Higher slices are left out: their need
    divides the range noise by 1 - t, and the top of the envelope is the
    cylinder's anyway. When no slice is seen (a lidar above the canopy never
    sees under an overhang), the base is unobserved and the cone stays the
    cylinder, the safe envelope.
    """
    if height <= 0 or len(d) == 0:
        return Cone(top_radius, top_radius, max(height, 0.0), 0.0)
    t = h / height
    edges = np.linspace(0.0, max_fraction, bins + 1)
    base, seen = 0.0, False
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (t >= lo) & (t < hi)
        if np.count_nonzero(sel) >= min_points:
            seen = True
            base = max(base, (float(np.quantile(d[sel], quantile)) - top_radius * hi) / (1.0 - hi))
    if not seen:  # the underside is hidden (overhang seen from above): the base is unobserved, keep the cylinder
        base = top_radius
    base = float(np.clip(base, 0.0, top_radius))
    return Cone(top_radius, base, height, math.degrees(math.atan2(top_radius - base, height)))


def row_axes(centres: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Unit row direction (2,) and across direction (2,) (the row direction turned +90 deg) of centres (P, 2)."""
    if len(centres) >= 3:
        _, nn = cKDTree(centres).query(centres, k=2)
        vec = centres[nn[:, 1]] - centres
        ang = 2.0 * np.arctan2(vec[:, 1], vec[:, 0])  # axial: a direction and its opposite agree
        a = 0.5 * math.atan2(float(np.sin(ang).sum()), float(np.cos(ang).sum()))
        u = np.array([math.cos(a), math.sin(a)])
    elif len(centres) == 2:
        u = centres[1] - centres[0]
        u = u / (np.linalg.norm(u) or 1.0)
    else:
        u = np.array([1.0, 0.0])
    if u[0] < -1e-9 or (abs(u[0]) <= 1e-9 and u[1] < 0):  # rows run eastwards (or northwards)
        u = -u
    return u, np.array([-u[1], u[0]])


def row_order(centres: NDArray[np.float64], row_gap_m: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Order (P,) of the plants: rows by their across coordinate, then along each row; and each plant's row (P,)."""
    if len(centres) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    u, v = row_axes(centres)
    across, along = centres @ v, centres @ u
    by_across = np.argsort(across, kind="stable")
    row_sorted = np.concatenate([[0], np.cumsum(np.diff(across[by_across]) > row_gap_m)])
    row = np.empty(len(centres), np.int64)
    row[by_across] = row_sorted
    return np.lexsort((along, row)), row
