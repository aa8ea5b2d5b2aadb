"""The map store: immutable versions vNNNN of each field, published atomically.

Layout (MAP_FORMAT.md): `<root>/<field>/versions/vNNNN/` and `<root>/<field>/LATEST`,
plus the store's own `<field>/.lock` and, only while a publisher runs or after
one was killed, `versions/.tmp-vNNNN-<uuid>/` and `LATEST.tmp-<uuid>`.

Crash safety. A publisher holds the field lock, copies the staging folder into
a `.tmp-*` folder (hashing as it copies), writes manifest.json last, fsyncs
every file and folder, checks the copy with the loader's own `verify_folder`,
and only then makes it visible: on local disk by one rename(2) (atomic), then a
new LATEST written to `LATEST.tmp-<uuid>`, fsynced and os.replace'd (atomic).
A kill at any moment therefore leaves either nothing visible or a complete
version, and a LATEST that names a complete version; `.tmp-*` leftovers are
ignored by every reader and removed by `gc_incomplete` (publish runs it first).
Object stores have no atomic rename: there the tmp folder's files are copied to
the final folder data first and manifest.json last, and the final folder is
verified before LATEST moves. So off local disk a version folder counts as
complete only once its manifest.json exists (versions() lists only those) and
verifies (load_map checks it); a manifest-less `vNNNN/` left by a kill is
removed by `gc_incomplete`. LATEST is written to `LATEST.tmp-<uuid>` and moved
with `fs.mv` (on S3 a server-side copy, which replaces the LATEST object whole).

Lineage: a publish's default parent is the version LATEST names once the lock
is held. A publisher killed between its rename and LATEST leaves a complete
version that LATEST does not name; the next publish still builds on LATEST.
"""

from __future__ import annotations

import os
import re
import shutil
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field as dc_field
from enum import Enum
from pathlib import Path
from typing import Any

import fsspec
from fsspec.implementations.local import LocalFileSystem

from pipeline.store.errors import StoreError, TamperedVersion
from pipeline.store.files import copy_in, fsync_dir, staging_files, step, write_small
from pipeline.store.lock import local_lock, object_lock
from pipeline.store.manifest import (MANIFEST, ManifestFields, build_manifest, check_manifest, dump_manifest,
                                     parse_fields)
from pipeline.store.verify import verify_folder

VERSION_RE = re.compile(r"^v(\d{4,})$")
FIELD_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
DEFAULT_WAIT_S = 60.0


class Parent(Enum):
    """Sentinel for publish's default parent: the version LATEST names when the lock is taken."""

    LATEST = "latest"


@dataclass(frozen=True)
class VersionInfo:
    """A complete version as `versions()` lists it (from its manifest.json)."""

    name: str
    parent: str | None
    dates: tuple[str, ...]
    created_utc: str
    metrics: dict[str, Any] = dc_field(default_factory=dict)
    inputs_sha256: str | None = None


