"""The seasonal-merge benchmark (issue 5, "cheap updates") runs and writes its JSON: a smoke run on the quick
preset (2 short dates). No timing is asserted against its target, only that the figures are there and sane."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.slow
def test_bench_writes_season_json(tmp_path: Path):
    run = subprocess.run([sys.executable, "-m", "bench", "--only", "season", "--out", str(tmp_path), "--preset", "quick"],
                         capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    result = json.loads((tmp_path / "season.json").read_text())
    assert result["n_dates"] == 2 and len(result["dates"]) == 2
    for key in ("refresh_s", "rebuild_s", "refresh_vs_rebuild", "merge_s", "peak_rss_mb"):
        assert isinstance(result[key], float) and math.isfinite(result[key]) and result[key] >= 0, key
    assert result["refresh_s"] > 0 and result["rebuild_s"] > 0
    # the refresh is one of the rebuild's dates built again (fresh process): a ratio, never zero nor absurd
    assert 0.0 < result["refresh_vs_rebuild"] < 5.0
    assert result["merge_s"] < result["refresh_s"]  # the merge is one part of the refresh
    assert 50.0 < result["peak_rss_mb"] < 64_000.0
    # the refresh and the rebuild end in the same season: both dates in the last version, one RMSE per date
    assert result["refresh"]["version_dates"] == result["rebuild"]["version_dates"] == result["dates"]
    assert result["refresh"]["date"] == result["dates"][-1]
    rmse = result["trajectory_rmse_cm"]
    assert set(rmse) == set(result["dates"])
    assert all(isinstance(v, float) and 0.0 <= v < 1000.0 for v in rmse.values())  # sane, not the 5 cm target
    per_date = result["rebuild_dates"]
    assert [d["date"] for d in per_date] == result["dates"]
    assert all(d["seconds"] > 0 and d["version"].startswith("v") for d in per_date)
    assert math.isclose(sum(d["seconds"] for d in per_date), result["rebuild_s"], rel_tol=0.01, abs_tol=0.05)
    assert "camera_sfm" in result["refresh"]["step_s"] and "map_version" in result["refresh"]["step_s"]
