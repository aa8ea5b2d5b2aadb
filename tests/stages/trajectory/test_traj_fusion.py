"""gtsam fusion of degenerate lidar odometry, wheel odometry and GNSS with a jump (stages.trajectory.fusion)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from trajruns import T_BASE_LIDAR, Run, wheel_odometry

from pipeline.geodesy import LocalFrame
from pipeline.types import GnssTrack
from stages.trajectory import (GnssEnu, TrajectoryConfig, fuse_trajectory, gnss_enu, read_g2o, se3,
                               with_disagreement, write_g2o)

LEVER = np.array([0.0, 0.0, 1.8])  # GNSS antenna 1.8 m above base_link (rig.yaml gnss mount)
JUMP = (50.0, 53.0)  # the receiver re-acquires 30 m east for 3 s
DROPOUT = (70.0, 80.0)  # no fixes near a shed


def simulated_gnss(run: Run, rate_hz: float = 5.0, sigma: float = 2.0, seed: int = 2) -> tuple[GnssEnu, np.ndarray]:
    """Antenna fixes with 2 m (4 m up) white noise, a 30 m jump and a dropout; and which fixes jumped."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, run.path.duration, 1.0 / rate_hz)
    T = run.path.T_world_base(t)
    xyz = se3.transform(T, np.tile(LEVER, (len(t), 1))) + rng.normal(0, 1, (len(t), 3)) * [sigma, sigma, 2 * sigma]
    jumped = (t > JUMP[0]) & (t < JUMP[1])
    xyz[jumped, 0] += 30.0
    keep = ~((t > DROPOUT[0]) & (t < DROPOUT[1]))
    return GnssEnu(t[keep], xyz[keep], np.tile([sigma, sigma, 2 * sigma], (int(keep.sum()), 1))), jumped[keep]


def _rmse_h(fused_T: np.ndarray, truth_T: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((fused_T[:, :2, 3] - truth_T[:, :2, 3]) ** 2, axis=1))))


@pytest.fixture(scope="module")
def inputs(flat_run: Run):
    wheel, P = wheel_odometry(flat_run.path)
    lidar = with_disagreement(flat_run.result, wheel.t, P, T_BASE_LIDAR, flat_run.config)
    gnss, jumped = simulated_gnss(flat_run)
    return lidar, wheel, gnss, jumped


def test_fusion_recovers_the_trajectory_and_rejects_the_jump(flat_run: Run, inputs) -> None:
    """Expected horizontal RMSE with exact odometry: sigma * sqrt(3 / N) (x, y, heading fitted to N fixes) =
    2 * sqrt(3 / 480) = 0.16 m; the bound 0.3 m leaves room for the wheel odometry's drift."""
    lidar, wheel, gnss, jumped = inputs
    cfg = flat_run.config
    fused = fuse_trajectory(lidar.t, cfg, lidar=lidar, T_base_lidar=T_BASE_LIDAR, wheel=wheel, gnss=gnss,
                            gnss_lever_arm=LEVER)
    plain = fuse_trajectory(lidar.t, cfg.model_copy(update={"fusion": cfg.fusion.model_copy(update={"gnss_kernel": "none"})}),
                            lidar=lidar, T_base_lidar=T_BASE_LIDAR, wheel=wheel, gnss=gnss, gnss_lever_arm=LEVER)
    truth = flat_run.path.T_world_base(fused.t)
    rmse, rmse_plain = _rmse_h(fused.T_world_base, truth), _rmse_h(plain.T_world_base, truth)
    z_rms = float(np.sqrt(np.mean(fused.T_world_base[:, 2, 3] ** 2)))
    r = fused.report
    print(f"\nfusion over {len(fused.t)} keys, {r['n_gnss']} fixes: horizontal RMSE {rmse:.3f} m (Cauchy) vs "
          f"{rmse_plain:.3f} m (no kernel); up RMS {z_rms:.3f} m; {r['n_gnss_rejected']} fixes rejected "
          f"({int(jumped.sum())} jumped); GNSS RMS residual {r['gnss_rms_residual_inliers_m']:.2f} m (inliers); "
          f"marginal sigma_h median {r['sigma_horizontal_median_m']:.3f} m; {r['iterations']} LM iterations, "
          f"{r['elapsed_s']} s")
    assert len(gnss.t) > 450 and int(jumped.sum()) == 14
    assert rmse < 0.3
    assert rmse_plain > 3 * rmse and rmse_plain > 0.5
    assert r["n_lidar_inflated"] >= 0.95 * r["n_lidar_factors"] and r["aligned_to_gnss"]
    t_in = np.clip(gnss.t, fused.t[0], fused.t[-1])
    ant = se3.transform(fused.at(t_in), np.tile(LEVER, (len(gnss.t), 1)))
    res = np.linalg.norm(ant[:, :2] - gnss.xyz[:, :2], axis=1)
    assert res[jumped].min() > 25.0  # the jump is left out, not averaged in
    assert r["n_gnss_rejected"] >= 14 and r["n_gnss_rejected"] <= 14 + 5
    assert 2.4 < r["gnss_rms_residual_inliers_m"] < 3.2  # 2 m per axis: 2.83 m horizontal
    assert z_rms < 0.5 and r["sigma_horizontal_median_m"] < 0.5
    # interpolation to any time: the midpoints between keys are as good as the keys
    mid = (fused.t[:-1] + fused.t[1:]) / 2
    assert _rmse_h(fused.at(mid), flat_run.path.T_world_base(mid)) < 0.3


