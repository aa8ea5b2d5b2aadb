"""What every step shares: where a survey and its work area are, and CSV helpers."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

from pipeline.artefacts import StageResult, WorkArea
from pipeline.config import FarmmapConfig, field_config_path
from pipeline.field import FieldConfig


@dataclass(frozen=True)
class SurveyRef:
    """Where one survey and its work area are."""

    field: str
    date: str
    surveys_root: Path
    work_root: Path
    field_config: Path | None = None

    @property
    def path(self) -> Path:
        return self.surveys_root / self.field / self.date

    @property
    def partition_key(self) -> str:
        return f"{self.field}/{self.date}"

    def work(self) -> WorkArea:
        return WorkArea(self.work_root, self.field, self.date)

    def load_field(self) -> FieldConfig | None:
        """The field config: --field-config, else configs/fields/<field>.yaml, else None (defaults)."""
        path = self.field_config or field_config_path(self.field)
        return FieldConfig.from_yaml(path) if path.exists() else None


def write_csv(path: Path, header: list[str], rows: list[tuple[object, ...]]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def field_of(ingest: StageResult) -> FieldConfig:
    """The field config that ingest resolved for the survey (origin filled in from GNSS where needed)."""
    return FieldConfig.model_validate_json((ingest.path / "field.json").read_text())


def gnss_fixes(ingest: StageResult, config: FarmmapConfig):  # -> stages.trajectory.GnssEnu | None
    """Fixes of ingest's gnss_enu.csv with per-axis sigmas (h_acc_m, else fusion.gnss_sigma_m)."""
    import numpy as np

    from stages.trajectory import GnssEnu
    from stages.trajectory.inputs import FREE_SIGMA_M

    path = ingest.path / "gnss_enu.csv"
    if not path.exists():
        return None
    rows = read_csv(path)
    if not rows:
        return None
    a = np.array([[float(r[k]) for k in ("t", "x", "y", "z", "h_acc_m")] for r in rows])
    f = config.trajectory.fusion
    h = np.where(np.isfinite(a[:, 4]) & (a[:, 4] > 0), a[:, 4], f.gnss_sigma_m)
    up = np.isfinite(a[:, 3])
    sigma = np.stack([h, h, np.where(up, h * f.gnss_vertical_factor, FREE_SIGMA_M)], 1)
    return GnssEnu(a[:, 0], np.column_stack([a[:, 1:3], np.where(up, a[:, 3], 0.0)]), sigma)
