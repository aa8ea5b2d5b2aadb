"""The merged season judged against ground truth (issue 5's targets), on a version folder being published.

Two figures, for every date of the version whose survey folder has ground truth:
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
                                                        config.evaluate.direction_tie_deg),
                     "position_error_cm": {k: round(v, 2) for k, v in evaluate.error_summary_cm(errors).items()},
                     "answered_by": {d: answered.count(d) for d in sorted(set(answered) - {None})},
                     "query_errors_cm": [round(float(e), 2) if np.isfinite(e) else None for e in errors]}
    return out
