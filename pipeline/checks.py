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
