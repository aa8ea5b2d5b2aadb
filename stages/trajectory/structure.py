"""The trajectory's horizontal position and heading refined on the structure the lidars see again and again.

Why: after the fusion the lidar trajectory still wanders slowly in heading
(2018-05-04: 0.15 deg RMS against the truth, up to 0.28 deg within a lane, at
under 0.5 Hz) and by a few mm across and along the track. The camera map's
keyframes carry it (kiss-icp's heading is trusted only where it agrees with the
wheels). A spinning lidar sees a plant from up to 12 m ahead, beside it, and
12 m behind, and from the next lane too; placed with a heading 0.2 deg off at
10 m, it lands 3.5 cm off where the pass beside it put it. The G-PC then holds
each plant two or three times a few mm to cm apart, and an L-PC registered on
it is off by as much (demo dates: 8-9 mm median where a G-PC placed by the true
trajectory gives 2.2 mm).

The structure itself is the constraint, as the soil is for the height
(ground.py): a plant, a post, a wall is where it is, whenever it was seen.

1. a subsample of every sweep's and scan's points (ground.sample_points) is
   placed by the trajectory at each point's firing time; the structure
   (scale.structure_mask: at least `structure_height_m` above the soil) is kept;
2. each point's local plane (PCA of its `neighbours` nearest structure points,
   any time) gives a normal n; points on a horizontal surface (|n_z| above
   `max_normal_z`: the top of a plant says nothing horizontally) are left out;
3. each point i is paired with a structure point j seen at least `min_dt_s`
   from it (another part of the pass, another lane: points of one sweep share
   its error) within `max_pair_m`: of the nearest such, the one nearest to the
   line through x_i along n (`pairing`, _pairs); the residual is n . (x_i - x_j)
   (coarse to fine: the first iteration pairs within `coarse_scale` times the
   reach with as many times the sigma, the last within max_pair_m);
4. a correction of the base_link pose, dx(t), dy(t), dyaw(t) (world axes, about
   the base_link origin), piecewise linear in time with knots every `knot_s`,
   moves x_i by [dx, dy] + dyaw z x v_i (v_i = R(t_i) q_i, q_i the point in
   base_link), and both ends of every pair; the pairs' residuals are solved by
   linear least squares with a Huber kernel (iteratively reweighted), second
   differences of the knots as smoothness priors (`smooth_sigma_m`,
   `smooth_sigma_rad`) and priors on the correction itself (`prior_sigma_m`,
   `prior_sigma_rad`): the structure fixes the trajectory against itself, not
   against the world (moving everything together changes no residual), so the
   priors keep the field frame of the fusion (GNSS, camera map);
5. steps 2-4 are repeated `iterations` times from the corrected points.

The correction is applied at the input trajectory's own times (after
ground.refine_on_ground: its knots carry the shake), its height, roll and pitch
left as they were. The normal equations are sparse (pairs tie knots up to a
survey apart, but each row touches four knots), the cost linear in the points.

Measured (docs/design.md): in the test scene a 0.19 deg, 5 mm wander is cut to
0.005 deg and 1.3 mm (0.015 deg with nearest pairs). On the demo dates, against
nearest pairs on the same camera maps: heading error on the lanes 0.067-0.095 ->
0.037-0.069 deg RMS, L-PC median 3.9-5.6 -> 3.0-4.5 mm. What is left is mostly
faster than 4 s, which 1 s knots cannot follow.

Memory: the subsample (points_per_sweep a sweep, 28 bytes each) and, per
iteration, one KD-tree of the structure points.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from pipeline.types import Rig, Sweep
from stages.trajectory import se3
from stages.trajectory.config import StructureRefineConfig
from stages.trajectory.ground import RefinedTrajectory, knot_priors, robust_solve, sample_with
from stages.trajectory.pushbroom import TimedPoses
from stages.trajectory.scale import structure_mask

F64 = NDArray[np.float64]


def _normals(xyz: F64, tree: cKDTree, k: int) -> tuple[F64, NDArray[np.bool_]]:
    """Unit normals (N, 3) of each point's k-neighbourhood (PCA) and which neighbourhoods are surfaces, not lines."""
    k = min(k, len(xyz))
    _, idx = tree.query(xyz, k=k)
    nb = xyz[idx] - xyz[idx].mean(axis=1, keepdims=True)
    lam, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))
    surface = lam[:, 1] >= 0.05 * np.maximum(lam[:, 2], 1e-12)
    return vec[:, :, 0], surface


