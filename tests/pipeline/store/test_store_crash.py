"""Killed publishers and concurrent refreshes, with real processes (multiprocessing 'forkserver').

Each child publishes with a test-only step hook (pipeline.store.files.step_hook)
that reports every step through a pipe and sleeps a few ms after it, so that
SIGKILLs at stratified random delays land all over the publish: before the
lock, mid-copy, after the manifest, between the rename and LATEST, after LATEST.
"""

from __future__ import annotations

import hashlib
import multiprocessing as mp
from multiprocessing import forkserver
import os
import random
import signal
import time
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import pytest
from store_helpers import child_publish, manifest_fields, staging_content, write_staging

from pipeline.store import MapStore, load_map

KILLS = 50
STEP_SLEEP_S = 0.004
FIELD = "demo"
# the steps a publish reports (pipeline.store.files.step), in order; "copied" once per file
PHASES = ("start", "locked", "copied", "manifest", "verified", "renamed", "latest written", "latest")

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs POSIX signals")


@pytest.fixture(scope="module")
def ctx() -> Any:
    """A forkserver context whose server has imported the store, so a child starts in milliseconds."""
    context = mp.get_context("forkserver")
    context.set_forkserver_preload(["store_helpers"])
    # Python 3.11's forkserver ignores the parent's sys.path when preloading: hand it over by PYTHONPATH.
    saved = os.environ.get("PYTHONPATH")
    here, repo = Path(__file__).resolve().parent, Path(__file__).resolve().parents[3]
    os.environ["PYTHONPATH"] = os.pathsep.join([str(here), str(repo)] + ([saved] if saved else []))
    try:
        forkserver.ensure_running()
    finally:
        if saved is None:
            del os.environ["PYTHONPATH"]
        else:
            os.environ["PYTHONPATH"] = saved
    return context


def _start(ctx: Any, store: MapStore, staging: Path, tag: str, sleep_s: float,
           wait_s: float = 30.0) -> tuple[Any, Connection]:
    reader, writer = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=child_publish, daemon=True,
                       args=(store.root, FIELD, str(staging), tag, sleep_s, wait_s, writer))
    proc.start()
    writer.close()
    return proc, reader


def _drain(reader: Connection) -> list[tuple[Any, ...]]:
    """Every message the child got out before it ended (or was killed)."""
    msgs: list[tuple[Any, ...]] = []
    try:
        while reader.poll(0):
            msgs.append(reader.recv())
    except Exception:  # EOF, or a message cut short by the kill that does not unpickle
        pass
    return msgs


def _expected(tag: str, n_files: int, file_bytes: int) -> dict[str, dict[str, Any]]:
    return {rel: {"sha256": hashlib.sha256(d).hexdigest(), "bytes": len(d)}
            for rel, d in staging_content(tag, n_files, file_bytes).items()}


def _check_store(store: MapStore, expected: dict[str, dict[str, dict[str, Any]]]) -> list[str]:
    """Only complete versions are visible, each loads and holds exactly its own staging content."""
    vroot = f"{store.root}/{FIELD}/versions"
    visible = sorted(n for n in os.listdir(vroot) if not n.startswith(".tmp-"))
    names = [v.name for v in store.versions(FIELD)]
    assert names == visible, f"visible folders {visible} but complete versions {names}"
    for info in store.versions(FIELD):
        v = load_map(store, FIELD, info.name)
        assert v.files == expected[v.manifest["metrics"]["tag"]], f"{info.name} mixes files"
        assert info.parent is None or info.parent in names[: names.index(info.name)]
    latest = load_map(store, FIELD)
    assert latest.name in names
    return names


def _until_step(reader: Connection, phase: str, nth: int) -> list[tuple[Any, ...]]:
    """Messages up to the nth (0-based) step whose name starts with phase ("start": none)."""
    msgs: list[tuple[Any, ...]] = []
    seen = 0
    while phase != "start":
        assert reader.poll(20), f"child never reached {phase}"
        msgs.append(reader.recv())
        if msgs[-1][0] == "step" and msgs[-1][1].startswith(phase):
            if seen == nth:
                break
            seen += 1
    return msgs


def _outcome(store: MapStore, tag: str, before: str | None, names: list[str], leftovers: list[str]) -> str:
    if store.latest(FIELD) != before:
        return "latest moved"
    if names and load_map(store, FIELD, names[-1]).manifest["metrics"]["tag"] == tag:
        return "visible, LATEST not yet moved"
    return "tmp left" if leftovers else "nothing written"


