"""Thin adapters between the orchestrator (or the CLI) and the stages (CONVENTIONS.md §3).

Each step reads its typed inputs (a survey through pipeline.survey, earlier
results through pipeline.artefacts), calls one stage function, and persists the
result as a keyed stage folder with `config.json` and `report.json`. A step
whose key already has a finished result returns it without recomputing.
Dagster assets and the CLI call these, so both run exactly the same code.
"""

from pipeline.steps.camera import camera_eval_step, grid_step, sfm_plan_step, sfm_step, sfm_tile_step
from pipeline.steps.common import SurveyRef
from pipeline.steps.publish import publish_step
from pipeline.steps.lidar import gpc_step, lidar_eval_step, plants_step, trajectory_step
from pipeline.steps.survey import ingest_step, keyframes_step, validate_step

__all__ = ["SurveyRef", "camera_eval_step", "gpc_step", "lidar_eval_step", "plants_step", "publish_step", "trajectory_step", "grid_step", "ingest_step", "keyframes_step", "sfm_plan_step", "sfm_step", "sfm_tile_step", "validate_step"]
