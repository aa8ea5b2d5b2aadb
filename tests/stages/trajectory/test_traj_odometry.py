"""kiss-icp odometry (stages.trajectory.odometry) and degeneracy detection on simulated sweeps with known poses."""

from __future__ import annotations

import numpy as np
from trajruns import KISS, T_BASE_LIDAR, Run, run_kiss, survey_path, wheel_odometry
from trajsim import Serpentine, farm_scene, spinning_sweep

from pipeline.types import Sweep
from stages.trajectory import TrajectoryConfig, kiss_icp_odometry, with_disagreement


def _errors(run: Run) -> np.ndarray:
    truth = run.truth_sensor(run.result.t)
    return np.linalg.norm(run.result.T_odom_sensor[:, :3, 3] - truth[:, :3, 3], axis=1)


def test_kiss_icp_follows_the_serpentine(structured_run: Run) -> None:
    r = structured_run.result
    e = _errors(structured_run)
    travel = structured_run.path.total
    print(f"\nkiss-icp structured: {len(r)} sweeps over {travel:.1f} m, position error max {e.max():.3f} m, "
          f"final {e[-1]:.3f} m, {r.report['elapsed_s']} s ({r.report['conditioning_s']} s conditioning)")
    assert travel > 29.0
    assert e.max() < 0.06  # 0.2 % of 30 m: a few cm, as for kiss-icp on structure
    truth = structured_run.truth_sensor(r.t)
    yaw_err = np.arctan2(r.T_odom_sensor[:, 1, 0], r.T_odom_sensor[:, 0, 0]) - np.arctan2(truth[:, 1, 0], truth[:, 0, 0])
    assert np.abs(np.angle(np.exp(1j * yaw_err))).max() < np.deg2rad(1.5)  # measured 1.04 deg at most, in the U-turns
    assert not r.degenerate.any()  # posts, trees and sheds constrain every direction
    assert r.translation_ratio.min() > 0.1 and r.rotation_ratio.min() > 0.05
    assert r.report["kiss_icp"]["mapping"]["voxel_size"] == 0.3  # the resolved kiss-icp config is reported


def test_flat_ground_is_degenerate_and_flagged(flat_run: Run) -> None:
    r = flat_run.result
    truth = flat_run.truth_sensor(r.t)
    moved = np.linalg.norm(truth[-1, :3, 3] - truth[0, :3, 3])
    reported = np.linalg.norm(r.T_odom_sensor[-1, :3, 3])
    print(f"\nflat ground: truth moved {moved:.2f} m net, kiss-icp reports {reported:.3f} m; "
          f"translation ratio median {np.median(r.translation_ratio):.4f}, rotation {np.median(r.rotation_ratio):.2e}")
    assert moved > 4.0 and reported < 0.1 * moved  # ICP "happily reports no motion"
    assert r.degenerate.all()  # conditioning: x, y and yaw unconstrained by a plane
    weak = r.axes_translation[:, :, :2]  # the two weakest translation directions of each frame
    assert np.all(np.abs(weak[:, 2, :]) < 0.1)  # ... are horizontal
    assert np.all(np.abs(r.axes_rotation[:, 2, 0]) > 0.9)  # ... and the weakest rotation is yaw
    wheel, P = wheel_odometry(flat_run.path)
    flagged = with_disagreement(r, wheel.t, P, T_BASE_LIDAR, flat_run.config)
    moving = flat_run.path.arc(r.t) > flat_run.path.arc(r.t - 1.0) + 0.1  # more than 0.1 m in the last second
    assert flagged.disagreement[moving].mean() > 0.95 and not flagged.disagreement[r.t < 3.0].any()
    assert flagged.report["n_disagreement"] == int(flagged.disagreement.sum())


