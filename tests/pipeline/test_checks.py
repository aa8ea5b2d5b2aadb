"""The lidar map's accuracy check (pipeline.checks.lidar_failures) against issue 4's thresholds."""

from __future__ import annotations

from pipeline.checks import lidar_failures
from stages.evaluate.config import EvaluateConfig

MET = {"plant_f1": 1.0, "centre_error_median_cm": 0.8, "radius_error_median_cm": 1.1, "height_error_median_cm": 0.9,
       "lpc_error_median_mm": 4.0, "lpc_error_max_mm": 12.0}


def test_a_lidar_map_that_meets_every_threshold_passes() -> None:
    assert lidar_failures(MET, EvaluateConfig()) == []


def test_each_missed_or_unmeasured_figure_is_one_line() -> None:
    metrics = {**MET, "plant_f1": 0.99, "lpc_error_max_mm": 20.4}
    del metrics["lpc_error_median_mm"]  # no L-PC query verified
    assert lidar_failures(metrics, EvaluateConfig()) == [
        "plant_f1 0.99 < 0.995", "lpc_error_median_mm not measured", "lpc_error_max_mm 20.4 > 13.0"]
    assert lidar_failures({**MET, "centre_error_median_cm": 1.0}, EvaluateConfig()) == []  # at the threshold: met
    assert lidar_failures(metrics, EvaluateConfig(min_plant_f1=0.98, max_lpc_error_median_mm=50,
                                                  max_lpc_error_max_mm=25)) == ["lpc_error_median_mm not measured"]
