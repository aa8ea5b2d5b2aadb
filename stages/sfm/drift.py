"""SfM scale drift along the survey, corrected with wheel odometry.

Forward motion along rows gives incremental SfM little to hold its scale with,
and a serpentine of rows seen one at a time has no loop to close: the scale of
the model drifts smoothly along the track (on the demo survey from -3 % to +3 %
of its mean, a 10 cm shape error after the best similarity). Wheel odometry
measures distance with a constant calibration error but no drift in scale, so
the ratio odometry / SfM distance over a window of keyframe segments is the
local scale, up to one constant factor. `correct_scale_drift` divides out the
local scale relative to the global one: camera centres are re-integrated from
their rescaled steps (rotations kept) and each 3-D point moves with the keyframe
in the middle of its track. The global scale and the frame are left to
georegistration.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pycolmap
from numpy.typing import NDArray

from stages.sfm.config import SfmConfig
from stages.sfm.georegister import _cameras, interpolate_track, odometry_ratio


def _smooth(x: NDArray[np.float64], w: NDArray[np.float64], window: int) -> NDArray[np.float64]:
    """Weighted moving sum of x over `window` samples (edges: what is there)."""
    # np.convolve's "same" mode returns max(len(x), len(k)) samples: the window may not exceed the track
    k = np.ones(min(max(int(window), 1), len(x)))
    return np.convolve(x * w, k, mode="same")


def correct_scale_drift(reconstruction: pycolmap.Reconstruction, image_times: Mapping[str, float],
                        odom_t: NDArray[np.float64], odom_xy: NDArray[np.float64] | None,
                        odom_distance_m: NDArray[np.float64] | None, config: SfmConfig,
                        base_in_cam: NDArray[np.float64] | None = None) -> dict[str, object]:
    """Correct (in place) the model's scale drift along the track with odometry; returns a report.

    The local scale of each keyframe segment is sum(odometry) / sum(SfM) over
    config.drift_window_keyframes segments around it (wheel-slip segments and
    stops left out); the correction factor is local / global scale, clipped to
    +- config.drift_max_correction.
    """
    names, centres, rots = _cameras(reconstruction)
    fit = odometry_ratio(names, centres, rots, image_times, odom_t, odom_distance_m, config, odom_xy, base_in_cam)
    if fit is None:
        return {"applied": False, "why": "too few keyframe segments with odometry motion"}
    order = sorted((i for i in range(len(names)) if names[i] in image_times), key=lambda i: image_times[names[i]])
    if len(order) < 3:
        return {"applied": False, "why": "too few keyframes with times"}
    c, r = centres[order], rots[order]
    times = np.array([image_times[names[i]] for i in order])
    if odom_xy is not None:
        xy, valid = interpolate_track(times, np.asarray(odom_t, float), np.asarray(odom_xy, float).reshape(-1, 2),
                                      config.gnss_max_gap_s)
        d_odo = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    else:
        dist, valid = interpolate_track(times, np.asarray(odom_t, float), np.asarray(odom_distance_m, float),
                                        config.gnss_max_gap_s)
        d_odo = np.diff(dist[:, 0])
    p = c if base_in_cam is None else c + np.einsum("kij,j->ki", r, np.asarray(base_in_cam, float)) / fit.scale
    d_sfm = np.linalg.norm(np.diff(p, axis=0), axis=1)
    use = np.zeros(len(d_sfm))
    seg_index = {n: k for k, n in enumerate(names[i] for i in order[1:])}
    for n, keep in zip(fit.segments, fit.keep):
        use[seg_index[n]] = float(keep)
    use *= valid[1:] & valid[:-1]
    win = config.drift_window_keyframes
    num, den = _smooth(d_odo, use, win), _smooth(d_sfm, use, win)
    ok = den > 0
    local = np.where(ok, num / np.where(ok, den, 1.0), fit.scale)
    factor = np.clip(local / fit.scale, 1 - config.drift_max_correction, 1 + config.drift_max_correction)
    # camera centres re-integrated from rescaled steps (steps of the camera centre, rotations unchanged)
    steps = np.diff(c, axis=0) * factor[:, None]
    new_c = np.vstack([c[:1], c[0] + np.cumsum(steps, axis=0)])
    # keep the model's centroid where it was (georegistration fits the frame anyway)
    new_c += c.mean(axis=0) - new_c.mean(axis=0)
    kf_factor = np.concatenate([[factor[0]], (factor[1:] + factor[:-1]) / 2, [factor[-1]]])
    by_id: dict[int, int] = {}
    for k, i in enumerate(order):
        image = reconstruction.find_image_with_name(names[i])
        by_id[image.image_id] = k
        R_cw = image.cam_from_world().rotation.matrix()
        cam_from_world = pycolmap.Rigid3d(pycolmap.Rotation3d(R_cw), -R_cw @ new_c[k])
        frame = reconstruction.frame(image.frame_id)
        # trivial rig: rig_from_world is cam_from_world
        frame.rig_from_world = cam_from_world
    moved = 0
    for pid in list(reconstruction.point3D_ids()):
        point = reconstruction.point3D(pid)
        ks = sorted(by_id[e.image_id] for e in point.track.elements if e.image_id in by_id)
        if not ks:
            continue
        k = ks[len(ks) // 2]
        point.xyz = new_c[k] + kf_factor[k] * (np.asarray(point.xyz) - c[k])
        moved += 1
    return {"applied": True, "window_keyframes": win, "points_moved": moved,
            "correction_min": round(float(factor.min()), 4), "correction_max": round(float(factor.max()), 4),
            "odometry_scale": round(float(fit.scale), 6)}
