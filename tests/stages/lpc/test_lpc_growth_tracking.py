"""lpc_growth_curve tracks an answer verified on structure, and starts from the guess again after one verified on
the ground alone (which fixes height and tilt, not where along and across the L-PC lies)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import stages.lpc.growth as growth
from stages.lpc import LpcConfig
from stages.lpc.localize import LpcResult


def _run(monkeypatch: pytest.MonkeyPatch, structure_fitness: float) -> list[tuple[bool, np.ndarray]]:
    """The (tracked, start pose) of each localisation when the first one verifies 3 cm off with this structure
    fitness (NaN: on the ground alone) and every later one verifies where it starts."""
    calls: list[tuple[bool, np.ndarray]] = []
    answer = np.eye(4)
    answer[0, 3] = 0.03

    def fake(local, gpc, guess, config, tracked=False):
        calls.append((tracked, np.array(guess)))
        T = answer if len(calls) == 1 else np.array(guess)
        return LpcResult(True, T, 1.0, 0.001, "", structure_fitness if len(calls) == 1 else 0.9)

    monkeypatch.setattr(growth, "localize_lpc", fake)
    sweeps = [np.random.default_rng(k).normal(size=(20, 3)) for k in range(3)]
    growth.lpc_growth_curve(sweeps, np.eye(4), None, LpcConfig(), initial_guess=np.eye(4))
    return calls


def test_an_answer_verified_on_structure_is_tracked(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = _run(monkeypatch, 0.95)
    assert [c[0] for c in calls] == [False, True, True]
    assert calls[1][1][0, 3] == pytest.approx(0.03)  # from the first answer


def test_an_answer_verified_on_the_ground_alone_is_not_tracked(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = _run(monkeypatch, math.nan)
    assert [c[0] for c in calls] == [False, False, True]
    assert calls[1][1][0, 3] == 0.0  # from the guess again, not from the 3 cm answer
