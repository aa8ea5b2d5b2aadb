"""Durable file operations of a publish: staging walk, hashed copy, fsync.

On local disk every written file is fsynced and made read-only (a published
file is never rewritten); folders are fsynced by the caller before the rename.
On other fsspec filesystems writes go through `fs.open`/`fs.pipe_file`, whose
durability is the backend's (an object is durable once its PUT returns).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import fsspec

from pipeline.store.errors import StoreError
from pipeline.store.manifest import CHUNK, MANIFEST

# Test-only: called with the name of each publish step ("locked", "copied <name>", "manifest",
# "verified", "renamed", "latest written", "latest"), so a test can slow a publish down and
# kill it between any two steps.
step_hook: Callable[[str], None] | None = None


def step(name: str) -> None:
    """Report a publish step to the test hook, if one is set."""
    if step_hook is not None:
        step_hook(name)


def fsync_dir(path: str) -> None:
    """fsync a local folder, so the names created in it survive a power cut."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def staging_files(staging: Path) -> list[tuple[str, Path]]:
    """(relative POSIX path, file) of every file under the staging folder, sorted.

    A symlinked file is followed (its content is copied: a version holds real
    files); a symlinked folder, a special file or a manifest.json is refused.
    """
    if not staging.is_dir():
        raise StoreError(f"{staging}: staging folder does not exist")
    out: list[tuple[str, Path]] = []
    for dirpath, dirnames, filenames in os.walk(staging, followlinks=False):
        for d in dirnames:
            if os.path.islink(os.path.join(dirpath, d)):
                raise StoreError(f"{Path(dirpath) / d}: staging holds a symlinked folder; copy it in instead")
        for name in filenames:
            full = Path(dirpath) / name
            rel = full.relative_to(staging).as_posix()
            if rel == MANIFEST:
                raise StoreError(f"{full}: the store writes manifest.json; remove it from the staging folder")
            if "\\" in rel or not full.is_file():
                raise StoreError(f"{full}: not a regular file (or a name with a backslash)")
            out.append((rel, full))
    return sorted(out)


def copy_in(fs: fsspec.AbstractFileSystem, local: bool, src: Path, dst: str) -> dict[str, Any]:
    """Copy one staging file to dst, hashing as it goes; its manifest entry {sha256, bytes}."""
    digest, size = hashlib.sha256(), 0
    fs.makedirs(dst.rsplit("/", 1)[0], exist_ok=True)
    with open(src, "rb") as fi, (open(dst, "xb") if local else fs.open(dst, "wb")) as fo:
        while chunk := fi.read(CHUNK):
            digest.update(chunk)
            size += len(chunk)
            fo.write(chunk)
        if local:
            fo.flush()
            os.fchmod(fo.fileno(), 0o444)
            os.fsync(fo.fileno())
    step(f"copied {dst.rsplit('/', 1)[-1]}")
    return {"sha256": digest.hexdigest(), "bytes": size}


def write_small(fs: fsspec.AbstractFileSystem, local: bool, path: str, data: bytes) -> None:
    """Write a small new file whole (fsynced and read-only on local disk)."""
    if not local:
        fs.pipe_file(path, data)
        return
    with open(path, "xb") as f:
        f.write(data)
        f.flush()
        os.fchmod(f.fileno(), 0o444)
        os.fsync(f.fileno())
