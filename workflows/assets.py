"""Assets of one survey date: wiring of pipeline.steps, no maths (CONVENTIONS.md §2)."""


import warnings

import dagster as dg

from pipeline.artefacts import StageResult
from pipeline.steps import (
    camera_eval_step,
    gpc_step,
    grid_step,
    ingest_step,
    keyframes_step,
    lidar_eval_step,
    plants_step,
    publish_step,
    sfm_step,
    sfm_tile_step,
    trajectory_step,
    validate_step,
)
from pipeline.checks import camera_failures, lidar_failures
from pipeline.steps.camera import sfm_pending_tiles
from pipeline.steps.lidar import built_lidar
from pipeline.steps.publish import version_figures
from workflows.metadata import report_metadata
from workflows.partitions import surveys
from workflows.resources import FarmmapResource


@dg.asset(partitions_def=surveys, group_name="survey", description="The survey folder, validated against SURVEY_FORMAT.md.")
def survey_validated(context: dg.AssetExecutionContext, farmmap: FarmmapResource) -> dict:
    report = validate_step(farmmap.survey(context.partition_key), farmmap.config())
    context.add_output_metadata(report_metadata(report))
    return report


@dg.asset(partitions_def=surveys, group_name="survey", description="Sensor streams in field ENU and their summary.")
def survey_ingested(context: dg.AssetExecutionContext, farmmap: FarmmapResource, survey_validated: dict) -> StageResult:
    result = ingest_step(farmmap.survey(context.partition_key), farmmap.config(), survey_validated["fingerprint"])
    context.add_output_metadata({"folder": str(result.path), **report_metadata(result.report())})
    return result


@dg.asset(partitions_def=surveys, group_name="camera", description="Keyframes chosen by sharpness and parallax.")
def keyframes(context: dg.AssetExecutionContext, farmmap: FarmmapResource,
              survey_ingested: StageResult) -> StageResult | None:
    result = keyframes_step(farmmap.survey(context.partition_key), farmmap.config(), survey_ingested)
    return _record(context, result, "survey has no camera")


def _record(context: dg.AssetExecutionContext | dg.OpExecutionContext, result: StageResult | None, why: str) -> StageResult | None:
    if result is None:
        context.add_output_metadata({"skipped": why})
        return None
    context.add_output_metadata({"folder": str(result.path), **report_metadata(result.report())})
    return result


# SfM is a graph: features and matches with the tiles' plan, the mapper on each tile as a dynamic output (so that
# tiles run on different workers under the cluster profile), then the merge and georegistration.
@dg.op(out={"tiles": dg.DynamicOut()}, description="Features, matches and the mapper's tiles of the keyframes.")
def sfm_plan(context: dg.OpExecutionContext, farmmap: FarmmapResource, survey_ingested: StageResult,
             keyframes: StageResult | None):
    plan, pending = sfm_pending_tiles(farmmap.survey(context.partition_key), farmmap.config(), survey_ingested,
                                      keyframes)
    for k in pending:
        yield dg.DynamicOutput((plan, keyframes, k), output_name="tiles", mapping_key=f"tile_{k:03d}")


@dg.op(description="The mapper on one tile of the plan.")
def sfm_tile(context: dg.OpExecutionContext, farmmap: FarmmapResource, planned: tuple) -> StageResult:
    plan, keyframes, k = planned
    result = sfm_tile_step(farmmap.survey(context.partition_key), farmmap.config(), plan, keyframes, k)
    context.add_output_metadata({"folder": str(result.path), **report_metadata(result.report())})
    return result


@dg.op(description="The tiles merged, scaled and georegistered into the camera map.")
def sfm_merge(context: dg.OpExecutionContext, farmmap: FarmmapResource, survey_ingested: StageResult,
              keyframes: StageResult | None, tiles: list) -> StageResult | None:
    result = sfm_step(farmmap.survey(context.partition_key), farmmap.config(), survey_ingested, keyframes,
                      tiles=tiles or None)
    return _record(context, result, "survey has no camera")


@dg.graph_asset(partitions_def=surveys, group_name="camera",
                description="Metric, georegistered SfM of the keyframes (pycolmap), its tiles fanned out.")
def camera_sfm(survey_ingested: StageResult, keyframes: StageResult | None) -> StageResult | None:
    tiles = sfm_plan(survey_ingested, keyframes)
    return sfm_merge(survey_ingested, keyframes, tiles.map(sfm_tile).collect())


@dg.asset(partitions_def=surveys, group_name="camera", description="mn-scaled mesh occupancy grids, directions, destinations.")
def mesh_grid(context: dg.AssetExecutionContext, farmmap: FarmmapResource, survey_ingested: StageResult,
              camera_sfm: StageResult | None) -> StageResult | None:
    result = grid_step(farmmap.survey(context.partition_key), farmmap.config(), survey_ingested, camera_sfm)
    return _record(context, result, "no camera map")


@dg.asset(partitions_def=surveys, group_name="camera",
          description="Table IV: relocalisation of the ground-truth queries in the camera map, and map accuracy.")
def camera_eval(context: dg.AssetExecutionContext, farmmap: FarmmapResource, survey_ingested: StageResult,
                keyframes: StageResult | None, camera_sfm: StageResult | None,
                mesh_grid: StageResult | None) -> StageResult | None:
    result = camera_eval_step(farmmap.survey(context.partition_key), farmmap.config(), survey_ingested,
                              keyframes, camera_sfm, mesh_grid)
    return _record(context, result, "no camera map or no ground truth")


# partitions_def: without it the check loads every partition of camera_eval (a dict) once a second date exists.
# Dagster 1.13 calls a partitioned check "preview"; it is what makes a check per date possible, so it is used.
warnings.filterwarnings("ignore", message="Specifying a partitions_def on an AssetCheckSpec")


