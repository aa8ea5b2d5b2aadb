"""Cross-date constraints from visual matches: a new date's keyframes relocalised in the previous map.

The camera maps of two dates are each georegistered with their own GNSS bias
(~2 m), and plant centres need the lidar map; but the soil, posts and the shed
look alike from one date to the next, so the new date's keyframes relocalise
in the previous version's camera map (stages.reloc). Each relocalised keyframe
pairs its camera pose in the new date's own frame with its pose in the previous
map. A robust similarity over the camera centres (RANSAC, stages.sfm.sim3) picks
the pairs that agree and must find a scale within max_scale_error of one (both
maps are metric, each by its own GNSS); the new date is taken at the previous
map's scale (the merge scales its own frame by the fitted scale) and the rigid
fit on the inliers is the constraint. That fit uses each keyframe's
orientation as well as its centre (each pose stands for its centre and the tips
of its three axes, AXIS_M long): a survey along one row has collinear camera
centres, which leave the rotation about the row free, and a roll of 7.5 deg
there (what centres alone gave on two simulated 20 s dates) carries base_link,
1 m below the camera, 13 cm sideways. On three 20 s demo dates (36 of 36
keyframes relocalised) the trajectory RMSE per date after the merge is 1.0, 0.6
and 0.5 cm with the orientations, 2.1, 5.9 and 7.4 cm with centres alone, and
the dates' GNSS offsets differ by 2.3 m.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from stages.season.config import VisualConfig
from stages.season.geometry import inv, kabsch_3d
from stages.season.types import F64, CrossDateConstraint
from stages.sfm.sim3 import robust_sim3


AXIS_M = 1.0  # length of the axes that stand for a keyframe's orientation in the rigid fit (base_link is ~1 m away)


def _with_axes(T: F64) -> F64:
    """Centre and axis tips (N, 4, 3) of camera poses T (N, 4, 4)."""
    return np.concatenate([T[:, None, :3, 3], T[:, None, :3, 3] + AXIS_M * np.swapaxes(T[:, :3, :3], 1, 2)], axis=1)


def scaled_poses(T: F64, scale: float) -> F64:
    """Poses (N, 4, 4) with their positions scaled by `scale` about the frame's origin (orientations kept)."""
    out = np.array(T, dtype=np.float64, copy=True)
    out[:, :3, 3] *= scale
    return out


def visual_constraint(own_T: F64, previous_T: F64, T_previous_ref: F64, date_ref: str, date_new: str,
                      config: VisualConfig) -> tuple[CrossDateConstraint | None, dict[str, object]]:
    """The rigid constraint of _fit (see there)."""
    c, report, _, _ = _fit(own_T, previous_T, T_previous_ref, date_ref, date_new, config)
    return c, report


