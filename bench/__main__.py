"""Run the benchmarks, each in its own process so that its peak memory is its own.

    python -m bench --out data/bench [--only foundation] [--preset quick]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

BENCHMARKS = ["foundation", "camera", "season", "lidar"]


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m bench")
    parser.add_argument("--out", type=Path, default=Path("data/bench"))
    parser.add_argument("--only", action="append", choices=BENCHMARKS)
    parser.add_argument("--preset", default=None, help="config preset, e.g. quick for a smoke run")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    failed = 0
    for name in args.only or BENCHMARKS:
        print(f"== bench {name}", flush=True)
        extra = ["--preset", args.preset] if args.preset else []
        rc = subprocess.call([sys.executable, "-m", f"bench.{name}", "--out", str(args.out), *extra])
        if rc != 0:
            print(f"bench {name} failed with exit code {rc}", file=sys.stderr)
            failed += 1
            continue
        print(json.dumps(json.loads((args.out / f"{name}.json").read_text()), indent=2))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
