"""The map store's exceptions (children of `pipeline.errors.FarmmapError`).

Each message names the store path (and the file, the lock or the version) so the
CLI can print it as one line (CONVENTIONS.md §11).
"""

from __future__ import annotations

from pipeline.errors import FarmmapError


class StoreError(FarmmapError):
    """A map store operation cannot be done: unknown field or version, bad name, bad staging folder."""


class TamperedVersion(StoreError):
    """A published version does not match its manifest (changed, missing, extra or escaping file)."""

    def __init__(self, version_path: str, file: str, reason: str) -> None:
        self.version_path = version_path
        self.file = file
        self.reason = reason
        super().__init__(f"{version_path}: {file}: {reason}; the version is refused")


class StoreLocked(StoreError):
    """Another publisher holds the field's lock longer than the caller is willing to wait."""

    def __init__(self, lock_path: str, holder: str, waited_s: float) -> None:
        self.lock_path = lock_path
        self.holder = holder
        self.waited_s = waited_s
        super().__init__(
            f"{lock_path}: the field is locked by {holder} (waited {waited_s:.1f} s); "
            "another publish or gc is running; retry later or pass a larger wait_s"
        )
