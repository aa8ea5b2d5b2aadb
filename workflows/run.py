"""Run the DAG of one survey in-process on the embedded instance (what `farmmap map` calls)."""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import dagster as dg

from pipeline import runlog
from workflows.assets import survey_assets, survey_checks
from workflows.partitions import surveys
from workflows.resources import FarmmapResource


STORAGE_READY = ".storage_ready"  # in DAGSTER_HOME: its sqlite storage has been created


def ensure_dagster_home(home: Path, profile: str | None = None, wait_s: float = 600.0) -> None:
    """Create DAGSTER_HOME with the profile's dagster.yaml (workflows.profiles) unless one is there (it is kept), and
    its sqlite storage (when the yaml names no other), under a lock on DAGSTER_HOME/.init.lock.

    Two `farmmap map` commands started at once on a fresh machine both created Dagster's sqlite tables, and one died
    with "table secondary_indexes already exists". The first now creates them while the other waits (up to wait_s,
    else StoreLocked naming the holder); afterwards the marker file STORAGE_READY skips the lock."""
    import yaml

    from pipeline.store.lock import local_lock
    from workflows.profiles import instance_yaml, load_profile

    home.mkdir(parents=True, exist_ok=True)
    if (home / STORAGE_READY).exists() and (home / "dagster.yaml").exists():
        return
    with local_lock(str(home / ".init.lock"), wait_s):
        if not (home / "dagster.yaml").exists():
            (home / "dagster.yaml").write_text(instance_yaml(load_profile(profile)))
        if (home / STORAGE_READY).exists():
            return
        if "storage" not in (yaml.safe_load((home / "dagster.yaml").read_text()) or {}):  # sqlite under home
            with dg.DagsterInstance.from_config(str(home)) as instance:
                instance.get_dynamic_partitions(surveys.name)  # touches the run, event and schedule storages
        (home / STORAGE_READY).touch()


# Dagster's console logger prints every event at DEBUG; the CLI shows its own progress instead.
QUIET = {"loggers": {"console": {"config": {"log_level": "WARNING"}}}}


@dataclass
class RunOutcome:
    run_id: str
    success: bool
    materialized: dict[str, dict[str, str]]  # asset name -> its metadata as text
    error: str | None  # the first step failure that is not a failed check
    checks: dict[str, tuple[bool, dict[str, str]]] = field(default_factory=dict)  # check -> (passed, metadata)


def register_partition(instance: dg.DagsterInstance, key: str) -> bool:
    """Add the survey's dynamic partition if it is new; True if it was added."""
    if key in instance.get_dynamic_partitions(surveys.name):
        return False
    instance.add_dynamic_partitions(surveys.name, [key])
    return True


def materialize_survey(resource: FarmmapResource, key: str, instance: dg.DagsterInstance,
                       on_step: Callable[[str, str], None] | None = None,
                       selection: list[str] | None = None) -> RunOutcome:
    """Materialise the survey assets of partition `key` (all, or those named and what they need).

    `on_step(asset, status)` follows the run.
    """
    register_partition(instance, key)
    tag = uuid.uuid4().hex
    box: dict[str, object] = {}

    def work() -> None:
        try:
            chosen = None if selection is None else dg.AssetSelection.assets(*selection).upstream()
            box["result"] = dg.materialize([*survey_assets, *survey_checks], partition_key=key, instance=instance, selection=chosen,
                                           run_config=QUIET,
                                           resources={"farmmap": resource}, tags={"farmmap/cli": tag},
                                           raise_on_error=False)
        except Exception as exc:  # a definition error: report it as the outcome
            box["error"] = exc

    thread = threading.Thread(target=work, daemon=True)
    thread.start()
    seen: set[tuple[str, str]] = set()
    while thread.is_alive():
        thread.join(0.5)
        if on_step is not None:
            _follow(instance, tag, seen, on_step)
    if on_step is not None:
        _follow(instance, tag, seen, on_step)
    if "error" in box:
        raise box["error"]  # type: ignore[misc]
    result = box["result"]
    runlog.event("dagster_run", run_id=result.run_id, partition=key, success=bool(result.success))  # type: ignore[attr-defined]
    materialized: dict[str, dict[str, str]] = {}
    for event in result.get_asset_materialization_events():  # type: ignore[attr-defined]
        mat = event.step_materialization_data.materialization
        materialized[mat.asset_key.to_user_string()] = {k: str(v.value) for k, v in mat.metadata.items()}
    checks = {}
    for ev in result.get_asset_check_evaluations():  # type: ignore[attr-defined]
        checks[ev.check_name] = (bool(ev.passed), {k: str(v.value) for k, v in ev.metadata.items()})
    error = None
    if not result.success:  # type: ignore[attr-defined]
        for event in result.all_events:  # type: ignore[attr-defined]
            if event.is_step_failure and "AssetCheckFailed" not in (event.step_failure_data.error.cls_name or ""):
                error = _root_message(event.step_failure_data.error)
                break
    return RunOutcome(result.run_id, bool(result.success), materialized, error, checks)  # type: ignore[attr-defined]


def _root_message(info) -> str:
    """The message of the innermost user error of a step failure."""
    while info is not None and info.cause is not None:
        info = info.cause
    return info.message.strip() if info is not None else "step failed"


def _follow(instance: dg.DagsterInstance, tag: str, seen: set[tuple[str, str]],
            on_step: Callable[[str, str], None]) -> None:
    runs = instance.get_runs(filters=dg.RunsFilter(tags={"farmmap/cli": tag}), limit=1)
    if not runs:
        return
    for record in instance.all_logs(runs[0].run_id):
        event = record.dagster_event
        if event is None or event.step_key is None:
            continue
        status = {"STEP_START": "started", "STEP_SUCCESS": "done", "STEP_FAILURE": "failed"}.get(event.event_type_value)
        if status and (event.step_key, status) not in seen:
            seen.add((event.step_key, status))
            on_step(event.step_key, status)
    time.sleep(0)
