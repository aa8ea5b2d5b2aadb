"""`make test-cluster`: two dates of the demo season through Postgres, Redis and two Celery workers.

scripts/test-cluster.sh starts the servers and workers and sets FARMMAP_PROFILE=cluster with the shared folders;
outside it (FARMMAP_CLUSTER unset) this test is not collected by `make test` (marker `cluster`) and skips.
The cluster run must give the same map as the local run (the CLI's in-process path) of the same surveys.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import re
from pathlib import Path

import pytest

pytestmark = pytest.mark.cluster

DATES = ("2018-05-15", "2018-06-02")
TIMING_KEY = re.compile(r"(^|_)(s|ms|seconds)$|^timings|^elapsed|^load_avg")
VOLATILE = {"manifest.json", "report.html", "metrics.json"}  # metrics.json is compared without its timings


def _strip_timings(value: object) -> object:
    if isinstance(value, dict):
        return {k: _strip_timings(v) for k, v in value.items() if not TIMING_KEY.search(k)}
    if isinstance(value, list):
        return [_strip_timings(v) for v in value]
    return value


def _digest(version: Path) -> dict[str, str]:
    files = {}
    for path in sorted(p for p in version.rglob("*") if p.is_file()):
        rel = path.relative_to(version).as_posix()
        if rel in VOLATILE:
            continue
        files[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
    metrics = _strip_timings(json.loads((version / "metrics.json").read_text()))
    files["metrics.json (without timings)"] = hashlib.sha256(json.dumps(metrics, sort_keys=True).encode()).hexdigest()
    return files


@pytest.fixture(scope="module")
def cluster_env() -> dict[str, str]:
    if os.environ.get("FARMMAP_CLUSTER") != "1" or os.environ.get("FARMMAP_PROFILE") != "cluster":
        pytest.skip("runs under `make test-cluster` (scripts/test-cluster.sh starts Postgres, Redis and the workers)")
    return dict(os.environ)


def test_two_dates_through_celery_workers_give_the_local_map(cluster_env: dict[str, str], tmp_path: Path):
    import dagster as dg

    from pipeline.config import field_config_path, load_config
    from pipeline.field import FieldConfig
    from stages.simulate import simulate_survey
    from workflows.assets import lidar_assets, survey_assets
    from workflows.definitions import map_survey_job, resource_from_env
    from workflows.partitions import partition_key
    from workflows.resources import FarmmapResource
    from workflows.run import materialize_survey, register_partition

    resource = resource_from_env()
    config = resource.config()
    # cluster.yaml is in force, and pycolmap runs on one thread (sfm.deterministic): the runs compare file by file
    assert config.sfm.threads == 1 and config.sfm.tile_keyframes == 26
    spec = FieldConfig.from_yaml(field_config_path("demo"))
    for date in DATES:
        simulate_survey(spec, load_config(preset="quick").simulate, dt.date.fromisoformat(date), Path(resource.surveys_root))

    workers_of_tiles: dict[str, set[str]] = {}
    with dg.DagsterInstance.get() as instance:
        assert type(instance.run_storage).__name__ == "PostgresRunStorage"
        for date in DATES:
            key = partition_key("demo", date)
            register_partition(instance, key)
            result = dg.execute_job(dg.reconstructable(map_survey_job), instance=instance,
                                    tags={"dagster/partition": key})
            assert result.success, [str(e.event_specific_data.error) for e in result.all_events if e.is_step_failure]
            workers: dict[str, str] = {}
            for record in instance.all_logs(result.run_id):
                event = record.dagster_event
                if event is not None and event.is_engine_event and event.step_key:
                    worker = (event.engine_event_data.metadata or {}).get("Celery worker")
                    if worker is not None:  # "Executing steps ... in celery worker"
                        workers[event.step_key] = str(getattr(worker, "value", worker))
            assert workers, "no step reported a Celery worker: the run did not go through the cluster"
            workers_of_tiles[date] = {w for step, w in workers.items() if "sfm_tile" in step}
            assert sum("sfm_tile" in s for s in workers) >= 2, f"{date}: SfM tiles {sorted(workers)}"

    # the tiles of each date went to both workers (the two tiles are ready together; each worker takes one)
    assert any(len(w) == 2 for w in workers_of_tiles.values()), workers_of_tiles

    # the local run: the CLI's in-process path over the same surveys, into its own work area and store
    local = FarmmapResource(surveys_root=resource.surveys_root, work_root=str(tmp_path / "work"),
                            store_root=str(tmp_path / "maps"), preset=resource.preset,
                            config_files=list(resource.config_files))
    camera_only = [a.key.to_user_string() for a in survey_assets if a not in lidar_assets]  # what map_survey builds
    with dg.DagsterInstance.ephemeral() as instance:
        for date in DATES:
            outcome = materialize_survey(local, partition_key("demo", date), instance, selection=camera_only)
            assert outcome.success, outcome.error
    for version in ("v0001", "v0002"):
        ours = Path(resource.store_root) / "demo" / "versions" / version
        theirs = tmp_path / "maps" / "demo" / "versions" / version
        assert ours.is_dir() and theirs.is_dir(), version
        a, b = _digest(ours), _digest(theirs)
        assert a.keys() == b.keys(), set(a) ^ set(b)
        differing = sorted(k for k in a if a[k] != b[k])
        assert not differing, f"{version}: the cluster and local maps differ in {differing}"
