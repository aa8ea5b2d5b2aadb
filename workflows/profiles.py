"""Deployment profiles (configs/profiles/<name>.yaml): the Dagster instance and the executor that runs steps.

`local` (the default) is sqlite under DAGSTER_HOME and the multiprocess executor with forkserver workers;
`cluster` is Postgres storage (dagster-postgres) and the Celery executor (dagster-celery) with a Redis broker;
`k8s` is the step-per-pod executor of dagster-k8s under the Dagster Helm chart (deploy/k8s/values.yaml; untested).
FARMMAP_PROFILE names the profile of a process; every process of one deployment must name the same one.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import dagster as dg
import yaml

from pipeline.errors import ConfigError

PROFILE_DIR = Path(__file__).resolve().parent.parent / "configs" / "profiles"
PROFILE_ENV = "FARMMAP_PROFILE"


@dataclass(frozen=True)
class Profile:
    name: str
    instance: dict[str, Any]  # the dagster.yaml of DAGSTER_HOME
    executor: dict[str, Any]  # {kind: config}, one kind


def load_profile(name: str | None = None) -> Profile:
    """The profile `name` (default: FARMMAP_PROFILE, else local); ConfigError in one line if it is not there."""
    name = name or os.environ.get(PROFILE_ENV) or "local"
    path = PROFILE_DIR / f"{name}.yaml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in PROFILE_DIR.glob("*.yaml")))
        raise ConfigError(f"{PROFILE_ENV}={name}: no profile {path} (known: {known})")
    data = yaml.safe_load(path.read_text()) or {}
    executor = data.get("executor") or {}
    if not isinstance(data.get("instance"), dict) or not isinstance(executor, dict) or len(executor) != 1:
        raise ConfigError(f"{path}: a profile needs an 'instance' mapping and an 'executor' with one kind")
    return Profile(name, data["instance"], executor)


def executor_def(profile: Profile) -> dg.ExecutorDefinition:
    """The executor of the profile, configured; its config may read the environment ({env: VAR})."""
    (kind, config), = profile.executor.items()
    config = config or {}
    if kind == "in_process":
        return dg.in_process_executor
    if kind == "multiprocess":
        return dg.multiprocess_executor.configured(config, name="farmmap_multiprocess")
    if kind == "celery":
        from dagster_celery import celery_executor  # the cluster extra (pyproject): only this profile needs it

        return celery_executor.configured(config, name="farmmap_celery")
    if kind == "k8s_job":
        from dagster_k8s import k8s_job_executor  # not installed here: the Kubernetes image brings dagster-k8s

        return k8s_job_executor.configured(config, name="farmmap_k8s_job")
    raise ConfigError(f"{PROFILE_DIR / (profile.name + '.yaml')}: unknown executor {kind!r} "
                      "(in_process, multiprocess, celery, k8s_job)")


def instance_yaml(profile: Profile) -> str:
    return yaml.safe_dump(profile.instance, sort_keys=False)


def _resolved(value: Any) -> Any:
    if isinstance(value, dict) and set(value) == {"env"}:
        if value["env"] not in os.environ:
            raise ConfigError(f"the cluster profile reads {value['env']}, which is not set")
        return os.environ[value["env"]]
    return value


def celery_config_module(profile: Profile) -> str:
    """The `dagster_celery_config` module a Celery worker imports (dagster_celery.make_app): the executor's broker,
    backend and config_source, environment read now, as the executor reads it in the runs."""
    (kind, config), = profile.executor.items()
    if kind != "celery":
        raise ConfigError(f"profile {profile.name} has no celery executor")
    lines = [f"broker_url = {_resolved(config['broker'])!r}", f"result_backend = {_resolved(config['backend'])!r}"]
    lines += [f"{k} = {_resolved(v)!r}" for k, v in (config.get("config_source") or {}).items()]
    return "\n".join(lines) + "\n"
