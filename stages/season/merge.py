"""The seasonal merge: register each new date to the earlier ones, solve the season graph, carry plant ids.

merge_season(new dates, config, previous=state) is the whole stage: with
previous=None it merges all the given dates at once; with the previous
version's state it adds dates to it, reusing the stored constraints (earlier
pairs are not registered again) and warm-starting LM at the stored optimum, so
both paths solve the same graph and agree. Plant ids of earlier dates are kept
as they were; only the new dates are assigned.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gtsam
import numpy as np

from stages.season.config import SeasonConfig
from stages.season.geometry import apply, inv, yaw_of
from stages.season.plants import (DatePlantFlags, SeasonPlant, TrackBook, assign_date, centre_consistency_rms,
                                  date_flags, season_plants)
from stages.season.posegraph import (SeasonGraph, build_graph, initial_poses, keyframes_of, optimise, poses_of,
                                     rigid_correction, write_g2o)
from stages.season.register import register_centres
from stages.season.state import SeasonState
from stages.season.types import F64, CrossDateConstraint, DateMap, Registration, SeasonError, as_points


# the lidar trajectory places its map (_lidar_corrections) when this many of its poses have a common position and
# they spread across the field (the narrower extent's standard deviation, m): a straight path leaves the roll about
# itself unfixed
MIN_LIDAR_FIT_POSES, MIN_LIDAR_FIT_SPREAD_M = 10, 0.5


@dataclass(frozen=True, eq=False)
class SeasonResult:
    """The merged season: per-date corrections to apply to that date's products, poses, plants, the graph."""

    state: SeasonState  # pass as previous= to add the next date
    corrections: dict[str, F64]  # date -> (4, 4) T_common_own: maps the date's own frame into the common frame
    keyframe_t: dict[str, F64]  # date -> (K,) keyframe times
    poses: dict[str, F64]  # date -> (K, 4, 4) optimised keyframe poses, common frame
    registrations: tuple[tuple[str, str, Registration], ...]  # (reference date, new date, result) of this merge
    plants: tuple[SeasonPlant, ...]
    flags: dict[str, DatePlantFlags]
    report: dict[str, Any]
    graph: SeasonGraph
    values: gtsam.Values
    lidar_corrections: dict[str, F64]  # date -> (4, 4) its lidar map's frame (plants, G-PC) -> the common frame


def _check_dates(previous: SeasonState, new: Sequence[DateMap]) -> None:
    if not new:
        raise SeasonError("season: merge needs at least one new date")
    order = list(previous.dates) + [d.date for d in new]
    if any(b <= a for a, b in zip(order, order[1:])):
        raise SeasonError(f"season: dates must be new and increasing, got {order}")


