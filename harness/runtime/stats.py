"""Loop timing kept by every node's driver (receive counters: :mod:`dbc.rxstats`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

import numpy as np

RECENT: Final = 1000  # ticks the recent percentiles are taken over


@dataclass
class LoopStats:
    """Lateness of a periodic loop's ticks against their absolute deadlines."""

    period_s: float
    late_threshold_s: float = 1.5e-3
    max_samples: int = 200_000
    ticks: int = 0
    skipped: int = 0  # deadlines dropped because a tick ran more than a period late
    late: int = 0  # ticks later than late_threshold_s
    max_s: float = 0.0
    _samples: list[float] = field(default_factory=list, repr=False)
    # the last RECENT ticks' lateness as a ring (a list and the next slot: compiled, a list's reads
    # and writes are direct; the percentiles need the values, not their order)
    _recent: list[float] = field(default_factory=list, repr=False)
    _recent_next: int = field(default=0, repr=False)
    _recent_nonzero: int = field(default=0, repr=False)  # how many of _recent are not 0.0

    def record(self, lateness_s: float) -> None:
        """Record one tick that started ``lateness_s`` after its deadline."""
        self.ticks += 1
        if lateness_s > self.max_s:
            self.max_s = lateness_s
        if lateness_s > self.late_threshold_s:
            self.late += 1
        recent = self._recent
        if lateness_s != 0.0:
            self._recent_nonzero += 1
        if len(recent) < RECENT:
            recent.append(lateness_s)
        else:  # full: the oldest sample's slot takes the new one
            i = self._recent_next
            if recent[i] != 0.0:
                self._recent_nonzero -= 1
            recent[i] = lateness_s
            self._recent_next = i + 1 if i + 1 < RECENT else 0
        if len(self._samples) < self.max_samples:
            self._samples.append(lateness_s)
        else:  # keep a uniform-in-time reservoir cheaply: overwrite cyclically
            self._samples[self.ticks % self.max_samples] = lateness_s

    def reset(self) -> None:
        """Start counting afresh (RESET_STATS)."""
        self.ticks = self.skipped = self.late = 0
        self.max_s = 0.0
        self._samples.clear()
        self._recent.clear()
        self._recent_next = 0
        self._recent_nonzero = 0

    def percentile(self, q: float) -> float:
        """Lateness percentile ``q`` (0..100) in seconds; 0 without samples."""
        if not self._samples:
            return 0.0
        return float(np.percentile(np.asarray(self._samples), q))

    def recent_percentiles(self) -> tuple[float, float]:
        """(p50, p99) lateness in seconds over the last :data:`RECENT` ticks."""
        if not self._recent or not self._recent_nonzero:
            # every tick on its deadline (simulated time): what numpy gives for all zeros, without it
            return 0.0, 0.0
        p50, p99 = np.percentile(np.asarray(self._recent, dtype=float), [50, 99])
        return float(p50), float(p99)

    def summary(self) -> dict[str, float]:
        """p50/p99/max lateness (ms), late and skipped tick counts."""
        return {
            "ticks": float(self.ticks),
            "p50_ms": self.percentile(50) * 1e3,
            "p99_ms": self.percentile(99) * 1e3,
            "max_ms": self.max_s * 1e3,
            "late": float(self.late),
            "late_pct": 100.0 * self.late / self.ticks if self.ticks else 0.0,
            "skipped": float(self.skipped),
        }
