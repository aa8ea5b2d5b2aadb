"""Structured run logs: one JSON-lines file per CLI command, and the summary it ends with.

Every event is a record of the standard `logging` logger "farmmap" with its
fields in `extra={"fields": {...}}`, so any handler sees them: the CLI's JSON
lines file (`RunLog`), Dagster's event log (DAGSTER_HOME's dagster.yaml lists
"farmmap" in `python_logs.managed_python_loggers`, so runs the daemon starts
keep them too), or a test's handler. The stages and steps only call `event`;
where the records go is the caller's choice.

Events (the `event` field of each line):
- run_started / run_finished: the command, its arguments, pid, host; status
  ok | error, exit code, seconds and the error's one line;
- stage_built: stage, key, folder and seconds of a stage result written now;
- stage_reused: stage, key, folder of a finished result found by its key
  (nothing recomputed);
- version_published / publish_skipped: the version, its folder, or why not;
- dagster_run: the Dagster run id of each materialisation a command starts.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import os
import socket
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

LOGGER = logging.getLogger("farmmap")
LOGGER.setLevel(logging.INFO)
DEFAULT_LOG_ROOT = Path("data/logs")
LOG_ROOT_ENV = "FARMMAP_LOG_DIR"


def event(name: str, level: int = logging.INFO, **fields: Any) -> None:
    """Log one structured event to the "farmmap" logger (a no-op cost when nobody listens)."""
    LOGGER.log(level, f"{name} {json.dumps(fields, default=str)}", extra={"fields": {"event": name, **fields}})


def _record_dict(record: logging.LogRecord, run_id: str) -> dict[str, Any]:
    fields = getattr(record, "fields", None) or {"event": "message", "message": record.getMessage()}
    stamp = dt.datetime.fromtimestamp(record.created, dt.timezone.utc).isoformat(timespec="milliseconds")
    return {"ts": stamp, "run": run_id, "level": record.levelname.lower(), **fields}


class _JsonLines(logging.Handler):
    """Appends each record as one JSON line, the file opened per record: nothing is buffered (a killed command
    keeps what it logged), and whoever closes the logger's handlers (Dagster does, at the end of a run that
    manages the "farmmap" logger) cannot close the file under us."""

    def __init__(self, path: Path, run_id: str, records: list[dict[str, Any]]) -> None:
        super().__init__(logging.INFO)
        self.path, self.run_id, self.records = path, run_id, records
        self._write_lock = threading.Lock()

    def emit(self, record: logging.LogRecord) -> None:
        row = _record_dict(record, self.run_id)
        with self._write_lock:
            self.records.append(row)
            with open(self.path, "a", encoding="utf-8") as fh:
                fh.write(json.dumps(row, default=str) + "\n")


@dataclass
class RunLog:
    """The log of one command: its file and the records it holds so far."""

    command: str
    run_id: str
    path: Path
    started: float
    records: list[dict[str, Any]] = field(default_factory=list)
    exit_code: int = 0  # how the command ended when it returned instead of raising: set by the caller
    error: str | None = None

    def events(self, name: str) -> list[dict[str, Any]]:
        return [r for r in self.records if r.get("event") == name]

    def summary(self) -> dict[str, Any]:
        """What was built, reused and published, and where, from the records (built wins over reused)."""
        built = {(r["stage"], r["key"]): r for r in self.events("stage_built")}
        reused = {(r["stage"], r["key"]): r for r in self.events("stage_reused") if (r["stage"], r["key"]) not in built}
        return {
            "command": self.command, "seconds": round(time.perf_counter() - self.started, 1),
            "built": [{"stage": s, "seconds": r.get("seconds"), "folder": r.get("folder")} for (s, _), r in built.items()],
            "reused": [{"stage": s, "folder": r.get("folder")} for (s, _), r in reused.items()],
            "published": [{"version": r["version"], "folder": r.get("folder")} for r in self.events("version_published")],
            "skipped": [r.get("reason", "") for r in self.events("publish_skipped")],
            "dagster_runs": [r["run_id"] for r in self.events("dagster_run")],
            "log": str(self.path),
        }


def log_root() -> Path:
    return Path(os.environ.get(LOG_ROOT_ENV) or DEFAULT_LOG_ROOT)


@contextmanager
def run_log(command: str, args: list[str], root: Path | None = None) -> Iterator[RunLog]:
    """Log a command to <root>/<UTC time>-<command>-<id>.jsonl; run_finished says how it ended."""
    root = Path(root) if root is not None else log_root()
    root.mkdir(parents=True, exist_ok=True)
    run_id = uuid.uuid4().hex[:8]
    stamp = dt.datetime.now(dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    log = RunLog(command, run_id, root / f"{stamp}-{command}-{run_id}.jsonl", time.perf_counter())
    handler = _JsonLines(log.path, run_id, log.records)
    LOGGER.addHandler(handler)
    event("run_started", command=command, args=args, pid=os.getpid(), host=socket.gethostname())
    status, code, error = "ok", 0, None
    try:
        yield log
        code, error = log.exit_code, log.error
        status = "ok" if code == 0 else "error"
    except SystemExit as exc:  # typer.Exit and sys.exit: the command chose its code
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        status = "ok" if code == 0 else "error"
        raise
    except BaseException as exc:  # the project's errors and click's Exit carry exit_code
        code = getattr(exc, "exit_code", 1)
        if code != 0:
            status, error = "error", str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise
    finally:
        event("run_finished", level=logging.INFO if status == "ok" else logging.ERROR, command=command,
              status=status, exit_code=code, seconds=round(time.perf_counter() - log.started, 3), error=error)
        LOGGER.removeHandler(handler)


def read_log(path: Path) -> list[dict[str, Any]]:
    """The records of a run log file, in order."""
    return [json.loads(line) for line in Path(path).read_text(encoding="utf-8").splitlines() if line.strip()]


def summary_line(summary: dict[str, Any], status: str) -> str:
    """The one line a command ends with: how it ended, how long, what was built, reused, published, the log."""
    parts = [f"farmmap {summary['command']}: {status} in {summary['seconds']:.1f} s"]
    if summary["built"]:
        parts.append("built " + ", ".join(f"{b['stage']} {b['seconds']:.1f} s" for b in summary["built"]))
    if summary["reused"]:
        parts.append("reused " + ", ".join(r["stage"] for r in summary["reused"]) + " (unchanged)")
    for pub in summary["published"]:
        parts.append(f"published {pub['version']} at {pub['folder']}")
    for why in summary["skipped"]:
        parts.append(f"not published: {why}")
    parts.append(f"log {summary['log']}")
    return " | ".join(parts)
