"""Time one default simulated date: `python -m stages.simulate.bench [--workers N] [--date YYYY-MM-DD]`.

Prints the wall time, the CPU seconds of this process and of its workers, the
machine's load before and after (other work on the machine slows the wall
time, not the CPU seconds), the time of each stage and the size of each part
of the survey folder. The survey is written to a temporary folder and removed.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import resource
import tempfile
import time
from pathlib import Path

from pipeline.field import FieldConfig
from stages.simulate import SimulateConfig, simulate_survey

FIELD = Path(__file__).resolve().parents[2] / "configs" / "fields" / "demo.yaml"


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir() else path.stat().st_size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=SimulateConfig().workers)
    ap.add_argument("--date", default="2018-05-04")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    config = SimulateConfig(workers=args.workers, seed=args.seed)
    field = FieldConfig.from_yaml(FIELD)
    stages: dict[str, float] = {}
    t0 = time.perf_counter()

    def progress(stage: str, done: int, total: int) -> None:
        stages[stage] = time.perf_counter() - t0  # when each stage last reported

    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        out = simulate_survey(field, config, dt.date.fromisoformat(args.date), Path(tmp), progress)
        wall = time.perf_counter() - t0
        me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        print(f"date {args.date}, workers {args.workers}, {os.cpu_count()} CPUs")
        print(f"wall {wall:.1f} s; CPU {me.ru_utime + me.ru_stime:.1f} s here + {kids.ru_utime + kids.ru_stime:.1f} s "
              f"in workers; load average {load0[0]:.2f} -> {os.getloadavg()[0]:.2f}")
        print("stages done at: " + ", ".join(f"{k} {v:.1f} s" for k, v in stages.items()))
        for part in sorted(out.iterdir()):
            print(f"  {part.name:14s} {_size(part) / 1e6:8.2f} MB")
        print(f"  {'total':14s} {_size(out) / 1e6:8.2f} MB")


if __name__ == "__main__":
    main()
