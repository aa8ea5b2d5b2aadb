"""The merged season judged against ground truth (issue 5's targets), on a version folder being published.

Three figures; the first two for every date of the version whose survey folder has ground truth:
- `trajectory_rmse_cm`: the date's keyframes (base_link) in the merged map against the truth, after ONE
  similarity fitted over every date's keyframes together (stages.evaluate.season_alignment). Each date's own
  GNSS bias (about 2 m) shows here unless the merge removed it.
- `localisation`: the date's ground-truth queries relocalised in the merged version exactly as a robot does
  (every date's relocalisation index, newest first, as pipeline.localize answers; its top-level grids; the
  run's RelocConfig); `answered_by` counts the dates whose keyframes answered, Table IV per cell size beside the
  position error. Decision: a date-D query is judged where the merged map put date D there: the truth goes
  into the common frame by that one similarity, plus the local displacement of date D's own keyframes in the
  merged map (LocalTruthToMap, the per-date camera_eval's `query_frame: local`). A query answered from another
  date's keyframes that the merge left a few cm off date D's therefore shows that offset: it is the
  disagreement between dates that a robot on date D would meet.
- `lpc` (season_lpc): the newest date's L-PC queries localised in the version's G-PC as a robot does, against
  the truth in the season's frame (the first date's too); earlier dates keep the figures of the versions they
  published.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.config import FarmmapConfig
from pipeline.steps.common import SurveyRef

F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class DateTruth:
    """One date of a merged version beside its ground truth."""

    map_xyz: F64  # (K, 3) the date's keyframe base_link positions in the merged map
    true_xyz: F64  # (K, 3) the truth at the keyframe times
    truth: Any  # pipeline.survey GroundTruth (queries and trajectory)
    survey: Any  # the opened survey (its folder and calibration)


def _T_cam_base(folder: Path) -> F64:
    rig = json.loads((folder / "rig.json").read_text()) if (folder / "rig.json").exists() else {}
    return np.linalg.inv(np.asarray(rig["camera"], float)) if "camera" in rig else np.eye(4)


def season_truth(folder: Path, ref: SurveyRef, config: FarmmapConfig) -> dict[str, DateTruth]:
    """Each date of the version at folder whose survey (under ref.surveys_root) has a ground-truth trajectory."""
    from pipeline.steps.camera import camera_keyframes
    from pipeline.survey import open_survey
    from stages.evaluate import interpolate_positions

    T_cam_base = _T_cam_base(folder)
    rows, times, T = camera_keyframes(folder / "keyframes.csv")
    dates = np.array([r["date"] for r in rows])
    out: dict[str, DateTruth] = {}
    for date in sorted(set(dates)):
        path = ref.surveys_root / ref.field / date
        if not path.is_dir():
            continue
        survey = open_survey(path, config.validate_, validate=False)
        truth = survey.ground_truth()
        if truth is None or truth.trajectory is None:
            continue
        on = dates == date
        true = interpolate_positions(times[on], np.asarray(truth.trajectory.t),
                                     np.asarray(truth.trajectory.T_world_base)[:, :3, 3])
        out[date] = DateTruth((T[on] @ T_cam_base)[:, :3, 3], true, truth, survey)
    return out


def season_rmse(truths: dict[str, DateTruth]) -> dict[str, float]:
    """trajectory_rmse_cm per date (needs two dates: one date alone is its own camera_eval's keyframe RMSE)."""
    from stages.evaluate import season_rmse_cm

    if len(truths) < 2:
        return {}
    return season_rmse_cm({d: t.map_xyz for d, t in truths.items()}, {d: t.true_xyz for d, t in truths.items()})


def season_localisation(folder: Path, ref_date: str, truths: dict[str, DateTruth], config: FarmmapConfig,
                        ) -> dict[str, Any]:
    """Per date: its queries relocalised in the version at folder, Table IV per cell size and the position error."""
    import cv2

    from pipeline.localize import reloc_indices
    from stages import evaluate
    from stages.grid import io as grid_io
    from stages.reloc import Relocalizer, load_index, localize_in_order

    files = [p.relative_to(folder).as_posix() for p in folder.rglob("reloc_index.npz")]
    dates = sorted({rel.split("/")[1] for rel in files if rel.startswith("dates/")} | {ref_date})  # ref_date: newest
    indices = reloc_indices(files, dates)
    if len(truths) < 2 or not indices:
        return {}
    relocalizers = [(d, Relocalizer(load_index((folder / rel).parent), config.reloc, None)) for d, rel in indices]
    grids = {g.key: g for g in map(grid_io.read_grid_json, sorted((folder / "grid").glob("occupancy_*cm.json")))}
    T_base_cam = np.linalg.inv(_T_cam_base(folder))
    to_map = evaluate.season_alignment({d: t.map_xyz for d, t in truths.items()},
                                       {d: t.true_xyz for d, t in truths.items()})
    out: dict[str, Any] = {}
    for date, t in truths.items():
        outcomes, answered = [], []
        for q in t.truth.queries:
            path = t.survey.path / "queries" / q.file
            image = cv2.imread(str(path)) if path.suffix.lower() in (".png", ".jpg", ".jpeg") else None
            if image is None:
                continue
            by, answer = localize_in_order(relocalizers, cv2.cvtColor(image, cv2.COLOR_BGR2RGB), t.survey.calibration)
            answered.append(by)
            outcomes.append(evaluate.QueryOutcome(q.file, answer.T_world_cam if answer.ok else None,
                                                  np.asarray(q.T_world_base)))
        if not outcomes:
            continue
        truth_to_map = evaluate.LocalTruthToMap(to_map, t.true_xyz, t.map_xyz, config.evaluate.local_sigma_m)
        errors = evaluate.position_errors_cm(outcomes, truth_to_map, T_base_cam)
        out[date] = {"cells": evaluate.evaluate_queries(outcomes, grids, truth_to_map, T_base_cam,
                                                        config.evaluate.direction_tie_deg,
                                                        config.evaluate.cell_tie_mm),
                     "position_error_cm": {k: round(v, 2) for k, v in evaluate.error_summary_cm(errors).items()},
                     "answered_by": {d: answered.count(d) for d in sorted(set(answered) - {None})},
                     "query_errors_cm": [round(float(e), 2) if np.isfinite(e) else None for e in errors]}
    return out


def season_lpc(folder: Path, ref_date: str, truths: dict[str, DateTruth], ingest: Any, config: FarmmapConfig
               ) -> dict[str, Any]:
    """The newest date's L-PC queries localised in the version's G-PC (folder/gpc.ply), exactly as a robot does
    with `farmmap localize --cloud F --guess x,y,yaw` (pipeline.localize: the G-PC as the version holds it, the
    guess levelled onto its ground), against the truth in the merged map's frame; {} without a G-PC or without the
    date's truth. The first date of a season is judged too: its lidar map is placed in the season like any
    other's (stages.season.merge._lidar_corrections), after its camera map.

    Decisions:
    - Only the newest date (ref_date): the version holds the newest G-PC, the field as the robot meets it now.
      Each earlier date was judged so in the version its date published (that version holds its G-PC, and stays
      loadable); publish carries those entries forward.
    - The L-PCs are lidar_eval's (pipeline.steps.lidar.lpc_queries and query_odometry, the same random streams:
      the same sweeps, odometry errors and guesses), so both figures stand side by side. The first sweep is
      localised from the guess, the whole L-PC tracked from that answer (stages.lpc.lpc_growth_curve; lidar_eval
      also localises it at 2, 4, ... sweeps). From the guess alone, the whole 8-sweep L-PC (its features and
      gated RANSAC) took 18 s a query on 2018-07-08 beside another job; the two steps take about 10 s alone.
    - The truth goes into the merged frame by the one similarity over every date's keyframes (the frame of
      trajectory_rmse_cm). The headline lpc_error_* figures are there. The G-PC was moved into that frame by the
      merge's lidar correction of the date, so the error holds whatever the merge left between the date's lidar
      map and the season's frame.
    - `lpc_error_median_local_mm` / `_max_local_mm` judge the same answers where the camera queries are judged
      (season_localisation: plus date D's keyframes' local displacement in the merged map). The lidar map moves
      rigidly while the camera map bends (10-17 mm median between the two trajectories of a full demo date), so
      these hold the camera map's bending too: how far a robot's lidar answer lies from its camera answer."""
    import math
    import time

    from pipeline.errors import InputError
    from pipeline.localize import guess_pose, read_version_gpc
    from pipeline.steps.lidar import lpc_queries, query_odometry
    from stages import evaluate
    from stages.lpc import accumulate_lpc, lpc_growth_curve, pose_error, prepare_map

    if ref_date not in truths or not (folder / "gpc.ply").exists():
        return {}
    started = time.perf_counter()
    gpc = read_version_gpc(folder / "gpc.ply", f"the version of {ref_date} being published")
    if isinstance(gpc, str):  # the merge wrote it: not the user's input
        raise RuntimeError(gpc)
    prepared = prepare_map(gpc, config.lpc)
    prepare_s = time.perf_counter() - started
    to_map = evaluate.season_alignment({d: t.map_xyz for d, t in truths.items()},
                                       {d: t.true_xyz for d, t in truths.items()})
    A = np.eye(4)  # the alignment's rotation and shift: the true poses' orientation in the merged frame
    A[:3, :3], A[:3, 3] = to_map.R, to_map.t
    t = truths[ref_date]
    local_map = evaluate.LocalTruthToMap(to_map, t.true_xyz, t.map_xyz, config.evaluate.local_sigma_m)
    rows: list[dict[str, Any]] = []
    odo_rng = np.random.default_rng(1)  # lidar_eval's
    for q in lpc_queries(t.survey, ingest, A, to_map):
        sweeps = accumulate_lpc(q.sweeps, query_odometry(q.T_first_k, odo_rng)).sweeps()
        yaw = math.degrees(math.atan2(q.guess[1, 0], q.guess[0, 0]))
        row: dict[str, Any] = {"file": q.file, "n_sweeps": len(sweeps)}
        try:
            guess = guess_pose((q.guess[0, 3], q.guess[1, 3], yaw), sweeps[0], gpc)
            last = lpc_growth_curve(sweeps, q.T_true, prepared, config.lpc, guess, sorted({1, len(sweeps)}))[-1]
        except InputError as exc:  # e.g. no L-PC point within lpc.max_range_m
            rows.append({**row, "ok": False, "reason": str(exc)})
            continue
        T_local = q.T_true.copy()
        T_local[:3, 3] = local_map.apply((np.linalg.inv(A) @ q.T_global)[None, :3, 3])[0]
        rows.append({**row, "ok": last.ok, "reason": last.reason, "error_mm": round(last.translation_error_mm, 3),
                     "error_deg": round(last.rotation_error_deg, 4),
                     "error_local_mm": round(pose_error(last.T_map_local, T_local)[0], 3)})
    if not rows:
        return {}
    ok = [r for r in rows if r["ok"]]
    out: dict[str, Any] = {"gpc_date": ref_date, "n_queries": len(rows), "n_ok": len(ok),
                           "success_rate": round(len(ok) / len(rows), 4)}
    for key, suffix in (("error_mm", ""), ("error_local_mm", "_local")) if ok else ():
        e = [r[key] for r in ok]
        out.update({f"lpc_error_median{suffix}_mm": round(float(np.median(e)), 3),
                    f"lpc_error_max{suffix}_mm": round(float(np.max(e)), 3)})
    out.update(prepare_map_s=round(prepare_s, 1), seconds=round(time.perf_counter() - started, 1), queries=rows)
    return out
