"""The Dagster resource that tells every asset where surveys, work and the map store are."""

from __future__ import annotations

from pathlib import Path

import dagster as dg

from pipeline.config import FarmmapConfig, load_config
from pipeline.steps import SurveyRef


class FarmmapResource(dg.ConfigurableResource):
    """Folders and config of a farmmap deployment (set from the environment or the CLI)."""

    surveys_root: str = "data/surveys"
    work_root: str = "data/work"
    store_root: str = "data/maps"
    config_files: list[str] = []
    preset: str | None = None
    overrides: list[str] = []
    field_config: str | None = None

    def config(self) -> FarmmapConfig:
        return load_config([Path(f) for f in self.config_files], self.preset, self.overrides)

    def survey(self, partition_key: str) -> SurveyRef:
        field, date = partition_key.split("/", 1)
        return SurveyRef(field=field, date=date, surveys_root=Path(self.surveys_root),
                         work_root=Path(self.work_root),
                         field_config=Path(self.field_config) if self.field_config else None)
