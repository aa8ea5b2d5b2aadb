"""Publishing, listing, loading, rolling back: on local disk and on fsspec memory://."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path

import pytest
from store_helpers import manifest_fields, staging_content, write_staging

from pipeline.store import FORMAT, MapStore, StoreError, StoreLocked, TamperedVersion, load_map

Stage = Callable[[str], tuple[Path, dict[str, bytes]]]


def _publish3(store: MapStore, stage: Stage) -> list[dict[str, bytes]]:
    contents = []
    for tag in ("a", "b", "c"):
        folder, content = stage(tag)
        contents.append(content)
        store.publish("demo", folder, manifest_fields(tag))
    return contents


def test_three_versions_lineage_latest_and_manifest(store: MapStore, stage: Stage) -> None:
    assert store.latest("demo") is None and store.versions("demo") == [] and store.next_version("demo") == "v0001"
    names = []
    for tag in ("a", "b", "c"):
        folder, content = stage(tag)
        names.append(store.publish("demo", folder, manifest_fields(tag)))
        assert store.latest("demo") == names[-1]
        v = load_map(store, "demo")
        assert v.name == names[-1]
        assert v.manifest["format"] == FORMAT and v.manifest["field"] == "demo"
        assert set(v.files) == set(content)  # every file, manifest.json aside
        for rel, data in content.items():
            assert v.files[rel] == {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
            assert v.read_bytes(rel) == data
        assert v.manifest["metrics"] == {"tag": tag} and v.read_json("metrics.json") == {"tag": tag}
    assert names == ["v0001", "v0002", "v0003"]
    infos = store.versions("demo")
    assert [i.name for i in infos] == names
    assert [i.parent for i in infos] == [None, "v0001", "v0002"]
    assert infos[0].dates == ("2018-05-04",) and infos[0].created_utc.endswith("Z")
    assert store.next_version("demo") == "v0004" and store.fields() == ["demo"]
    named = load_map(store, "demo", "v0002")
    assert named.parent == "v0001" and named.manifest["code_version"] == "0.1.0+b"
    with named.open("plants.csv", "r") as f:
        assert f.readline().startswith("plant_id,")
    latest_text = store.fs.cat_file(f"{store.field_path('demo')}/LATEST").decode()
    assert latest_text == "v0003\n"


def test_published_versions_are_never_rewritten(store: MapStore, stage: Stage) -> None:
    folder, _ = stage("a")
    store.publish("demo", folder, manifest_fields("a"))
    vdir = store.version_path("demo", "v0001")
    before = {p: store.fs.cat_file(p) for p in store.fs.find(vdir)}
    for tag in ("b", "c"):
        store.publish("demo", stage(tag)[0], manifest_fields(tag))
    assert {p: store.fs.cat_file(p) for p in store.fs.find(vdir)} == before
    load_map(store, "demo", "v0001")


def test_rollback_moves_latest_only(store: MapStore, stage: Stage) -> None:
    _publish3(store, stage)
    assert store.rollback("demo", "v0001") == "v0001"
    assert store.latest("demo") == "v0001" and load_map(store, "demo").name == "v0001"
    assert [v.name for v in store.versions("demo")] == ["v0001", "v0002", "v0003"]
    # the next refresh builds on what robots run now, and takes a fresh name
    assert store.publish("demo", stage("d")[0], manifest_fields("d")) == "v0004"
    assert load_map(store, "demo").parent == "v0001"
    assert store.rollback("demo", "v0003") == "v0003"  # undoing a rollback is allowed too
    with pytest.raises(StoreError, match="v0009"):
        store.rollback("demo", "v0009")
    with pytest.raises(StoreError, match="bad version name"):
        store.rollback("demo", "../v0001")


def test_explicit_parent_and_bad_inputs(store: MapStore, stage: Stage, tmp_path: Path) -> None:
    _publish3(store, stage)
    assert store.publish("demo", stage("p")[0], manifest_fields("p"), parent="v0001") == "v0004"
    assert store.versions("demo")[-1].parent == "v0001"
    assert store.publish("demo", stage("q")[0], manifest_fields("q"), parent=None) == "v0005"
    assert store.versions("demo")[-1].parent is None
    with pytest.raises(StoreError, match="parent 'v0042'"):
        store.publish("demo", stage("r")[0], manifest_fields("r"), parent="v0042")
    with pytest.raises(StoreError, match="utm_epsg"):
        store.publish("demo", stage("s")[0], {**manifest_fields("s"), "utm_epsg": "zone 16"})
    with pytest.raises(StoreError, match="files"):
        store.publish("demo", stage("s")[0], {**manifest_fields("s"), "files": {}})
    bad = write_staging(tmp_path / "with-manifest", {"manifest.json": b"{}"})
    with pytest.raises(StoreError, match="manifest.json"):
        store.publish("demo", bad, manifest_fields("x"))
    with pytest.raises(StoreError, match="does not exist"):
        store.publish("demo", tmp_path / "nowhere", manifest_fields("x"))
    with pytest.raises(StoreError, match="bad field name"):
        store.publish("../etc", stage("t")[0], manifest_fields("t"))
    assert [v.name for v in store.versions("demo")] == [f"v000{i}" for i in range(1, 6)]
    with pytest.raises(StoreError, match="nothing has been published"):
        load_map(store, "other")


def test_any_subset_of_files_and_an_empty_version(store: MapStore, tmp_path: Path) -> None:
    only = write_staging(tmp_path / "only", {"plants.csv": b"plant_id,x,y,radius_m,height_m\n"})
    empty = tmp_path / "empty"
    empty.mkdir()
    assert store.publish("f2", only, manifest_fields()) == "v0001"
    assert store.publish("f2", empty, manifest_fields()) == "v0002"
    assert set(load_map(store, "f2", "v0001").files) == {"plants.csv"}
    assert load_map(store, "f2").files == {}


def test_gc_incomplete_and_next_version(store: MapStore, stage: Stage) -> None:
    store.publish("demo", stage("a")[0], manifest_fields("a"))
    fpath = store.field_path("demo")
    store.fs.makedirs(f"{fpath}/versions/.tmp-v0002-dead", exist_ok=True)
    store.fs.pipe_file(f"{fpath}/versions/.tmp-v0002-dead/plants.csv", b"half")
    store.fs.pipe_file(f"{fpath}/LATEST.tmp-dead", b"v0002\n")
    assert [v.name for v in store.versions("demo")] == ["v0001"]
    assert store.next_version("demo") == "v0002"
    assert sorted(store.gc_incomplete("demo")) == ["LATEST.tmp-dead", "versions/.tmp-v0002-dead"]
    assert not store.fs.exists(f"{fpath}/versions/.tmp-v0002-dead")
    assert store.gc_incomplete("demo") == []
    assert store.publish("demo", stage("b")[0], manifest_fields("b")) == "v0002"
    assert load_map(store, "demo").name == "v0002"


def test_object_store_counts_a_version_only_with_its_manifest(stage: Stage) -> None:
    """A kill in the middle of the copy to the final name leaves a manifest-less vNNNN on object stores."""
    store = MapStore("memory://maps-partial")
    try:
        store.publish("demo", stage("a")[0], manifest_fields("a"))
        store.fs.makedirs(f"{store.field_path('demo')}/versions/v0002", exist_ok=True)
        store.fs.pipe_file(f"{store.field_path('demo')}/versions/v0002/plants.csv", b"partial copy")
        assert [v.name for v in store.versions("demo")] == ["v0001"]
        assert load_map(store, "demo").name == "v0001"
        assert store.gc_incomplete("demo") == ["versions/v0002"]
        assert store.publish("demo", stage("b")[0], manifest_fields("b")) == "v0002"
        load_map(store, "demo", "v0002")
    finally:
        store.fs.rm(store.root, recursive=True)


def test_local_store_url_forms_and_local_path(tmp_path: Path, stage: Stage) -> None:
    folder, content = stage("a")
    MapStore(f"file://{tmp_path}/maps").publish("demo", folder, manifest_fields("a"))
    v = load_map(str(tmp_path / "maps"), "demo")
    assert v.local_path("plants.csv").read_bytes() == content["plants.csv"]
    with pytest.raises(StoreError, match="not a file of version"):
        v.read_text("../LATEST")
    with pytest.raises(StoreError, match="read-only"):
        v.open("plants.csv", "wb")
    assert (v.local_path("plants.csv").stat().st_mode & 0o222) == 0  # published files are read-only
    mem = MapStore("memory://maps-lp")
    try:
        mem.publish("demo", folder, manifest_fields("a"))
        with pytest.raises(StoreError, match="not on local disk"):
            load_map(mem, "demo").local_path("plants.csv")
    finally:
        mem.fs.rm(mem.root, recursive=True)


def test_staging_file_symlink_is_copied_folder_symlink_refused(local_store: MapStore, tmp_path: Path) -> None:
    outside = write_staging(tmp_path / "work", staging_content("w"))
    staging = tmp_path / "staging"
    staging.mkdir()
    (staging / "plants.csv").symlink_to(outside / "plants.csv")
    local_store.publish("demo", staging, manifest_fields())
    v = load_map(local_store, "demo")
    assert not v.local_path("plants.csv").is_symlink()
    (staging / "tiles").symlink_to(outside / "tiles")
    with pytest.raises(StoreError, match="symlinked folder"):
        local_store.publish("demo", staging, manifest_fields())


def test_a_held_lock_makes_publish_wait_then_fail_cleanly(store: MapStore, stage: Stage) -> None:
    folder, _ = stage("a")
    with store.lock("demo"):
        with pytest.raises(StoreLocked, match=rf"demo/\.lock: the field is locked by pid {os.getpid()}") as info:
            store.publish("demo", folder, manifest_fields("a"), wait_s=0.1)
        assert info.value.waited_s >= 0.1
        with pytest.raises(StoreLocked):
            store.gc_incomplete("demo", wait_s=0.0)
    assert store.versions("demo") == [] and store.latest("demo") is None
    assert store.publish("demo", folder, manifest_fields("a"), wait_s=0.1) == "v0001"


def test_a_stale_lock_object_on_an_object_store_names_its_holder(stage: Stage) -> None:
    store = MapStore("memory://maps-stale")
    try:
        store.fs.pipe_file(store.lock_path("demo"), b"pid 4242 on robot-shed since 2026-01-01T00:00:00Z\n")
        with pytest.raises(StoreLocked, match="pid 4242 on robot-shed"):
            store.publish("demo", stage("a")[0], manifest_fields("a"), wait_s=0.05)
        store.break_lock("demo")
        assert store.publish("demo", stage("a")[0], manifest_fields("a"), wait_s=0.05) == "v0001"
        assert not store.fs.exists(store.lock_path("demo"))
    finally:
        store.fs.rm(store.root, recursive=True)


def test_object_store_copy_is_verified_before_latest_moves(stage: Stage, monkeypatch: pytest.MonkeyPatch) -> None:
    store = MapStore("memory://maps-badcopy")
    try:
        store.publish("demo", stage("a")[0], manifest_fields("a"))
        real_cp = store.fs.cp_file

        def corrupting_cp(src: str, dst: str, **kw: object) -> None:
            real_cp(src, dst)
            if dst.endswith("plants.csv"):
                store.fs.pipe_file(dst, b"bit rot")

        monkeypatch.setattr(store.fs, "cp_file", corrupting_cp)
        with pytest.raises(TamperedVersion, match="plants.csv"):
            store.publish("demo", stage("b")[0], manifest_fields("b"))
        monkeypatch.undo()
        assert [v.name for v in store.versions("demo")] == ["v0001"] and store.latest("demo") == "v0001"
        assert not store.fs.exists(store.version_path("demo", "v0002"))
        assert store.publish("demo", stage("b")[0], manifest_fields("b")) == "v0002"
    finally:
        store.fs.rm(store.root, recursive=True)


def test_the_same_inputs_publish_no_duplicate_version(store: MapStore, stage: Stage) -> None:
    same = {**manifest_fields("a"), "inputs_sha256": "1" * 64}
    assert store.publish("demo", stage("a")[0], same) == "v0001"
    assert store.publish("demo", stage("a")[0], same) == "v0001"  # a rerun with nothing changed
    assert [v.name for v in store.versions("demo")] == ["v0001"]
    assert store.versions("demo")[0].inputs_sha256 == "1" * 64
    assert load_map(store, "demo").manifest["inputs_sha256"] == "1" * 64
    changed = {**manifest_fields("b"), "inputs_sha256": "2" * 64}
    assert store.publish("demo", stage("b")[0], changed) == "v0002"
    store.rollback("demo", "v0001")  # LATEST is v0001 again: its inputs are the same, so no new version
    assert store.publish("demo", stage("a")[0], same) == "v0001"
    assert store.publish("demo", stage("b")[0], changed) == "v0003"  # not LATEST's inputs: a new version
    assert store.publish("demo", stage("c")[0], manifest_fields("c")) == "v0004"  # no hash: always a new version
