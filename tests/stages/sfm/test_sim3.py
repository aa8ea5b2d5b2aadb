"""Robust Sim3, rotation uncertainty and the level prior on synthetic point sets with known answers."""

from __future__ import annotations

import numpy as np
import pycolmap
import pytest

from stages.sfm.sim3 import Similarity, level_about_axis, refit_given_rotation, robust_sim3, rotation_std, umeyama


def _truth() -> Similarity:
    R = pycolmap.Rotation3d(np.array([0.4, -0.7, 1.9])).matrix()
    return Similarity(2.75, R, np.array([120.0, -45.0, 3.5]))


def test_umeyama_exact():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(10, 3))
    T = _truth()
    fit = umeyama(src, T.apply(src))
    assert fit.scale == pytest.approx(T.scale, rel=1e-12)
    np.testing.assert_allclose(fit.R, T.R, atol=1e-12)
    np.testing.assert_allclose(fit.t, T.t, atol=1e-9)


def test_robust_sim3_recovers_known_transform_with_20_percent_outliers():
    rng = np.random.default_rng(1)
    src = rng.uniform(-20, 20, size=(100, 3))  # camera centres (SfM units)
    T = _truth()
    dst = T.apply(src)
    outliers = rng.choice(100, size=20, replace=False)
    dst[outliers] += rng.normal(scale=30.0, size=(20, 3)) + 15.0  # GNSS jumps
    fit = robust_sim3(src, dst, threshold=0.05, iterations=300, seed=3)
    assert fit is not None
    assert fit.transform.scale == pytest.approx(T.scale, rel=1e-6)
    np.testing.assert_allclose(fit.transform.R, T.R, atol=1e-6)
    np.testing.assert_allclose(fit.transform.t, T.t, atol=1e-6)
    expected = np.ones(100, bool)
    expected[outliers] = False
    np.testing.assert_array_equal(fit.inliers, expected)
    assert fit.inliers.mean() == pytest.approx(0.8)
    assert np.median(fit.residuals[fit.inliers]) < 1e-9
    assert fit.residuals[~fit.inliers].min() > 0.05
    # same answer as pycolmap's LO-RANSAC
    ref = pycolmap.estimate_sim3d_robust(src, dst, pycolmap.RANSACOptions(max_error=0.05, random_seed=0))
    assert ref["num_inliers"] == 80
    assert ref["tgt_from_src"].scale == pytest.approx(fit.transform.scale, rel=1e-6)


def test_robust_sim3_noisy_within_tolerance_and_per_point_threshold():
    rng = np.random.default_rng(2)
    src = rng.uniform(-50, 50, size=(200, 3))
    T = _truth()
    sigma = np.where(np.arange(200) % 2 == 0, 0.02, 2.0)  # RTK and standard fixes mixed
    dst = T.apply(src) + rng.normal(size=(200, 3)) * sigma[:, None]
    bad = np.arange(0, 200, 5)
    dst[bad] += 25.0
    fit = robust_sim3(src, dst, threshold=3.5 * sigma, seed=0)
    assert fit is not None
    assert not fit.inliers[bad].any()
    assert fit.transform.scale == pytest.approx(T.scale, rel=1e-3)
    np.testing.assert_allclose(fit.transform.apply(src[:3]), T.apply(src[:3]), atol=0.5)


def test_robust_sim3_gives_up_without_consensus():
    rng = np.random.default_rng(3)
    assert robust_sim3(rng.normal(size=(10, 3)), rng.normal(size=(10, 3)) * 100, 0.01, min_inliers=4) is None
    assert robust_sim3(np.zeros((2, 3)), np.zeros((2, 3)), 1.0) is None


def test_rotation_std_flags_collinear_centres():
    t = np.linspace(0, 100, 50)
    line = np.column_stack([t * 0.6, t * -0.8, np.zeros_like(t)])  # a straight row
    std, axis = rotation_std(line, np.full(50, 1.0))
    assert std > 1e3  # the roll about the row is not observable
    assert abs(abs(axis @ np.array([0.6, -0.8, 0.0])) - 1) < 1e-9
    grid = np.column_stack([t, np.tile([0.0, 30.0], 25), np.zeros_like(t)])  # two rows 30 m apart
    std2, _ = rotation_std(grid, np.full(50, 1.0))
    assert np.degrees(std2) < 1.0


def test_level_prior_fixes_roll_about_a_row():
    """Cameras driving along a row, rolled 40 deg about the row by a bad fit: the level prior removes the roll."""
    heading = np.array([0.6, -0.8, 0.0])
    right = np.cross(heading, [0, 0, 1.0])  # horizontal, to the right of the driving direction
    down = np.array([0, 0, -1.0])
    R_wc = np.column_stack([right, down, heading])  # OpenCV camera axes x right, y down, z forward
    roll = pycolmap.Rotation3d(heading * np.radians(40)).matrix()
    R_bad = roll  # model -> ENU fit that is off by a roll about the row
    # the model's camera axes (source frame) such that R_bad @ axis_src is the rolled camera
    right_src, down_src = np.linalg.inv(R_bad) @ (roll @ R_wc[:, 0]), np.linalg.inv(R_bad) @ (roll @ R_wc[:, 1])
    fixed = level_about_axis(R_bad, heading, right_src, down_src)
    assert fixed is not None
    assert abs((fixed @ right_src)[2]) < 1e-9
    assert (fixed @ down_src)[2] < -0.99
    np.testing.assert_allclose(fixed @ right_src, right, atol=1e-9)
    assert level_about_axis(np.eye(3), np.array([0, 0, 1.0]), right, down) is None


def test_refit_given_rotation():
    rng = np.random.default_rng(5)
    src = rng.normal(size=(20, 3))
    T = _truth()
    fit = refit_given_rotation(src, T.apply(src), T.R)
    assert fit.scale == pytest.approx(T.scale)
    np.testing.assert_allclose(fit.t, T.t, atol=1e-9)
    S = fit.to_pycolmap()
    np.testing.assert_allclose(S.matrix()[:, :3], T.scale * T.R, atol=1e-9)


def test_level_prior_levels_rows_driven_both_ways():
    """Two rows driven east then west (plus a few turn cameras): their right axes cancel in the mean, which left a
    two-row survey tilted 26 deg; each camera is levelled instead."""
    cams = []
    for heading in [np.array([1.0, 0, 0])] * 20 + [np.array([-1.0, 0, 0])] * 20 + [np.array([0.0, 1.0, 0])] * 3:
        right = np.cross(heading, [0, 0, 1.0])
        down = np.cross(heading, right)  # completes x right, y down, z forward
        pitch = pycolmap.Rotation3d(right * np.radians(-27)).matrix()  # looking 27 deg down at the ground
        cams.append(pitch @ np.column_stack([right, down, heading]))
    R_wc = np.array(cams)  # (N, 3, 3) camera -> model; the model frame is ENU itself, so the right fit is I
    axis = np.array([1.0, 0.0, 0.0])  # rows along x: GNSS leaves the roll about x free
    R_bad = pycolmap.Rotation3d(axis * np.radians(26)).matrix()  # the fit: rolled 26 deg about the rows
    right_src, down_src = R_wc[:, :, 0], R_wc[:, :, 1]
    assert abs(right_src.mean(axis=0)[1]) < 1e-9  # the mean right axis has no across-row part left to level with
    fixed = level_about_axis(R_bad, axis, right_src, down_src)
    assert fixed is not None
    np.testing.assert_allclose(fixed, np.eye(3), atol=1e-9)
