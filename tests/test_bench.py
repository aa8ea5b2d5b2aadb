"""The benchmark harness runs and writes its JSON (a smoke run on the quick preset; no timing is asserted)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.slow
def test_bench_writes_foundation_json(tmp_path: Path):
    run = subprocess.run([sys.executable, "-m", "bench", "--out", str(tmp_path), "--preset", "quick"],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    result = json.loads((tmp_path / "foundation.json").read_text())
    for key in ("sim_s_per_date", "sim_realtime_factor", "validate_vs_decode", "keyframes_vs_decode", "peak_rss_mb"):
        assert isinstance(result[key], float) and result[key] > 0
    assert result["validate_problems"] == 0
    assert result["frames"] == 120  # 20 s at 6 fps
