"""What every benchmark measures of its own process: peak memory (and /proc/self/status numbers)."""

from __future__ import annotations

import resource
from pathlib import Path


def proc_status(key: str) -> int | None:
    """A number of /proc/self/status (Linux), e.g. VmHWM (kB) or Threads; None elsewhere."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1])
    except OSError:
        pass
    return None


def peak_rss_mb() -> float:
    """Peak RSS of this process, MB. VmHWM, not ru_maxrss: a spawned worker is forked before its exec, and Linux
    keeps ru_maxrss across exec, so every worker would report at least its parent's peak (~550 MB here)."""
    hwm_kb = proc_status("VmHWM")
    if hwm_kb is None:
        hwm_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return round(hwm_kb / 1024.0, 1)
