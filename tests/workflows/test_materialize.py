"""One survey date materialised in-process through the Dagster DAG, on a survey with known contents."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import dagster as dg

from workflows.resources import FarmmapResource
from workflows.run import materialize_survey


# The builder's video is too small and textureless for SfM; the camera map is tested end to end on the simulator.
FOUNDATION = ["keyframes"]


def _resource(survey: Path, tmp_path: Path) -> FarmmapResource:
    return FarmmapResource(surveys_root=str(survey.parents[1]), work_root=str(tmp_path / "work"),
                           store_root=str(tmp_path / "maps"))


def test_materialize_one_date(valid_survey: Path, tmp_path: Path):
    field, date = valid_survey.parent.name, valid_survey.name
    key = f"{field}/{date}"
    steps: list[tuple[str, str]] = []
    with dg.instance_for_test() as instance:
        outcome = materialize_survey(_resource(valid_survey, tmp_path), key, instance,
                                     on_step=lambda s, st: steps.append((s, st)), selection=FOUNDATION)
        assert outcome.success, outcome.error
        assert key in instance.get_dynamic_partitions("surveys")
    assert set(outcome.materialized) == {"survey_validated", "survey_ingested", "keyframes"}
    assert ("keyframes", "done") in steps
    ingest = Path(outcome.materialized["survey_ingested"]["folder"])
    report = json.loads((ingest / "report.json").read_text())
    assert report["referenced"] is True  # no field config: origin at the first fix
    assert report["camera"]["frames"] == len(list(csv.DictReader(open(ingest / "frames.csv"))))
    gnss = list(csv.DictReader(open(ingest / "gnss_enu.csv")))
    assert abs(float(gnss[0]["x"])) < 1e-6 and abs(float(gnss[0]["y"])) < 1e-6  # origin = first fix
    assert (ingest / "config.json").exists() and (ingest / "rig.json").exists()
    kf = Path(outcome.materialized["keyframes"]["folder"])
    rows = list(csv.DictReader(open(kf / "keyframes.csv")))
    assert rows and all((kf / "images" / r["image"]).exists() for r in rows)
    kf_report = json.loads((kf / "report.json").read_text())
    assert kf_report["keyframes"] == len(rows)
    assert kf_report["keyframes"] + sum(kf_report["rejected"].values()) == report["camera"]["frames"]


def test_rerun_recomputes_nothing(valid_survey: Path, tmp_path: Path):
    key = f"{valid_survey.parent.name}/{valid_survey.name}"
    res = _resource(valid_survey, tmp_path)
    with dg.instance_for_test() as instance:
        first = materialize_survey(res, key, instance, selection=FOUNDATION)
        mtime = (Path(first.materialized["keyframes"]["folder"]) / "report.json").stat().st_mtime_ns
        second = materialize_survey(res, key, instance, selection=FOUNDATION)
    assert second.materialized["keyframes"]["folder"] == first.materialized["keyframes"]["folder"]
    assert (Path(second.materialized["keyframes"]["folder"]) / "report.json").stat().st_mtime_ns == mtime


def test_broken_survey_fails_validation_and_writes_nothing(valid_survey: Path, tmp_path: Path):
    (valid_survey / "READY").unlink()
    key = f"{valid_survey.parent.name}/{valid_survey.name}"
    with dg.instance_for_test() as instance:
        outcome = materialize_survey(_resource(valid_survey, tmp_path), key, instance)
    assert not outcome.success
    assert "READY" in (outcome.error or "")
    assert not (tmp_path / "work").exists() or not any((tmp_path / "work").rglob("report.json"))


def test_cli_validate_exit_codes(valid_survey: Path):
    ok = subprocess.run([sys.executable, "-m", "pipeline.cli", "validate", str(valid_survey)],
                        capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    (valid_survey / "READY").unlink()
    bad = subprocess.run([sys.executable, "-m", "pipeline.cli", "validate", str(valid_survey)],
                         capture_output=True, text=True)
    assert bad.returncode == 2
    lines = [line for line in bad.stdout.splitlines() if line.strip()]
    assert len(lines) == 1 and "READY" in lines[0] and str(valid_survey) in lines[0]


def test_a_changed_setting_reruns_only_the_stages_it_affects(valid_survey: Path, tmp_path: Path):
    key = f"{valid_survey.parent.name}/{valid_survey.name}"
    base = _resource(valid_survey, tmp_path)
    with dg.instance_for_test() as instance:
        first = materialize_survey(base, key, instance, selection=FOUNDATION)
        assert first.success, first.error
        folder = {a: Path(first.materialized[a]["folder"]) for a in ("survey_ingested", "keyframes")}
        stamp = {a: (f / "report.json").stat().st_mtime_ns for a, f in folder.items()}
        # a keyframes setting: ingest is reused as it was, keyframes is rebuilt into a new keyed folder
        changed = FarmmapResource(**{**base.model_dump(), "overrides": ["keyframes.min_parallax_px=30"]})
        second = materialize_survey(changed, key, instance, selection=FOUNDATION)
        assert second.success, second.error
        assert Path(second.materialized["survey_ingested"]["folder"]) == folder["survey_ingested"]
        assert (folder["survey_ingested"] / "report.json").stat().st_mtime_ns == stamp["survey_ingested"]
        assert Path(second.materialized["keyframes"]["folder"]) != folder["keyframes"]
        assert (folder["keyframes"] / "report.json").stat().st_mtime_ns == stamp["keyframes"]  # the old one stays
        # a setting of a later stage (SfM) changes none of these
        later = FarmmapResource(**{**base.model_dump(), "overrides": ["sfm.min_keypoints=50"]})
        third = materialize_survey(later, key, instance, selection=FOUNDATION)
        assert {a: Path(third.materialized[a]["folder"]) for a in folder} == folder
