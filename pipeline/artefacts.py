"""Stage results on disk, keyed by what made them (CONVENTIONS.md §7, §10).

A stage result lives in `<work>/<field>/<date>/<stage>-<key>/` where `key` is a
hash of the stage name, its config section and the keys of its inputs, as hloc
names its outputs after their settings. A changed setting gives a new key, so
only the stages it affects rerun. A result folder is written under a temporary
name and renamed into place when complete, so a folder that exists is whole:
a run killed mid-stage leaves only a `.tmp-*` folder, which the next run
removes and redoes. Each result folder holds `config.json` (the resolved config
section) and `report.json` (counts and timings) beside the stage's own files.

The key also holds the stage's code version (STAGE_VERSIONS): a change of code
that changes a stage's result bumps it, so results of the old code are not
reused (settings are hashed, code is not; a cached SfM model once hid a new
default of the mapper this way).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from pipeline.runlog import event


# Bump a stage's number when its code changes what it writes (a stage absent here is at 1).
# 2: sfm (ground-robot levelling, global BA at 50 % growth), camera_eval and lidar_eval (the map's own frame),
#    trajectory (camera-map anchors), plants (soil model).
# 3: trajectory (cross-lane loop closures), sfm (the cameras decide up when the GNSS fit tilts them > 5 deg;
#    merged tiles drop points with large reprojection error or small triangulation angle).
STAGE_VERSIONS: dict[str, int] = {"sfm": 3, "camera_eval": 2, "trajectory": 4, "gpc": 3, "plants": 4, "lidar_eval": 6}


def stage_key(stage: str, config: BaseModel | dict[str, Any] | None, inputs: dict[str, str]) -> str:
    """12 hex digits of sha256 over the stage name, its code version, its config and its input keys."""
    cfg = config.model_dump(mode="json") if isinstance(config, BaseModel) else (config or {})
    blob = json.dumps({"stage": stage, "version": STAGE_VERSIONS.get(stage, 1), "config": cfg,
                       "inputs": dict(sorted(inputs.items()))}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


@dataclass(frozen=True)
class StageResult:
    """A finished stage result folder."""

    stage: str
    key: str
    path: Path

    def report(self) -> dict[str, Any]:
        return json.loads((self.path / "report.json").read_text())

    @property
    def ref(self) -> str:
        """The input key that downstream stages hash: `<stage>-<key>`."""
        return f"{self.stage}-{self.key}"


class WorkArea:
    """The stage results of one survey (field, date) under a work root."""

    def __init__(self, root: Path, field: str, date: str) -> None:
        self.root = Path(root) / field / date

    def result(self, stage: str, key: str) -> StageResult | None:
        """The finished result of `stage` with `key`, or None."""
        path = self.root / f"{stage}-{key}"
        return StageResult(stage, key, path) if (path / "report.json").exists() else None

    def cached(self, stage: str, key: str) -> StageResult | None:
        """result(), for a step deciding whether to run: a hit is logged as reused (nothing recomputed)."""
        done = self.result(stage, key)
        if done is not None:
            event("stage_reused", stage=stage, key=key, folder=str(done.path))
        return done

    @contextmanager
    def writing(self, stage: str, key: str, config: BaseModel | None) -> Iterator[Path]:
        """A temporary folder to write a result into; renamed into place on success."""
        self.root.mkdir(parents=True, exist_ok=True)
        for stale in self.root.glob(f".tmp-{stage}-{key}-*"):
            shutil.rmtree(stale, ignore_errors=True)
        tmp = self.root / f".tmp-{stage}-{key}-{uuid.uuid4().hex[:8]}"
        tmp.mkdir()
        started = time.perf_counter()
        try:
            if config is not None:
                (tmp / "config.json").write_text(json.dumps(config.model_dump(mode="json"), indent=2, sort_keys=True))
            yield tmp
            if not (tmp / "report.json").exists():
                raise RuntimeError(f"stage {stage} wrote no report.json in {tmp}")
            # the stage's own wall time (write_report), not only the writing: the summary says what the build cost
            seconds = json.loads((tmp / "report.json").read_text()).get("seconds")
            final = self.root / f"{stage}-{key}"
            if final.exists():  # an equal result finished meanwhile: keep it, results are deterministic
                shutil.rmtree(tmp)
            else:
                _fsync_tree(tmp)
                os.replace(tmp, final)
            event("stage_built", stage=stage, key=key, folder=str(final),
                  seconds=seconds if isinstance(seconds, (int, float)) else round(time.perf_counter() - started, 3))
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


def write_report(folder: Path, report: dict[str, Any], started: float) -> dict[str, Any]:
    """Write report.json with the stage's counts and its wall time."""
    out = {**report, "seconds": round(time.perf_counter() - started, 3)}
    (folder / "report.json").write_text(json.dumps(out, indent=2, sort_keys=True, default=_json_default) + "\n")
    return out


def _json_default(obj: Any) -> Any:
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _fsync_tree(folder: Path) -> None:
    for path in folder.rglob("*"):
        if path.is_file():
            with open(path, "rb") as fh:
                os.fsync(fh.fileno())
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
