"""Fusion of lidar odometry, wheel odometry and GNSS in a gtsam pose graph, in field ENU.

ARCHITECTURE.md "Hard cases": degenerate lidar odometry (flat ground) and
GNSS jumps/dropouts. One Pose3 per key time (integer keys 0..M-1, so the
graph can be written as g2o); gtsam's Pose3 tangent is [rotation, translation]:
- lidar odometry: BetweenFactorPose3 per key interval; the sensor-frame
  covariance is inflated along the directions the registration did not
  constrain (degeneracy.weak_axes), and in the horizontal and the heading where it
  disagreed with a reference, then moved to base_link with Pose3.AdjointMap;
- wheel odometry: BetweenFactorPose3 of the planar increment lifted to 3-D,
  z/roll/pitch loosely constrained, sigma growing with distance;
- camera map (optional): with `camera_anchor` (default) a PriorFactorPose3 on
  each keyframe key at the camera map's base_link pose, and no GNSS factors: the
  camera map is georegistered by one Sim3 over every fix, so the lidar graph
  only fills in between keyframes and shares its frame. Otherwise a
  BetweenFactorPose3 of the base_link increment between consecutive keyframes
  (relative motion only), sigma growing with distance (its scale), beside GNSS;
- GNSS: GPSFactor (GPSFactorArm with the antenna lever arm from rig.yaml) on
  the nearest key, the fix moved by the initial guess's motion over the gap;
- level: AttitudeFactorPose3 on every key (body up = ENU up, level_sigma_rad), the
  only absolute roll/pitch information without an IMU;
- loop closures (optional): BetweenFactorPose3 between keys of different lanes (lanes.cross_lane_factors);
- robust kernels via gtsam.noiseModel.Robust.Create (Cauchy/Huber/Tukey).
Solved with gtsam.LevenbergMarquardtOptimizer; gtsam.Marginals summarises the
uncertainty. The odometry frame is aligned to ENU by the GNSS factors (the
initial guess by a robust 2-D fit).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError
from pipeline.types import Odometry, Trajectory
from stages.trajectory import se3
from stages.trajectory.camera import key_indices
from stages.trajectory.config import FusionConfig, TrajectoryConfig
from stages.trajectory.degeneracy import weak_axes
from stages.trajectory.inputs import GnssEnu, align_2d, robust
from stages.trajectory.odometry import OdometryResult

F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class FusedTrajectory:
    """Fused poses of base_link in field ENU at the key times, with the graph that made them."""

    t: F64  # (M,)
    T_world_base: F64  # (M, 4, 4)
    report: dict[str, Any] = field(default_factory=dict)
    graph: gtsam.NonlinearFactorGraph | None = None
    values: gtsam.Values | None = None

    def at(self, t: F64, tolerance_s: float = 0.0) -> F64:
        """Poses (K, 4, 4) at any times t (K,) within the keys (SE(3) interpolation)."""
        return se3.interpolate(self.t, self.T_world_base, t, tolerance_s=tolerance_s)

    def as_trajectory(self) -> Trajectory:
        return Trajectory(t=self.t.copy(), T_world_base=self.T_world_base.copy())


def _noise(cov_or_sigmas: F64, kernel: str, k: float) -> gtsam.noiseModel.Base:
    base = (gtsam.noiseModel.Diagonal.Sigmas(cov_or_sigmas) if cov_or_sigmas.ndim == 1
            else gtsam.noiseModel.Gaussian.Covariance(cov_or_sigmas))
    return robust(base, kernel, k)


def _bracket(t: F64, t_keys: F64) -> NDArray[np.bool_]:
    """Key intervals (M-1,) that lie inside the time span of t."""
    return (t_keys[:-1] >= t[0] - 1e-9) & (t_keys[1:] <= t[-1] + 1e-9)


def _lidar_factors(lidar: OdometryResult, T_base_lidar: F64, t_keys: F64, cfg: TrajectoryConfig,
                   ) -> list[tuple[int, F64, F64, bool]]:
    """(interval index, T_rel base (4, 4), covariance (6, 6) gtsam order, inflated) per key interval covered."""
    f, d = cfg.fusion, cfg.degeneracy
    T_ob = lidar.T_odom_base(T_base_lidar)
    use = _bracket(lidar.t, t_keys)
    idx = np.flatnonzero(use)
    if not idx.size:
        return []
    A = se3.interpolate(lidar.t, T_ob, t_keys[idx], tolerance_s=1e-9)
    B = se3.interpolate(lidar.t, T_ob, t_keys[idx + 1], tolerance_s=1e-9)
    Ad = gtsam.Pose3(T_base_lidar).AdjointMap()
    frame_of = np.searchsorted(lidar.t, t_keys[idx + 1], side="left").clip(0, len(lidar) - 1)
    out = []
    R_sb = T_base_lidar[:3, :3].T  # base_link axes in the sensor frame
    for j, i in enumerate(idx):
        cov = np.diag([f.lidar_sigma_rad**2] * 3 + [f.lidar_sigma_m**2] * 3)  # sensor frame, [w, v]
        k = frame_of[j]  # the frame that ends this interval carries its registration
        weak_r = list(weak_axes(lidar.eig_rotation[k], lidar.axes_rotation[k], d.min_rotation_ratio))
        weak_t = list(weak_axes(lidar.eig_translation[k], lidar.axes_translation[k], d.min_translation_ratio))
        if not lidar.degenerate[k]:
            weak_r, weak_t = [], []
        if lidar.disagreement is not None and lidar.disagreement[k]:  # travel / turn wrong: horizontal and heading
            weak_t += [R_sb[:, 0], R_sb[:, 1]]
            weak_r += [R_sb[:, 2]]
        for v in weak_r:
            cov[:3, :3] += (f.degenerate_sigma_rad**2 - f.lidar_sigma_rad**2) * np.outer(v, v)
        for v in weak_t:
            cov[3:, 3:] += (f.degenerate_sigma_m**2 - f.lidar_sigma_m**2) * np.outer(v, v)
        inflated = bool(weak_r or weak_t)
        out.append((int(i), se3.inv(A[j]) @ B[j], Ad @ cov @ Ad.T, inflated))
    return out


def _wheel_factors(wheel: Odometry, t_keys: F64, f: FusionConfig) -> list[tuple[int, F64, F64]]:
    """(interval index, T_rel (4, 4), sigmas (6,) gtsam order) of the planar wheel odometry per key interval."""
    T = se3.pose2(wheel.x, wheel.y, wheel.yaw)
    idx = np.flatnonzero(_bracket(wheel.t, t_keys))
    if not idx.size:
        return []
    A = se3.interpolate(wheel.t, T, t_keys[idx], tolerance_s=1e-9)
    B = se3.interpolate(wheel.t, T, t_keys[idx + 1], tolerance_s=1e-9)
    rel = se3.inv(A) @ B
    dist = np.linalg.norm(rel[:, :2, 3], axis=1)
    out = []
    for j, i in enumerate(idx):
        s_xy = max(f.wheel_sigma_per_m * dist[j], f.wheel_sigma_min_m)
        s_yaw = max(f.wheel_yaw_sigma_per_m * dist[j], f.wheel_yaw_sigma_min_rad)
        rp = f.wheel_sigma_roll_pitch_rad
        out.append((int(i), rel[j], np.array([rp, rp, s_yaw, s_xy, s_xy, f.wheel_sigma_z_m])))
    return out


def _camera_factors(camera: Trajectory, t_keys: F64, f: FusionConfig) -> list[tuple[int, int, F64, F64]]:
    """(key a, key b, T_rel base (4, 4), sigmas (6,) gtsam order) between consecutive keyframes that are keys."""
    k = key_indices(t_keys, camera.t)
    T = np.asarray(camera.T_world_base)
    out = []
    for j in range(len(k) - 1):
        a, b = int(k[j]), int(k[j + 1])
        if a < 0 or b <= a or camera.t[j + 1] - camera.t[j] > f.camera_max_gap_s:
            continue
        rel = se3.inv(T[j]) @ T[j + 1]
        s_t = f.camera_sigma_m + f.camera_sigma_per_m * float(np.linalg.norm(rel[:3, 3]))
        out.append((a, b, rel, np.array([f.camera_sigma_rad] * 3 + [s_t] * 3)))
    return out


def _lidar_scale(lidar_f: list, init: F64) -> tuple[float | None, int]:
    """Travel of the trusted lidar increments over that of init (M, 4, 4) on the same key intervals, and how many."""
    num = den = 0.0
    n = 0
    for i, T, _, inflated in lidar_f:
        d_init = float(np.linalg.norm((se3.inv(init[i]) @ init[i + 1])[:3, 3]))
        if inflated or d_init < 0.005:  # standing still says nothing about scale
            continue
        num, den, n = num + float(np.linalg.norm(T[:3, 3])), den + d_init, n + 1
    return (num / den if den > 0 else None), n


def _scaled(T: F64, centre: F64, scale: float) -> F64:
    """Pose T (4, 4) with its position scaled about centre (3,)."""
    out = T.copy()
    out[:3, 3] = centre + scale * (T[:3, 3] - centre)
    return out


def _median_tilt_deg(camera: Trajectory) -> float:
    """Median angle (deg) between the camera map's base_link up axes and ENU up."""
    up = np.asarray(camera.T_world_base)[:, 2, 2]
    return float(np.degrees(np.arccos(np.clip(np.median(up), -1.0, 1.0))))


