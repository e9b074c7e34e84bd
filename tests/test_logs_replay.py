"""The replay's schedule on a simulated clock: sends at their sim-time instants, never early,
and late wake-ups do not accumulate into drift (``logs.replay.replay``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from logs.errors import LogError
from logs.replay import ReplayFrame, replay


class _SimClock:
    """A clock that advances only when slept on, each sleep overshooting by a seeded lateness."""

    def __init__(self, late_s: np.ndarray) -> None:
        self.now_s = 100.0
        self._late = iter(late_s)

    def __call__(self) -> float:
        return self.now_s

    def sleep(self, seconds: float) -> None:
        self.now_s += seconds + float(next(self._late, 0.0))


def _frames(times_s: list[float]) -> list[ReplayFrame]:
    return [ReplayFrame(int(round(t * 1e9)), 0, 1, bytes([n % 256]), 1) for n, t in enumerate(times_s)]


@pytest.mark.parametrize("speed", [1.0, 2.5])
def test_sends_never_early_and_lateness_does_not_accumulate(speed: float) -> None:
    # 10 slots a second for 5 s, three datagrams a slot (one log time), as a vehicle's channel
    times = [n * 0.1 for n in range(51) for _ in range(3)]
    frames = _frames(times)
    overshoot = np.random.default_rng(3).exponential(0.03, 10_000)  # late wake-ups, ~30 ms on average
    clock = _SimClock(overshoot)
    sent: list[tuple[float, bytes]] = []
    result = replay(frames, lambda d: sent.append((clock(), d)), speed, clock=clock, sleep=clock.sleep)
    assert [d for _, d in sent] == [f.data for f in frames]
    offsets = np.array([t for t, _ in sent]) - 100.0
    target = np.array(times) / speed
    late = offsets - target
    assert np.all(late >= 0.0)  # never before its instant
    # each send is late by at most the overshoot of the one sleep that reached its instant,
    # never by the sum of earlier ones (~3 s over the ~100 sleeps of 5 s): no drift
    assert late.max() <= overshoot.max() + 1e-9 and result.max_late_s == pytest.approx(late.max())
    assert result.datagrams_sent == result.frames_sent == len(frames) and not result.interrupted
    assert result.sim_span_s == pytest.approx(5.0) and result.wall_time_s >= 5.0 / speed


def test_infinite_speed_sends_back_to_back_and_bad_speed_is_refused() -> None:
    clock = _SimClock(np.zeros(0))
    result = replay(_frames([0.0, 1.0, 2.0]), lambda d: None, math.inf, clock=clock, sleep=clock.sleep)
    assert result.datagrams_sent == 3 and result.wall_time_s == 0.0
    with pytest.raises(LogError, match="speed must be > 0"):
        replay(_frames([0.0]), lambda d: None, 0.0)
