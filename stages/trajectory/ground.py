"""The trajectory's height, roll and pitch refined on the ground every lidar sees (continuous in time).

Why: a ground robot shakes on rough soil (1-4 Hz, a few tenths of a degree)
and no sensor of the rig measures it at that rate. Lidar odometry gives a pose
per sweep (10 Hz, and on a bare field its registration is degenerate), the
camera map a pose per keyframe (2 Hz), wheel odometry is planar. A spinning
lidar at 1.45 m sees the soil at 5-10 m, at grazing incidence: there a roll
error of 0.2 deg lifts the soil by 2-3.5 cm, and the G-PC's soil band becomes
thicker than a young plant is tall (demo date: 0.29 deg roll/pitch error over
0.5 s, 23-36 mm soil band, 699 plants found for 83).

The soil itself is the constraint. It is smooth at the cell size (`cell_m`)
and seen many times, from many poses, by every lidar; the shake is not. So:

1. a subsample of every sweep's and scan's points (`points_per_sweep`,
   `points_per_scan`, within `max_range_m`, below `max_base_height_m` in
   base_link: ground, not walls) is placed by the trajectory at each point's
   firing time, keeping its firing time and its offset v = R(t) q from the
   base_link origin (q: the point in base_link);
2. the soil surface h(x, y) is the median height of the points in each cell;
   cells whose spread (MAD) exceeds `max_cell_mad_m` (a post, a wall, a plant)
   are left out, and so are points more than `max_residual_m` off h;
3. a correction of the base_link pose, dz(t), droll(t), dpitch(t) (world axes,
   about the base_link origin), piecewise linear in time with knots every
   `knot_s`, is solved by linear least squares on the heights:
   z + dz + droll v_y - dpitch v_x = h(x, y), with a Huber kernel
   (iteratively reweighted), second differences of the knots as smoothness
   priors (`smooth_sigma_m`, `smooth_sigma_rad`) and weak priors on the
   correction itself (`prior_sigma_m`, `prior_sigma_rad`), which also fix what
   the points do not see (the pitch of across-track 2-D scans alone). The
   normal equations are banded (scipy.sparse), so the cost is linear in the
   survey length;
4. steps 2-3 are repeated `iterations` times, h from the corrected points.

The result is the trajectory sampled at the knots (denser than its keys: it
carries the shake) with the corrections applied. Horizontal position and
heading are left as they were: the ground does not see them.

Memory: the subsample (about 7 k points per survey second at the defaults,
28 bytes each) and one median per observed cell; the rest is per iteration.

Measured on the full demo date (163 s, camera map + cross-lane closures; README):
soil residual 23.0 -> 11.4 mm RMS, roll/pitch error over 0.5 s 0.287 -> 0.024
deg and height 10.9 -> 1.7 mm against the ground truth; plants 699 -> 89 found
for 83 (F1 0.18 -> 0.95, before the G-PC's turn and standstill rules).
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.linalg import spsolve
from scipy.spatial.transform import Rotation

from pipeline.types import Rig, Sweep
from stages.trajectory import se3
from stages.trajectory.config import GroundRefineConfig
from stages.trajectory.pushbroom import TimedPoses

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]


@dataclass(frozen=True, eq=False)
class RefinedTrajectory:
    """base_link poses in field ENU at the knot times, with what the refinement measured."""

    t: F64  # (K,)
    T_world_base: F64  # (K, 4, 4)
    correction: F64  # (K, 3) applied at each pose: dz (m), droll, dpitch (rad) on the soil; dx, dy (m), dyaw (rad) on structure
    report: dict[str, Any] = field(default_factory=dict)


def sample_points(sweeps: Iterable[Sweep], trajectory: TimedPoses, rig: Rig, *, min_range_m: float,
                  max_range_m: float, max_base_height_m: float, points_per_sweep: int, points_per_scan: int,
                  rng: np.random.Generator) -> tuple[F64, F32, F32, dict[str, int]]:
    """A random subsample of every sweep's and scan's points placed by the trajectory at each point's firing time:
    firing times (N,), offsets v = R(t) q from the base_link origin (N, 3) (q: the point in base_link) and the
    base_link origins p (N, 3), time ordered; the point in the world is p + v. Kept: range within
    [min_range_m, max_range_m], at most max_base_height_m high in base_link, inside the trajectory's span."""
    t0, t1 = float(trajectory.t[0]), float(trajectory.t[-1])
    ts: list[F64] = []
    qs: list[F32] = []
    counts = {"n_sweeps": 0, "n_scans": 0, "n_points": 0}
    for s in sweeps:
        if s.sensor not in rig:
            continue  # assemble_pushbroom names an unknown sensor; here it only has no points to give
        pts = np.asarray(s.points_xyz, dtype=np.float64)
        dt = np.zeros(pts.shape[0]) if s.point_dt is None else np.asarray(s.point_dt, dtype=np.float64)
        t = s.t + dt
        r = np.linalg.norm(pts, axis=1)
        q = se3.transform(rig[s.sensor].T_base_sensor, pts)
        ok = np.flatnonzero((r >= min_range_m) & (r <= max_range_m) & (t >= t0) & (t <= t1) & (q[:, 2] <= max_base_height_m))
        n = points_per_sweep if s.kind == "cloud" else points_per_scan
        counts["n_sweeps" if s.kind == "cloud" else "n_scans"] += 1
        if ok.size > n:
            ok = rng.choice(ok, n, replace=False)
        ts.append(t[ok])
        qs.append(q[ok].astype(np.float32))
    if not ts:
        return np.zeros(0), np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32), counts
    t = np.concatenate(ts)
    q = np.concatenate(qs)
    order = np.argsort(t, kind="stable")
    t, q = t[order], q[order]
    v = np.empty_like(q)
    p = np.empty_like(q)
    for a in range(0, t.size, 200_000):  # (n, 4, 4) poses only a block at a time
        T = se3.interpolate(trajectory.t, trajectory.T_world_base, t[a:a + 200_000])
        v[a:a + 200_000] = np.einsum("nij,nj->ni", T[:, :3, :3], q[a:a + 200_000].astype(np.float64))
        p[a:a + 200_000] = T[:, :3, 3]
    counts["n_points"] = int(t.size)
    return t, v, p, counts


