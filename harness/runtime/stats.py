"""Loop timing and receive statistics kept by every node."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, fields

import numpy as np

from dbc.e2e import E2EStatus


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
    _recent: deque[float] = field(default_factory=lambda: deque(maxlen=1000), repr=False)

    def record(self, lateness_s: float) -> None:
        """Record one tick that started ``lateness_s`` after its deadline."""
        self.ticks += 1
        if lateness_s > self.max_s:
            self.max_s = lateness_s
        if lateness_s > self.late_threshold_s:
            self.late += 1
        self._recent.append(lateness_s)
        if len(self._samples) < self.max_samples:
            self._samples.append(lateness_s)
        else:  # keep a uniform-in-time reservoir cheaply: overwrite cyclically
            self._samples[self.ticks % self.max_samples] = lateness_s

    def percentile(self, q: float) -> float:
        """Lateness percentile ``q`` (0..100) in seconds; 0 without samples."""
        if not self._samples:
            return 0.0
        return float(np.percentile(np.asarray(self._samples), q))

    def recent_percentiles(self) -> tuple[float, float]:
        """(p50, p99) lateness in seconds over the last 1000 ticks."""
        if not self._recent:
            return 0.0, 0.0
        p50, p99 = np.percentile(np.fromiter(self._recent, float), [50, 99])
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


@dataclass
class RxCounters:
    """Receive counters of one message."""

    ok: int = 0
    lost: int = 0
    repeated: int = 0
    sequence_errors: int = 0
    crc_errors: int = 0
    length_errors: int = 0
    out_of_range: int = 0
    refused: int = 0  # passed E2E, but the application refused the values (e.g. an impossible request)

    def count(self, status: E2EStatus, lost: int) -> None:
        """Account one received frame."""
        if status is E2EStatus.OK:
            self.ok += 1
            self.lost += lost
        elif status is E2EStatus.REPEATED:
            self.repeated += 1
        elif status is E2EStatus.WRONG_SEQUENCE:
            self.sequence_errors += 1
        elif status is E2EStatus.WRONG_CRC:
            self.crc_errors += 1
        elif status is E2EStatus.WRONG_LENGTH:
            self.length_errors += 1
        elif status is E2EStatus.OUT_OF_RANGE:
            self.out_of_range += 1

    @property
    def errors(self) -> int:
        """Frames rejected for any reason."""
        return (
            self.repeated
            + self.sequence_errors
            + self.crc_errors
            + self.length_errors
            + self.out_of_range
            + self.refused
        )


@dataclass
class RxStats:
    """Receive statistics of one node: per message, plus what matched no message."""

    per_message: dict[str, RxCounters] = field(default_factory=dict)
    unknown_id: int = 0
    malformed: int = 0  # error frames, remote frames, extended IDs, FD frames
    own_echo: int = 0  # own transmissions seen again (udp_multicast loops them back)
    dropped_overflow: int = 0  # frames left for the next tick by the per-tick bound

    def counters(self, name: str) -> RxCounters:
        """The counters of ``name`` (created on first use)."""
        c = self.per_message.get(name)
        if c is None:
            c = self.per_message[name] = RxCounters()
        return c

    def summary(self) -> dict[str, dict[str, int]]:
        """Plain-dict view for printing."""
        out: dict[str, dict[str, int]] = {
            name: {f.name: getattr(c, f.name) for f in fields(c)} for name, c in sorted(self.per_message.items())
        }
        out["_other"] = {"unknown_id": self.unknown_id, "malformed": self.malformed, "own_echo": self.own_echo}
        return out
