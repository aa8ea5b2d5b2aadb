"""Config of the evaluation (stages.evaluate): the thresholds of the blocking checks."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class EvaluateConfig(BaseModel):
    """A map whose figures miss these thresholds is not published (blocking Dagster asset checks)."""

    model_config = ConfigDict(extra="forbid")

    min_success_rate: float = Field(
        0.99, ge=0, le=1, description="Least localisation success frequency at every cell size (Table IV)."
    )
    max_rmse_cm_30: float = Field(5.0, gt=0, description="Largest Eq. (1) RMSE at 30 cm cells, cm.")
    min_registered_fraction: float = Field(0.95, ge=0, le=1, description="Least fraction of keyframes the SfM registers.")
