"""A run killed at any point resumes from its last finished stage and gives the same result (slow).

Each stage writes into `.tmp-<stage>-<key>-*` and renames it into place when it is complete
(pipeline.artefacts.WorkArea.writing), so a kill leaves finished stages and at most a temporary folder. The
run is killed (SIGKILL, nothing runs on the way out) after increasing delays, so that the kills land before,
in and between the stages; the rerun must reuse every stage that had finished and produce the keyframes of an
uninterrupted run.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import dagster as dg
import pytest

from workflows.resources import FarmmapResource
from workflows.run import materialize_survey

REPO = Path(__file__).resolve().parents[2]
RUN = """
import sys
import dagster as dg
from workflows.resources import FarmmapResource
from workflows.run import materialize_survey
surveys, work, key = sys.argv[1:4]
with dg.instance_for_test() as instance:
    materialize_survey(FarmmapResource(surveys_root=surveys, work_root=work, store_root=work + "/maps"), key, instance,
                       selection=["keyframes"])
"""


def _finished(folder: Path) -> dict[str, int]:
    """Visible stage results (`<stage>-<key>`) and the mtime of their report.json."""
    return {p.name: (p / "report.json").stat().st_mtime_ns for p in folder.glob("*-*") if not p.name.startswith(".")} \
        if folder.is_dir() else {}


@pytest.mark.slow
def test_killed_runs_resume_and_give_the_same_keyframes(valid_survey: Path, tmp_path: Path):
    field, date = valid_survey.parent.name, valid_survey.name
    key, surveys = f"{field}/{date}", str(valid_survey.parents[1])
    with dg.instance_for_test() as instance:
        ref = materialize_survey(FarmmapResource(surveys_root=surveys, work_root=str(tmp_path / "ref")), key, instance,
                                 selection=["keyframes"])
    assert ref.success, ref.error
    expected = (Path(ref.materialized["keyframes"]["folder"]) / "keyframes.csv").read_text()
    # kill points: as soon as a stage is being written (mid-stage), as soon as ingest has finished (between
    # stages), and after a fixed delay
    points = {"mid-stage": lambda f: any(f.glob(".tmp-*")), "after ingest": lambda f: any(f.glob("ingest-*")),
              "at 2 s": None}
    for n, (name, when) in enumerate(points.items()):
        work = tmp_path / f"killed-{n}"
        folder = work / field / date
        proc = subprocess.Popen([sys.executable, "-c", RUN, surveys, str(work), key], cwd=REPO,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + (2.0 if when is None else 120.0)
        while time.monotonic() < deadline and proc.poll() is None and (when is None or not when(folder)):
            time.sleep(0.005)
        hit = when is None or when(folder)
        proc.kill()
        proc.wait()
        assert hit, f"{name}: the run finished before the kill point"  # the kill landed where it was meant to
        before = _finished(folder)
        for stage in before:  # what is visible is complete
            assert (folder / stage / "report.json").is_file(), (name, stage)
        with dg.instance_for_test() as instance:
            again = materialize_survey(FarmmapResource(surveys_root=surveys, work_root=str(work)), key, instance,
                                       selection=["keyframes"])
        assert again.success, (name, again.error)
        after = _finished(folder)
        for stage, mtime in before.items():  # finished stages are reused, not recomputed
            assert after[stage] == mtime, (name, stage)
        assert (Path(again.materialized["keyframes"]["folder"]) / "keyframes.csv").read_text() == expected, name
        assert not list(folder.glob(".tmp-*")), name  # the rerun cleared what the killed stage left