def _wheel_scale(wheel_f: list, anchor: list[tuple[int, F64]], min_chord_m: float = 1.0) -> tuple[float | None, int]:
    """The wheel odometry's scale against the anchors: the sum of the anchors' horizontal chords over the sum of
    the wheel chain's between the same keys. The anchors are taken in order, each span from one anchor to the first
    at least min_chord_m away (consecutive keyframes are a few cm apart, where the keyframes' noise would count);
    a span with a key interval without a wheel factor is left out. (None, 0) without a span."""
    rel = {i: T for i, T, _ in wheel_f}
    num = den = 0.0
    n = 0
    a, Ta = anchor[0] if anchor else (0, np.eye(4))
    for b, Tb in anchor[1:]:
        chord = float(np.linalg.norm(Tb[:2, 3] - Ta[:2, 3]))
        if chord < min_chord_m:
            continue
        if all(i in rel for i in range(a, b)):
            chain = np.eye(4)
            for i in range(a, b):
                chain = chain @ rel[i]
            num, den, n = num + chord, den + float(np.linalg.norm(chain[:2, 3])), n + 1
        a, Ta = b, Tb
    return (num / den if den > 0 else None), n


def _camera_anchors(camera: Trajectory, t_keys: F64) -> list[tuple[int, F64]]:
    """(key, base_link pose (4, 4)) of each camera keyframe that is a key (camera.keys_with_keyframes)."""
    k = key_indices(t_keys, camera.t)
    T = np.asarray(camera.T_world_base)
    return [(int(i), T[j]) for j, i in enumerate(k) if i >= 0]


