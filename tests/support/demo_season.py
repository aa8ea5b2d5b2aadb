"""A demo season built the ways users build it, once per test session (slow: several minutes on 2 cores).

1. `farmmap map` builds the first date from nothing (it simulates the survey), camera and lidar map, and
   publishes v0001;
2. then the scheduled refresh takes over: each later survey appears with READY, the sensor is evaluated
   in-process, its run request becomes a dynamic partition and a run of the `map_survey` job, which builds the
   date, merges it into the season and publishes the next version.
The end-to-end tests and the notebooks read what this leaves behind.
"""

from __future__ import annotations

import datetime as dt
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

FIRST = "2018-05-15"
REFRESHED = ("2018-06-02", "2018-06-15")


@dataclass
class DemoSeason:
    root: Path
    surveys: Path
    work: Path
    store: Path
    env: dict[str, str]
    map_args: list[str]  # the `farmmap map` command line of the first date
    first: subprocess.CompletedProcess[str]
    sensor_requests: list[list[str]] = field(default_factory=list)  # partition keys per sensor evaluation
    refresh_ok: dict[str, bool] = field(default_factory=dict)  # date -> its run succeeded
    refresh_errors: dict[str, str] = field(default_factory=dict)


def build_demo_season(root: Path) -> DemoSeason:
    import dagster as dg

    from pipeline.config import field_config_path, load_config
    from pipeline.field import FieldConfig
    from stages.simulate import simulate_survey
    from workflows.definitions import build_definitions
    from workflows.resources import FarmmapResource

    surveys, work, store, home = root / "surveys", root / "work", root / "maps", root / "dagster"
    env = {**os.environ, "DAGSTER_HOME": str(home)}
    args = [sys.executable, "-m", "pipeline.cli", "map", "--date", FIRST, "--field", "demo", "--surveys", str(surveys),
            "--work", str(work), "--store", str(store), "--preset", "quick", "--lidar"]
    first = subprocess.run(args, capture_output=True, text=True, env=env, timeout=900)
    season = DemoSeason(root, surveys, work, store, env, args, first)
    if first.returncode != 0:
        return season
    resource = FarmmapResource(surveys_root=str(surveys), work_root=str(work), store_root=str(store), preset="quick")
    defs = build_definitions(resource)
    sensor, job = defs.resolve_sensor_def("ready_surveys"), defs.resolve_job_def("map_survey")
    config = load_config(preset="quick")
    spec = FieldConfig.from_yaml(field_config_path("demo"))
    with dg.DagsterInstance.from_config(str(home)) as instance:  # the instance the CLI used
        for date in REFRESHED:
            simulate_survey(spec, config.simulate, dt.date.fromisoformat(date), surveys)  # writes READY last
            result = sensor(dg.build_sensor_context(instance=instance))
            keys = [r.partition_key for r in result.run_requests]
            season.sensor_requests.append(keys)
            for request in result.dynamic_partitions_requests:
                instance.add_dynamic_partitions(request.partitions_def_name, list(request.partition_keys))
            for key in keys:
                run = job.execute_in_process(partition_key=key, instance=instance, raise_on_error=False)
                season.refresh_ok[key.split("/")[1]] = run.success
                if not run.success:
                    season.refresh_errors[key] = "; ".join(
                        str(e.event_specific_data.error.message) for e in run.all_events  # type: ignore[union-attr]
                        if e.is_step_failure)[:2000]
    return season
