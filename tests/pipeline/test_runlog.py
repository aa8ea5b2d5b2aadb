"""Structured run logs (pipeline.runlog): one JSON-lines file per command, and the summary it ends with."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import dagster as dg
import pytest
from pydantic import BaseModel

from pipeline.artefacts import WorkArea, write_report
from pipeline.errors import InputError
from pipeline.runlog import event, read_log, run_log, summary_line


class _Cfg(BaseModel):
    a: int = 1


def _build(work: WorkArea, stage: str, key: str) -> None:
    if work.cached(stage, key) is not None:
        return
    with work.writing(stage, key, _Cfg()) as out:
        write_report(out, {"n": 1}, 0.0)


def test_a_run_log_holds_start_stages_and_finish_and_the_summary_tells_built_from_reused(tmp_path: Path):
    work = WorkArea(tmp_path / "work", "demo", "2018-05-04")
    _build(work, "ingest", "k1")  # built before the command: reused by it
    with run_log("map", ["map", "--date", "2018-05-04"], root=tmp_path / "logs") as log:
        _build(work, "ingest", "k1")
        _build(work, "keyframes", "k2")
        _build(work, "keyframes", "k2")  # a second look finds the result just built: still "built"
        event("version_published", version="v0001", folder="store/demo/v0001")
    rows = read_log(log.path)
    assert [r["event"] for r in rows] == ["run_started", "stage_reused", "stage_built", "stage_reused",
                                          "version_published", "run_finished"]
    assert {r["run"] for r in rows} == {log.run_id} and all(r["ts"].endswith("+00:00") for r in rows)
    assert rows[0]["args"] == ["map", "--date", "2018-05-04"] and rows[-1]["status"] == "ok"
    assert rows[2]["folder"].endswith("keyframes-k2") and rows[2]["seconds"] >= 0
    result = work.result("keyframes", "k2")
    assert result is not None and rows[2]["seconds"] == result.report()["seconds"]  # the stage's time, from its report
    summary = log.summary()
    assert [b["stage"] for b in summary["built"]] == ["keyframes"]
    assert [r["stage"] for r in summary["reused"]] == ["ingest"]
    line = summary_line(summary, "ok")
    assert line.startswith("farmmap map: ok in ") and "built keyframes" in line and "reused ingest" in line
    assert "published v0001 at store/demo/v0001" in line and str(log.path) in line


def test_a_failed_command_logs_its_error_line_and_exit_code(tmp_path: Path):
    with pytest.raises(InputError):
        with run_log("validate", ["validate", "x"], root=tmp_path) as log:
            raise InputError("survey/x: no such folder")
    last = read_log(log.path)[-1]
    assert last["event"] == "run_finished" and last["status"] == "error" and last["level"] == "error"
    assert last["error"] == "survey/x: no such folder" and last["exit_code"] == 2


def test_the_cli_logs_each_command_and_ends_with_a_summary_line_on_stderr(tmp_path: Path):
    env = {**os.environ, "FARMMAP_LOG_DIR": str(tmp_path / "logs")}
    bad = subprocess.run([sys.executable, "-m", "pipeline.cli", "validate", str(tmp_path / "missing")],
                         capture_output=True, text=True, env=env, timeout=120)
    assert bad.returncode == 2
    assert "farmmap validate:" not in bad.stderr  # a failure ends with its own line only; the log has the rest
    config = subprocess.run([sys.executable, "-m", "pipeline.cli", "config", "show", "--set", "bogus.key=1"],
                            capture_output=True, text=True, env=env, timeout=120)
    assert config.returncode == 2 and config.stderr.strip().splitlines() == ["error: --set bogus.key=1: key bogus: unknown key"]
    ok = subprocess.run([sys.executable, "-m", "pipeline.cli", "versions", "--store", str(tmp_path / "maps")],
                        capture_output=True, text=True, env=env, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert "farmmap versions: ok in" in ok.stderr and "farmmap versions" not in ok.stdout
    logs = sorted((tmp_path / "logs").glob("*.jsonl"))
    assert len(logs) == 3
    finished = {read_log(p)[0]["command"]: read_log(p)[-1] for p in logs}
    assert finished["validate"]["status"] == "error" and finished["validate"]["exit_code"] == 2
    assert finished["config"]["error"] == "--set bogus.key=1: key bogus: unknown key"  # the project's one line
    assert finished["versions"]["status"] == "ok" and finished["versions"]["exit_code"] == 0


def test_dagster_runs_keep_the_farmmap_events_in_their_event_log():
    @dg.asset
    def one_stage() -> None:
        event("stage_built", stage="ingest", key="k", folder="w/ingest-k", seconds=0.1)

    with dg.instance_for_test(overrides={"python_logs": {"managed_python_loggers": ["farmmap"]}}) as instance:
        result = dg.materialize([one_stage], instance=instance)
        messages = [r.user_message for r in instance.all_logs(result.run_id)]
    assert any(m.startswith("stage_built ") and '"folder": "w/ingest-k"' in m for m in messages)
