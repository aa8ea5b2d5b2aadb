"""The synthetic strip-cropping season: this project's Gazebo (`farmmap simulate`).

Renders, per collection date, a survey folder that follows SURVEY_FORMAT.md
exactly (camera video, GNSS NMEA, a ROS 1 bag of spinning and pushbroom lidar,
wheel odometry) with its ground truth, from a field of cabbage and bean rows
(seed 001 §2.4) on the dates of seed 000 Table II. Deterministic per seed.

    from pipeline.field import FieldConfig
    from stages.simulate import SimulateConfig, simulate_season
    field = FieldConfig.from_yaml(Path("configs/fields/demo.yaml"))
    simulate_season(field, SimulateConfig(seed=0), Path("data/surveys"))

The heavy modules (open3d, PyAV) load on first call, so that importing the
config model (pipeline.config does) stays cheap.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable
from pathlib import Path

from pipeline.field import FieldConfig
from stages.simulate.config import SimulateConfig

__all__ = ["SimulateConfig", "simulate_season", "simulate_survey"]


def simulate_season(field: FieldConfig, config: SimulateConfig, out_root: Path,
                    progress: Callable[[str, int, int], None] | None = None) -> list[Path]:
    """Write <out_root>/<field>/<date>/ for every date of `config.dates`; returns the survey folders."""
    from stages.simulate.survey import simulate_season as run

    return run(field, config, Path(out_root), progress)


def simulate_survey(field: FieldConfig, config: SimulateConfig, date: dt.date, out_root: Path,
                    progress: Callable[[str, int, int], None] | None = None) -> Path:
    """Write <out_root>/<field>/<date>/ for one date; returns the survey folder."""
    from stages.simulate.survey import simulate_survey as run

    return run(field, config, date, Path(out_root), progress)
