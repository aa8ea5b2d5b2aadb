"""The season pose graph in gtsam: every date's keyframes in one frame (ARCHITECTURE.md "seasonal merge").

One Pose3 per keyframe (a date's trajectory subsampled every keyframe_spacing_m
or keyframe_yaw_rad), integer keys `slot * KEY_STRIDE + i` so the graph writes
as g2o. Factors:
- odometry: BetweenFactorPose3 of consecutive keyframes, the date's own
  relative pose, sigmas growing with the distance (no kernel: it is the date's
  own map, already fused);
- GNSS: GPSFactor on the keyframe nearest each fix (Huber by default), sigmas
  scaled so a date's correlated fixes weigh as gnss_effective_fixes;
- cross-date: BetweenFactorPose3 between the keyframes of two dates nearest the
  matched plants, measuring T_a_j^-1 T_a_b T_b_i; the registration covariance
  is moved there with Pose3.AdjointMap (Cauchy by default);
- a weak level prior per date; a gauge prior only when no date has GNSS.
Solved with gtsam.LevenbergMarquardtOptimizer from an initial guess seeded by
consensus over the cross-date constraints, so an outlier constraint does not
seed LM and the redescending kernel can drop it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gtsam
import numpy as np

from stages.season.config import PoseGraphConfig
from stages.season.geometry import apply, inv, kabsch_3d, pose, spread_rms
from stages.season.types import F64, CrossDateConstraint, DateMap, SeasonError
from stages.trajectory.inputs import robust

KEY_STRIDE = 1_000_000  # keys of date slot s: s * KEY_STRIDE + keyframe index


@dataclass(frozen=True, eq=False)
class Keyframes:
    """A date's subsampled trajectory in its own frame, with the GNSS fix attached to each keyframe (NaN: none)."""

    date: str
    t: F64  # (K,)
    T_own: F64  # (K, 4, 4)
    gnss_xyz: F64  # (K, 3) fix moved to the keyframe time, NaN rows without a fix
    gnss_sigma: F64  # (K, 3) sigmas as reported (scaling for correlation happens in the graph)


@dataclass(frozen=True, eq=False)
class SeasonGraph:
    """The gtsam graph of a season with what each between-factor is (for the report and the g2o file)."""

    graph: gtsam.NonlinearFactorGraph
    between: list[tuple[int, int, F64, F64]]  # (key a, key b, measured (4, 4), covariance (6, 6)) of every Between
    cross: list[tuple[int, int, int, F64, F64]]  # (constraint index, key a, key b, measured, covariance)


def key(slot: int, i: int) -> int:
    return slot * KEY_STRIDE + i


def select_keyframes(T: F64, spacing_m: float, yaw_rad: float) -> np.ndarray:
    """Indices of the poses T (K, 4, 4) kept: the first, each after spacing_m travelled or yaw_rad turned, the last."""
    keep = [0]
    dist = 0.0
    for k in range(1, len(T)):
        dist += float(np.linalg.norm(T[k, :3, 3] - T[k - 1, :3, 3]))
        R = T[keep[-1], :3, :3].T @ T[k, :3, :3]
        turned = abs(np.arctan2(R[1, 0], R[0, 0]))
        if dist >= spacing_m or turned >= yaw_rad:
            keep.append(k)
            dist = 0.0
    if keep[-1] != len(T) - 1:
        keep.append(len(T) - 1)
    return np.asarray(keep, dtype=np.int64)


def keyframes_of(dm: DateMap, cfg: PoseGraphConfig) -> Keyframes:
    """The date's keyframes and, per keyframe, the nearest fix within gnss_max_dt_s moved by the own motion between."""
    idx = select_keyframes(dm.T_world_base, cfg.keyframe_spacing_m, cfg.keyframe_yaw_rad)
    if len(idx) >= KEY_STRIDE:
        raise SeasonError(f"season: date {dm.date}: {len(idx)} keyframes exceed the key space ({KEY_STRIDE})")
    t = dm.t[idx]
    z = np.full((len(idx), 3), np.nan)
    sig = np.full((len(idx), 3), np.nan)
    g = dm.gnss
    if g is not None and len(g.t):
        j = np.zeros(len(t), dtype=np.int64)
        if len(g.t) > 1:
            j = np.clip(np.searchsorted(g.t, t), 1, len(g.t) - 1)
            j = np.where(np.abs(g.t[j - 1] - t) <= np.abs(g.t[j] - t), j - 1, j)
        ok = np.abs(g.t[j] - t) <= cfg.gnss_max_dt_s
        p = dm.T_world_base[:, :3, 3]
        at_fix = np.column_stack([np.interp(g.t[j], dm.t, p[:, a]) for a in range(3)])
        z[ok] = g.xyz[j[ok]] - (at_fix[ok] - p[idx[ok]])
        sig[ok] = g.sigma[j[ok]]
    return Keyframes(dm.date, t, dm.T_world_base[idx], z, sig)