def test_trusting_degenerate_lidar_breaks_the_fusion(flat_run: Run, inputs) -> None:
    """Without the degeneracy flags kiss-icp's 'no motion' (2 cm sigma) outvotes the wheels: much worse."""
    lidar, wheel, gnss, _ = inputs
    cfg = flat_run.config
    blind = replace(lidar, degenerate=np.zeros(len(lidar), bool), disagreement=None)
    fused = fuse_trajectory(lidar.t, cfg, lidar=blind, T_base_lidar=T_BASE_LIDAR, wheel=wheel, gnss=gnss,
                            gnss_lever_arm=LEVER)
    rmse = _rmse_h(fused.T_world_base, flat_run.path.T_world_base(fused.t))
    print(f"\ndegenerate lidar trusted: horizontal RMSE {rmse:.2f} m")
    assert rmse > 1.0


def test_wheel_only_keeps_the_odometry_frame_and_g2o_round_trip(flat_run: Run, tmp_path: Path) -> None:
    wheel, P = wheel_odometry(flat_run.path)
    keys = wheel.t[::10]
    fused = fuse_trajectory(keys, flat_run.config, wheel=wheel)
    assert np.abs(fused.T_world_base - P[::10]).max() < 1e-4  # no GNSS: the world is the odometry frame
    counts = write_g2o(fused.graph, fused.values, tmp_path / "fused.g2o")
    assert counts == {"vertices": len(keys), "edges": len(keys) - 1, "factors_left_out": 1 + len(keys)}  # priors, level
    graph, values = read_g2o(tmp_path / "fused.g2o")
    assert graph.size() == len(keys) - 1 and values.size() == len(keys)
    assert np.abs(values.atPose3(7).matrix() - fused.T_world_base[7]).max() < 1e-6


def test_gnss_enu_uses_the_field_frame() -> None:
    frame = LocalFrame(42.3758, -71.1478, 30.0)
    e, n, u = np.array([0.0, 100.0, -50.0]), np.array([0.0, 20.0, 80.0]), np.array([0.0, 1.0, -2.0])
    lat, lon, alt = frame.to_geodetic(e, n, u)
    alt[2] = np.nan
    track = GnssTrack(t=np.arange(3.0), lat=lat, lon=lon, alt=alt, h_acc_m=np.array([0.5, np.nan, 1.0]), source="test")
    g = gnss_enu(track, frame, TrajectoryConfig().fusion)
    assert np.abs(g.xyz[:2] - np.stack([e, n, u], 1)[:2]).max() < 1e-6
    assert g.sigma[0].tolist() == [0.5, 0.5, 1.0] and g.sigma[1, 0] == 2.0  # unknown accuracy: gnss_sigma_m
    assert g.xyz[2, 2] == 0.0 and g.sigma[2, 2] >= 1e3  # unknown altitude: free