class MapStore:
    """Versions of each field's map under one root: local disk or any fsspec URL."""

    def __init__(self, root: str | Path, fs: fsspec.AbstractFileSystem | None = None) -> None:
        if fs is None:
            fs, path = fsspec.core.url_to_fs(str(root))
        else:
            path = fs._strip_protocol(str(root))
        self.fs: fsspec.AbstractFileSystem = fs
        self.root: str = path.rstrip("/") or "/"
        self.is_local: bool = isinstance(fs, LocalFileSystem)

    def __repr__(self) -> str:
        return f"MapStore({self.fs.unstrip_protocol(self.root)!r})"

    # paths -----------------------------------------------------------------
    def field_path(self, field: str) -> str:
        """`<root>/<field>`, after checking the name cannot leave the root."""
        if not FIELD_RE.match(field):
            raise StoreError(f"{self.root}: bad field name {field!r} (letters, digits, '.', '_', '-')")
        return f"{self.root}/{field}"

    def version_path(self, field: str, version: str) -> str:
        """`<root>/<field>/versions/<version>`, after checking the name is vNNNN."""
        if not VERSION_RE.match(version):
            raise StoreError(f"{self.field_path(field)}: bad version name {version!r} (expected vNNNN)")
        return f"{self.field_path(field)}/versions/{version}"

    def _entries(self, path: str) -> list[str]:
        """Base names under a folder; [] when it does not exist."""
        try:
            return sorted(p.rstrip("/").rsplit("/", 1)[-1] for p in self.fs.ls(path, detail=False))
        except FileNotFoundError:
            return []

    # reading ---------------------------------------------------------------
    def fields(self) -> list[str]:
        """Fields that have a versions/ folder."""
        return [f for f in self._entries(self.root)
                if FIELD_RE.match(f) and self.fs.isdir(f"{self.root}/{f}/versions")]

    def versions(self, field: str) -> list[VersionInfo]:
        """Complete versions (a valid manifest.json), oldest first; `.tmp-*` folders are ignored.

        The full checksum check is load_map's; this reads only each manifest.
        """
        out: list[VersionInfo] = []
        for name in self._entries(f"{self.field_path(field)}/versions"):
            if not VERSION_RE.match(name):
                continue
            path = self.version_path(field, name)
            try:
                m = check_manifest(self.fs.cat_file(f"{path}/{MANIFEST}"), path, field, name)
            except (FileNotFoundError, TamperedVersion, IsADirectoryError, NotADirectoryError):
                continue
            out.append(VersionInfo(name, m["parent"], tuple(m.get("dates", ())), str(m.get("created_utc", "")),
                                   dict(m.get("metrics") or {}), m.get("inputs_sha256")))
        return sorted(out, key=lambda v: int(v.name[1:]))

    def latest(self, field: str) -> str | None:
        """The version LATEST names, or None before the first publish."""
        path = f"{self.field_path(field)}/LATEST"
        try:
            name = bytes(self.fs.cat_file(path)).decode().strip()
        except FileNotFoundError:
            return None
        if not VERSION_RE.match(name):
            raise StoreError(f"{path}: holds {name!r}, not a version name")
        return name

    def next_version(self, field: str) -> str:
        """The name the next publish takes: one past the highest vNNNN folder, complete or not."""
        nums = [int(m.group(1)) for n in self._entries(f"{self.field_path(field)}/versions")
                if (m := VERSION_RE.match(n))]
        return f"v{max(nums, default=0) + 1:04d}"

    # locking ---------------------------------------------------------------
    def lock_path(self, field: str) -> str:
        """The field's lock file (local flock) or lock object (other filesystems)."""
        return f"{self.field_path(field)}/.lock"

    @contextmanager
    def lock(self, field: str, wait_s: float = DEFAULT_WAIT_S) -> Iterator[None]:
        """Hold the field's exclusive lock (StoreLocked after wait_s seconds)."""
        self.fs.makedirs(f"{self.field_path(field)}/versions", exist_ok=True)
        held = (local_lock(self.lock_path(field), wait_s) if self.is_local
                else object_lock(self.fs, self.lock_path(field), wait_s))
        with held:
            yield

    def break_lock(self, field: str) -> None:
        """Remove a stale lock object on a non-local store (a local flock dies with its holder)."""
        if not self.is_local and self.fs.exists(self.lock_path(field)):
            self.fs.rm_file(self.lock_path(field))

    # writing ---------------------------------------------------------------
    def publish(self, field: str, staging_dir: Path, manifest_fields: dict[str, Any] | ManifestFields,
                parent: str | None | Parent = Parent.LATEST, wait_s: float = DEFAULT_WAIT_S) -> str:
        """Publish the staging folder's files as the field's next version; returns its name.

        When manifest_fields carry `inputs_sha256` and LATEST was built from the same inputs, nothing is published
        and LATEST's name is returned: rerunning a refresh with nothing changed adds no duplicate version. The test
        runs under the lock, so two refreshes of the same inputs at once give one version.
        """
        fpath = self.field_path(field)
        fields = parse_fields(manifest_fields, fpath)
        files = staging_files(Path(staging_dir))
        with self.lock(field, wait_s):
            step("locked")
            self._gc_locked(field)
            if fields.inputs_sha256 and (latest := self.latest(field)) is not None:
                same = [v for v in self.versions(field) if v.name == latest and v.inputs_sha256 == fields.inputs_sha256]
                if same:
                    return latest
            if parent is Parent.LATEST:
                parent = self.latest(field)
            elif parent is not None and parent not in {v.name for v in self.versions(field)}:
                raise StoreError(f"{fpath}: parent {parent!r} is not a complete version")
            name = self.next_version(field)
            tmp = f"{fpath}/versions/.tmp-{name}-{uuid.uuid4().hex[:12]}"
            try:
                self.fs.makedirs(tmp, exist_ok=False)
                listed = {rel: copy_in(self.fs, self.is_local, src, f"{tmp}/{rel}") for rel, src in files}
                manifest = build_manifest(fields, field, name, parent, listed)
                write_small(self.fs, self.is_local, f"{tmp}/{MANIFEST}", dump_manifest(manifest))
                step("manifest")
                if self.is_local:
                    for dirpath, _, _ in sorted(os.walk(tmp), reverse=True):
                        fsync_dir(dirpath)
                verify_folder(self.fs, tmp, field, name, self.is_local)
                step("verified")
                self._promote(field, name, tmp, [rel for rel, _ in files])
            except BaseException:
                if self.fs.exists(tmp):
                    self.fs.rm(tmp, recursive=True)
                raise
            step("renamed")
            self._write_latest(field, name)
            step("latest")
        return name

    def rollback(self, field: str, to: str, wait_s: float = DEFAULT_WAIT_S) -> str:
        """Point LATEST at an already published version after verifying it; nothing is deleted."""
        with self.lock(field, wait_s):
            verify_folder(self.fs, self.version_path(field, to), field, to, self.is_local)
            if self.latest(field) != to:
                self._write_latest(field, to)
        return to

    def gc_incomplete(self, field: str, wait_s: float = DEFAULT_WAIT_S) -> list[str]:
        """Remove leftovers of killed publishers (under the lock, so none is in progress)."""
        with self.lock(field, wait_s):
            return self._gc_locked(field)

    def _gc_locked(self, field: str) -> list[str]:
        """Remove `.tmp-*` leftovers (and, off local disk, manifest-less vNNNN); the caller holds the lock."""
        fpath = self.field_path(field)
        doomed = [n for n in self._entries(fpath) if n.startswith("LATEST.tmp-")]
        for name in self._entries(f"{fpath}/versions"):
            incomplete = (not self.is_local and VERSION_RE.match(name)
                          and not self.fs.exists(f"{fpath}/versions/{name}/{MANIFEST}"))
            if name.startswith(".tmp-") or incomplete:
                doomed.append(f"versions/{name}")
        for rel in doomed:
            path = f"{fpath}/{rel}"
            if self.is_local and os.path.isdir(path) and not os.path.islink(path):
                shutil.rmtree(path)
            else:
                self.fs.rm(path, recursive=True)
        return doomed

    def _promote(self, field: str, name: str, tmp: str, rels: list[str]) -> None:
        """Make the verified tmp folder the version folder `name`."""
        final = self.version_path(field, name)
        if self.fs.exists(final):
            raise StoreError(f"{final}: exists already; a published version is never rewritten")
        if self.is_local:
            os.rename(tmp, final)  # atomic: readers see no folder or the whole version
            fsync_dir(final.rsplit("/", 1)[0])
            return
        for rel in [*rels, MANIFEST]:  # manifest.json last: it is what makes the version complete
            self.fs.makedirs(f"{final}/{rel}".rsplit("/", 1)[0], exist_ok=True)
            self.fs.cp_file(f"{tmp}/{rel}", f"{final}/{rel}")
        try:
            verify_folder(self.fs, final, field, name, local=False)
        except TamperedVersion:
            self.fs.rm_file(f"{final}/{MANIFEST}")  # no longer complete, then gone
            self.fs.rm(final, recursive=True)
            raise
        self.fs.rm(tmp, recursive=True)

    def _write_latest(self, field: str, name: str) -> None:
        """Replace LATEST atomically with one line: the version name."""
        fpath = self.field_path(field)
        tmp = f"{fpath}/LATEST.tmp-{uuid.uuid4().hex[:12]}"
        data = f"{name}\n".encode()
        if self.is_local:
            with open(tmp, "xb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            step("latest written")
            os.replace(tmp, f"{fpath}/LATEST")
            fsync_dir(fpath)
        else:
            self.fs.pipe_file(tmp, data)
            self.fs.mv(tmp, f"{fpath}/LATEST")