def _odometry_sigmas(rel: F64, cfg: PoseGraphConfig) -> F64:
    d = float(np.linalg.norm(rel[:3, 3]))
    s_t = cfg.odometry_sigma_m + cfg.odometry_sigma_per_m * d
    s_r = cfg.odometry_sigma_rad + cfg.odometry_sigma_rad_per_m * d
    rp = cfg.odometry_sigma_roll_pitch_rad
    return np.array([rp, rp, s_r, s_t, s_t, cfg.odometry_sigma_z_m])


def cross_factor(c: CrossDateConstraint, a: Keyframes, b: Keyframes) -> tuple[int, int, F64, F64]:
    """(keyframe of a, keyframe of b, measured relative pose (4, 4), its covariance (6, 6)) of a constraint."""
    centre_a = apply(c.T_a_b, c.centre_b[None])[0]
    j = int(np.argmin(np.linalg.norm(a.T_own[:, :2, 3] - centre_a[:2], axis=1)))
    i = int(np.argmin(np.linalg.norm(b.T_own[:, :2, 3] - c.centre_b[:2], axis=1)))
    M = inv(a.T_own[j]) @ c.T_a_b @ b.T_own[i]
    Ad = gtsam.Pose3(inv(b.T_own[i]) @ pose(np.eye(3), c.centre_b)).AdjointMap()
    cov = Ad @ c.covariance @ Ad.T
    return j, i, M, (cov + cov.T) / 2


def build_graph(kfs: Sequence[Keyframes], constraints: Sequence[CrossDateConstraint], cfg: PoseGraphConfig,
                ) -> SeasonGraph:
    """The season graph over the keyframes of every date (slot = position in kfs) and the constraints."""
    slot = {k.date: s for s, k in enumerate(kfs)}
    graph = gtsam.NonlinearFactorGraph()
    between: list[tuple[int, int, F64, F64]] = []
    cross: list[tuple[int, int, int, F64, F64]] = []
    any_gnss = any(np.isfinite(k.gnss_xyz[:, 0]).any() for k in kfs)
    for s, kf in enumerate(kfs):
        for i in range(len(kf.t) - 1):
            rel = inv(kf.T_own[i]) @ kf.T_own[i + 1]
            cov = np.diag(_odometry_sigmas(rel, cfg) ** 2)
            graph.add(gtsam.BetweenFactorPose3(key(s, i), key(s, i + 1), gtsam.Pose3(rel),
                                               gtsam.noiseModel.Gaussian.Covariance(cov)))
            between.append((key(s, i), key(s, i + 1), rel, cov))
        lv = cfg.level_sigma_rad
        level = np.array([lv, lv, 10.0, 1e3, 1e3, 1e3])
        if not any_gnss and s == 0:
            level = np.array([lv, lv, cfg.gauge_sigma_rad] + [cfg.gauge_sigma_m] * 3)
        prior = gtsam.noiseModel.Diagonal.Sigmas(level)
        graph.add(gtsam.PriorFactorPose3(key(s, 0), gtsam.Pose3(kf.T_own[0]), prior))
        has = np.flatnonzero(np.isfinite(kf.gnss_xyz[:, 0]))
        scale = float(np.sqrt(max(1.0, len(has) / cfg.gnss_effective_fixes)))
        for g in has.tolist():
            base = gtsam.noiseModel.Diagonal.Sigmas(kf.gnss_sigma[g] * scale)
            noise = robust(base, cfg.gnss_kernel, cfg.gnss_kernel_k)
            graph.add(gtsam.GPSFactor(key(s, g), kf.gnss_xyz[g], noise))
    for n, c in enumerate(constraints):
        if c.date_a not in slot or c.date_b not in slot or c.date_a == c.date_b:
            raise SeasonError(f"season: constraint {c.date_a} <- {c.date_b} ({c.source}) names a date not in the "
                              "season")
        sa, sb = slot[c.date_a], slot[c.date_b]
        j, i, M, cov = cross_factor(c, kfs[sa], kfs[sb])
        noise = robust(gtsam.noiseModel.Gaussian.Covariance(cov), cfg.cross_kernel, cfg.cross_kernel_k)
        graph.add(gtsam.BetweenFactorPose3(key(sa, j), key(sb, i), gtsam.Pose3(M), noise))
        between.append((key(sa, j), key(sb, i), M, cov))
        cross.append((n, key(sa, j), key(sb, i), M, cov))
    return SeasonGraph(graph, between, cross)