def _initial(t_keys: F64, lidar_f: list, wheel_f: list, camera_f: list, gnss: GnssEnu | None,
             lever: F64) -> tuple[F64, dict[str, Any]]:
    """Initial poses (M, 4, 4): the chain of increments (camera map, else lidar where trusted, else wheel), aligned
    to GNSS. A camera increment spanning several keys is split along its screw motion by time."""
    rel = [np.eye(4) for _ in range(len(t_keys) - 1)]
    for i, T, _ in wheel_f:
        rel[i] = T
    for i, T, _, inflated in lidar_f:
        if not inflated:
            rel[i] = T
    for a, b, T, _ in camera_f:
        xi = se3.se3_log(T[None])[0]
        s = (t_keys[a:b + 1] - t_keys[a]) / (t_keys[b] - t_keys[a])
        P = se3.se3_exp(s[:, None] * xi[None])
        for i in range(a, b):
            rel[i] = se3.inv(P[i - a]) @ P[i - a + 1]
    chain = [np.eye(4)]
    for T in rel:
        chain.append(chain[-1] @ T)
    poses = np.stack(chain)
    info: dict[str, Any] = {"aligned_to_gnss": False}
    if gnss is not None and len(gnss.t):
        p = se3.interpolate(t_keys, poses, np.clip(gnss.t, t_keys[0], t_keys[-1]))
        ant = se3.transform(p, np.broadcast_to(lever, (len(p), 3)).copy())
        T_align, n_in = align_2d(ant, gnss.xyz, gnss.sigma[:, 0])
        poses = T_align[None] @ poses
        info = {"aligned_to_gnss": True, "alignment_inliers": n_in}
    return poses, info


