"""Cross-date registration of plant centres (and static structure points): new date -> reference, robust.

Why not ICP from the initial guess: each date is georegistered with its own
GNSS bias (2-3 m) while plants stand 0.3-0.5 m apart along a row, so the
nearest neighbour of a plant is usually the wrong plant. Instead:

1. vote (a Hough transform over yaw x translation, correspondence-free): for
   each yaw step every pair (new point, reference point) within max_offset_m
   votes for the translation that would overlay them; true alignments pile up
   in one cell, wrong ones scatter. The yaw step is chosen so that half a step
   moves the farthest point by half a cell;
2. the distinct peaks (non-maximum suppression, then `distinct_m` apart as
   alignments) are each refined by ICP on mutual nearest neighbours with a
   Cauchy weight and a shrinking gate (weighted 2-D Kabsch), and scored by
   their inliers (structure points weigh `structure_weight`);
3. refuse rather than guess: too few inliers, too small a part of the smaller
   set, a runner-up (a distinct alignment) matching at least
   `max_ambiguity_ratio` of the best's plants (a periodic row shifted by one
   plant) unless static structure decides (the best matches
   `min_structure_margin` more structure points: plants cannot tell the
   shifts of a periodic row apart, a post can), or too large a residual;
4. with 3-D centres (x, y, ground height) the height offset, and roll/pitch
   when the inliers spread in 2-D, come from a linear fit of the height
   residuals, so the horizontal fit is never traded for the vertical.

The covariance is the Gauss-Newton one of the point-to-point fit at the
inliers' centroid, plus floors; unobserved axes get the configured loose sigmas.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from stages.season.config import RegistrationConfig
from stages.season.geometry import apply, hat, inv, kabsch_2d, pose, rot_xy, rot_z, spread_rms
from stages.season.types import F64, Registration, SeasonError, as_points

I64 = NDArray[np.int64]


@dataclass(frozen=True)
class _Sets:
    """The two point sets (new already moved by the initial guess), with the reference trees."""

    ref: F64  # (N, 3)
    new: F64  # (M, 3)
    ref_s: F64  # (S, 3) structure
    new_s: F64  # (S', 3)
    tree: cKDTree
    tree_s: cKDTree | None


@dataclass(frozen=True)
class _Fit:
    T: F64  # (4, 4) horizontal alignment of the (moved) new set
    score: float
    pairs: I64  # (k, 2) plant pairs (ref, new)
    pairs_s: I64  # (k', 2) structure pairs


def _mutual(tree: cKDTree, ref: F64, p: F64, gate: float) -> tuple[I64, F64]:
    """Pairs (k, 2) (ref index, p index) that are mutual nearest neighbours within gate (xy), with distances (k,)."""
    if not len(p):
        return np.zeros((0, 2), np.int64), np.zeros(0)
    d, j = tree.query(p, distance_upper_bound=gate)
    i = np.flatnonzero(np.isfinite(d))
    if not len(i):
        return np.zeros((0, 2), np.int64), np.zeros(0)
    _, back = cKDTree(p).query(ref[j[i]])
    keep = back == i
    return np.column_stack([j[i][keep], i[keep]]).astype(np.int64), d[i][keep]


def _match(s: _Sets, T: F64, gate: float) -> tuple[I64, F64, I64, F64]:
    p = apply(T, s.new)[:, :2]
    pairs, d = _mutual(s.tree, s.ref[:, :2], p, gate)
    if s.tree_s is None:
        return pairs, d, np.zeros((0, 2), np.int64), np.zeros(0)
    ps, ds = _mutual(s.tree_s, s.ref_s[:, :2], apply(T, s.new_s)[:, :2], gate)
    return pairs, d, ps, ds


def _icp(s: _Sets, T: F64, cfg: RegistrationConfig) -> _Fit:
    """Refine a candidate alignment on mutual nearest neighbours, gate shrinking to inlier_m; score at inlier_m."""
    gate = 1.5 * cfg.vote_cell_m + cfg.inlier_m
    for _ in range(cfg.icp_iterations):
        pairs, d, ps, ds = _match(s, T, gate)
        if len(pairs) + len(ps) < 3:
            break
        src = np.vstack([s.new[pairs[:, 1], :2], s.new_s[ps[:, 1], :2]])
        dst = np.vstack([s.ref[pairs[:, 0], :2], s.ref_s[ps[:, 0], :2]])
        w = np.concatenate([np.ones(len(pairs)), np.full(len(ps), cfg.structure_weight)])
        w = w / (1.0 + (np.concatenate([d, ds]) / cfg.icp_kernel_m) ** 2)
        if w.sum() <= 0:
            break
        yaw, t = kabsch_2d(src, dst, w)
        T_new = pose(rot_z(yaw), np.array([t[0], t[1], 0.0]))
        moved = spread_rms(T_new, T, s.new)
        T = T_new
        if gate <= cfg.inlier_m and moved < 1e-7:
            break
        gate = max(cfg.inlier_m, gate * 0.6)
    pairs, _, ps, _ = _match(s, T, cfg.inlier_m)
    return _Fit(T, len(pairs) + cfg.structure_weight * len(ps), pairs, ps)


def _votes(s: _Sets, cfg: RegistrationConfig) -> list[F64]:
    """Distinct candidate alignments (4, 4) of the yaw x translation vote, best first."""
    rng = np.random.default_rng(0)
    sub = s.new if len(s.new) <= cfg.max_vote_points else s.new[rng.choice(len(s.new), cfg.max_vote_points, False)]
    groups = [(sub[:, :2], s.ref[:, :2], s.tree, 1.0)]
    if s.tree_s is not None and len(s.new_s):
        groups.append((s.new_s[:, :2], s.ref_s[:, :2], s.tree_s, cfg.structure_weight))
    c = s.new[:, :2].mean(axis=0)
    radius = max(float(np.max(np.linalg.norm(s.new[:, :2] - c, axis=1))), 1.0)
    half_steps = int(np.ceil(cfg.max_yaw_rad * radius / cfg.vote_cell_m))  # half a step moves `radius` half a cell
    n_yaw = min(cfg.max_yaw_steps, 2 * half_steps + 1)
    yaws = np.linspace(-cfg.max_yaw_rad, cfg.max_yaw_rad, n_yaw) if n_yaw > 1 else np.zeros(1)
    nb = int(np.ceil(cfg.max_offset_m / cfg.vote_cell_m))
    edges = np.arange(-nb, nb + 1) * cfg.vote_cell_m
    peaks: list[tuple[float, F64]] = []
    for yaw in yaws:
        R = rot_z(float(yaw))[:2, :2]
        H = np.zeros((len(edges) - 1, len(edges) - 1))
        for pts, ref, tree, weight in groups:
            p = (pts - c) @ R.T + c
            sdm = cKDTree(p).sparse_distance_matrix(tree, cfg.max_offset_m, output_type="ndarray")
            if len(sdm):
                d = ref[sdm["j"]] - p[sdm["i"]]
                H += weight * np.histogram2d(d[:, 0], d[:, 1], bins=[edges, edges])[0]
        Hs = ndimage.uniform_filter(H, size=3, mode="constant") * 9.0  # a true peak split over cells is summed
        top = np.argwhere((Hs == ndimage.maximum_filter(Hs, size=5, mode="constant")) & (Hs > 0))
        top = top[np.argsort(-Hs[top[:, 0], top[:, 1]], kind="stable")[: cfg.candidates]]
        for i, j in top:
            t = np.array([edges[i], edges[j]]) + cfg.vote_cell_m / 2
            peaks.append((float(Hs[i, j]), pose(rot_z(float(yaw)), np.append(c + t - R @ c, 0.0))))
    peaks.sort(key=lambda x: -x[0])
    kept: list[F64] = []
    for _, T in peaks:
        if all(spread_rms(T, K, sub) > cfg.distinct_m for K in kept):
            kept.append(T)
            if len(kept) == cfg.candidates:
                break
    return kept


def _vertical(s: _Sets, T: F64, pairs: I64, cfg: RegistrationConfig) -> tuple[F64, bool]:
    """T with the height offset (and roll/pitch when the inliers spread in 2-D) fitted; whether tilt was fitted."""
    q = apply(T, s.new[pairs[:, 1]])
    dz = s.ref[pairs[:, 0], 2] - q[:, 2]
    centre = q.mean(axis=0)
    xy = q[:, :2] - centre[:2]
    minor = float(np.sqrt(max(np.linalg.eigvalsh(np.cov(xy.T))[0], 0.0))) if len(xy) > 2 else 0.0
    tilt = minor >= cfg.min_tilt_spread_m
    if tilt:
        a, b, cc = np.linalg.lstsq(np.column_stack([np.ones(len(xy)), xy]), dz, rcond=None)[0]
        R = rot_xy(float(cc), float(-b))
    else:
        a, R = float(np.mean(dz)), np.eye(3)
    T_v = pose(R, centre + np.array([0.0, 0.0, a]) - R @ centre)
    return T_v @ T, tilt


def _covariance(s: _Sets, fit: _Fit, T_final: F64, T0: F64, use_z: bool, tilt: bool,
                cfg: RegistrationConfig) -> tuple[F64, F64]:
    """Covariance (6, 6) gtsam [rot, trans] of the fit at the inliers' centroid in the new date's own frame."""
    src = apply(inv(T0), np.vstack([s.new[fit.pairs[:, 1]], s.new_s[fit.pairs_s[:, 1]]]))
    dst = np.vstack([s.ref[fit.pairs[:, 0]], s.ref_s[fit.pairs_s[:, 0]]])
    T_own = T_final @ T0
    r = dst - apply(T_own, src)
    n = len(src)
    var_h = max(float(np.sum(r[:, :2] ** 2)) / max(2 * n - 3, 1), 1e-12)
    var_z = max(float(np.sum(r[:, 2] ** 2)) / max(n - (3 if tilt else 1), 1), 1e-12)
    centre = src.mean(axis=0)
    H = np.zeros((6, 6))
    for p in src - centre:
        J = np.hstack([-hat(p), np.eye(3)])  # residual (3,) per [rot, trans] perturbation at the centre
        H += J[:2].T @ J[:2] / var_h
        if use_z:
            H += np.outer(J[2], J[2]) / var_z
    obs = [2, 3, 4] + ([5] if use_z else []) + ([0, 1] if use_z and tilt else [])
    obs.sort()
    cov = np.diag([cfg.unobserved_sigma_rad**2] * 3 + [cfg.unobserved_sigma_m**2] * 3)
    sub = np.linalg.inv(H[np.ix_(obs, obs)])
    floors = np.array([cfg.sigma_floor_rad**2] * 3 + [cfg.sigma_floor_m**2] * 3)[obs]
    cov[np.ix_(obs, obs)] = sub + np.diag(floors)
    return cov, centre


def register_centres(ref_centres: F64, new_centres: F64, config: RegistrationConfig, *, initial: F64 | None = None,
                     ref_structure: F64 | None = None, new_structure: F64 | None = None) -> Registration:
    """Rigid transform new -> reference of plant centres (N, 2|3) and (M, 2|3), or a refusal saying why.

    initial (4, 4): guess of new -> reference (default identity: both dates georegistered to the field ENU);
    the search covers max_offset_m and max_yaw_rad around it. ref_structure / new_structure (S, 2|3): static
    structure points, matched only among themselves. Heights are used when both centre sets are 3-D.
    """
    cfg = config
    ref, new = as_points(ref_centres, "reference centres"), as_points(new_centres, "new centres")
    use_z = np.shape(ref_centres)[1] == 3 and np.shape(new_centres)[1] == 3
    T0 = np.eye(4) if initial is None else np.asarray(initial, dtype=np.float64)
    if T0.shape != (4, 4) or not np.all(np.isfinite(T0)):
        raise SeasonError(f"season: registration initial guess must be a finite (4, 4) transform, got {T0.shape}")
    rs = np.zeros((0, 3)) if ref_structure is None else as_points(ref_structure, "reference structure points")
    ns = np.zeros((0, 3)) if new_structure is None else as_points(new_structure, "new structure points")
    n_min = min(len(ref), len(new))
    if n_min < cfg.min_points:
        return _refused(f"too few plant centres ({len(ref)} reference, {len(new)} new; at least {cfg.min_points})")
    s = _Sets(ref, apply(T0, new), rs, apply(T0, ns), cKDTree(ref[:, :2]),
              cKDTree(rs[:, :2]) if len(rs) and len(ns) else None)
    fits = sorted((_icp(s, T, cfg) for T in _votes(s, cfg)), key=lambda f: -f.score)
    if not fits:
        return _refused(f"no pair of centres lies within max_offset_m ({cfg.max_offset_m} m) of each other")
    best = fits[0]
    runner = next((f for f in fits[1:] if spread_rms(f.T, best.T, s.new) > cfg.distinct_m), None)
    k = len(best.pairs)
    frac = k / n_min
    ratio = len(runner.pairs) / k if runner is not None and k else 0.0
    structure_margin = len(best.pairs_s) - (len(runner.pairs_s) if runner is not None else 0)
    d = apply(best.T, s.new[best.pairs[:, 1]])[:, :2] - s.ref[best.pairs[:, 0], :2] if k else np.zeros((0, 2))
    rms = float(np.sqrt(np.mean(np.sum(d**2, axis=1)))) if k else float("nan")
    runner_score = runner.score if runner is not None else 0.0
    confidence = float(max(0.0, 1.0 - runner_score / best.score)) if best.score > 0 else 0.0
    found = Registration(False, "", None, k, frac, rms, len(runner.pairs) if runner is not None else 0, confidence,
                         best.pairs, None, None)
    if k < cfg.min_inliers:
        return replace(found, reason=f"too few inliers ({k} < {cfg.min_inliers})")
    if frac < cfg.min_inlier_fraction:
        return replace(found, reason=f"inliers are {frac:.0%} of the smaller set (< {cfg.min_inlier_fraction:.0%})")
    if ratio >= cfg.max_ambiguity_ratio and runner is not None and structure_margin < cfg.min_structure_margin:
        shift = spread_rms(runner.T, best.T, s.new)
        return replace(found, reason=f"ambiguous: an alignment {shift:.2f} m away matches {len(runner.pairs)} plants "
                                     f"against {k} (ratio {ratio:.2f} >= {cfg.max_ambiguity_ratio}) and structure "
                                     f"does not decide ({structure_margin} more structure points)")
    if rms > cfg.max_rms_m:
        return replace(found, reason=f"inlier RMS {rms * 100:.1f} cm exceeds {cfg.max_rms_m * 100:.1f} cm")
    T_final, tilt = _vertical(s, best.T, best.pairs, cfg) if use_z else (best.T, False)
    cov, centre = _covariance(s, best, T_final, T0, use_z, tilt, cfg)
    return replace(found, ok=True, T_ref_new=T_final @ T0, covariance=cov, centre_new=centre)


def _refused(reason: str) -> Registration:
    return Registration(False, reason, None, 0, 0.0, float("nan"), 0, 0.0, np.zeros((0, 2), np.int64), None, None)
