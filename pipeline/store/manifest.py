"""manifest.json of a map version (MAP_FORMAT.md): building, checking, hashing.

The store owns `format`, `field`, `version`, `parent` and `files`; the caller
gives the rest (`ManifestFields`: dates, origin, utm_epsg, config_sha256,
code_version, metrics, optionally created_utc). A manifest path is always a
relative POSIX path inside the version folder; `check_rel_path` is the one
place that decides what "inside" means.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Iterable
from datetime import datetime, timezone
from typing import IO, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from pipeline.store.errors import StoreError, TamperedVersion

FORMAT = "farmmap-map/1"
MANIFEST = "manifest.json"
CHUNK = 1 << 20
_SHA256 = re.compile(r"^[0-9a-f]{64}$")


class Origin(BaseModel):
    """The field origin (WGS84) that the version's ENU frame is anchored at."""

    model_config = ConfigDict(extra="forbid")
    lat: float = Field(description="Latitude of the field origin, degrees.")
    lon: float = Field(description="Longitude of the field origin, degrees.")
    alt: float = Field(description="Ellipsoidal height of the field origin, metres.")


class ManifestFields(BaseModel):
    """What the caller of `MapStore.publish` puts into manifest.json (the store adds the rest)."""

    model_config = ConfigDict(extra="forbid")
    dates: list[str] = Field(description="Survey dates (YYYY-MM-DD) merged into this version, oldest first.")
    origin: Origin = Field(description="Field origin of the ENU frame.")
    utm_epsg: int = Field(description="EPSG code of the field's UTM zone (GeoTIFF/LAZ outputs).")
    config_sha256: str = Field(description="sha256 of the resolved config that built the version.")
    code_version: str = Field(description="farmmap version that built the version, e.g. 0.3.0+g1a2b3c4.")
    metrics: dict[str, Any] = Field(default_factory=dict, description="Summary figures of metrics.json.")
    created_utc: str | None = Field(default=None, description="ISO time with Z; the store's clock when omitted.")
    inputs_sha256: str | None = Field(
        default=None, description="Hash of the stage results and config the version was built from: publishing the same "
        "inputs again returns the existing version instead of a duplicate.")


def utc_now() -> str:
    """Now as MAP_FORMAT.md writes it: 2026-12-14T12:00:00Z."""
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def parse_fields(manifest_fields: dict[str, Any] | ManifestFields, where: str) -> ManifestFields:
    """Validate the caller's manifest fields; StoreError names the bad key."""
    if isinstance(manifest_fields, ManifestFields):
        return manifest_fields
    try:
        return ManifestFields.model_validate(manifest_fields)
    except ValidationError as exc:
        bad = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors())
        raise StoreError(f"{where}: manifest_fields: {bad}") from exc


def build_manifest(
    fields: ManifestFields, field: str, version: str, parent: str | None, files: dict[str, dict[str, Any]]
) -> dict[str, Any]:
    """The manifest dict, keys in MAP_FORMAT.md's order."""
    return {
        "format": FORMAT,
        "field": field,
        "version": version,
        "parent": parent,
        "dates": list(fields.dates),
        "created_utc": fields.created_utc or utc_now(),
        "origin": fields.origin.model_dump(),
        "utm_epsg": fields.utm_epsg,
        "config_sha256": fields.config_sha256,
        "code_version": fields.code_version,
        "files": {k: files[k] for k in sorted(files)},
        "metrics": fields.metrics,
        **({"inputs_sha256": fields.inputs_sha256} if fields.inputs_sha256 else {}),
    }


def dump_manifest(manifest: dict[str, Any]) -> bytes:
    """manifest.json bytes (indented, trailing newline)."""
    return (json.dumps(manifest, indent=2) + "\n").encode()


def sha256_of(stream: IO[bytes]) -> tuple[str, int]:
    """(hex sha256, bytes) of everything left in a binary stream."""
    digest, size = hashlib.sha256(), 0
    while chunk := stream.read(CHUNK):
        digest.update(chunk)
        size += len(chunk)
    return digest.hexdigest(), size


def check_rel_path(rel: str, version_path: str) -> None:
    """Refuse a manifest path that is absolute, empty, not normalised or leaves the folder."""
    parts = rel.split("/")
    shown = rel if rel.isprintable() else repr(rel)  # the message stays one line: a name may hold a newline
    if (
        not rel
        or rel.startswith(("/", "\\"))
        or "\\" in rel
        or re.match(r"^[A-Za-z]:", rel)
        or any(p in ("", ".", "..") for p in parts)
        or "\x00" in rel
    ):
        raise TamperedVersion(version_path, shown, "path is absolute or leaves the version folder")
    if not rel.isprintable():  # control characters: no file the store writes has them, and messages stay one line
        raise TamperedVersion(version_path, shown, "path holds control characters")
    if rel == MANIFEST:
        raise TamperedVersion(version_path, rel, "manifest.json lists itself")


def check_manifest(raw: bytes, version_path: str, field: str, version: str) -> dict[str, Any]:
    """Parse and check manifest.json; TamperedVersion(manifest.json) on any problem."""

    def bad(reason: str) -> TamperedVersion:
        return TamperedVersion(version_path, MANIFEST, reason)

    try:
        manifest = json.loads(raw)
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, UnicodeDecodeError, a 4300+ digit int; too deep
        raise bad(f"not JSON ({exc})") from exc
    if not isinstance(manifest, dict):
        raise bad("not a JSON object")
    if manifest.get("format") != FORMAT:
        raise bad(f"format is {manifest.get('format')!r}, expected {FORMAT!r}")
    if manifest.get("field") != field or manifest.get("version") != version:
        raise bad(f"names field {manifest.get('field')!r} version {manifest.get('version')!r}, "
                  f"but lies at {field}/{version}")
    parent = manifest.get("parent")
    if parent is not None and not isinstance(parent, str):
        raise bad("parent is neither a version name nor null")
    files = manifest.get("files")
    if not isinstance(files, dict):
        raise bad("files is not an object")
    for rel, entry in files.items():
        check_rel_path(rel, version_path)
        if (not isinstance(entry, dict) or not isinstance(entry.get("sha256"), str)
                or not _SHA256.match(entry["sha256"]) or not isinstance(entry.get("bytes"), int)
                or isinstance(entry.get("bytes"), bool) or entry["bytes"] < 0):
            raise bad(f"files[{rel!r}] is not {{sha256: 64 hex digits, bytes: int >= 0}}")
    return manifest


def extra_and_missing(listed: Iterable[str], present: Iterable[str]) -> tuple[list[str], list[str]]:
    """(files present but not listed, files listed but not present), manifest.json aside."""
    listed_set, present_set = set(listed), set(present) - {MANIFEST}
    return sorted(present_set - listed_set), sorted(listed_set - present_set)
