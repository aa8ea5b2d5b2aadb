"""Fixtures of the map-store tests: a store on local disk or in fsspec memory, staging folders."""

from __future__ import annotations

import sys
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import fsspec
import pytest

sys.path.insert(0, str(Path(__file__).parent))  # store_helpers, under any pytest import mode

from store_helpers import staging_content, write_staging  # noqa: E402

from pipeline.store import MapStore  # noqa: E402


@pytest.fixture(params=["local", "memory"])
def store(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[MapStore]:
    """A fresh, empty store: a tmp folder, or a unique memory:// root (removed afterwards)."""
    if request.param == "local":
        yield MapStore(tmp_path / "maps")
        return
    root = f"memory://maps-{uuid.uuid4().hex[:8]}"
    yield MapStore(root)
    fs = fsspec.filesystem("memory")
    if fs.exists(root):
        fs.rm(root, recursive=True)


@pytest.fixture
def local_store(tmp_path: Path) -> MapStore:
    return MapStore(tmp_path / "maps")


@pytest.fixture
def stage(tmp_path: Path) -> Callable[[str], tuple[Path, dict[str, bytes]]]:
    """stage(tag) -> (staging folder, its content {rel: bytes})."""
    def make(tag: str) -> tuple[Path, dict[str, bytes]]:
        content = staging_content(tag)
        return write_staging(tmp_path / f"staging-{tag}", content), content

    return make