def test_killed_publisher_never_leaves_a_broken_store(ctx: Any, tmp_path: Path) -> None:
    """KILLS publishers SIGKILLed at random moments: half at stratified random delays over the
    whole publish (so kills land mid-write, mid-fsync, mid-rename), half a random fraction of a
    step after a chosen step, cycling through every phase (so each phase is hit whatever the
    machine's speed)."""
    rng = random.Random(5)
    n_files, file_bytes = 6, 16 * 1024
    store = MapStore(tmp_path / "maps")
    tags = ["base", "calib"] + [f"k{i}" for i in range(KILLS)]
    expected = {tag: _expected(tag, n_files, file_bytes) for tag in tags}
    stagings = {tag: write_staging(tmp_path / f"s-{tag}", staging_content(tag, n_files, file_bytes)) for tag in tags}
    store.publish(FIELD, stagings["base"], manifest_fields("base"))
    durations = []
    for _ in range(3):  # an unkilled publish, three times: the slowest sets the kill window
        proc, reader = _start(ctx, store, stagings["calib"], "calib", STEP_SLEEP_S)
        proc.join(30)
        msgs = _drain(reader)
        assert msgs[-1][0] == "done", msgs
        durations.append(msgs[-1][2] - msgs[0][2])
    window = 1.5 * max(durations)
    outcomes: dict[str, int] = {}
    started = time.monotonic()
    for i in range(KILLS):
        tag, before = f"k{i}", store.latest(FIELD)
        proc, reader = _start(ctx, store, stagings[tag], tag, STEP_SLEEP_S)
        assert reader.poll(20), "child did not start"
        msgs = [reader.recv()]
        if i % 2 == 0:
            time.sleep((i // 2 + rng.random()) / (KILLS // 2) * window)
        else:
            phase = PHASES[(i // 2) % len(PHASES)]
            msgs += _until_step(reader, phase, rng.randrange(n_files + 3) if phase == "copied" else 0)
            time.sleep(rng.random() * STEP_SLEEP_S)
        proc.kill()  # SIGKILL (a no-op if it has finished)
        proc.join(10)
        steps = [m[1] for m in [*msgs, *_drain(reader)] if m[0] == "step"]
        names = _check_store(store, expected)
        leftovers = [n for n in os.listdir(f"{store.root}/{FIELD}/versions") if n.startswith(".tmp-")]
        last = "copied a file" if steps and steps[-1].startswith("copied") else steps[-1] if steps else "none"
        for key in (_outcome(store, tag, before, names, leftovers), f"last step: {last}"):
            outcomes[key] = outcomes.get(key, 0) + 1
        removed = store.gc_incomplete(FIELD, wait_s=5)
        assert {r for r in removed if r.startswith("versions/")} == {f"versions/{n}" for n in leftovers}
        assert all(r.startswith(("versions/.tmp-", "LATEST.tmp-")) for r in removed), removed
        assert _check_store(store, expected) == names
    elapsed = time.monotonic() - started
    print(f"\n{KILLS} kills in {elapsed:.1f} s, publish window {window * 1000:.0f} ms: {sorted(outcomes.items())}")
    assert outcomes.get("tmp left", 0) >= 5, outcomes
    assert outcomes.get("visible, LATEST not yet moved", 0) >= 1, outcomes
    assert outcomes.get("latest moved", 0) >= 1, outcomes
    assert elapsed < 60


def test_two_refreshes_at_once_publish_one_after_the_other(ctx: Any, tmp_path: Path) -> None:
    """Two processes publish at once: the lock serialises them; names, parents and files stay apart."""
    store = MapStore(tmp_path / "maps")
    stagings = {t: write_staging(tmp_path / t, staging_content(t)) for t in ("base", "A", "B")}
    store.publish(FIELD, stagings["base"], manifest_fields("base"))
    runs = {t: _start(ctx, store, stagings[t], t, 0.03) for t in ("A", "B")}
    msgs = {}
    for t, (proc, reader) in runs.items():
        proc.join(30)
        msgs[t] = _drain(reader)
    done = {t: m[-1] for t, m in msgs.items()}
    assert all(d[0] == "done" for d in done.values()), done
    first, second = sorted(("A", "B"), key=lambda t: done[t][1])
    assert [done[first][1], done[second][1]] == ["v0002", "v0003"]
    assert msgs[second][0][2] < done[first][2], "the two publishes did not overlap"
    step_t = {t: {m[1]: m[2] for m in msgs[t] if m[0] == "step"} for t in msgs}
    assert step_t[second]["locked"] >= step_t[first]["latest"], "the second did not wait for the first"
    v2, v3 = load_map(store, FIELD, "v0002"), load_map(store, FIELD, "v0003")
    assert (v2.parent, v3.parent) == ("v0001", "v0002")
    assert v2.files == _expected(first, 4, 2048) and v3.files == _expected(second, 4, 2048)
    assert store.latest(FIELD) == "v0003"


def test_a_second_refresh_with_a_short_wait_fails_cleanly(ctx: Any, tmp_path: Path) -> None:
    """While one process publishes, another with wait_s=0.2 gets StoreLocked naming the lock and the pid."""
    store = MapStore(tmp_path / "maps")
    stagings = {t: write_staging(tmp_path / t, staging_content(t)) for t in ("A", "B")}
    slow, slow_reader = _start(ctx, store, stagings["A"], "A", 0.05)
    msgs: list[tuple[Any, ...]] = []
    while not any(m[0] == "step" and m[1] == "locked" for m in msgs):
        assert slow_reader.poll(20), "first publisher never took the lock"
        msgs.append(slow_reader.recv())
    quick, quick_reader = _start(ctx, store, stagings["B"], "B", 0.0, wait_s=0.2)
    quick.join(20)
    result = _drain(quick_reader)[-1]
    assert result[0] == "locked"
    assert f"{store.root}/{FIELD}/.lock" in result[1] and f"pid {slow.pid}" in result[1]
    slow.join(30)
    assert _drain(slow_reader)[-1][:2] == ("done", "v0001")
    assert [v.name for v in store.versions(FIELD)] == ["v0001"]
    assert load_map(store, FIELD).manifest["metrics"]["tag"] == "A"
