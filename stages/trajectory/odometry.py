"""3-D lidar odometry with kiss-icp through its Python API, streaming, with degeneracy per frame.

Follows kiss-icp 1.3.0 `kiss_icp.kiss_icp.KissICP`: `KissICP(config=KISSConfig)`,
`register_frame(points, timestamps)` (deskews with `last_delta` when given
timestamps, voxelises, registers to the local map, updates it) and its
`last_pose` / `last_delta` attributes. kiss-icp's deskewing normalises each
sweep's timestamps to [0, 1] and applies the last inter-frame delta over them,
referencing the sweep's end (`Preprocessor::Preprocess`: `exp((s - 1) * log(delta))`);
that is exact when sweeps are contiguous (span = frame period). Decimated
streams (every n-th sweep) use `deskew="farmmap"`: deskew.deskew with the
velocity of the last delta over its elapsed time, also to the sweep's end
(referencing the start feeds velocity errors back into the next prediction in
weakly constrained directions and diverges at 10 Hz). Either way a pose is
stamped at its sweep's last firing time; with `deskew="none"` at the sweep time.

kiss-icp's constant-velocity prediction `last_pose @ last_delta` assumes evenly
spaced frames (kiss-icp issue #259); `last_delta` is rescaled to the actual
interval before each frame, so dropped sweeps do not break the prediction, and
a sweep after a gap is deskewed the "farmmap" way (counted in the report).
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from kiss_icp.kiss_icp import KissICP
from numpy.typing import NDArray

from pipeline.errors import InputError
from pipeline.types import Sweep
from stages.trajectory import se3
from stages.trajectory.config import TrajectoryConfig, kiss_config
from stages.trajectory.degeneracy import flag_disagreement, is_degenerate, registration_conditioning
from stages.trajectory.deskew import deskew

F64 = NDArray[np.float64]
SweepInput = tuple[float, F64, F64 | None] | Sweep  # (t, points (N, 3) sensor frame, point_dt (N,) or None)


@dataclass(frozen=True, eq=False)
class OdometryResult:
    """Poses of the lidar in kiss-icp's odometry frame (the first registered sensor pose), one per sweep."""

    t: F64  # (M,) time of each pose: the sweep's last firing time when deskewed, else the sweep time
    T_odom_sensor: F64  # (M, 4, 4)
    degenerate: NDArray[np.bool_]  # (M,) ill-conditioned registration or disagreement with a reference
    eig_translation: F64  # (M, 3) ascending eigenvalues of the translation block of J^T J / n (degeneracy.py)
    axes_translation: F64  # (M, 3, 3) their directions (columns), sensor frame
    eig_rotation: F64  # (M, 3) ascending eigenvalues of the rotation block, m^2
    axes_rotation: F64  # (M, 3, 3) their axes (columns), sensor frame
    n_points: NDArray[np.int64]  # (M,) points kiss-icp registered (after its voxelisation)
    n_planar: NDArray[np.int64]  # (M,) of those (sampled), the ones with a planar map neighbourhood (J^T J rows)
    disagreement: NDArray[np.bool_] | None = None  # (M,) set by with_disagreement
    report: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def translation_ratio(self) -> F64:
        """(M,) smallest / largest translation eigenvalue (0: a direction is unconstrained)."""
        return self.eig_translation[:, 0] / np.maximum(self.eig_translation[:, 2], 1e-12)

    @property
    def rotation_ratio(self) -> F64:
        """(M,) smallest / largest rotation eigenvalue (0: an axis is unconstrained)."""
        return self.eig_rotation[:, 0] / np.maximum(self.eig_rotation[:, 2], 1e-12)

    @property
    def degeneracy(self) -> F64:
        """(M,) the smaller of the two conditioning ratios: the registration's weakest direction."""
        return np.minimum(self.translation_ratio, self.rotation_ratio)

    def T_odom_base(self, T_base_sensor: F64) -> F64:
        """Poses (M, 4, 4) of base_link in the odometry frame, given the lidar mount T_base_sensor (4, 4)."""
        return self.T_odom_sensor @ se3.inv(T_base_sensor)


def _unpack(item: SweepInput, index: int) -> tuple[float, F64, F64 | None]:
    if isinstance(item, Sweep):
        return item.t, item.points_xyz, item.point_dt
    try:
        t, pts, dt = item
    except (TypeError, ValueError):
        raise InputError(f"kiss_icp_odometry: sweep {index}: expected (t, points, point_dt) or a Sweep") from None
    return float(t), pts, dt


def _contiguous(interval_s: float, point_dt: F64, tolerance: float = 0.1) -> bool:
    """The sweep spans the interval since the previous pose (within tolerance): kiss-icp's deskew holds."""
    span = float(point_dt.max() - point_dt.min()) if point_dt.size else 0.0
    return span > 0 and abs(interval_s - span) <= tolerance * span