def _pairs(xyz: F64, t: F64, tree: cKDTree, normal: F64, cfg: StructureRefineConfig, reach_m: float,
           at: NDArray[np.int64] | None = None) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(i, j): the pair of each point i of `at` (all points when None) among the points seen at least min_dt_s from
    it within reach_m.

    `pairing` "tangential" (the default): of the `pair_candidates` nearest such points, the one nearest to the line
    through i along its normal n, whatever its distance along n. "nearest": the nearest in 3-D (of the `neighbours`
    nearest). The nearest in 3-D is biased: among another pass's points scattered by the range noise (about 1 cm)
    about its surface, the one nearest to x_i lies on x_i's side of that surface, so the residual n . (x_i - x_j)
    is shrunk toward 0 and each round removes only part of the error (2018-05-04, four rounds from the finished
    trajectory: heading 0.067 -> 0.057 deg RMS against the truth; tangential 0.036). Chosen across n only, x_j's
    offset along n is independent of x_i's noise."""
    at = np.arange(len(xyz)) if at is None else at
    k = cfg.pair_candidates if cfg.pairing == "tangential" else cfg.neighbours
    dist, idx = tree.query(xyz[at], k=min(k, len(xyz)), distance_upper_bound=reach_m, workers=-1)
    dist, idx = dist.reshape(len(at), -1), idx.reshape(len(at), -1)
    found = np.isfinite(dist)
    idx = np.where(found, idx, 0)
    ok = found & (np.abs(t[idx] - t[at, None]) >= cfg.min_dt_s)
    if cfg.pairing == "tangential":  # squared distance from the normal line: |d|^2 - (n . d)^2
        along = np.einsum("nki,ni->nk", xyz[idx], normal[at]) - np.einsum("ni,ni->n", xyz[at], normal[at])[:, None]
        first = np.argmin(np.where(ok, dist**2 - along**2, np.inf), axis=1)
    else:
        first = np.argmax(ok, axis=1)
    has = np.flatnonzero(ok.any(axis=1))
    return at[has], idx[has, first[has]]


def _jacobian(n: F64, v: F64) -> F64:
    """d(n . x) / d(dx, dy, dyaw) (N, 3) for points x = p + v moved by [dx, dy, 0] + dyaw z x v."""
    return np.column_stack([n[:, 0], n[:, 1], -n[:, 0] * v[:, 1] + n[:, 1] * v[:, 0]])


def _solve(rows_knots: list[tuple[NDArray[np.int64], F64, F64]], e: F64, x_now: F64,
           cfg: StructureRefineConfig, sigma_m: float) -> F64:
    """The knot update (K, 3) minimising the robust pair residuals e + J dx under the priors.

    rows_knots: per end of a pair, (knot index j (P,), its weight at knot j+1 a (P,), signed d(n.x)/d(knot) (P, 3))."""
    K = x_now.shape[0]
    n = e.size
    rows, cols, vals = [], [], []
    for j, a, jac in rows_knots:
        for k, wgt in ((j, 1.0 - a), (j + 1, a)):
            rows.append(np.repeat(np.arange(n), 3))
            cols.append((3 * k[:, None] + np.arange(3)[None, :]).ravel())
            vals.append((jac * wgt[:, None]).ravel())
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, 3 * K))
    H_prior = knot_priors(K, (cfg.smooth_sigma_m, cfg.smooth_sigma_m, cfg.smooth_sigma_rad),
                          (cfg.prior_sigma_m, cfg.prior_sigma_m, cfg.prior_sigma_rad))
    return robust_solve(A, e, H_prior, x_now, sigma_m, cfg.kernel_k, cfg.irls_iterations)


def _moved(x: F64, j: NDArray[np.int64], a: F64, v0: F64, p0: F64) -> tuple[F64, F64]:
    """The points p0 + v0 (N, 3) and their offsets under the knot corrections x (K, 3) [dx, dy, dyaw]."""
    c = x[j] * (1 - a)[:, None] + x[j + 1] * a[:, None]
    cos, sin = np.cos(c[:, 2]), np.sin(c[:, 2])
    v = np.column_stack([cos * v0[:, 0] - sin * v0[:, 1], sin * v0[:, 0] + cos * v0[:, 1], v0[:, 2]])
    w = p0 + v
    w[:, :2] += c[:, :2]
    return w, v