@dg.asset_check(asset=camera_eval, blocking=True, partitions_def=surveys,
                description="Localisation success and RMSE meet their thresholds.")
def camera_accuracy(context: dg.AssetCheckExecutionContext, farmmap: FarmmapResource,
                    camera_eval: StageResult | None) -> dg.AssetCheckResult:
    if camera_eval is None:
        return dg.AssetCheckResult(passed=True, metadata={"skipped": "nothing to evaluate"})
    failures = camera_failures(camera_eval.report(), farmmap.config().evaluate)
    return dg.AssetCheckResult(passed=not failures, metadata={"failures": "; ".join(failures) or "none"})


@dg.asset(partitions_def=surveys, group_name="lidar",
          description="Lidar trajectory: kiss-icp odometry fused with the camera map, wheel odometry and GNSS (gtsam).")
def lidar_trajectory(context: dg.AssetExecutionContext, farmmap: FarmmapResource, survey_ingested: StageResult,
                     camera_sfm: StageResult | None) -> StageResult | None:
    result = trajectory_step(farmmap.survey(context.partition_key), farmmap.config(), survey_ingested, camera_sfm)
    return _record(context, result, "survey has no lidar")


@dg.asset(partitions_def=surveys, group_name="lidar", description="The general point cloud G-PC of the date.")
def gpc(context: dg.AssetExecutionContext, farmmap: FarmmapResource, survey_ingested: StageResult,
        lidar_trajectory: StageResult | None) -> StageResult | None:
    result = gpc_step(farmmap.survey(context.partition_key), farmmap.config(), survey_ingested, lidar_trajectory)
    return _record(context, result, "no lidar trajectory")


@dg.asset(partitions_def=surveys, group_name="lidar", description="Plants: centre, radius, height, cone.")
def plants(context: dg.AssetExecutionContext, farmmap: FarmmapResource, survey_ingested: StageResult,
           gpc: StageResult | None) -> StageResult | None:
    result = plants_step(farmmap.survey(context.partition_key), farmmap.config(), survey_ingested, gpc)
    return _record(context, result, "no G-PC")


@dg.asset(partitions_def=surveys, group_name="lidar", description="Plant detection, trajectory and L-PC errors against ground truth.")
def lidar_eval(context: dg.AssetExecutionContext, farmmap: FarmmapResource, survey_ingested: StageResult,
               lidar_trajectory: StageResult | None, plants: StageResult | None,
               gpc: StageResult | None) -> StageResult | None:
    result = lidar_eval_step(farmmap.survey(context.partition_key), farmmap.config(), survey_ingested,
                             lidar_trajectory, plants, gpc)
    return _record(context, result, "no lidar map or no ground truth")


@dg.asset(partitions_def=surveys, group_name="publish",
          description="The date's map published as a new immutable version of the map store (after the blocking "
                      "checks), with the date's lidar map (G-PC, plants, lidar metrics) when it has been built.")
def map_version(context: dg.AssetExecutionContext, farmmap: FarmmapResource, survey_ingested: StageResult,
                keyframes: StageResult | None, camera_sfm: StageResult | None, mesh_grid: StageResult | None,
                camera_eval: StageResult | None) -> str | None:
    # The lidar assets are not inputs: the refresh job (map_survey) builds the camera map only, as a full date's
    # lidar evaluation takes many minutes. The version takes the lidar map that is already in the work area for this
    # config and these inputs (built by lidar_survey, the UI, or `farmmap map --lidar`, which builds it first).
    ref, config = farmmap.survey(context.partition_key), farmmap.config()
    plants_result, gpc_result, lidar_eval_result = built_lidar(ref, config, survey_ingested, camera_sfm)
    name = publish_step(ref, config, farmmap.store_root, survey_ingested, keyframes, camera_sfm, mesh_grid, camera_eval,
                        plants_result, gpc_result, lidar_eval_result)
    held = [r.ref for r in (gpc_result, plants_result, lidar_eval_result) if r is not None]
    season = version_figures(farmmap.store_root, ref.field, name, ref.date) if name else {}
    context.add_output_metadata({"version": name or "not published (unreferenced or empty map)",
                                 "store": farmmap.store_root, "lidar": ", ".join(held) or "not built",
                                 **report_metadata(season, "season.")})
    return name


@dg.asset_check(asset=lidar_eval, blocking=True, partitions_def=surveys,
                description="Plant detection, plant geometry and L-PC localisation meet their thresholds (issue 4). "
                            "Nothing is downstream of lidar_eval in a run: a version still takes the lidar map, with "
                            "these figures in its metrics; `farmmap map --strict` exits 3 on a failure.")
def lidar_accuracy(context: dg.AssetCheckExecutionContext, farmmap: FarmmapResource,
                   lidar_eval: StageResult | None) -> dg.AssetCheckResult:
    if lidar_eval is None:
        return dg.AssetCheckResult(passed=True, metadata={"skipped": "nothing to evaluate"})
    failures = lidar_failures(lidar_eval.report()["metrics"], farmmap.config().evaluate)
    return dg.AssetCheckResult(passed=not failures, metadata={"failures": "; ".join(failures) or "none"})


camera_assets = [keyframes, camera_sfm, mesh_grid, camera_eval]
GRAPH_ASSETS = {"camera_sfm"}  # assets made of several ops (the CLI counts their steps)
lidar_assets = [lidar_trajectory, gpc, plants, lidar_eval]
survey_assets = [survey_validated, survey_ingested, *camera_assets, *lidar_assets, map_version]
survey_checks = [camera_accuracy, lidar_accuracy]
