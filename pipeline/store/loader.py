"""The robot-facing loader: `load_map(store, field, version)` returns a verified MapVersion.

Every load checks the whole version (verify.py): manifest format, every file's
size and sha256, no missing or extra file, no path leaving the folder. The
MapVersion then reads only files its manifest lists. The check is made once,
at load; a version is immutable, so later reads trust it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, cast

import fsspec

from pipeline.store.errors import StoreError
from pipeline.store.manifest import MANIFEST
from pipeline.store.store import MapStore
from pipeline.store.verify import verify_folder


@dataclass(frozen=True)
class MapVersion:
    """A loaded, verified map version."""

    name: str
    field: str
    path: str  # the version folder, in fs's terms
    fs: fsspec.AbstractFileSystem
    manifest: dict[str, Any]
    is_local: bool

    @property
    def files(self) -> dict[str, dict[str, Any]]:
        """manifest.json's files: {relative path: {sha256, bytes}}."""
        return cast(dict[str, dict[str, Any]], self.manifest["files"])

    @property
    def parent(self) -> str | None:
        return cast(str | None, self.manifest["parent"])

    @property
    def dates(self) -> list[str]:
        return list(self.manifest.get("dates", []))

    def has(self, rel: str) -> bool:
        """Whether the version holds the file rel (relative POSIX path)."""
        return rel in self.files

    def _full(self, rel: str) -> str:
        if rel != MANIFEST and rel not in self.files:
            raise StoreError(f"{self.path}: {rel!r} is not a file of version {self.name}")
        return f"{self.path}/{rel}"

    def open(self, rel: str, mode: str = "rb") -> IO[Any]:
        """Open a file of the version for reading ("rb" or "r")."""
        if mode not in ("rb", "r"):
            raise StoreError(f"{self.path}: {rel}: versions are read-only (mode {mode!r})")
        return cast(IO[Any], self.fs.open(self._full(rel), mode))

    def read_bytes(self, rel: str) -> bytes:
        return bytes(self.fs.cat_file(self._full(rel)))

    def read_text(self, rel: str, encoding: str = "utf-8") -> str:
        return self.read_bytes(rel).decode(encoding)

    def read_json(self, rel: str) -> Any:
        try:
            return json.loads(self.read_bytes(rel))
        except json.JSONDecodeError as exc:
            raise StoreError(f"{self.path}/{rel}: not JSON ({exc})") from exc

    def local_path(self, rel: str) -> Path:
        """The file on local disk (for readers that need a path: rasterio, laspy, pycolmap)."""
        if not self.is_local:
            raise StoreError(f"{self.fs.unstrip_protocol(self.path)}: not on local disk; use .open({rel!r})")
        return Path(self._full(rel))


def load_map(store: str | Path | MapStore, field: str, version: str = "latest") -> MapVersion:
    """Load and verify a version ("latest" = the one LATEST names); TamperedVersion on any mismatch."""
    store = store if isinstance(store, MapStore) else MapStore(store)
    if version == "latest":
        name = store.latest(field)
        if name is None:
            raise StoreError(f"{store.field_path(field)}/LATEST: missing; nothing has been published for {field!r}")
    else:
        name = version
    path = store.version_path(field, name)
    if not store.fs.isdir(path):
        raise StoreError(f"{path}: no version {name} of field {field!r}")
    manifest = verify_folder(store.fs, path, field, name, store.is_local)
    return MapVersion(name, field, path, store.fs, manifest, store.is_local)