def merge_season(new_dates: Sequence[DateMap], config: SeasonConfig, *, previous: SeasonState | None = None,
                 constraints: Sequence[CrossDateConstraint] = ()) -> SeasonResult:
    """Merge new_dates (in date order) into previous (or start a season); constraints: extra cross-date ones
    (e.g. visual keyframe matches), robust-weighted like the registrations."""
    t0 = time.perf_counter()
    prev = previous if previous is not None else SeasonState()
    _check_dates(prev, new_dates)
    kfs = list(prev.keyframes) + [keyframes_of(dm, config.graph) for dm in new_dates]
    plants = list(prev.plants) + [dm.plants for dm in new_dates]
    structure = list(prev.structure) + [dm.structure for dm in new_dates]
    dates = [k.date for k in kfs]
    cons = list(prev.constraints)
    regs: list[tuple[str, str, Registration]] = []
    before = {kf.date: rigid_correction(kf.T_own, T)[0] for kf, T in zip(prev.keyframes, prev.poses)}
    guess = _guessed_corrections(prev, before, new_dates, constraints)  # of the lidar maps' frames
    # a date whose camera map was taken at the season's scale (DateMap.scale != 1) has two frames, the camera map's
    # and the lidar map's: its plant registrations then place its lidar map only (_lidar_corrections)
    rescaled = {dm.date for dm in new_dates if dm.scale != 1.0}
    for n, dm in enumerate(new_dates):
        slot = len(prev.dates) + n
        earlier = list(range(slot - 1, -1, -1))[: config.register_against]
        for a in earlier:
            initial = inv(guess[dates[a]]) @ guess[dm.date] if dates[a] in guess and dm.date in guess else None
            r = register_centres(plants[a].centres, dm.plants.centres, config.registration, initial=initial,
                                 ref_structure=structure[a], new_structure=dm.structure)
            regs.append((dates[a], dm.date, r))
            if r.ok and dm.date not in rescaled:
                cons.append(r.constraint(dates[a], dm.date))
    cons += list(constraints)
    sg = build_graph(kfs, cons, config.graph)
    init = initial_poses(kfs, cons, config.graph, dict(zip(prev.dates, prev.poses)))
    values, lm = optimise(sg, kfs, init, config.graph)
    poses = poses_of(values, kfs)
    fits = {k.date: rigid_correction(k.T_own, poses[k.date]) for k in kfs}
    corr = {d: f[0] for d, f in fits.items()}
    lidar = _lidar_corrections(prev, before, new_dates, corr, regs, _common_positions(new_dates, kfs, poses, corr, cons,
                                                                                        config.warp))
    corrected = {d: apply(lidar[d], as_points(p.centres, "plant centres")) for d, p in zip(dates, plants)}
    radius = {d: p.radius_m for d, p in zip(dates, plants)}
    height = {d: p.height_m for d, p in zip(dates, plants)}
    book: TrackBook = prev.book
    for dm in new_dates:
        book = assign_date(book, dm.date, corrected, radius, config.tracks)
    flags = {d: date_flags(book, d, len(p)) for d, p in zip(dates, plants)}
    state = SeasonState(tuple(kfs), tuple(plants), tuple(structure), tuple(cons),
                        tuple(poses[d] for d in dates), book, tuple(lidar[d] for d in dates))
    report = _report(kfs, cons, regs, lm, poses, fits, flags, config)
    report["plant_centre_consistency_rms_m"] = centre_consistency_rms(book, corrected)
    report["n_plants"] = len(book.tracks)
    report["elapsed_s"] = round(time.perf_counter() - t0, 3)
    return SeasonResult(state, corr, {k.date: k.t for k in kfs}, poses, tuple(regs),
                        season_plants(book, corrected, radius, height, dates[-1]), flags, report, sg, values, lidar)


def _guessed_corrections(prev: SeasonState, before: dict[str, F64], new_dates: Sequence[DateMap],
                         constraints: Sequence[CrossDateConstraint]) -> dict[str, F64]:
    """Lidar map frame -> common frame of each date as far as it is known before registering plants: the earlier
    dates' from the previous merge, a new date's camera correction through a given constraint (e.g. visual) to a
    date already placed.

    The plant registration searches max_offset_m and max_yaw_rad around the guess it is given; without one, around
    identity, i.e. both dates' georegistrations. Two demo dates' own frames differ by 9.5 deg of yaw (their GNSS
    headings), beyond any plausible yaw search, where the visual constraint puts them within centimetres. A
    rescaled date's guess is the rigid camera correction of its rescaled frame applied to its lidar map as it is,
    unscaled: the lidar map keeps its own (metric) frame (_lidar_corrections).
    before: the earlier dates' camera corrections from the previous merge."""
    camera = dict(before)
    guess = {d: (L if L is not None else camera[d]) for d, L in zip(prev.dates, prev.lidar_corrections_or_none())}
    for dm in new_dates:
        for c in constraints:
            if c.date_b == dm.date and c.date_a in camera:
                camera[dm.date] = camera[c.date_a] @ c.T_a_b
            elif c.date_a == dm.date and c.date_b in camera:
                camera[dm.date] = camera[c.date_b] @ inv(c.T_a_b)
            else:
                continue
            guess[dm.date] = camera[dm.date]
            break
    return guess


