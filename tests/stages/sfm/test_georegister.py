"""Georegistration on synthetic trajectories with known answers: robust Sim3, GNSS jumps/dropouts, rows, lever arm."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import camera_axes, centres_by_name, model_from_enu

from stages.sfm import SfmConfig, georegister, not_georegistered, odometry_scale
from stages.sfm.georegister import interpolate_track


def serpentine(n_per_row: int = 40, spacing: float = 0.5, row_gap: float = 3.0):
    """Two rows driven in opposite directions joined by a turn: (K, 3) ENU centres, (K, 3, 3) rotations, times (K,)."""
    a = np.column_stack([np.arange(n_per_row) * spacing, np.zeros(n_per_row), np.full(n_per_row, 1.2)])
    turn = np.array([[a[-1, 0] + 1.0, row_gap / 2, 1.2]])
    b = np.column_stack([a[::-1, 0], np.full(n_per_row, row_gap), np.full(n_per_row, 1.2)])
    centres = np.vstack([a, turn, b])
    heading = np.gradient(centres, axis=0)
    rots = np.array([camera_axes(h) for h in heading])
    return centres, rots, np.arange(len(centres)) * 0.5


def gnss_track(centres: np.ndarray, times: np.ndarray, sigma: float, rng: np.random.Generator, rate_hz: float = 10.0):
    """GNSS fixes at rate_hz along the piecewise-linear path, with isotropic noise sigma."""
    t = np.arange(times[0], times[-1] + 1e-9, 1.0 / rate_hz)
    enu = np.column_stack([np.interp(t, times, centres[:, k]) for k in range(3)])
    return t, enu + rng.normal(scale=sigma, size=enu.shape)


def test_georegister_recovers_sim3_rejects_jumps_and_skips_dropouts(T_true):
    rng = np.random.default_rng(0)
    centres, rots, times = serpentine()
    rec = model_from_enu(centres, rots, T_true)
    gt, genu = gnss_track(centres, times, 0.02, rng)  # RTK
    jump = (gt > 5.0) & (gt < 8.0)
    genu[jump] += [4.0, -3.0, 0.0]  # a GNSS jump on re-acquisition
    drop = (gt > 20.0) & (gt < 24.0)
    gt, genu = gt[~drop], genu[~drop]  # dropout near a shed
    names = [f"{i:06d}.png" for i in range(len(centres))]
    image_times = dict(zip(names, times))
    res = georegister(rec, image_times, gt, genu, 0.02, SfmConfig())
    assert res.georegistered and res.metric and res.source == "gnss"
    assert res.scale == pytest.approx(T_true.scale, rel=1e-3)
    dR = res.transform.R @ T_true.R.T
    angle_deg = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
    assert angle_deg < 3 * res.rotation_std_deg  # within the uncertainty the GNSS geometry allows
    in_jump = [n for n, t in image_times.items() if 5.0 < t < 8.0]
    assert in_jump and not any(res.inliers[n] for n in in_jump)
    in_gap = [n for n, t in image_times.items() if 20.5 < t < 23.5]
    assert in_gap and not any(n in res.residuals_m for n in in_gap)
    assert res.residual_median_m < 0.03
    outliers = [n for n, ok in res.inliers.items() if not ok]
    assert all(4.9 <= image_times[n] <= 8.1 for n in outliers)  # only keyframes interpolated from jumped fixes
    assert res.inlier_fraction == pytest.approx(1 - len(outliers) / len(res.inliers))
    assert not res.level_prior_used and res.rotation_std_deg < 0.5
    after = centres_by_name(rec)  # the reconstruction itself is now in ENU
    err = [np.linalg.norm(after[n] - c) for n, c in zip(names, centres)]
    assert max(err) < 0.05
    rep = res.report()
    assert rep["residual_rms_m"] is not None and rep["residual_max_m"] >= rep["residual_median_m"]


def test_straight_row_with_standard_gnss_is_levelled(T_true):
    """Centres on a line leave the roll about the row to the level prior; the cameras come out level."""
    rng = np.random.default_rng(1)
    n = 60
    heading = np.array([0.8, 0.6, 0.0])
    centres = np.outer(np.arange(n) * 0.4, heading) + [0.0, 0.0, 1.0]
    rots = np.array([camera_axes(heading) for _ in range(n)])
    times = np.arange(n) * 0.4
    rec = model_from_enu(centres, rots, T_true)
    gt, genu = gnss_track(centres, times, 1.5, rng, rate_hz=5.0)
    res = georegister(rec, {f"{i:06d}.png": t for i, t in enumerate(times)}, gt, genu, 1.5, SfmConfig())
    assert res.georegistered and res.level_prior_used
    assert res.rotation_std_deg > 10.0
    assert res.residual_median_m < 1.54 * 1.5 * 1.3  # median 3-D norm of N(0, sigma^2 I) is 1.54 sigma
    for image_id in rec.reg_image_ids():
        R_wc = rec.image(image_id).cam_from_world().rotation.matrix().T
        assert abs(R_wc[2, 0]) < np.sin(np.radians(3.0))  # x axis (right) level
        assert R_wc[2, 1] < -0.9  # y axis (down) points down
        assert R_wc[:, 2] @ heading > np.cos(np.radians(15.0))  # looking along the row
    assert any("levelled" in w for w in res.warnings)


def test_lever_arm_is_taken_out(T_true):
    centres, rots, times = serpentine(20)
    lever = np.array([0.5, -1.2, -0.3])  # antenna 0.5 m right, 1.2 m above, 0.3 m behind the camera (camera frame)
    antenna = centres + np.einsum("kij,j->ki", rots, lever)
    names = {f"{i:06d}.png": t for i, t in enumerate(times)}
    with_arm = georegister(model_from_enu(centres, rots, T_true), names, times, antenna, 0.01, SfmConfig(), lever)
    without = georegister(model_from_enu(centres, rots, T_true), names, times, antenna, 0.01,
                          SfmConfig(gnss_inlier_sigmas=500.0))
    assert with_arm.residual_max_m < 1e-4
    assert without.residual_max_m > 0.2  # 'right' flips with the driving direction: rows look 1 m apart wrongly


def test_without_gnss_nothing_is_invented(T_true):
    centres, rots, times = serpentine(10)
    rec = model_from_enu(centres, rots, T_true)
    before = centres_by_name(rec)
    res = georegister(rec, {}, None, None, None, SfmConfig())
    assert not res.georegistered and not res.metric and res.scale is None
    assert res.warnings and "not metric" in res.warnings[0]
    after = centres_by_name(rec)
    assert all(np.array_equal(before[n], after[n]) for n in before)
    assert not_georegistered(rec, "x").report()["residual_median_m"] is None


def test_odometry_gives_metric_scale_only(T_true):
    rng = np.random.default_rng(2)
    centres, rots, times = serpentine(30)
    rec = model_from_enu(centres, rots, T_true)
    seg = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    seg[5] *= 1.8  # wheel slip
    cum = np.concatenate([[0.0], np.cumsum(seg * (1 + rng.normal(scale=0.002, size=seg.size)))])
    res = odometry_scale(rec, {f"{i:06d}.png": t for i, t in enumerate(times)}, times, cum, SfmConfig())
    assert res.metric and not res.georegistered and res.source == "odometry"
    assert res.scale == pytest.approx(T_true.scale, rel=5e-3)
    assert sum(not v for v in res.inliers.values()) >= 1  # the slip segment is rejected


def test_interpolate_track_marks_gaps():
    t_fix = np.array([0.0, 1.0, 2.0, 10.0, 11.0])
    v, ok = interpolate_track(np.array([0.5, 1.5, 5.0, 10.5, 12.0]), t_fix, np.arange(5.0)[:, None], 1.0)
    np.testing.assert_allclose(v[:2, 0], [0.5, 1.5])
    np.testing.assert_array_equal(ok, [True, True, False, True, False])
    v1, ok1 = interpolate_track(np.array([3.0, 4.0]), np.array([3.0]), np.array([[7.0]]), 1.0)
    assert ok1.tolist() == [True, False] and v1[0, 0] == 7.0


def test_odometry_fixes_the_scale_that_a_correlated_gnss_bias_distorts(T_true):
    """A slowly varying GNSS bias is correlated with position on a small field: the free Sim3 scale absorbs it."""
    rng = np.random.default_rng(5)
    centres, rots, times = serpentine()
    names = [f"{i:06d}.png" for i in range(len(centres))]
    image_times = dict(zip(names, times))
    gt, genu = gnss_track(centres, times, 0.3, rng)
    mean = centres.mean(axis=0)
    genu = genu + 0.2 * (genu - mean) * [1.0, 1.0, 0.0]  # a bias growing along the track: GNSS looks 20 % larger
    odom_xy = np.column_stack([np.interp(gt, times, centres[:, k]) for k in range(2)]) * 0.995  # wheel radius -0.5 %
    rec = model_from_enu(centres, rots, T_true)
    free = georegister(rec, image_times, gt, genu, 0.3, SfmConfig(scale_source="gnss"), odom_t=gt, odom_xy=odom_xy)
    assert free.scale_source == "gnss" and free.scale == pytest.approx(1.2 * T_true.scale, rel=0.03)
    rec = model_from_enu(centres, rots, T_true)
    res = georegister(rec, image_times, gt, genu, 0.3, SfmConfig(), odom_t=gt, odom_xy=odom_xy)
    assert res.georegistered and res.metric and res.scale_source == "odometry"
    assert res.scale == pytest.approx(T_true.scale, rel=0.01)
    assert res.gnss_scale == pytest.approx(free.scale, rel=1e-6)
    assert any("correlated GNSS bias" in w for w in res.warnings)
    assert res.report()["scale_source"] == "odometry"


def test_odometry_scale_measures_base_link_chords(T_true):
    """Odometry measures base_link; the camera is ahead of the axle, so its chords differ in turns."""
    centres, rots, times = serpentine(20, row_gap=1.0)
    base_in_cam = np.array([0.0, 0.6, -0.8])  # base_link below and behind the camera (camera frame)
    base = centres + np.einsum("kij,j->ki", rots, base_in_cam)
    rec = model_from_enu(centres, rots, T_true)
    res = odometry_scale(rec, dict(zip([f"{i:06d}.png" for i in range(len(centres))], times)), times, None, SfmConfig(),
                         odom_xy=base[:, :2], base_in_cam=base_in_cam)
    assert res.metric and res.scale == pytest.approx(T_true.scale, rel=1e-6)


def test_short_straight_track_with_vertical_gnss_drift_takes_up_from_the_cameras(T_true):
    """5 m of straight travel while the fixes' height drifts 4 m (standard GNSS's vertical bias, 2x the horizontal):
    a free fit tilts the track (the 20 s demo survey's map came out 82 deg tilted, its worst axis vertical), and
    levelling the roll about that axis cannot untilt it. Up comes from the cameras (no roll, level
    travel); heading, scale and position from GNSS in 2-D."""
    rng = np.random.default_rng(3)
    n = 25
    heading = np.array([1.0, 0.0, 0.0])
    centres = np.outer(np.arange(n) * 0.2, heading) + [0.0, 0.0, 1.0]
    rots = np.array([camera_axes(heading) for _ in range(n)])
    times = np.arange(n) * 0.8
    rec = model_from_enu(centres, rots, T_true)
    gt, genu = gnss_track(centres, times, 0.3, rng, rate_hz=5.0)
    genu[:, 2] += 4.0 * (gt - gt[0]) / (gt[-1] - gt[0])  # the vertical bias drifting over the 20 s
    genu[:, 1] += 0.5 * np.sin(gt / 3.0)
    res = georegister(rec, {f"{i:06d}.png": t for i, t in enumerate(times)}, gt, genu, 1.5, SfmConfig())
    assert res.georegistered and res.level_prior_used
    assert any("levelled" in w for w in res.warnings)
    for image_id in rec.reg_image_ids():
        R_wc = rec.image(image_id).cam_from_world().rotation.matrix().T
        assert abs(R_wc[2, 0]) < np.sin(np.radians(1.0))  # right axis level
        assert np.degrees(np.arcsin(-R_wc[2, 2])) == pytest.approx(10.0, abs=1.0)  # pitched 10 deg down, as the truth
        look = R_wc[:2, 2] / np.linalg.norm(R_wc[:2, 2])
        assert look @ heading[:2] > np.cos(np.radians(10.0))  # heading from 5 m of GNSS with 0.5 m wander


def test_small_field_with_a_wandering_gnss_height_is_levelled_by_the_cameras(T_true):
    """Four short lanes (6 x 9 m) while the fixes' height wanders 3 m across the field (a slow GNSS bias): the
    white-noise rotation uncertainty looks small (many fixes, low noise), so the free fit was trusted and came out
    tilted (six lanes of 4 m: 24.5 deg, refused by the grid). The cameras' up disagrees with it by more than
    max_level_disagreement_deg, so the ground-robot prior decides up."""
    rng = np.random.default_rng(5)
    lanes, per_lane = 4, 30
    parts = []
    for k in range(lanes):
        x = np.arange(per_lane) * 0.2
        parts.append(np.column_stack([x if k % 2 == 0 else x[::-1], np.full(per_lane, 3.0 * k), np.full(per_lane, 1.2)]))
    centres = np.vstack(parts)
    rots = np.array([camera_axes(h) for h in np.gradient(centres, axis=0)])
    times = np.arange(len(centres)) * 0.7
    rec = model_from_enu(centres, rots, T_true)
    gt, genu = gnss_track(centres, times, 0.2, rng, rate_hz=5.0)
    y = np.interp(gt, times, centres[:, 1])
    genu[:, 2] += 3.0 * y / y.max()  # 3 m of height over 9 m across the lanes: an 18 deg ramp
    names = {f"{i:06d}.png": t for i, t in enumerate(times)}
    free_rec = model_from_enu(centres, rots, T_true)
    free = georegister(free_rec, names, gt, genu, 0.2, SfmConfig(level_prior="never"))
    roll_free = max(np.degrees(np.arcsin(abs(free_rec.image(i).cam_from_world().rotation.matrix().T[2, 0])))
                    for i in free_rec.reg_image_ids())
    assert free.rotation_std_deg < 2.0 and roll_free > 10.0  # the case the white-noise figure misses
    res = georegister(rec, names, gt, genu, 0.2, SfmConfig())
    assert res.georegistered and res.level_prior_used and res.gnss_tilt_deg > 10.0
    assert any("max_level_disagreement_deg" in w for w in res.warnings)
    for image_id in rec.reg_image_ids():
        R_wc = rec.image(image_id).cam_from_world().rotation.matrix().T
        assert abs(R_wc[2, 0]) < np.sin(np.radians(1.0))  # right axis level
        assert np.degrees(np.arcsin(-R_wc[2, 2])) == pytest.approx(10.0, abs=1.0)  # pitched 10 deg down, as the truth
