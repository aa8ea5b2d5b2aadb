"""The Dagster definitions load, and the sensor picks up READY surveys only."""

from __future__ import annotations

from pathlib import Path

import dagster as dg

from workflows.definitions import build_definitions, defs
from workflows.resources import FarmmapResource


def test_definitions_load():
    dg.Definitions.validate_loadable(defs)
    job = defs.resolve_job_def("map_survey")
    assert job.partitions_def is not None and job.partitions_def.name == "surveys"
    keys = {k.to_user_string() for k in defs.resolve_asset_graph().get_all_asset_keys()}
    assert {"survey_validated", "survey_ingested", "keyframes"} <= keys
    assert defs.resolve_sensor_def("ready_surveys") is not None
    assert defs.resolve_schedule_def("nightly_refresh") is not None


def _survey(root: Path, field: str, date: str, ready: bool) -> None:
    d = root / field / date
    d.mkdir(parents=True)
    (d / "survey.yaml").write_text(f"field: {field}\ndate: {date}\n")
    if ready:
        (d / "READY").touch()


def test_sensor_requests_ready_surveys_once(tmp_path: Path):
    _survey(tmp_path, "demo", "2018-05-04", ready=True)
    _survey(tmp_path, "demo", "2018-05-15", ready=False)
    _survey(tmp_path, "other", "2018-06-02", ready=True)
    d = build_definitions(FarmmapResource(surveys_root=str(tmp_path)))
    sensor = d.resolve_sensor_def("ready_surveys")
    with dg.instance_for_test() as instance:
        result = sensor(dg.build_sensor_context(instance=instance))
        keys = sorted(r.partition_key for r in result.run_requests)
        assert keys == ["demo/2018-05-04", "other/2018-06-02"]
        assert sorted(result.dynamic_partitions_requests[0].partition_keys) == keys
        instance.add_dynamic_partitions("surveys", keys)
        (tmp_path / "demo" / "2018-05-15" / "READY").touch()
        again = sensor(dg.build_sensor_context(instance=instance))
        assert [r.partition_key for r in again.run_requests] == ["demo/2018-05-15"]


def test_schedule_adds_partitions(tmp_path: Path):
    _survey(tmp_path, "demo", "2018-05-04", ready=True)
    d = build_definitions(FarmmapResource(surveys_root=str(tmp_path)))
    schedule = d.resolve_schedule_def("nightly_refresh")
    with dg.instance_for_test() as instance:
        requests = schedule(dg.build_schedule_context(instance=instance))
        assert [r.partition_key for r in requests] == ["demo/2018-05-04"]
        assert instance.get_dynamic_partitions("surveys") == ["demo/2018-05-04"]