def test_ground_rings_bias_kiss_icp() -> None:
    """The hard case measured: with the ground in view kiss-icp under-reports travel, yet stays well-conditioned.

    Ring points of a slow platform (0.14 m between registered sweeps, rings 0.7 m apart) match the previous
    sweep's rings, pulling toward standing still; posts and trees keep the problem conditioned, so only the
    disagreement with wheel odometry (or the fusion) can see it.
    """
    path = survey_path()
    cfg = TrajectoryConfig(deskew="farmmap", kiss_icp=KISS)
    r = run_kiss(farm_scene(), path, cfg, t_end=14.0)
    truth = Run(path, farm_scene(), cfg, r).truth_sensor(r.t)
    ratio = np.linalg.norm(r.T_odom_sensor[-1, :3, 3]) / np.linalg.norm(truth[-1, :3, 3])
    print(f"\nground in view: kiss-icp travel / true travel over {np.linalg.norm(truth[-1, :3, 3]):.2f} m = {ratio:.3f}")
    assert 0.85 < ratio < 0.99
    assert not r.degenerate.any()


def test_kiss_icp_deskew_and_pose_time() -> None:
    """Contiguous 10 Hz sweeps through a 1 rad/s U-turn at 1 m/s: kiss-icp's own deskew, poses at the sweep end.

    (deskew="farmmap" equals kiss-icp's own on contiguous sweeps: test_deskew_matches_kiss_icp_preprocessor.)
    """
    path = Serpentine(lanes=2, length=2.0, spacing=2.0, speed=1.0, still_s=1.0, ramp_s=1.0)
    scene = farm_scene()
    scene.ground = False
    rms: dict[str, float] = {}
    for mode in ("kiss_icp", "none"):
        cfg = TrajectoryConfig(deskew=mode, kiss_icp=KISS)
        r = run_kiss(scene, path, cfg, step_s=0.1)
        run = Run(path, scene, cfg, r)
        e = np.linalg.norm(r.T_odom_sensor[:, :3, 3] - run.truth_sensor(r.t)[:, :3, 3], axis=1)
        rms[mode] = float(np.sqrt(np.mean(e**2)))
        if mode == "kiss_icp":
            fired = r.t - np.arange(len(r)) * 0.1  # each pose at its sweep's last firing time (0.1 s x 359/360)
            assert np.allclose(fired, 0.1 * 359 / 360, atol=1e-9)
            starts = run.truth_sensor(r.t - fired)
            rms["vs_start"] = float(np.sqrt(np.mean(np.sum((r.T_odom_sensor[:, :3, 3] - starts[:, :3, 3]) ** 2, 1))))
    print(f"\nU-turn at 1 m/s, position RMS: kiss-icp deskew {rms['kiss_icp']:.3f} m, "
          f"none {rms['none']:.3f} m; "
          f"kiss-icp poses against the sweep starts {rms['vs_start']:.3f} m")
    assert rms["kiss_icp"] < 0.85 * rms["none"]  # measured 0.029 vs 0.039 m
    assert rms["vs_start"] > 2 * rms["kiss_icp"]  # the poses are not at the sweep start


def test_kiss_icp_survives_dropped_sweeps() -> None:
    """Four sweeps lost mid-turn: the prediction is rescaled to the gap and the next sweep deskewed by deskew()."""
    path = Serpentine(lanes=2, length=2.0, spacing=2.0, speed=1.0, still_s=1.0, ramp_s=1.0)
    scene = farm_scene()
    scene.ground = False
    rng = np.random.default_rng(0)
    times = [t for t in np.arange(0.0, path.duration, 0.1) if not 3.0 < t < 3.45]

    def sweeps():
        for t0 in times:
            pts, dt = spinning_sweep(scene, path.T_world_base, T_BASE_LIDAR, t0, noise_m=0.01, rng=rng)
            yield Sweep(t=t0, sensor="lidar", kind="cloud", points_xyz=pts, point_dt=dt)

    cfg = TrajectoryConfig(deskew="kiss_icp", kiss_icp=KISS)
    r = kiss_icp_odometry(sweeps(), cfg)
    e = np.linalg.norm(r.T_odom_sensor[:, :3, 3] - Run(path, scene, cfg, r).truth_sensor(r.t)[:, :3, 3], axis=1)
    print(f"\n4 sweeps dropped in the U-turn: position RMS {np.sqrt(np.mean(e**2)):.3f} m, max {e.max():.3f} m")
    assert r.report["n_deskew_fallback"] == 1 and len(r) == len(times)
    assert np.sqrt(np.mean(e**2)) < 0.05
