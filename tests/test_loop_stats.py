"""LoopStats' recent percentiles: the all-on-time shortcut gives exactly what numpy gives."""

from __future__ import annotations

import random

import numpy as np

from harness.runtime.stats import RECENT, LoopStats


def _numpy_recent(samples: list[float]) -> tuple[float, float]:
    window = samples[-RECENT:]
    if not window:
        return 0.0, 0.0
    p50, p99 = np.percentile(np.asarray(window, dtype=float), [50, 99])
    return float(p50), float(p99)


def test_recent_percentiles_equal_numpy_through_zero_and_late_runs() -> None:
    rng = random.Random(5)
    stats = LoopStats(0.001)
    samples: list[float] = []
    assert stats.recent_percentiles() == (0.0, 0.0)
    # on time, then a burst of late ticks, then on time until the burst has left the window, and again
    plan = [(0.0, 1500), (None, 30), (0.0, RECENT - 1), (0.0, 5), (None, 1), (0.0, RECENT), (None, 2500)]
    shortcut_seen = numpy_seen = False
    for value, n in plan:
        for _ in range(n):
            x = rng.uniform(0.0, 3e-3) if value is None else value
            stats.record(x)
            samples.append(x)
            got = stats.recent_percentiles()
            assert got == _numpy_recent(samples)
            if any(samples[-RECENT:]):
                numpy_seen = True
            else:
                shortcut_seen = True
    assert shortcut_seen and numpy_seen
    assert stats.recent_percentiles() != (0.0, 0.0)
    stats.reset()
    assert stats.recent_percentiles() == (0.0, 0.0)
    stats.record(0.0)
    assert stats.recent_percentiles() == (0.0, 0.0)
    stats.record(2e-3)
    assert stats.recent_percentiles() == _numpy_recent([0.0, 2e-3])