def sample_with(sweeps: Iterable[Sweep], trajectory: TimedPoses, rig: Rig, cfg: Any, rng: np.random.Generator
                ) -> tuple[F64, F32, F32, dict[str, int]]:
    """sample_points with a refinement config's sampling fields (min_range_m, max_range_m, max_base_height_m,
    points_per_sweep, points_per_scan)."""
    return sample_points(sweeps, trajectory, rig, min_range_m=cfg.min_range_m, max_range_m=cfg.max_range_m,
                         max_base_height_m=cfg.max_base_height_m, points_per_sweep=cfg.points_per_sweep,
                         points_per_scan=cfg.points_per_scan, rng=rng)


def cells_by_height(xyz: F64, cell_m: float) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """The points (N >= 1, 3) grouped by horizontal cell of cell_m, each cell's from low to high: (order (N,),
    starts (C,), counts (C,)), cell k being order[starts[k]:starts[k] + counts[k]]. One sort, no np.unique (slow
    in numpy 2.4: stages.trajectory.scale.occupancy)."""
    ij = np.floor(xyz[:, :2] / cell_m).astype(np.int64)
    ij -= ij.min(0)
    cid = ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]
    order = np.lexsort((xyz[:, 2], cid))
    cs = cid[order]
    starts = np.flatnonzero(np.r_[True, cs[1:] != cs[:-1]])
    return order, starts, np.diff(np.r_[starts, cs.size])