def fuse_trajectory(t_keys: F64, config: TrajectoryConfig, *, lidar: OdometryResult | None = None,
                    T_base_lidar: F64 | None = None, wheel: Odometry | None = None, gnss: GnssEnu | None = None,
                    gnss_lever_arm: F64 | None = None, camera: Trajectory | None = None,
                    loop_closures: list[tuple[int, int, F64, F64]] | None = None,
                    camera_scale: float | None = None) -> FusedTrajectory:
    """Fused base_link trajectory in ENU at t_keys (M,) (e.g. the lidar sweep times, or decimated odometry times).

    lidar + T_base_lidar (4, 4): kiss_icp_odometry's result and the lidar mount.
    wheel: planar wheel odometry in its own frame. gnss: fixes in ENU (inputs.gnss_enu).
    gnss_lever_arm (3,): antenna position in base_link (rig.yaml), default the origin.
    camera: base_link poses of the camera map at its keyframe times (camera.camera_base_trajectory); only
    keyframes that are keys (camera.keys_with_keyframes) give factors, and only its relative motion is used.
    loop_closures: (key a, key b, T_rel (4, 4), sigmas (6,) gtsam [rot, trans]) between-factors, e.g. the cross-lane
    registrations of lanes.cross_lane_factors, under config.lanes' robust kernel.
    camera_scale: with camera anchors, the scale applied to their positions about their centre (e.g. scale.crisp_scale
    of a first fusion; 1.0: none); None: the lidar odometry's travel when fusion.camera_scale_from_lidar.
    Without GNSS the world is the odometry frame at the first key.
    """
    f = config.fusion
    t_keys = np.asarray(t_keys, dtype=np.float64)
    if t_keys.ndim != 1 or t_keys.shape[0] < 2 or np.any(np.diff(t_keys) <= 0):
        raise InputError("fuse_trajectory: t_keys must be (M,), M >= 2, strictly increasing")
    if lidar is not None and T_base_lidar is None:
        raise InputError("fuse_trajectory: lidar odometry needs T_base_lidar (the lidar mount of rig.yaml)")
    lever = np.zeros(3) if gnss_lever_arm is None else np.asarray(gnss_lever_arm, dtype=np.float64)
    t0 = time.perf_counter()
    lidar_f = (_lidar_factors(lidar, T_base_lidar, t_keys, config)
               if lidar is not None and T_base_lidar is not None else [])
    wheel_f = _wheel_factors(wheel, t_keys, f) if wheel is not None else []
    camera_f = _camera_factors(camera, t_keys, f) if camera is not None and len(camera) >= 2 else []
    has_camera = bool(camera_f)
    tilt = _median_tilt_deg(camera) if camera_f else float("nan")
    anchor = _camera_anchors(camera, t_keys) if camera_f and f.camera_anchor and tilt <= f.camera_anchor_max_tilt_deg else []
    gnss = None if anchor else gnss if gnss is not None and len(gnss) else None
    init, init_info = _initial(t_keys, lidar_f, wheel_f, camera_f, gnss, lever)
    if anchor:  # start from the camera map itself, interpolated between its keyframes (held outside them)
        assert camera is not None
        init = se3.interpolate(np.asarray(camera.t), np.asarray(camera.T_world_base), np.clip(t_keys, camera.t[0], camera.t[-1]))
        init_info = {"aligned_to_gnss": False, "anchored_to_camera_map": True, "camera_anchors": len(anchor)}
        camera_f = []  # the priors hold what the increments would
        scale = camera_scale
        if scale is not None:
            init_info["camera_scale"] = scale
        elif f.camera_scale_from_lidar and lidar_f:
            scale, n_scale = _lidar_scale(lidar_f, init)
            init_info.update(camera_scale_factors=n_scale)
            if scale is not None and n_scale >= f.camera_scale_min_factors:
                init_info["camera_scale_from_lidar"] = scale
                if abs(scale - 1.0) > f.camera_scale_max_change:
                    init_info["warning"] = (f"lidar odometry would scale the camera map by {scale:.3f}: beyond "
                                            f"camera_scale_max_change, left unscaled")
                    scale = None
            else:
                scale = None
        if scale is not None and scale != 1.0:
            centre = np.mean([T[:3, 3] for _, T in anchor], axis=0)
            init_info.update(camera_scale_applied=scale, camera_scale_centre=centre.tolist())
            anchor = [(k, _scaled(T, centre, scale)) for k, T in anchor]
            init = np.stack([_scaled(T, centre, scale) for T in init])
        if f.wheel_scale_from_anchors and wheel_f:  # the wheels at the anchors' scale, which may just have changed
            w_scale, n_w = _wheel_scale(wheel_f, anchor)
            init_info.update(wheel_scale_pairs=n_w)
            if w_scale is not None and abs(w_scale - 1.0) <= f.camera_scale_max_change:
                init_info["wheel_scale_applied"] = w_scale
                wheel_f = [(i, _scaled(T, np.zeros(3), w_scale), sig) for i, T, sig in wheel_f]
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for i, T in enumerate(init):
        values.insert(i, gtsam.Pose3(T))
    anchor_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([f.camera_prior_sigma_rad] * 3 + [f.camera_prior_sigma_m] * 3))
    for k, T in anchor:
        graph.add(gtsam.PriorFactorPose3(k, gtsam.Pose3(T), anchor_noise))
    for i, T, cov, _ in lidar_f:
        noise = _noise(cov, f.odometry_kernel, f.odometry_kernel_k)
        graph.add(gtsam.BetweenFactorPose3(i, i + 1, gtsam.Pose3(T), noise))
    for i, T, sig in wheel_f:
        graph.add(gtsam.BetweenFactorPose3(i, i + 1, gtsam.Pose3(T), _noise(sig, f.odometry_kernel, f.odometry_kernel_k)))
    for a, b, T, sig in camera_f:
        graph.add(gtsam.BetweenFactorPose3(a, b, gtsam.Pose3(T), _noise(sig, f.odometry_kernel, f.odometry_kernel_k)))
    for a, b, T, sig in loop_closures or []:
        graph.add(gtsam.BetweenFactorPose3(int(a), int(b), gtsam.Pose3(T),
                                           _noise(np.asarray(sig, np.float64), config.lanes.kernel, config.lanes.kernel_k)))
    rp = f.prior_roll_pitch_sigma_rad
    # With GNSS the fixes place the graph in ENU and the prior only levels it; without, it anchors the odometry frame.
    prior = [rp, rp, np.pi] + [1e3] * 3 if gnss is not None else [rp, rp, f.prior_yaw_sigma_rad] + [f.prior_sigma_m] * 3
    if not anchor:
        graph.add(gtsam.PriorFactorPose3(0, gtsam.Pose3(init[0]), gtsam.noiseModel.Diagonal.Sigmas(np.array(prior))))
    if f.level_sigma_rad > 0:  # the platform stands on near-level ground: its up axis is ENU up
        up, level = gtsam.Unit3(np.array([0.0, 0.0, 1.0])), gtsam.noiseModel.Isotropic.Sigma(2, f.level_sigma_rad)
        for i in range(len(t_keys)):
            graph.add(gtsam.AttitudeFactorPose3(i, up, level, up))
    gnss_key = _gnss_factors(graph, gnss, t_keys, init, lever, f) if gnss is not None else np.zeros(0, np.int64)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(f.max_iterations)
    params.setRelativeErrorTol(f.relative_error_tol)
    err0 = graph.error(values)
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    result = opt.optimize()
    poses = np.stack([result.atPose3(i).matrix() for i in range(len(t_keys))])
    report: dict[str, Any] = {
        "n_keys": len(t_keys), "n_lidar_factors": len(lidar_f), "n_lidar_inflated": sum(x[3] for x in lidar_f),
        "n_wheel_factors": len(wheel_f), "n_camera_factors": len(camera_f),
        "n_loop_closures": len(loop_closures or []),
        "n_camera_keyframes": 0 if camera is None else len(camera), **init_info,
        **({"camera_map_tilt_deg": round(tilt, 3), "camera_anchored": bool(anchor)} if has_camera else {}),
        "error_initial": float(err0), "error_final": float(graph.error(result)), "iterations": int(opt.iterations()),
    }
    if gnss is not None:
        report.update(_gnss_summary(poses, gnss, gnss_key, lever, f))
    if f.marginal_keys:
        report.update(_marginals(graph, result, len(t_keys), f.marginal_keys))
    report["elapsed_s"] = round(time.perf_counter() - t0, 3)
    return FusedTrajectory(t_keys.copy(), poses, report, graph, result)


