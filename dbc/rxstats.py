"""Receive counters: every E2E verdict per message, and what matched no message.

Pure bookkeeping of a node's receive side (the bus port fills it, the node's
step reads it: the ECU publishes it in ECU_RxStats and feeds its E2E state
machine from it).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from dbc.e2e import E2EStatus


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
    auth_failed: int = 0  # authenticated frames (SecOC, dbc.secoc) whose MAC did not verify: dropped, not an E2E error

    def reset(self) -> None:
        """Every counter back to zero (RESET_STATS)."""
        self.ok = self.lost = self.repeated = self.sequence_errors = self.crc_errors = 0
        self.length_errors = self.out_of_range = self.refused = self.auth_failed = 0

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
        elif status is E2EStatus.WRONG_MAC:
            self.auth_failed += 1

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
    malformed: int = 0  # error frames, remote frames, extended IDs, ill-typed messages, undecodable datagrams
    fd_frames: int = 0  # CAN FD frames (the bench's frames are classic): dropped
    own_echo: int = 0  # own transmissions given back by the bus (is_rx false)
    foreign: int = 0  # frames on one of this node's own transmit IDs that this node did not send
    foreign_ids: dict[int, int] = field(default_factory=dict)  # the same per identifier
    dropped_overflow: int = 0  # frames left for the next tick by the per-tick bound
    backlog: int = 0  # frames queued before the node's first tick, dropped unread (real-time processes)

    def counters(self, name: str) -> RxCounters:
        """The counters of ``name`` (created on first use)."""
        c = self.per_message.get(name)
        if c is None:
            c = self.per_message[name] = RxCounters()
        return c

    def reset(self) -> None:
        """Every counter back to zero, in place (RESET_STATS: whoever holds a message's counters keeps them)."""
        for c in self.per_message.values():
            c.reset()
        self.unknown_id = self.malformed = self.fd_frames = self.own_echo = self.foreign = 0
        self.dropped_overflow = self.backlog = 0
        self.foreign_ids.clear()

    def summary(self) -> dict[str, dict[str, int]]:
        """Plain-dict view for printing."""
        out: dict[str, dict[str, int]] = {
            name: {f.name: getattr(c, f.name) for f in fields(c)} for name, c in sorted(self.per_message.items())
        }
        out["_other"] = {
            "unknown_id": self.unknown_id,
            "malformed": self.malformed,
            "fd_frames": self.fd_frames,
            "own_echo": self.own_echo,
            "foreign": self.foreign,
            "backlog": self.backlog,
            **{f"foreign_{fid:03X}": n for fid, n in sorted(self.foreign_ids.items())},
        }
        return out
