"""A bus port's receive loop (:meth:`harness.runtime.port.BusPort.poll`), on its own so that it can be compiled.

Every node runs it once per tick; it is listed in ``tools/build_native.py`` with
the other hot-path modules.  It reads frames off a python-can bus without
blocking, decodes the ones its receiver listens to, and counts everything
else; it never raises for bus data.
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from typing import Protocol, cast

import can

from dbc.codec import Decoded
from dbc.e2e import E2EStatus
from dbc.rxstats import RxStats


class FrameDecoder(Protocol):
    """What the loop needs of a receiver (:class:`dbc.codec.Receiver`, or a wrapper of one)."""

    @property
    def frame_ids(self) -> frozenset[int]: ...

    def decode(self, frame_id: int, data: bytes | bytearray) -> Decoded: ...


def drain(
    bus: can.BusABC,
    receiver: FrameDecoder,
    own_ids: frozenset[int],
    known_ids: Collection[int],
    stats: RxStats,
    last_status: dict[str, E2EStatus],
    tap: Callable[[can.Message], None] | None,
    max_frames: int,
) -> list[Decoded]:
    """Up to ``max_frames`` frames off ``bus``: the decoded ones whose E2E status is OK, in arrival order.

    The rest is counted in ``stats``: malformed (error, remote, extended,
    FD frames and bus errors), own echoes, unknown IDs, and per message
    every E2E verdict; ``last_status`` gets each decoded message's verdict.
    ``tap`` sees every frame read.  More than ``max_frames`` waiting counts
    one ``dropped_overflow`` and leaves the rest queued.
    """
    out: list[Decoded] = []
    recv = bus.recv
    decode = receiver.decode
    wanted = receiver.frame_ids
    counters = stats.per_message
    ok = E2EStatus.OK
    for _ in range(max_frames):
        try:
            msg = recv(0.0)
        except can.CanError:
            stats.malformed += 1
            continue
        if msg is None:
            return out
        if tap is not None:
            tap(msg)
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.is_fd:
            stats.malformed += 1
            continue
        fid: int = msg.arbitration_id
        if fid in own_ids:
            stats.own_echo += 1
            continue
        if fid not in wanted:
            if fid not in known_ids:
                stats.unknown_id += 1
            continue  # a known frame for somebody else
        decoded = decode(fid, msg.data)
        status = decoded.status
        name = cast(str, decoded.name)  # a frame the receiver listens to always has its name
        last_status[name] = status
        if status is ok:
            c = counters[name]
            c.ok += 1
            if decoded.lost:
                c.lost += decoded.lost
            out.append(decoded)
        else:
            counters[name].count(status, 0)
    stats.dropped_overflow += 1
    return out
