"""Property-based tests (hypothesis) of manifest.json checking (issue 6, "Hardening").

`check_manifest` reads bytes that anyone with write access to the store could
have changed. Whatever they hold, it returns the manifest or raises
`TamperedVersion` (a `StoreError`, a `FarmmapError`) with a one-line message
that names the version folder and manifest.json; never another exception. A
manifest the store builds always passes and reads back equal. Derandomized and
bounded, so CI is reproducible and quick.
"""

from __future__ import annotations

import json
from typing import Any

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from pipeline.errors import FarmmapError
from pipeline.store.errors import StoreError, TamperedVersion
from pipeline.store.manifest import MANIFEST, ManifestFields, build_manifest, check_manifest, check_rel_path, dump_manifest
from json_paths import json_paths  # tests/support

FAST = settings(max_examples=80, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
VERSION_PATH = "/maps/demo/v0003"
FIELD, VERSION = "demo", "v0003"

SHA = st.text("0123456789abcdef", min_size=64, max_size=64)
# names the store writes: any printable text (check_rel_path refuses control and other non-printable characters)
REL = st.lists(st.text(st.characters(blacklist_categories=["Cs", "Cc", "Cf", "Co", "Cn", "Zl", "Zp", "Zs"],
                                     blacklist_characters="/\\"), min_size=1, max_size=6),
               min_size=1, max_size=3).map("/".join).filter(lambda r: all(p not in (".", "..") for p in r.split("/")))
JSON_SCALARS = st.one_of(st.none(), st.booleans(), st.integers(min_value=-(2**70), max_value=2**70), st.floats(), st.text(max_size=10))
JSON_VALUES = st.recursive(JSON_SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                                 st.dictionaries(st.text(max_size=8), inner, max_size=4)), max_leaves=10)


@st.composite
def manifests(draw: st.DrawFn) -> dict[str, Any]:
    """A manifest as the store builds it."""
    fields = ManifestFields(
        dates=draw(st.lists(st.dates().map(str), max_size=3)),
        origin={"lat": draw(st.floats(-90, 90)), "lon": draw(st.floats(-180, 180)), "alt": draw(st.floats(-500, 9000))},
        utm_epsg=draw(st.integers(32601, 32760)),
        config_sha256=draw(SHA),
        code_version="0.3.0+gabc",
        metrics=draw(st.dictionaries(st.text(max_size=8), st.floats(allow_nan=False), max_size=3)),
        created_utc="2026-12-14T12:00:00Z",
    )
    files = draw(st.dictionaries(REL.filter(lambda r: r != MANIFEST),
                                 st.fixed_dictionaries({"sha256": SHA, "bytes": st.integers(0, 2**40)}), max_size=4))
    parent = draw(st.one_of(st.none(), st.just("v0002")))
    return build_manifest(fields, FIELD, VERSION, parent, files)


def check(raw: bytes) -> dict[str, Any] | None:
    """check_manifest(raw); None and a checked message on TamperedVersion; anything else escapes."""
    try:
        return check_manifest(raw, VERSION_PATH, FIELD, VERSION)
    except TamperedVersion as exc:
        text = str(exc)
        assert "\n" not in text and "\r" not in text, f"not one line: {text!r}"
        assert text.startswith(f"{VERSION_PATH}: "), text
        assert exc.version_path == VERSION_PATH
        return None


@FAST
@given(manifest=manifests())
def test_built_manifests_pass_and_read_back(manifest: dict[str, Any]) -> None:
    assert check(dump_manifest(manifest)) == json.loads(json.dumps(manifest))




@FAST
@given(manifest=manifests(), data=st.data())
def test_mutated_manifest_values(manifest: dict[str, Any], data: st.DataObject) -> None:
    """Random values at random places, deleted and added keys, odd file paths: only TamperedVersion."""
    for _ in range(data.draw(st.integers(1, 3))):
        target = data.draw(st.sampled_from(json_paths(manifest)))
        if not target:
            manifest = data.draw(JSON_VALUES)
            break
        parent = manifest
        for step in target[:-1]:
            parent = parent[step]
        op = data.draw(st.sampled_from(["replace", "replace", "delete", "add", "add-file"]))
        if op == "replace":
            parent[target[-1]] = data.draw(JSON_VALUES)
        elif op == "delete":
            del parent[target[-1]]
        elif op == "add" and isinstance(parent, dict):
            parent[data.draw(st.text(max_size=8))] = data.draw(JSON_VALUES)
        elif op == "add-file" and isinstance(manifest, dict) and isinstance(manifest.get("files"), dict):
            rel = data.draw(st.one_of(REL, st.text(max_size=12), st.sampled_from(["../x", "/etc/passwd", "a/../b", "C:x", "a\\b", "a//b", MANIFEST, ""])))
            manifest["files"][rel] = data.draw(st.one_of(JSON_VALUES, st.fixed_dictionaries({"sha256": SHA, "bytes": st.integers(-2, 2**70)})))
    raw = json.dumps(manifest, indent=data.draw(st.sampled_from([None, 2])), ensure_ascii=data.draw(st.booleans())).encode("utf-8", "surrogatepass")
    check(raw)


@FAST
@given(manifest=manifests(), data=st.data())
def test_mutated_manifest_bytes(manifest: dict[str, Any], data: st.DataObject) -> None:
    """Truncated, flipped or spliced bytes of a good manifest."""
    raw = bytearray(dump_manifest(manifest))
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, max(0, len(raw) - 1)))
        op = data.draw(st.sampled_from(["flip", "truncate", "insert", "delete"]))
        if op == "flip" and raw:
            raw[i] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "truncate":
            del raw[i:]
        elif op == "insert":
            raw[i:i] = data.draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del raw[i:i + data.draw(st.integers(1, 8))]
    check(bytes(raw))


@FAST
@given(raw=st.one_of(st.binary(max_size=300), st.text(max_size=300).map(lambda s: s.encode("utf-8", "surrogatepass")),
                     JSON_VALUES.map(lambda v: json.dumps(v).encode())))
@example(raw=b"[" * 100_000).via("deep nesting")
@example(raw=b'{"format": ' + b"1" * 5000 + b"}").via("integer over Python's 4300-digit limit")
@example(raw='{"a": "\ud800"}'.encode("utf-8", "surrogatepass")).via("lone surrogate")
@example(raw=json.dumps({"format": "farmmap-map/1", "field": FIELD, "version": VERSION, "files": {"../x\nforged line": {}}}).encode())
def test_arbitrary_bytes_as_manifest(raw: bytes) -> None:
    check(raw)


@FAST
@given(rel=st.text(max_size=20))
@example(rel="../\n")
def test_rel_path_check_only_raises_tampered_version(rel: str) -> None:
    try:
        check_rel_path(rel, VERSION_PATH)
    except TamperedVersion as exc:
        assert "\n" not in str(exc) and "\r" not in str(exc)
    else:
        parts = rel.split("/")
        assert rel and ".." not in parts and "." not in parts and "" not in parts and not rel.startswith("/")


def test_store_errors_are_project_errors() -> None:
    assert issubclass(TamperedVersion, StoreError) and issubclass(StoreError, FarmmapError)
