"""Scale-drift correction with wheel odometry on a synthetic model whose scale drifts along the track."""

from __future__ import annotations

import numpy as np
import pycolmap
from conftest import centres_by_name, model_from_enu
from test_georegister import serpentine

from stages.sfm import SfmConfig
from stages.sfm.drift import correct_scale_drift
from stages.sfm.sim3 import umeyama


def _drifted(centres: np.ndarray, drift: float) -> np.ndarray:
    """The same path with its steps scaled by 1 - drift ... 1 + drift along the track (SfM scale drift)."""
    f = np.linspace(1 - drift, 1 + drift, len(centres) - 1)
    return np.vstack([centres[:1], centres[0] + np.cumsum(np.diff(centres, axis=0) * f[:, None], axis=0)])


def _rmse_after_similarity(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    fit = umeyama(a, b)
    return float(np.sqrt(np.mean(np.sum((fit.apply(a) - b) ** 2, axis=1)))), fit.scale


def test_drift_correction_removes_a_smooth_scale_drift(T_true):
    centres, rots, times = serpentine(60, row_gap=1.0)
    names = [f"{i:06d}.png" for i in range(len(centres))]
    rec = model_from_enu(_drifted(centres, 0.04), rots, T_true)
    before, _ = _rmse_after_similarity(np.array([centres_by_name(rec)[n] for n in names]), centres)
    t_odo = np.linspace(times[0], times[-1], 10 * len(times))
    odom_xy = np.column_stack([np.interp(t_odo, times, centres[:, k]) for k in range(2)]) * 1.01  # wheel scale +1 %
    rep = correct_scale_drift(rec, dict(zip(names, times)), t_odo, odom_xy, None, SfmConfig(drift_window_keyframes=9))
    assert rep["applied"] and rep["correction_min"] < 0.98 and rep["correction_max"] > 1.02
    after, _ = _rmse_after_similarity(np.array([centres_by_name(rec)[n] for n in names]), centres)
    assert before > 0.15 and after < 0.2 * before
    for n, R in zip(names, rots):  # rotations untouched
        image = rec.find_image_with_name(n)
        np.testing.assert_allclose(image.cam_from_world().rotation.matrix().T, T_true.R.T @ R, atol=1e-9)


def test_drift_correction_without_odometry_motion_does_nothing(T_true):
    centres, rots, times = serpentine(10)
    names = [f"{i:06d}.png" for i in range(len(centres))]
    rec = model_from_enu(centres, rots, T_true)
    before = centres_by_name(rec)
    rep = correct_scale_drift(rec, dict(zip(names, times)), times, np.zeros((len(times), 2)), None, SfmConfig())
    assert not rep["applied"]
    assert all(np.array_equal(before[n], c) for n, c in centres_by_name(rec).items())


def test_smooth_keeps_the_length_of_a_track_shorter_than_the_window():
    from stages.sfm.drift import _smooth

    x = np.ones(35)
    out = _smooth(x, np.ones(35), 40)
    assert out.shape == (35,)
    assert out.max() == 35.0  # the whole track is inside the window around its middle