def kiss_icp_odometry(sweeps: Iterable[SweepInput], config: TrajectoryConfig) -> OdometryResult:
    """kiss-icp odometry over a stream of sweeps (never held together), with the conditioning of each registration.

    sweeps: time-ordered (t, points (N, 3) in the sensor frame at each firing time,
    point_dt (N,) seconds after t or None) or pipeline.types.Sweep.
    """
    kcfg = kiss_config(config.kiss_icp)
    if config.deskew == "kiss_icp" and not kcfg.data.deskew:
        raise InputError("trajectory.deskew is 'kiss_icp' but trajectory.kiss_icp.data.deskew is false; set deskew: none")
    odom = KissICP(config=kcfg)
    rng = np.random.default_rng(0)
    ts: list[float] = []
    poses: list[F64] = []
    cond = []
    n_pts: list[int] = []
    t_start, t_cond, n_fallback = time.perf_counter(), 0.0, 0
    for i, item in enumerate(sweeps):
        t, pts, dt = _unpack(item, i)
        pts = np.ascontiguousarray(pts, dtype=np.float64)
        if dt is not None:
            dt = np.asarray(dt, dtype=np.float64)
            if dt.shape != (pts.shape[0],):
                raise InputError(f"kiss_icp_odometry: sweep {i} at t={t}: point_dt {dt.shape} vs points {pts.shape}")
        t_pose = t + (float(dt.max()) if config.deskew != "none" and dt is not None and dt.size else 0.0)
        if ts and t_pose <= ts[-1]:
            raise InputError(f"kiss_icp_odometry: sweep {i} at t={t} is not after the previous one ({ts[-1]})")
        if len(ts) >= 2:  # rescale the constant-velocity prediction to this frame's interval
            ratio = (t_pose - ts[-1]) / (ts[-1] - ts[-2])
            if abs(ratio - 1.0) > 1e-6:
                odom.last_delta = se3.se3_exp(ratio * se3.se3_log(odom.last_delta[None]))[0]
        mode = config.deskew
        if mode == "kiss_icp" and dt is not None and ts and not _contiguous(t_pose - ts[-1], dt):
            mode, n_fallback = "farmmap", n_fallback + 1  # kiss-icp would spread the whole gap's delta over the sweep
        stamps = dt if mode == "kiss_icp" and dt is not None else np.zeros(0)
        if mode == "farmmap" and dt is not None and ts:
            twist = se3.se3_log(odom.last_delta[None])[0] / (t_pose - ts[-1])
            pts = deskew(pts, dt - (t_pose - t), twist)  # to the last firing time, as kiss-icp does
        _, source = odom.register_frame(pts, stamps)
        pose = np.array(odom.last_pose, dtype=np.float64)
        c0 = time.perf_counter()
        local = odom.local_map.point_cloud()
        local = local[np.sum((local - pose[:3, 3]) ** 2, axis=1) <= config.degeneracy.map_radius_m**2]
        cond.append(registration_conditioning(np.asarray(source), pose, local, config.degeneracy, rng))
        t_cond += time.perf_counter() - c0
        ts.append(t_pose)
        poses.append(pose)
        n_pts.append(int(len(source)))
    if not ts:
        raise InputError("kiss_icp_odometry: no sweeps")
    degenerate = np.array([is_degenerate(c, config.degeneracy) for c in cond])
    elapsed = time.perf_counter() - t_start
    return OdometryResult(
        t=np.array(ts),
        T_odom_sensor=np.stack(poses),
        degenerate=degenerate,
        eig_translation=np.stack([c.eig_translation for c in cond]),
        axes_translation=np.stack([c.axes_translation for c in cond]),
        eig_rotation=np.stack([c.eig_rotation for c in cond]),
        axes_rotation=np.stack([c.axes_rotation for c in cond]),
        n_points=np.array(n_pts, dtype=np.int64),
        n_planar=np.array([c.n_used for c in cond], dtype=np.int64),
        report={
            "n_sweeps": len(ts),
            "n_degenerate": int(degenerate.sum()),
            "elapsed_s": round(elapsed, 3),
            "conditioning_s": round(t_cond, 3),
            "deskew": config.deskew,
            "n_deskew_fallback": n_fallback,
            "kiss_icp": kcfg.model_dump(mode="json"),
        },
    )


def with_disagreement(result: OdometryResult, ref_t: F64, ref_T_base: F64, T_base_sensor: F64,
                      config: TrajectoryConfig, *, use_heading: bool = True) -> OdometryResult:
    """result with `disagreement` against a reference base_link trajectory (ref_t (K,), ref_T_base (K, 4, 4)) set
    and added to `degenerate` (degeneracy.flag_disagreement)."""
    bad = flag_disagreement(result.t, result.T_odom_base(T_base_sensor), ref_t, ref_T_base, config.degeneracy,
                            use_heading=use_heading)
    report = {**result.report, "n_disagreement": int(bad.sum()), "n_degenerate": int((result.degenerate | bad).sum())}
    return replace(result, degenerate=result.degenerate | bad, disagreement=bad, report=report)
