"""Evaluation against ground truth: the camera map as seed 000 Table IV (camera.py)."""

from stages.evaluate.camera import QueryOutcome, base_from_camera, evaluate_queries, interpolate_positions, map_alignment

__all__ = ["QueryOutcome", "base_from_camera", "evaluate_queries", "interpolate_positions", "map_alignment"]