def _fit(own_T: F64, previous_T: F64, T_previous_ref: F64, date_ref: str, date_new: str, config: VisualConfig,
         ) -> tuple[CrossDateConstraint | None, dict[str, object], F64, NDArray[np.bool_]]:
    """(constraint, report, the new date's poses at the fitted scale (N, 4, 4), inlier mask (N,)).

    The constraint date_ref <- date_new from camera poses own_T (N, 4, 4) of the new date's keyframes (its own
    frame) and previous_T (N, 4, 4), the same keyframes relocalised in the previous map, whose frame maps into
    date_ref's own frame by inv(T_previous_ref) (T_previous_ref: date_ref's own frame -> the previous map's).
    None (with the reason in the report) when too few pairs agree or the scale is further from one than
    max_scale_error. The fitted scale (report "scale") is that of the new date's own frame against the previous
    map: the constraint is for the new frame scaled by it (scaled_poses), as the merge takes the new date.

    Each date's camera map takes its metric scale from its own GNSS georegistration, about 1 % off on the demo
    dates (alignment_scale 1.0126, 1.0112, 1.0006): 11 cm over a 20 m field between two dates, which no rigid
    constraint can remove."""
    own_T, prev_T = np.asarray(own_T, float).reshape(-1, 4, 4), np.asarray(previous_T, float).reshape(-1, 4, 4)
    own, prev = own_T[:, :3, 3], prev_T[:, :3, 3]
    report: dict[str, object] = {"pairs": int(len(own))}
    none = np.zeros(len(own), bool)
    if len(own) < config.min_pairs:
        return (None, {**report, "ok": False, "reason": f"{len(own)} relocalised keyframes < min_pairs {config.min_pairs}"},
                own_T, none)
    fit = robust_sim3(own, prev, config.inlier_threshold_m, seed=0, min_inliers=config.min_pairs)
    if fit is None:
        return (None, {**report, "ok": False, "reason": f"fewer than {config.min_pairs} pairs agree on one transform"},
                own_T, none)
    inl = np.asarray(fit.inliers, dtype=bool)
    scale = float(fit.transform.scale)
    report.update(inliers=int(inl.sum()), scale=scale)
    if abs(scale - 1.0) > config.max_scale_error:
        return None, {**report, "ok": False, "reason": f"scale {scale:.4f} between two metric maps"}, own_T, none
    own_T = scaled_poses(own_T, scale)  # the new date's own frame at the previous map's scale (see merge_date)
    own = own_T[:, :3, 3]
    src, dst = _with_axes(own_T[inl]).reshape(-1, 3), _with_axes(prev_T[inl]).reshape(-1, 3)
    T_prev_new = kabsch_3d(src, dst, np.ones(len(src)))
    res = np.linalg.norm(own[inl] @ T_prev_new[:3, :3].T + T_prev_new[:3, 3] - prev[inl], axis=1)
    rms = float(np.sqrt(np.mean(res**2)))
    # the rotation each pair alone gives, against the fit's: how well the orientations agree
    dR = np.einsum("ij,njk,nlk->nil", T_prev_new[:3, :3], own_T[inl, :3, :3], prev_T[inl, :3, :3])
    rot_rms = float(np.sqrt(np.mean(np.arccos(np.clip((np.trace(dR, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)) ** 2)))
    centre = own[inl].mean(axis=0)
    spread = float(np.sqrt(np.mean(np.sum((own[inl] - centre) ** 2, axis=1))))
    # relocalisation errors along one survey are correlated (one map), so the pairs are not counted as independent
    sigma_t = max(rms, config.min_sigma_m)
    sigma_r = max(rot_rms, sigma_t / max(spread, 1.0))
    cov = np.diag([sigma_r**2] * 3 + [sigma_t**2] * 3)
    report.update(ok=True, rms_m=rms, rotation_rms_deg=float(np.degrees(rot_rms)), spread_m=spread, sigma_m=sigma_t)
    T_ref_new = inv(np.asarray(T_previous_ref, float)) @ T_prev_new
    return CrossDateConstraint(date_ref, date_new, T_ref_new, cov, centre, "visual"), report, own_T, inl


def visual_constraints(own_T: F64, previous_T: F64, T_previous_ref: F64, date_ref: str, date_new: str,
                       config: VisualConfig) -> tuple[list[CrossDateConstraint], dict[str, object]]:
    """The constraints date_ref <- date_new of the visual fit (_fit): its one rigid constraint
    (config.per_keyframe False), or one per inlier keyframe (True): each relocalised keyframe's own transform
    new frame -> previous map (its pose there times the inverse of its own, at the fitted scale), centred on the
    keyframe, with per_keyframe_sigma_m / per_keyframe_sigma_rad. The one rigid constraint enters the graph
    between the two keyframes nearest its centre, and the rest of each date hangs on its odometry; ties along the whole
    survey fix the date's correction (a rigid transform of its products) where its queries are. What is left is
    how two dates' camera maps bend against each other (each ~1.5 cm from the truth), which no rigid correction
    removes. Empty with the reason in the report when the fit refuses."""
    c, report, own_T, inl = _fit(own_T, previous_T, T_previous_ref, date_ref, date_new, config)
    if c is None or not config.per_keyframe:
        return ([] if c is None else [c]), report
    prev_T = np.asarray(previous_T, float).reshape(-1, 4, 4)
    cov = np.diag([config.per_keyframe_sigma_rad**2] * 3 + [config.per_keyframe_sigma_m**2] * 3)
    ref_from_prev = inv(np.asarray(T_previous_ref, float))
    out = [CrossDateConstraint(date_ref, date_new, ref_from_prev @ prev_T[k] @ inv(own_T[k]), cov, own_T[k, :3, 3],
                               "visual") for k in np.flatnonzero(inl)]
    report.update(per_keyframe=len(out))
    return out, report
