"""The blocking checks of a map: which figures miss their thresholds (Dagster asset checks call these)."""

from __future__ import annotations

from typing import Any

from stages.evaluate.config import EvaluateConfig


def camera_failures(metrics: dict[str, Any], config: EvaluateConfig) -> list[str]:
    """One line per camera-map figure that misses its threshold (empty: the map may be published)."""
    failures: list[str] = []
    reg = metrics.get("registered_fraction")
    if reg is not None and reg < config.min_registered_fraction:
        failures.append(f"registered_fraction {reg:.3f} < {config.min_registered_fraction}")
    for size, cell in sorted(metrics.get("cells", {}).items()):
        rate = cell.get("success_rate")
        if rate is None or rate < config.min_success_rate:
            failures.append(f"success_rate at {size} m {rate} < {config.min_success_rate}")
    rmse = metrics.get("cells", {}).get("0.3", {}).get("rmse_cm")
    if rmse is not None and rmse > config.max_rmse_cm_30:
        failures.append(f"rmse_cm at 0.3 m {rmse:.1f} > {config.max_rmse_cm_30}")
    return failures


def lidar_failures(metrics: dict[str, Any], config: EvaluateConfig) -> list[str]:
    """One line per lidar-map figure (lidar_eval's metrics.json) that misses its threshold; a figure the date could
    not measure (no plants matched, no L-PC query verified) is a failure too."""
    limits = [("plant_f1", ">=", config.min_plant_f1), ("centre_error_median_cm", "<=", config.max_centre_error_cm),
              ("radius_error_median_cm", "<=", config.max_radius_error_cm),
              ("height_error_median_cm", "<=", config.max_height_error_cm),
              ("lpc_error_median_mm", "<=", config.max_lpc_error_median_mm),
              ("lpc_error_max_mm", "<=", config.max_lpc_error_max_mm)]
    failures: list[str] = []
    for key, op, limit in limits:
        value = metrics.get(key)
        if value is None:
            failures.append(f"{key} not measured")
        elif (value < limit) if op == ">=" else (value > limit):
            failures.append(f"{key} {value:.3g} {'<' if op == '>=' else '>'} {limit}")
    return failures
