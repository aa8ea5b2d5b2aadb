"""Evaluation against ground truth: the camera map as seed 000 Table IV (camera.py)."""

from stages.evaluate.camera import (LocalTruthToMap, QueryOutcome, base_from_camera, error_summary_cm, evaluate_queries,
                                    interpolate_positions, map_alignment, position_errors_cm, season_alignment,
                                    season_rmse_cm)

__all__ = ["LocalTruthToMap", "QueryOutcome", "base_from_camera", "error_summary_cm", "evaluate_queries", "interpolate_positions",
           "map_alignment", "position_errors_cm", "season_alignment", "season_rmse_cm"]
