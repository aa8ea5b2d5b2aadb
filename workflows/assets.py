"""Assets of one survey date: wiring of pipeline.steps, no maths (CONVENTIONS.md §2)."""


import dagster as dg

from pipeline.artefacts import StageResult
from pipeline.steps import ingest_step, keyframes_step, validate_step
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
    if result is None:
        context.add_output_metadata({"skipped": "survey has no camera"})
        return None
    context.add_output_metadata({"folder": str(result.path), **report_metadata(result.report())})
    return result


survey_assets = [survey_validated, survey_ingested, keyframes]
