"""The exclusive per-field lock that serialises publishers (and gc, rollback).

Local disk: `fcntl.flock` on `<field>/.lock`. The kernel drops the lock when
its holder dies (even by SIGKILL), so a killed publisher never leaves a stale
lock; the file itself stays (deleting a flock'd file races with waiters) and
holds the holder's pid, host and start time for the StoreLocked message.

Other fsspec filesystems: a lock object `<field>/.lock` created with exclusive
create (`open(mode="xb")`), removed on release. This is only as strong as the
backend's exclusive create (memory://, local, and object stores with
conditional writes honour it; a backend that rejects mode "xb" falls back to
check-then-write, which two publishers starting in the same instant can both
pass). A publisher killed on such a store leaves its lock object behind: the
StoreLocked message names the holder, and `MapStore.break_lock` removes it once
a person has checked that the holder is gone.
"""

from __future__ import annotations

import fcntl
import os
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager

import fsspec

from pipeline.store.errors import StoreLocked
from pipeline.store.manifest import utc_now

POLL_S = 0.05


def holder_text() -> str:
    """Who holds the lock: pid, host and since when."""
    return f"pid {os.getpid()} on {socket.gethostname()} since {utc_now()}"


def _describe(raw: bytes) -> str:
    text = raw.decode(errors="replace").strip()
    return text or "a process that has not yet written its pid"


@contextmanager
def local_lock(lock_path: str, wait_s: float) -> Iterator[None]:
    """Hold flock(LOCK_EX) on lock_path, waiting up to wait_s seconds, else StoreLocked."""
    fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
    start = time.monotonic()
    try:
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                waited = time.monotonic() - start
                if waited >= wait_s:
                    with open(lock_path, "rb") as f:
                        holder = _describe(f.read())
                    raise StoreLocked(lock_path, holder, waited) from None
                time.sleep(min(POLL_S, max(wait_s - waited, 0.001)))
        os.ftruncate(fd, 0)
        os.pwrite(fd, (holder_text() + "\n").encode(), 0)
        try:
            yield
        finally:
            os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _create_exclusive(fs: fsspec.AbstractFileSystem, lock_path: str, data: bytes) -> bool:
    """Create the lock object if absent; True when this call created it."""
    try:
        with fs.open(lock_path, "xb") as f:
            f.write(data)
        return True
    except FileExistsError:
        return False
    except (ValueError, NotImplementedError):  # backend without exclusive create: best effort
        if fs.exists(lock_path):
            return False
        fs.pipe_file(lock_path, data)
        return True


@contextmanager
def object_lock(fs: fsspec.AbstractFileSystem, lock_path: str, wait_s: float) -> Iterator[None]:
    """Hold the lock object at lock_path (exclusive create), waiting up to wait_s, else StoreLocked."""
    start = time.monotonic()
    while not _create_exclusive(fs, lock_path, (holder_text() + "\n").encode()):
        waited = time.monotonic() - start
        if waited >= wait_s:
            try:
                holder = _describe(fs.cat_file(lock_path))
            except FileNotFoundError:
                holder = "a holder that has just released it"
            raise StoreLocked(lock_path, holder, waited)
        time.sleep(min(POLL_S, max(wait_s - waited, 0.001)))
    try:
        yield
    finally:
        fs.rm_file(lock_path)
