"""What every benchmark measures of its own process: peak memory (and /proc/self/status numbers)."""

from __future__ import annotations

import json
import os
import resource
import time
from pathlib import Path
from typing import Any


def proc_status(key: str) -> int | None:
    """A number of /proc/self/status (Linux), e.g. VmHWM (kB) or Threads; None elsewhere."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1])
    except OSError:  # no procfs (not Linux): the caller falls back to what getrusage gives
        return None
    return None


def peak_rss_mb() -> float:
    """Peak RSS of this process, MB. VmHWM, not ru_maxrss: a spawned worker is forked before its exec, and Linux
    keeps ru_maxrss across exec, so every worker would report at least its parent's peak (~550 MB here)."""
    hwm_kb = proc_status("VmHWM")
    if hwm_kb is None:
        hwm_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return round(hwm_kb / 1024.0, 1)


def write_result(out: Path, name: str, result: dict[str, Any], started: float, load_before: float) -> None:
    """<out>/<name>.json: the result plus `load_avg_1min` (before, after: others sharing the cores) and `bench_s`
    (wall seconds since `started`, a time.perf_counter())."""
    result = {**result, "load_avg_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
              "bench_s": round(time.perf_counter() - started, 1)}
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