def refine_on_structure(sweeps: Iterable[Sweep], trajectory: TimedPoses, rig: Rig, config: StructureRefineConfig,
                        seed: int = 0) -> RefinedTrajectory:
    """The trajectory (base_link in field ENU) with its horizontal position and heading refined on the structure
    the sweeps see from several places.

    sweeps: time-ordered Sweeps of any lidar of the rig. Returns the poses at the trajectory's own times, with
    `correction` (K, 3) = dx, dy (m), dyaw (rad) there; with fewer than `min_pairs` pairs the trajectory is
    returned unchanged and the report says why.
    """
    started = time.perf_counter()
    cfg = config
    rng = np.random.default_rng(seed)
    tk = np.asarray(trajectory.t, dtype=np.float64)
    T_keys = np.asarray(trajectory.T_world_base, dtype=np.float64)
    t, v32, p32, counts = sample_with(sweeps, trajectory, rig, cfg, rng)
    report: dict[str, Any] = {**counts, "knot_s": cfg.knot_s}

    def unchanged(reason: str) -> RefinedTrajectory:
        report.update(applied=False, reason=reason, elapsed_s=round(time.perf_counter() - started, 3))
        return RefinedTrajectory(tk.copy(), T_keys.copy(), np.zeros((tk.size, 3)), report)

    if t.size < cfg.min_pairs or tk[-1] - tk[0] < 2 * cfg.knot_s:
        return unchanged(f"{t.size} points (min_pairs {cfg.min_pairs}) over {tk[-1] - tk[0]:.2f} s")
    keep = structure_mask(p32.astype(np.float64) + v32, cfg.soil_cell_m, cfg.soil_percentile, cfg.structure_height_m)
    t, v0, p0 = t[keep], v32[keep].astype(np.float64), p32[keep].astype(np.float64)
    report["n_structure"] = int(t.size)
    if t.size < cfg.min_pairs:
        return unchanged(f"{t.size} structure points (min_pairs {cfg.min_pairs})")
    n_knots = int(np.ceil((tk[-1] - tk[0]) / cfg.knot_s)) + 1
    knots = np.linspace(tk[0], tk[-1], n_knots)
    step = float(knots[1] - knots[0])
    j = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, n_knots - 2)
    a = (t - knots[j]) / step
    x = np.zeros((n_knots, 3))
    history = []
    for it in range(cfg.iterations + 1):
        # coarse to fine: the pairs' reach and sigma shrink from coarse_scale times theirs to theirs
        scale = cfg.coarse_scale ** (1.0 - min(it, cfg.iterations - 1) / max(cfg.iterations - 1, 1))
        w, v = _moved(x, j, a, v0, p0)
        tree = cKDTree(w)
        normal, surface = _normals(w, tree, cfg.neighbours)
        upright = np.flatnonzero(surface & (np.abs(normal[:, 2]) <= cfg.max_normal_z))  # only these are paired
        pi, pj = _pairs(w, t, tree, normal, cfg, cfg.max_pair_m * scale, upright)
        if pi.size > cfg.max_pairs:
            pick = np.sort(rng.choice(pi.size, cfg.max_pairs, replace=False))
            pi, pj = pi[pick], pj[pick]
        n = normal[pi]
        e = np.einsum("ni,ni->n", n, w[pi] - w[pj])
        inl = np.abs(e) <= cfg.max_pair_m
        history.append({"n_pairs": int(pi.size), "reach_mm": round(1000 * cfg.max_pair_m * scale, 1), "residual_rms_mm": round(1000 * float(np.sqrt(np.mean(e[inl] ** 2))), 3)
                        if inl.any() else None})
        if it == cfg.iterations:
            break
        if pi.size < cfg.min_pairs:
            report["iterations"] = history
            return unchanged(f"only {pi.size} pairs on upright structure (min_pairs {cfg.min_pairs})")
        ends = [(j[pi], a[pi], _jacobian(n, v[pi])), (j[pj], a[pj], -_jacobian(n, v[pj]))]
        x = x + _solve(ends, e, x, cfg, cfg.point_sigma_m * scale)
    limit = np.array([cfg.max_correction_m, cfg.max_correction_m, cfg.max_correction_rad])
    clipped = np.abs(x) > limit
    x = np.clip(x, -limit, limit)
    jk = np.clip(np.searchsorted(knots, tk, side="right") - 1, 0, n_knots - 2)
    ak = np.clip((tk - knots[jk]) / step, 0.0, 1.0)
    c = x[jk] * (1 - ak)[:, None] + x[jk + 1] * ak[:, None]
    T = T_keys.copy()
    T[:, :3, :3] = se3.pose2(np.zeros(tk.size), np.zeros(tk.size), c[:, 2])[:, :3, :3] @ T_keys[:, :3, :3]
    T[:, :2, 3] += c[:, :2]
    report.update(applied=True, n_knots=n_knots, iterations=history, n_clipped=int(clipped.any(1).sum()),
                  correction_rms={"x_mm": round(1000 * float(np.sqrt(np.mean(x[:, 0] ** 2))), 2),
                                  "y_mm": round(1000 * float(np.sqrt(np.mean(x[:, 1] ** 2))), 2),
                                  "yaw_deg": round(float(np.degrees(np.sqrt(np.mean(x[:, 2] ** 2)))), 4)},
                  elapsed_s=round(time.perf_counter() - started, 3))
    return RefinedTrajectory(tk.copy(), T, c, report)
