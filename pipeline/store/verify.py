"""Checking a version folder against its manifest.json: the one check that
`load_map`, `publish` (before the rename) and `rollback` all run.

A version is accepted only when manifest.json is a farmmap-map/1 manifest for
this field and version, every path it lists is relative and stays inside the
folder, the folder holds exactly the listed files (plus manifest.json), no
file or folder is a symbolic link (publish never writes one, so any link is
tampering, wherever it points), and every file has the listed size and sha256.
"""

from __future__ import annotations

import os
import stat
from typing import Any

import fsspec

from pipeline.store.errors import TamperedVersion
from pipeline.store.manifest import MANIFEST, check_manifest, extra_and_missing, sha256_of


def _local_present(path: str) -> list[str]:
    """Relative paths of the files under a local version folder; refuses links and special files."""
    if os.path.islink(path):
        raise TamperedVersion(path, ".", f"the version folder is a symbolic link to {os.readlink(path)}")
    present: list[str] = []
    for dirpath, dirnames, filenames in os.walk(path, followlinks=False):
        for name in dirnames + filenames:
            full = os.path.join(dirpath, name)
            rel = os.path.relpath(full, path).replace(os.sep, "/")
            mode = os.lstat(full).st_mode
            if stat.S_ISLNK(mode):
                raise TamperedVersion(path, rel, f"is a symbolic link (to {os.readlink(full)})")
            if name in filenames:
                if not stat.S_ISREG(mode):
                    raise TamperedVersion(path, rel, "is not a regular file")
                present.append(rel)
    return present


def _object_present(fs: fsspec.AbstractFileSystem, path: str) -> list[str]:
    """Relative paths of the objects under a version prefix on a non-local filesystem."""
    prefix = path.rstrip("/") + "/"
    return [p[len(prefix):] for p in fs.find(path, withdirs=False) if p.startswith(prefix)]


def verify_folder(
    fs: fsspec.AbstractFileSystem, path: str, field: str, version: str, local: bool
) -> dict[str, Any]:
    """The manifest of the version folder at `path`, once every check passes; else TamperedVersion."""
    manifest_path = f"{path}/{MANIFEST}"
    if local and os.path.islink(manifest_path):
        raise TamperedVersion(path, MANIFEST, "is a symbolic link")
    try:
        raw = fs.cat_file(manifest_path)
    except FileNotFoundError:
        raise TamperedVersion(path, MANIFEST, "missing: the version is incomplete") from None
    manifest = check_manifest(raw, path, field, version)
    files: dict[str, dict[str, Any]] = manifest["files"]
    present = _local_present(path) if local else _object_present(fs, path)
    extra, missing = extra_and_missing(files, present)
    if extra:
        raise TamperedVersion(path, extra[0], "is not listed in manifest.json")
    if missing:
        raise TamperedVersion(path, missing[0], "is listed in manifest.json but missing")
    real_root = os.path.realpath(path) + os.sep if local else ""
    for rel in sorted(files):
        full = f"{path}/{rel}"
        if local and not os.path.realpath(full).startswith(real_root):
            raise TamperedVersion(path, rel, "resolves outside the version folder")
        size = os.path.getsize(full) if local else int(fs.size(full))
        if size != files[rel]["bytes"]:
            raise TamperedVersion(path, rel, f"has {size} bytes, manifest.json says {files[rel]['bytes']}")
        with fs.open(full, "rb") as f:
            digest, _ = sha256_of(f)
        if digest != files[rel]["sha256"]:
            raise TamperedVersion(path, rel, f"sha256 {digest[:12]}… differs from manifest.json's "
                                             f"{files[rel]['sha256'][:12]}…")
    return manifest
