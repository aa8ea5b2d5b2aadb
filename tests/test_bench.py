"""The benchmark harness runs and writes its JSON (a smoke run on the quick preset; no timing is asserted)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest


@pytest.mark.slow
def test_bench_writes_foundation_json(tmp_path: Path):
    run = subprocess.run([sys.executable, "-m", "bench", "--only", "foundation", "--out", str(tmp_path), "--preset", "quick"],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    result = json.loads((tmp_path / "foundation.json").read_text())
    for key in ("sim_s_per_date", "sim_realtime_factor", "validate_vs_decode", "keyframes_vs_decode", "peak_rss_mb"):
        assert isinstance(result[key], float) and result[key] > 0
    assert result["validate_problems"] == 0
    assert result["frames"] == 120  # 20 s at 6 fps


@pytest.mark.slow
def test_bench_writes_camera_json(tmp_path: Path):
    """The camera benchmark's smoke run (tiny surveys: naive 4 s, growth 4/8/16 s) writes every issue-3 key."""
    run = subprocess.run([sys.executable, "-m", "bench", "--only", "camera", "--out", str(tmp_path), "--preset", "quick"],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    result = json.loads((tmp_path / "camera.json").read_text())
    for key in ("speedup_vs_naive", "reloc_p50_ms", "reloc_p95_ms", "peak_rss_mb"):
        assert isinstance(result[key], float) and result[key] > 0, key
    for key in ("registered_fraction", "registered_fraction_naive"):
        assert isinstance(result[key], float) and 0.0 <= result[key] <= 1.0, key
    assert isinstance(result["growth_exponent"], float) and np.isfinite(result["growth_exponent"])
    assert result["reloc_p50_ms"] <= result["reloc_p95_ms"]
    comparison = result["comparison"]
    assert comparison["ours_s"] > 0 and comparison["naive_s"] > 0
    assert 0 < comparison["keyframes"] <= comparison["frames"] == 24  # 4 s at 6 fps
    assert [g["frames"] for g in result["growth"]] == [24, 48, 96]  # 1x, 2x, 4x
    assert all(g["seconds"] > 0 for g in result["growth"])
    assert result["reloc"]["queries"] > 0