def _common_positions(new_dates: Sequence[DateMap], kfs: Sequence[Any], poses: dict[str, F64], corr: dict[str, F64],
                      cons: Sequence[CrossDateConstraint], warp: bool) -> dict[str, F64]:
    """Each new date's trajectory positions (K, 3) in the common frame, as the version shows its keyframes: bent
    by the graph (stages.season.warp) when warp is on and a cross-date constraint ties the date, else moved by
    its rigid correction (stages.season.warp.warped_dates, as season_warps bends the version's keyframes)."""
    from stages.season.warp import DateWarp, warped_dates

    bent = warped_dates(cons, warp)
    graph = {k.date: k for k in kfs}
    out: dict[str, F64] = {}
    for dm in new_dates:
        if dm.date in bent:
            kf = graph[dm.date]
            out[dm.date] = DateWarp.of(kf.t, kf.T_own, poses[dm.date]).poses(dm.T_world_base, dm.t)[:, :3, 3]
        else:
            out[dm.date] = apply(corr[dm.date], dm.T_world_base[:, :3, 3])
    return out


def _lidar_corrections(prev: SeasonState, before: dict[str, F64], new_dates: Sequence[DateMap],
                       corr: dict[str, F64], regs: Sequence[tuple[str, str, Registration]],
                       common: dict[str, F64]) -> dict[str, F64]:
    """Each date's lidar map frame -> common frame. An earlier date's moves with its camera correction's change.
    A new date with its lidar trajectory (DateMap.lidar_xyz) takes the rigid fit of that trajectory, at every
    trajectory time of the date, onto the date's positions in the common frame (common: _common_positions);
    without one, a date with one frame (DateMap.scale 1) takes its camera correction, a rescaled one its best
    accepted plant registration (most inliers) to an earlier date, and without one its camera correction.

    Why the trajectory: the lidar map then sits where the version shows the date's camera map, on average over
    the whole survey. Placed by the plant registrations (a chain back to the first date), each full demo date's
    lidar map sat 1.0-1.3 cm off that fit (v0004 of 2026-12-24), and 2018-07-08's L-PC queries, localised in the
    version's G-PC, came out 12.8 mm median and 19.7 mm max off the truth in the season's frame (3.1 / 6.1 mm in
    the date's own map; 2.9 / 5.3 mm placed by its trajectory). Fitting the graph's 62 keyframes of a date
    instead of its ~400 keyframes did not help (07-08: 13.5 mm median off the merged frame): the camera and lidar trajectories of a date differ by 10-17 mm
    median, correlated along the survey, and only the whole survey averages that out (mean under 2 mm).

    Why apart from the camera map's at all: the camera map is rescaled to the season by the visual fit
    (pipeline.steps.season) and the lidar map is not: it is metric (stages.trajectory.scale; before that measured
    the scale, the full demo dates' camera maps differed by up to 1.2 % and 2018-06-02's plants registered to the
    two earlier dates' with 47 and 43 inliers as they were, 14 and 12 scaled like its camera map). Put in the graph
    as rigid constraints, the plants pulled the rescaled camera maps apart (trajectory RMSE 4.0, 3.2 and 6.6 cm on
    three dates, against 1.8, 1.4 and 1.1 cm without them); placed by the camera correction, the plants of
    2018-06-02 missed the earlier dates' (consistency 3.8 cm against 2.3)."""
    from stages.season.geometry import kabsch_3d

    out: dict[str, F64] = {}
    for d, L in zip(prev.dates, prev.lidar_corrections_or_none()):
        out[d] = corr[d] @ inv(before[d]) @ (L if L is not None else before[d])
    for dm in new_dates:
        if dm.lidar_xyz is not None:
            ok = np.isfinite(dm.lidar_xyz).all(axis=1) & np.isfinite(common[dm.date]).all(axis=1)
            if _spreads(dm.lidar_xyz[ok]):
                out[dm.date] = kabsch_3d(dm.lidar_xyz[ok], common[dm.date][ok], np.ones(int(ok.sum())))
                continue
        if dm.scale == 1.0:  # one frame: the graph (which holds the plant constraints) places both maps
            out[dm.date] = corr[dm.date]
            continue
        best = max(((a, r) for a, b, r in regs if b == dm.date and r.ok and a in out and r.T_ref_new is not None),
                   key=lambda ar: ar[1].n_inliers, default=None)
        if best is not None:
            out[dm.date] = out[best[0]] @ best[1].T_ref_new
        else:
            out[dm.date] = corr[dm.date]
    return out