def _gnss_factors(graph: gtsam.NonlinearFactorGraph, gnss: GnssEnu, t_keys: F64, init: F64, lever: F64,
                  f: FusionConfig) -> NDArray[np.int64]:
    """Add one GPS factor per fix on its nearest key (within gnss_max_dt_s); the key of each fix (N,), -1 if none.

    The fix is moved by the antenna's motion between the fix time and the key time along the initial guess,
    so the key grid's spacing does not become a position error (0.1 s at 1 m/s would be 10 cm).
    """
    k = np.clip(np.searchsorted(t_keys, gnss.t), 1, len(t_keys) - 1)
    k = np.where(np.abs(gnss.t - t_keys[k - 1]) <= np.abs(gnss.t - t_keys[k]), k - 1, k)
    key = np.where(np.abs(gnss.t - t_keys[k]) <= f.gnss_max_dt_s, k, -1).astype(np.int64)
    inside = (gnss.t >= t_keys[0]) & (gnss.t <= t_keys[-1])
    arm = np.broadcast_to(lever, gnss.xyz.shape).copy()
    ant_fix = se3.transform(se3.interpolate(t_keys, init, np.clip(gnss.t, t_keys[0], t_keys[-1])), arm)
    shift = np.where(inside[:, None], ant_fix - se3.transform(init[np.maximum(key, 0)], arm), 0.0)
    for j in np.flatnonzero(key >= 0):
        z = gnss.xyz[j] - shift[j]
        noise = _noise(gnss.sigma[j], f.gnss_kernel, f.gnss_kernel_k)
        graph.add(gtsam.GPSFactorArm(int(key[j]), z, lever, noise) if np.any(lever)
                  else gtsam.GPSFactor(int(key[j]), z, noise))
    return key