def rigid_correction(T_own: F64, T_opt: F64) -> tuple[F64, float]:
    """Rigid C (4, 4) with T_opt ~ C T_own over the keyframes (positions and axes), and the position RMS left."""
    axes = lambda T: np.concatenate([T[:, :3, 3]] + [T[:, :3, 3] + T[:, :3, a] for a in range(3)])  # noqa: E731
    C = kabsch_3d(axes(T_own), axes(T_opt), np.ones(4 * len(T_own)))
    r = apply(C, T_own[:, :3, 3]) - T_opt[:, :3, 3]
    return C, float(np.sqrt(np.mean(np.sum(r**2, axis=1))))


def _consensus(cands: list[F64], probe: F64, tol: float) -> tuple[F64, int]:
    """The candidate agreeing (within tol at the probe points (N, 3)) with the most others, and that support."""
    support = [sum(spread_rms(a, b, probe) <= tol for b in cands) for a in cands]
    best = int(np.argmax(support))
    return cands[best], support[best]


def initial_poses(kfs: Sequence[Keyframes], constraints: Sequence[CrossDateConstraint], cfg: PoseGraphConfig,
                  known: Mapping[str, F64]) -> dict[str, F64]:
    """Initial keyframe poses (K, 4, 4) per date: known ones kept, the others placed greedily, best supported
    first, by consensus of the constraints to dates already placed (a date is only ever placed from placed dates,
    so one refused registration cannot seed a wrong guess); a date tied to none starts in its own frame."""
    C = {kf.date: rigid_correction(kf.T_own, known[kf.date])[0] for kf in kfs if kf.date in known}
    pending = [kf for kf in kfs if kf.date not in known]
    while pending:
        choice: tuple[int, int, F64] | None = None  # (support, position in pending, correction)
        for n, kf in enumerate(pending):
            cands = [C[c.date_a] @ c.T_a_b for c in constraints if c.date_b == kf.date and c.date_a in C]
            cands += [C[c.date_b] @ inv(c.T_a_b) for c in constraints if c.date_a == kf.date and c.date_b in C]
            if cands:
                T, support = _consensus(cands, kf.T_own[:, :3, 3], cfg.consensus_m)
                if choice is None or support > choice[0]:
                    choice = (support, n, T)
        n, T = (choice[1], choice[2]) if choice is not None else (0, np.eye(4))
        C[pending.pop(n).date] = T
    return {kf.date: known[kf.date] if kf.date in known else C[kf.date][None] @ kf.T_own for kf in kfs}


def optimise(sg: SeasonGraph, kfs: Sequence[Keyframes], init: Mapping[str, F64], cfg: PoseGraphConfig,
             ) -> tuple[gtsam.Values, dict[str, Any]]:
    """Levenberg-Marquardt from init; the values and a report (errors, iterations, cross-date residuals)."""
    values = gtsam.Values()
    for s, kf in enumerate(kfs):
        for i, T in enumerate(init[kf.date]):
            values.insert(key(s, i), gtsam.Pose3(T))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(cfg.max_iterations)
    params.setRelativeErrorTol(cfg.relative_error_tol)
    params.setAbsoluteErrorTol(1e-12)
    opt = gtsam.LevenbergMarquardtOptimizer(sg.graph, values, params)
    result = opt.optimize()
    residuals = []
    for _, ka, kb, M, cov in sg.cross:
        e = gtsam.Pose3(M).localCoordinates(result.atPose3(ka).between(result.atPose3(kb)))
        residuals.append(float(np.sqrt(e @ np.linalg.solve(cov, e))))
    return result, {"error_initial": float(sg.graph.error(values)), "error_final": float(sg.graph.error(result)),
                    "iterations": int(opt.iterations()), "cross_residual_sigmas": residuals}


def poses_of(values: gtsam.Values, kfs: Sequence[Keyframes]) -> dict[str, F64]:
    """Optimised keyframe poses (K, 4, 4) per date."""
    return {kf.date: np.stack([values.atPose3(key(s, i)).matrix() for i in range(len(kf.t))])
            for s, kf in enumerate(kfs)}


def write_g2o(sg: SeasonGraph, values: gtsam.Values, path: Path) -> None:
    """posegraph.g2o: the keyframe vertices and every between-factor (odometry and cross-date) with its Gaussian
    information. g2o has no GNSS or prior edge, so those stay out (gtsam.writeG2o writes Between factors only)."""
    g = gtsam.NonlinearFactorGraph()
    for ka, kb, M, cov in sg.between:
        g.add(gtsam.BetweenFactorPose3(ka, kb, gtsam.Pose3(M), gtsam.noiseModel.Gaussian.Covariance(cov)))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    gtsam.writeG2o(g, values, str(path))
