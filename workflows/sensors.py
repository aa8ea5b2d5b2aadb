"""New surveys with READY start a run (sensor); a daily schedule is the fallback."""

from __future__ import annotations

from pathlib import Path

import dagster as dg

from pipeline.survey import discover_surveys
from workflows.partitions import partition_key, surveys


def new_ready_keys(surveys_root: Path, known: set[str]) -> list[str]:
    """Partition keys of READY surveys under `surveys_root` that are not yet partitions."""
    keys = [partition_key(f, d.isoformat()) for f, d, _, ready in discover_surveys(surveys_root) if ready]
    return sorted(k for k in keys if k not in known)


def build_sensor(job: dg.JobDefinition, surveys_root: Path) -> dg.SensorDefinition:
    @dg.sensor(job=job, minimum_interval_seconds=60, default_status=dg.DefaultSensorStatus.RUNNING,
               description=f"Watches {surveys_root} for <field>/<date>/READY and builds each new survey.")
    def ready_surveys(context: dg.SensorEvaluationContext) -> dg.SensorResult:
        new = new_ready_keys(surveys_root, set(context.instance.get_dynamic_partitions(surveys.name)))
        return dg.SensorResult(
            run_requests=[dg.RunRequest(partition_key=k, run_key=k) for k in new],
            dynamic_partitions_requests=[surveys.build_add_request(new)] if new else [],
        )

    return ready_surveys


def build_schedule(job: dg.JobDefinition, surveys_root: Path) -> dg.ScheduleDefinition:
    @dg.schedule(job=job, cron_schedule="0 3 * * *", default_status=dg.DefaultScheduleStatus.STOPPED,
                 description="Fallback when no sensor runs: nightly scan for READY surveys.")
    def nightly_refresh(context: dg.ScheduleEvaluationContext) -> list[dg.RunRequest]:
        new = new_ready_keys(surveys_root, set(context.instance.get_dynamic_partitions(surveys.name)))
        if new:
            context.instance.add_dynamic_partitions(surveys.name, new)
        return [dg.RunRequest(partition_key=k, run_key=k) for k in new]

    return nightly_refresh
