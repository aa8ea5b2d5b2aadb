"""Deployment profiles (workflows.profiles): the instance yaml and the executor of each profile."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from pipeline.errors import ConfigError
from workflows.profiles import celery_config_module, executor_def, instance_yaml, load_profile
from workflows.run import ensure_dagster_home


def test_local_is_the_default_profile_sqlite_and_forkserver_processes(monkeypatch: pytest.MonkeyPatch, tmp_path: Path):
    monkeypatch.delenv("FARMMAP_PROFILE", raising=False)
    profile = load_profile()
    assert profile.name == "local" and "storage" not in profile.instance  # sqlite under DAGSTER_HOME
    assert profile.executor["multiprocess"]["start_method"] == {"forkserver": {}}
    assert executor_def(profile).name == "farmmap_multiprocess"
    ensure_dagster_home(tmp_path / "home")
    written = yaml.safe_load((tmp_path / "home" / "dagster.yaml").read_text())
    assert written["python_logs"]["managed_python_loggers"] == ["farmmap"] and written["telemetry"] == {"enabled": False}
    (tmp_path / "home" / "dagster.yaml").write_text("telemetry: {enabled: true}\n")
    ensure_dagster_home(tmp_path / "home", "cluster")  # a dagster.yaml already there is the user's: kept
    assert yaml.safe_load((tmp_path / "home" / "dagster.yaml").read_text()) == {"telemetry": {"enabled": True}}


def test_cluster_profile_is_postgres_and_celery_from_the_environment(monkeypatch: pytest.MonkeyPatch):
    profile = load_profile("cluster")
    db = yaml.safe_load(instance_yaml(profile))["storage"]["postgres"]
    assert db == {"postgres_url": {"env": "FARMMAP_PG_URL"}}
    assert executor_def(profile).name == "farmmap_celery"
    monkeypatch.setenv("FARMMAP_CELERY_BROKER", "redis://127.0.0.1:1/0")
    monkeypatch.delenv("FARMMAP_CELERY_BACKEND", raising=False)
    with pytest.raises(ConfigError, match="FARMMAP_CELERY_BACKEND, which is not set"):
        celery_config_module(profile)
    monkeypatch.setenv("FARMMAP_CELERY_BACKEND", "redis://127.0.0.1:1/1")
    module: dict[str, object] = {}
    exec(celery_config_module(profile), module)  # the module the workers import
    assert module["broker_url"] == "redis://127.0.0.1:1/0" and module["result_backend"] == "redis://127.0.0.1:1/1"
    assert module["worker_prefetch_multiplier"] == 1 and module["task_acks_late"] is True
    with pytest.raises(ConfigError, match="has no celery executor"):
        celery_config_module(load_profile("local"))


def test_an_unknown_profile_is_one_line_naming_the_known_ones():
    with pytest.raises(ConfigError) as info:
        load_profile("bogus")
    message = str(info.value)
    assert "\n" not in message and "FARMMAP_PROFILE=bogus" in message and "cluster, k8s, local" in message


def test_the_definitions_take_the_executor_of_the_profile():
    from workflows.definitions import build_definitions

    for name, executor in (("local", "farmmap_multiprocess"), ("cluster", "farmmap_celery")):
        job = build_definitions(profile=name).resolve_job_def("map_survey")
        assert job.executor_def.name == executor


def test_a_fresh_dagster_home_is_created_once_under_its_lock(tmp_path: Path) -> None:
    """Two commands starting at once on a fresh machine: the one that finds the lock held waits for the storage the
    other creates (before, both created the sqlite tables and one died: "table secondary_indexes already exists")."""
    import threading

    import dagster as dg

    from pipeline.store.errors import StoreLocked
    from pipeline.store.lock import local_lock
    from workflows.run import STORAGE_READY

    home = tmp_path / "home"
    home.mkdir()
    done = threading.Event()
    with local_lock(str(home / ".init.lock"), 1.0):  # another command is creating it
        with pytest.raises(StoreLocked, match="init.lock"):
            ensure_dagster_home(home, wait_s=0.2)
        waiter = threading.Thread(target=lambda: (ensure_dagster_home(home), done.set()))
        waiter.start()
        waiter.join(0.5)
        assert not done.is_set() and not (home / STORAGE_READY).exists()
    waiter.join(60)
    assert done.is_set() and (home / STORAGE_READY).exists()
    with dg.DagsterInstance.from_config(str(home)) as instance:  # the storage is there and opens
        assert instance.get_dynamic_partitions("surveys") == []
    ensure_dagster_home(home)  # the marker: no lock, nothing rewritten
