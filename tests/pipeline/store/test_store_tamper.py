"""The loader refuses any version that does not match its manifest, naming the file."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import pytest
from store_helpers import manifest_fields

from pipeline.store import MapStore, TamperedVersion, load_map

Stage = Callable[[str], tuple[Path, dict[str, bytes]]]


def _published(store: MapStore, stage: Stage) -> str:
    store.publish("demo", stage("a")[0], manifest_fields("a"))
    store.publish("demo", stage("b")[0], manifest_fields("b"))
    return store.version_path("demo", "v0002")


def _rewrite(store: MapStore, path: str, data: bytes) -> None:
    if store.is_local and os.path.exists(path):
        os.chmod(path, 0o644)  # published files are read-only
    store.fs.pipe_file(path, data)


def _edit_manifest(store: MapStore, vdir: str, edit: Callable[[dict], None]) -> None:
    manifest = json.loads(store.fs.cat_file(f"{vdir}/manifest.json"))
    edit(manifest)
    _rewrite(store, f"{vdir}/manifest.json", json.dumps(manifest).encode())


def _refused(store: MapStore, file: str, match: str) -> None:
    with pytest.raises(TamperedVersion, match=match) as info:
        load_map(store, "demo")
    assert info.value.file == file
    assert file in str(info.value)


def test_one_changed_byte_is_refused(store: MapStore, stage: Stage) -> None:
    vdir = _published(store, stage)
    rel = "tiles/node1/blob1.bin"
    data = bytearray(store.fs.cat_file(f"{vdir}/{rel}"))
    data[len(data) // 2] ^= 0x01
    _rewrite(store, f"{vdir}/{rel}", bytes(data))
    _refused(store, rel, "sha256")
    load_map(store, "demo", "v0001")  # the other version is untouched


def test_changed_size_extra_and_missing_files_are_refused(store: MapStore, stage: Stage) -> None:
    vdir = _published(store, stage)
    _rewrite(store, f"{vdir}/plants.csv", store.fs.cat_file(f"{vdir}/plants.csv") + b"p9,1,1,1,1,,\n")
    _refused(store, "plants.csv", "bytes")
    vdir = store.version_path("demo", "v0001")
    store.rollback("demo", "v0001")
    store.fs.pipe_file(f"{vdir}/grid/extra.json", b"{}")
    _refused(store, "grid/extra.json", "not listed")
    store.fs.rm_file(f"{vdir}/grid/extra.json")
    load_map(store, "demo")
    if store.is_local:
        os.chmod(vdir, 0o755)
    store.fs.rm_file(f"{vdir}/metrics.json")
    _refused(store, "metrics.json", "missing")


@pytest.mark.parametrize("bad", ["../x", "/etc/passwd", "grid/../../LATEST", "./plants.csv", "a//b", "C:/x"])
def test_manifest_paths_leaving_the_folder_are_refused(store: MapStore, stage: Stage, bad: str) -> None:
    vdir = _published(store, stage)
    _edit_manifest(store, vdir, lambda m: m["files"].update({bad: {"sha256": "0" * 64, "bytes": 0}}))
    _refused(store, bad, "leaves the version folder")


@pytest.mark.parametrize("bad", ["grid/a\nb.json", "x\x1b[2J"])
def test_manifest_paths_with_control_characters_are_refused_in_one_line(store: MapStore, stage: Stage, bad: str) -> None:
    vdir = _published(store, stage)
    _edit_manifest(store, vdir, lambda m: m["files"].update({bad: {"sha256": "0" * 64, "bytes": 0}}))
    with pytest.raises(TamperedVersion, match="control characters") as info:
        load_map(store, "demo")
    assert "\n" not in str(info.value) and repr(bad) in str(info.value)


def test_bad_manifests_are_refused(store: MapStore, stage: Stage) -> None:
    vdir = _published(store, stage)
    _edit_manifest(store, vdir, lambda m: m.update(format="farmmap-map/2"))
    _refused(store, "manifest.json", "format")
    _edit_manifest(store, vdir, lambda m: m.update(format="farmmap-map/1", version="v0001"))
    _refused(store, "manifest.json", "lies at demo/v0002")
    _edit_manifest(store, vdir, lambda m: m.update(version="v0002", files={"plants.csv": {"sha256": "x"}}))
    _refused(store, "manifest.json", "64 hex")
    _rewrite(store, f"{vdir}/manifest.json", b"{not json")
    _refused(store, "manifest.json", "not JSON")
    assert [v.name for v in store.versions("demo")] == ["v0001"]  # a broken version is not listed


def test_symlinks_are_refused(local_store: MapStore, stage: Stage, tmp_path: Path) -> None:
    vdir = Path(_published(local_store, stage))
    secret = tmp_path / "secret"
    secret.write_bytes((vdir / "plants.csv").read_bytes())  # same bytes: only the link gives it away
    os.chmod(vdir, 0o755)
    os.chmod(vdir / "plants.csv", 0o644)
    (vdir / "plants.csv").unlink()
    (vdir / "plants.csv").symlink_to(secret)
    _refused(local_store, "plants.csv", "symbolic link")
    (vdir / "plants.csv").unlink()
    (vdir / "plants.csv").write_bytes(secret.read_bytes())
    load_map(local_store, "demo")
    outside = tmp_path / "outside-grid"
    (vdir / "grid").rename(outside)
    (vdir / "grid").symlink_to(outside, target_is_directory=True)
    _refused(local_store, "grid", "symbolic link")


def test_a_symlinked_version_folder_is_refused(local_store: MapStore, stage: Stage, tmp_path: Path) -> None:
    vdir = Path(_published(local_store, stage))
    vdir.rename(tmp_path / "elsewhere")
    vdir.symlink_to(tmp_path / "elsewhere", target_is_directory=True)
    _refused(local_store, ".", "symbolic link")