def _cell_medians(xyz: F64, cell_m: float) -> tuple[F64, F64, NDArray[np.int64]]:
    """Per point (N,): the median height of its cell, the cell's median absolute deviation, and its point count."""
    order, starts, counts = cells_by_height(xyz, cell_m)
    zs = xyz[order, 2]
    med = zs[starts + (counts - 1) // 2]
    dev = np.abs(zs - np.repeat(med, counts))
    order2 = np.lexsort((dev, np.repeat(np.arange(starts.size), counts)))
    mad = dev[order2][starts + (counts - 1) // 2]
    out_med, out_mad, out_n = np.empty(zs.size), np.empty(zs.size), np.empty(zs.size, np.int64)
    out_med[order], out_mad[order], out_n[order] = np.repeat(med, counts), np.repeat(mad, counts), np.repeat(counts, counts)
    return out_med, out_mad, out_n


def _rotations(droll: F64, dpitch: F64) -> F64:
    """World-frame small rotations (N, 3, 3) about x (roll) and y (pitch)."""
    return Rotation.from_rotvec(np.column_stack([droll, dpitch, np.zeros_like(droll)])).as_matrix()


def knot_priors(n_knots: int, smooth: tuple[float, float, float], prior: tuple[float, float, float]) -> sp.csr_matrix:
    """(3K, 3K) information of the priors on K knots of 3 components: second differences with sigmas `smooth`, the
    value itself about 0 with sigmas `prior` (one per component)."""
    K = n_knots
    D = sp.diags([np.ones(K - 2), -2.0 * np.ones(K - 2), np.ones(K - 2)], [0, 1, 2], shape=(max(K - 2, 0), K))
    H = sp.csr_matrix((3 * K, 3 * K))
    for k in range(3):
        S = sp.csr_matrix((np.ones(K), (np.arange(K), 3 * np.arange(K) + k)), shape=(K, 3 * K))  # component k
        DS = D @ S
        H = H + (DS.T @ DS) / smooth[k] ** 2 + (S.T @ S) / prior[k] ** 2
    return H


def robust_solve(A: sp.csr_matrix, e: F64, H_prior: sp.csr_matrix, x_now: F64, sigma: float, kernel_k: float,
                 irls_iterations: int) -> F64:
    """The knot update dx (K, 3) minimising the Huber-weighted residuals e + A dx (sigma each) under the priors
    H_prior, which hold the total correction x_now + dx, not the update."""
    x = x_now.ravel()
    g_prior = H_prior @ x
    w = np.ones(e.size)
    dx = np.zeros(x.size)
    for _ in range(irls_iterations):
        Wd = sp.diags(w / sigma**2)
        H = (A.T @ Wd @ A + H_prior).tocsc()
        dx = -spsolve(H, A.T @ (Wd @ e) + g_prior)
        r = np.abs(e + A @ dx) / sigma
        w = np.where(r <= kernel_k, 1.0, kernel_k / np.maximum(r, 1e-12))  # Huber
    return dx.reshape(x_now.shape)


def _solve(j: NDArray[np.int64], a: F64, v: F64, e: F64, x_now: F64, cfg: GroundRefineConfig) -> F64:
    """The knot update dx (K, 3) minimising the robust height residuals e + J dx under the priors."""
    K = x_now.shape[0]
    n = e.size
    rows = np.repeat(np.arange(n), 6)
    cols = (3 * j[:, None] + np.arange(6)[None, :]).ravel()
    b = 1.0 - a
    jac = np.column_stack([b, b * v[:, 1], -b * v[:, 0], a, a * v[:, 1], -a * v[:, 0]]).ravel()
    A = sp.csr_matrix((jac, (rows, cols)), shape=(n, 3 * K))
    H_prior = knot_priors(K, (cfg.smooth_sigma_m, cfg.smooth_sigma_rad, cfg.smooth_sigma_rad),
                          (cfg.prior_sigma_m, cfg.prior_sigma_rad, cfg.prior_sigma_rad))
    return robust_solve(A, e, H_prior, x_now, cfg.point_sigma_m, cfg.kernel_k, cfg.irls_iterations)


def refine_on_ground(sweeps: Iterable[Sweep], trajectory: TimedPoses, rig: Rig, config: GroundRefineConfig,
                     seed: int = 0) -> RefinedTrajectory:
    """The trajectory (base_link in field ENU) with its height, roll and pitch refined on the soil the sweeps see.

    sweeps: time-ordered Sweeps of any lidar of the rig (3-D clouds and 2-D scans, per-point firing times).
    Returns the poses at the knot times; with fewer than `min_points` usable points it returns the trajectory
    at its own keys, unchanged, and says why in the report.
    """
    started = time.perf_counter()
    cfg = config
    rng = np.random.default_rng(seed)
    tk = np.asarray(trajectory.t, dtype=np.float64)
    T_keys = np.asarray(trajectory.T_world_base, dtype=np.float64)
    t, v32, p32, counts = sample_with(sweeps, trajectory, rig, cfg, rng)
    report: dict[str, Any] = {**counts, "knot_s": cfg.knot_s, "cell_m": cfg.cell_m}
    if t.size < cfg.min_points or tk[-1] - tk[0] < 2 * cfg.knot_s:
        report.update(applied=False, reason=f"{t.size} ground points (min_points {cfg.min_points}) over "
                                            f"{tk[-1] - tk[0]:.2f} s", elapsed_s=round(time.perf_counter() - started, 3))
        return RefinedTrajectory(tk.copy(), T_keys.copy(), np.zeros((tk.size, 3)), report)
    n_knots = int(np.ceil((tk[-1] - tk[0]) / cfg.knot_s)) + 1
    knots = np.linspace(tk[0], tk[-1], n_knots)
    step = float(knots[1] - knots[0])
    j = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, n_knots - 2)
    a = (t - knots[j]) / step
    v0, p0 = v32.astype(np.float64), p32.astype(np.float64)
    x = np.zeros((n_knots, 3))
    history = []
    for it in range(cfg.iterations + 1):
        c = x[j] * (1 - a)[:, None] + x[j + 1] * a[:, None]
        v = np.einsum("nij,nj->ni", _rotations(c[:, 1], c[:, 2]), v0)
        w = v + p0
        w[:, 2] += c[:, 0]
        med, mad, cnt = _cell_medians(w, cfg.cell_m)
        e = w[:, 2] - med
        use = (cnt >= cfg.min_cell_points) & (mad <= cfg.max_cell_mad_m) & (np.abs(e) <= cfg.max_residual_m)
        step_report = {"n_used": int(use.sum()), "residual_rms_mm": round(1000 * float(np.sqrt(np.mean(e[use] ** 2))), 2)
                       if use.any() else None,
                       "cell_mad_median_mm": round(1000 * float(np.median(mad[cnt >= cfg.min_cell_points])), 2)
                       if (cnt >= cfg.min_cell_points).any() else None}
        history.append(step_report)
        if it == cfg.iterations:
            break
        if use.sum() < cfg.min_points:
            report.update(applied=False, reason=f"only {int(use.sum())} points on ground-like cells (min_points {cfg.min_points})",
                          iterations=history, elapsed_s=round(time.perf_counter() - started, 3))
            return RefinedTrajectory(tk.copy(), T_keys.copy(), np.zeros((tk.size, 3)), report)
        x = x + _solve(j[use], a[use], v[use], e[use], x, cfg)
    clipped = np.abs(x) > np.array([cfg.max_correction_m, cfg.max_correction_rad, cfg.max_correction_rad])
    x = np.clip(x, -np.array([cfg.max_correction_m, cfg.max_correction_rad, cfg.max_correction_rad]),
                np.array([cfg.max_correction_m, cfg.max_correction_rad, cfg.max_correction_rad]))
    T = se3.interpolate(tk, T_keys, knots)
    T[:, :3, :3] = _rotations(x[:, 1], x[:, 2]) @ T[:, :3, :3]
    T[:, 2, 3] += x[:, 0]
    report.update(applied=True, n_knots=n_knots, iterations=history, n_clipped=int(clipped.any(1).sum()),
                  correction_rms={"z_mm": round(1000 * float(np.sqrt(np.mean(x[:, 0] ** 2))), 2),
                                  "roll_deg": round(float(np.degrees(np.sqrt(np.mean(x[:, 1] ** 2)))), 4),
                                  "pitch_deg": round(float(np.degrees(np.sqrt(np.mean(x[:, 2] ** 2)))), 4)},
                  elapsed_s=round(time.perf_counter() - started, 3))
    return RefinedTrajectory(knots, T, x, report)
