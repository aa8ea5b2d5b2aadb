"""Config of survey ingest (stages.ingest)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class IngestConfig(BaseModel):
    """How a validated survey is summarised and brought into the field ENU frame."""

    model_config = ConfigDict(extra="forbid")

    gnss_gap_factor: float = Field(
        3.0, gt=1, description="A GNSS gap longer than this many median fix intervals counts as a dropout."
    )
