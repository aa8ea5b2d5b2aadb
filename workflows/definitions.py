"""The Dagster definitions of farmmap: assets per survey date, sensor, schedule, resources.

Load with `dagster dev -m workflows.definitions` or `dagster-daemon run -m workflows.definitions`.
Folders come from FARMMAP_SURVEYS, FARMMAP_WORK and FARMMAP_STORE (defaults under data/), the config from
FARMMAP_PRESET and FARMMAP_CONFIG (files, os.pathsep between), the executor from FARMMAP_PROFILE.
"""

from __future__ import annotations

import os
from pathlib import Path

import dagster as dg

from workflows.assets import lidar_assets, survey_assets, survey_checks
from workflows.profiles import executor_def, load_profile
from workflows.resources import FarmmapResource
from workflows.sensors import build_schedule, build_sensor


def resource_from_env() -> FarmmapResource:
    return FarmmapResource(
        surveys_root=os.environ.get("FARMMAP_SURVEYS", "data/surveys"),
        work_root=os.environ.get("FARMMAP_WORK", "data/work"),
        store_root=os.environ.get("FARMMAP_STORE", "data/maps"),
        preset=os.environ.get("FARMMAP_PRESET") or None,
        config_files=[f for f in os.environ.get("FARMMAP_CONFIG", "").split(os.pathsep) if f],
    )


# What a refresh builds: the date's camera map, its merge into the season and the new version. The lidar map is
# its own job (its full-date evaluation takes many minutes); map_version puts it into the version when it was built
# before (lidar_survey then map_survey, as `farmmap map --lidar` runs them), and publishes without it otherwise.
map_job = dg.define_asset_job("map_survey", selection=dg.AssetSelection.assets(*(a for a in survey_assets
                                                                                 if a not in lidar_assets)),
                              description="Build the map of one survey date, merge it into the season, publish.")
lidar_job = dg.define_asset_job("lidar_survey", selection=dg.AssetSelection.assets(*lidar_assets).upstream(),
                                description="Build the lidar map of one survey date (trajectory, G-PC, plants, evaluation).")


def build_definitions(resource: FarmmapResource | None = None, profile: str | None = None) -> dg.Definitions:
    """The definitions with the profile's executor (FARMMAP_PROFILE, default local: workflows.profiles)."""
    resource = resource or resource_from_env()
    root = Path(resource.surveys_root)
    return dg.Definitions(
        assets=survey_assets,
        asset_checks=survey_checks,
        jobs=[map_job, lidar_job],
        sensors=[build_sensor(map_job, root)],
        schedules=[build_schedule(map_job, root)],
        resources={"farmmap": resource},
        executor=executor_def(load_profile(profile)),
    )


defs = build_definitions()


def map_survey_job() -> dg.JobDefinition:
    """The refresh job as these definitions resolve it, with the profile's executor: what `dg.reconstructable`
    takes, so that Celery workers rebuild the same job from this module."""
    return defs.resolve_job_def("map_survey")
