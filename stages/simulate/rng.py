"""Named, independent random streams of the simulator.

Every random quantity comes from `stream(seed, name, *keys)`: a numpy
Generator seeded by a SeedSequence over (seed, a fixed id of the stream name,
keys). Streams never share state, so adding a draw to one sensor never shifts
the noise of another, and a plant's shape does not depend on which dates are
simulated: determinism by construction rather than by call order.
"""

from __future__ import annotations

import zlib

import numpy as np


def _name_id(name: str) -> int:
    # crc32 is stable across processes and Python versions (hash() is salted).
    return zlib.crc32(name.encode("utf-8"))


def stream(seed: int, name: str, *keys: int) -> np.random.Generator:
    """An independent Generator for (seed, name, keys); keys are non-negative ints."""
    entropy = [int(seed), _name_id(name), *(int(k) for k in keys)]
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy)))


def key_of(text: str) -> int:
    """A stable non-negative int for a string key (plant id, date iso string)."""
    return _name_id(text)