def _gnss_summary(poses: F64, gnss: GnssEnu, key: NDArray[np.int64], lever: F64, f: FusionConfig) -> dict[str, Any]:
    """Residuals of the fixes used: RMS horizontal (all and inliers) and how many the kernel rejected."""
    used = key >= 0
    ant = se3.transform(poses[key[used]], np.broadcast_to(lever, (int(used.sum()), 3)).copy())
    r = gnss.xyz[used] - ant
    rh = np.linalg.norm(r[:, :2], axis=1)
    out_ = np.linalg.norm(r / gnss.sigma[used], axis=1) > f.gnss_outlier_sigmas
    rms = lambda x: float(np.sqrt(np.mean(x**2))) if x.size else float("nan")  # noqa: E731
    return {"n_gnss": int(used.sum()), "n_gnss_dropped": int((~used).sum()), "n_gnss_rejected": int(out_.sum()),
            "gnss_rms_residual_m": rms(rh), "gnss_rms_residual_inliers_m": rms(rh[~out_]),
            "gnss_rms_residual_up_m": rms(r[~out_, 2])}


def _marginals(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, n: int, n_keys: int) -> dict[str, Any]:
    """1-sigma horizontal position and yaw of evenly spread keys (gtsam.Marginals, base_link frame)."""
    try:
        m = gtsam.Marginals(graph, values)
    except RuntimeError as exc:  # an under-constrained graph: say so instead of failing the run
        return {"marginals_error": str(exc).splitlines()[0]}
    keys = np.unique(np.linspace(0, n - 1, min(n, n_keys)).astype(int))
    sig_h, sig_yaw = [], []
    for k in keys:
        C = m.marginalCovariance(int(k))  # [w, v] in the body frame; rotate the position block to the world
        R = values.atPose3(int(k)).rotation().matrix()
        Cp = R @ C[3:, 3:] @ R.T
        sig_h.append(float(np.sqrt(Cp[0, 0] + Cp[1, 1])))
        sig_yaw.append(float(np.sqrt(max((R @ C[:3, :3] @ R.T)[2, 2], 0.0))))
    return {"marginal_keys": len(keys), "sigma_horizontal_median_m": float(np.median(sig_h)),
            "sigma_horizontal_max_m": float(np.max(sig_h)), "sigma_yaw_max_rad": float(np.max(sig_yaw))}