def _spreads(xyz: F64) -> bool:
    """At least MIN_LIDAR_FIT_POSES positions (N, 3) whose narrower horizontal extent has a standard deviation of
    MIN_LIDAR_FIT_SPREAD_M or more."""
    if len(xyz) < MIN_LIDAR_FIT_POSES:
        return False
    xy = xyz[:, :2] - xyz[:, :2].mean(axis=0)
    return bool(np.linalg.eigvalsh(xy.T @ xy / len(xy))[0] >= MIN_LIDAR_FIT_SPREAD_M**2)


def _report(kfs: list, cons: list[CrossDateConstraint], regs: list, lm: dict[str, Any], poses: dict[str, F64],
            fits: dict[str, tuple[F64, float]], flags: dict[str, DatePlantFlags], config: SeasonConfig,
            ) -> dict[str, Any]:
    """JSON-able figures: registrations, cross-date residuals and outliers, per-date corrections and GNSS residuals."""
    res = lm["cross_residual_sigmas"]
    outlier = [r > config.graph.outlier_sigmas for r in res]
    per_date: dict[str, Any] = {}
    for kf in kfs:
        C, nonrigid = fits[kf.date]
        has = np.isfinite(kf.gnss_xyz[:, 0])
        rh = np.linalg.norm(poses[kf.date][has, :2, 3] - kf.gnss_xyz[has, :2], axis=1)
        tied = any(not o and kf.date in (c.date_a, c.date_b) for c, o in zip(cons, outlier))
        f = flags[kf.date]
        per_date[kf.date] = {
            "n_keyframes": len(kf.t), "n_gnss": int(has.sum()),
            "placed_by": "cross-date" if tied else "gnss" if has.any() else "own frame",
            "correction": {"dx_m": float(C[0, 3]), "dy_m": float(C[1, 3]), "dz_m": float(C[2, 3]),
                           "yaw_rad": yaw_of(C)},
            "nonrigid_rms_m": nonrigid,
            "gnss_rms_residual_m": float(np.sqrt(np.mean(rh**2))) if len(rh) else None,
            "plants": len(f.ids), "plants_new": len(f.new), "plants_missing": len(f.missing),
            "plants_replaced": len(f.replaced),
        }
    return {
        "dates": per_date,
        "registrations": [{"reference": a, "new": b, "ok": r.ok, "reason": r.reason, "inliers": r.n_inliers,
                           "rms_m": r.rms_m, "confidence": r.confidence} for a, b, r in regs],
        "cross_date": [{"date_a": c.date_a, "date_b": c.date_b, "source": c.source, "residual_sigmas": s,
                        "outlier": o} for c, s, o in zip(cons, res, outlier)],
        "n_cross_outliers": int(sum(outlier)),
        "lm": {k: v for k, v in lm.items() if k != "cross_residual_sigmas"},
    }


def write_posegraph(result: SeasonResult, path: Path) -> None:
    """posegraph.g2o of the merged season (keyframe vertices, odometry and cross-date edges) at path."""
    write_g2o(result.graph, result.values, path)
