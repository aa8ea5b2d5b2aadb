"""Memory of the streaming front (ingest + keyframes) on a survey 4x longer than the demo date.

The documented peak (README.md, Hardening): ingest + keyframe selection of a
survey four times as long as the demo date (~693 s, 4152 frames of 640x480 at
6 fps, h264, NMEA over all of it) needs at most 128 MB above its imports
(FRONT_LIMIT_MB) and at most 800 MB of peak RSS in all (MEMORY_PEAK_LIMIT_MB; VmHWM
of a fresh process, imports included), and its peak exceeds the
peak of a demo-length survey (173 s, 1038 frames; the demo date is ~163 s) by at most 32 MB
(MAX_GROWTH_MB): the video is decoded one frame at a time and each keyframe is
written out as soon as it is chosen, so nothing of the video accumulates. The runs must process every frame and select keyframes
at a steady rate (4x the video, 3-5x the keyframes), so the test cannot pass
on a run that stopped early.

Each survey runs in its own `python -c` process, so that the peak is that of
the front alone and not of pytest or of the builder.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from long_survey import build_long_survey

DEMO_SECONDS = 173.0  # at least the demo date (2018-05-04: ~163 s, 979 frames at 6 fps), so 4x is >= 4x
FPS = 6
# Measured (2 cores, h264 video): 1x 466-467 MB, 4x 469 MB (mpeg4: 461, 464), of which ~426 MB is the imports alone
# (pipeline.config imports every stage package: open3d, sklearn, gtsam, pycolmap). Limit: 4x peak + ~28 %.
# The imports' footprint depends on the environment: 426 MB in this session's venv, 547 MB in a freshly built one
# (the same package versions; every library maps more resident pages there). So the documented figures are the
# front's own memory above its imports (measured 43 MB and 67 MB) and a total that holds in both.
FRONT_LIMIT_MB = 128  # the 4x run's peak above its imports (README.md, Hardening)
MEMORY_PEAK_LIMIT_MB = 800  # the 4x run's whole peak, imports included (README.md, Hardening)
MAX_GROWTH_MB = 32  # 4x peak - 1x peak (measured 2-3 MB); one 640x480 RGB frame is 0.9 MB, the 4x video 3.8 GB
REPO = Path(__file__).resolve().parents[1]

FRONT = """
import json, sys, time
from pathlib import Path
from bench.measure import peak_rss_mb
from pipeline.config import load_config
from pipeline.steps.common import SurveyRef
from pipeline.steps.survey import ingest_step, keyframes_step

survey, work = Path(sys.argv[1]), Path(sys.argv[2])
ref = SurveyRef(survey.parent.name, survey.name, survey.parent.parent, work)
cfg = load_config()
imported_mb = peak_rss_mb()
t0 = time.perf_counter()
ingest = ingest_step(ref, cfg, survey_key="memory")
ingest_mb = peak_rss_mb()
keyframes = keyframes_step(ref, cfg, ingest)
rep = keyframes.report()
print(json.dumps({"peak_mb": peak_rss_mb(), "imported_mb": imported_mb, "ingest_mb": ingest_mb,
                  "frames_ingested": ingest.report()["camera"]["frames"], "frames": rep["frames"],
                  "keyframes": rep["keyframes"], "keyframe_pngs": len(list((keyframes.path / "images").glob("*.png"))),
                  "rejected": rep["rejected"], "seconds": round(time.perf_counter() - t0, 1)}))
"""


def _run_front(survey: Path, work: Path) -> dict[str, Any]:
    run = subprocess.run([sys.executable, "-c", FRONT, str(survey), str(work)], cwd=REPO, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[int, dict[str, Any]]:
    out: dict[int, dict[str, Any]] = {}
    for factor in (1, 4):
        root = tmp_path_factory.mktemp(f"long{factor}x")
        survey = build_long_survey(root / "surveys", factor * DEMO_SECONDS, FPS)
        out[factor] = {**_run_front(survey, root / "work"), "expected_frames": int(round(factor * DEMO_SECONDS * FPS))}
    print(json.dumps(out))
    return out


@pytest.mark.slow
def test_front_reads_every_frame_and_keyframes_grow_with_length(runs: dict[int, dict[str, Any]]):
    for r in runs.values():
        assert r["frames_ingested"] == r["frames"] == r["expected_frames"], r
        assert r["keyframe_pngs"] == r["keyframes"], r
    k1, k4 = runs[1]["keyframes"], runs[4]["keyframes"]
    assert k1 >= 100, runs[1]  # the pan gives one keyframe every ~5 frames
    assert 3 * k1 <= k4 <= 5 * k1, (k1, k4)


@pytest.mark.slow
def test_peak_of_4x_survey_within_documented_limit(runs: dict[int, dict[str, Any]]):
    assert runs[4]["peak_mb"] - runs[4]["imported_mb"] <= FRONT_LIMIT_MB, runs[4]
    assert runs[4]["peak_mb"] <= MEMORY_PEAK_LIMIT_MB, runs[4]


@pytest.mark.slow
def test_peak_does_not_grow_with_survey_length(runs: dict[int, dict[str, Any]]):
    growth = runs[4]["peak_mb"] - runs[1]["peak_mb"]
    assert growth <= MAX_GROWTH_MB, (runs[1], runs[4])
