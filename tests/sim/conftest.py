"""Fixtures of the simulator's tests."""

from __future__ import annotations

from collections.abc import Callable

import pytest


class FakeClock:
    """The kernel's fake clock (``sim.kernel``, ``FAKE``) for the Python loop: the i-th reading
    advances by tick * (1 + i % 7) ns, so that both engines see the same readings."""

    def __init__(self, tick: int) -> None:
        self.tick, self.calls, self.now = tick, 0, 0

    def __call__(self) -> int:
        self.now += self.tick * (1 + self.calls % 7)
        self.calls += 1
        return self.now


@pytest.fixture
def fake_clock() -> Callable[[int], Callable[[], int]]:
    """``fake_clock(tick)``: a new fake clock, to monkeypatch over ``perf_counter_ns``."""
    return FakeClock
