"""The lidar-map benchmark (issue 4) runs and writes its JSON: a smoke run on the quick preset (7 and 14 s surveys,
no camera map). No timing is asserted against its target, only that the figures are there and sane."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest


def _positive(value: object) -> bool:
    return isinstance(value, float) and math.isfinite(value) and value > 0


@pytest.mark.slow
def test_bench_writes_lidar_json(tmp_path: Path):
    run = subprocess.run([sys.executable, "-m", "bench", "--only", "lidar", "--out", str(tmp_path), "--preset", "quick"],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    result = json.loads((tmp_path / "lidar.json").read_text())
    for key in ("overhead_vs_kiss_icp", "sweeps_per_s", "sweeps_per_s_kiss_icp", "lpc_p50_ms", "lpc_p95_ms",
                "peak_rss_mb", "peak_rss_mb_kiss_icp", "overhead_vs_kiss_icp_cpu", "peak_rss_ratio_2x",
                "gpc_points_ratio_2x"):
        assert _positive(result[key]), key
    assert result["lpc_p50_ms"] <= result["lpc_p95_ms"]
    assert 0.0 <= result["lpc_ok_fraction"] <= 1.0
    assert math.isfinite(result["lpc_error_median_mm"]) and result["lpc_error_median_mm"] <= result["lpc_error_max_mm"]
    assert 50.0 < result["peak_rss_mb"] < 64_000.0
    # one G-PC build is trajectory + gpc, and kiss-icp's pipeline saw the same 3-D sweeps (10 Hz spinning lidar)
    comparison = result["comparison"]
    assert comparison["sweeps_3d"] > 0 and comparison["sweeps_all"] > comparison["sweeps_3d"]
    assert math.isclose(comparison["ours_stage_s"]["trajectory"] + comparison["ours_stage_s"]["gpc"],
                        comparison["ours_s"], rel_tol=0.02, abs_tol=0.05)
    assert math.isclose(result["sweeps_per_s"], comparison["sweeps_3d"] / comparison["ours_s"], rel_tol=0.02)
    # peak memory against field size: 1x and 2x the survey, each with its own peak and G-PC
    sizes = result["sizes"]
    assert [s["survey_s"] for s in sizes] == [7.0, 14.0]
    assert all(_positive(s["peak_rss_mb"]) and s["gpc_points"] > 0 for s in sizes)
    assert sizes[1]["sweeps_3d"] > sizes[0]["sweeps_3d"]
    lpc = result["lpc"]
    assert lpc["n_queries"] == len(lpc["queries"]) > 0
    assert all(_positive(q["ms"]) for q in lpc["queries"])
    assert result["threads"]["cpus"] >= 1 and len(result["load_avg_1min"]) == 2
