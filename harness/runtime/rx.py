"""A bus port's receive loop (:meth:`harness.runtime.port.BusPort.poll`), on its own so that it can be compiled.

Every node runs it once per tick; it is listed in ``tools/build_native.py`` with
the other hot-path modules.  It reads frames off a python-can bus without
blocking, decodes the ones its receiver listens to, and counts everything
else; it never raises for bus data.
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from typing import Any, Protocol, cast

import can

from dbc.codec import Decoded
from dbc.e2e import E2EStatus
from dbc.rxstats import RxStats
from harness.buses.frames import (
    F_ARBITRATION_ID,
    F_DATA,
    F_IS_ERROR_FRAME,
    F_IS_EXTENDED_ID,
    F_IS_FD,
    F_IS_REMOTE_FRAME,
    F_IS_RX,
    F_TIMESTAMP,
    READ,
    TO_BYTES,
    KeepFrames,
)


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
    sent: dict[tuple[int, bytes], None] | None = None,
    take: Callable[[int], list[can.Message]] | None = None,
) -> list[Decoded]:
    """Up to ``max_frames`` frames off ``bus``: the decoded ones whose E2E status is OK, in arrival order.

    The rest is counted in ``stats``: malformed (error, remote, extended
    frames, bus errors -- whatever the bus's read raises, python-can's own filter check's
    ``TypeError`` for an ID that is no int too -- and messages whose fields are not of python-can's
    types: an ``arbitration_id`` that is no int, a flag that is no bool, data
    that is no bytes/bytearray), FD frames, own echoes (``is_rx`` false: the
    bus gave back what this node sent), foreign frames on this node's own IDs
    (somebody else sending them; per ID in ``stats.foreign_ids``), unknown IDs, and per message every E2E
    verdict; ``last_status`` gets each decoded message's verdict.  ``tap``
    sees every well-typed frame read.  More than ``max_frames`` waiting
    counts one ``dropped_overflow`` and leaves the rest queued.

    ``sent`` (for a bus that hands a node's own frames back as received, as python-can's own
    udp_multicast does): what this node sent, by ID and bytes; a frame on an own ID that is in it
    is an own echo (taken out of it), not a foreign frame.

    Whatever the bus hands over, this never raises: the fields are read
    untyped and checked before use (compiled, a typed read of an ill-typed
    field would raise ``TypeError``).

    ``take`` (a bus's batch read, as ``wgsim``'s ``take_received``): called once with ``max_frames``,
    it returns what that many calls of ``recv`` would, without the final ``None``; the frames and
    every count are the same as through ``recv``.
    """
    out: list[Decoded] = []
    # the ID goes in as the message's own int object (Any: compiled, a typed int would be boxed anew)
    decode: Callable[[Any, bytes | bytearray], Decoded] = receiver.decode
    wanted = receiver.frame_ids
    counters = stats.per_message
    ok = E2EStatus.OK
    batch = take(max_frames) if take is not None else None
    read = READ
    keep = tap if type(tap) is KeepFrames else None
    recv = bus.recv if batch is None else None  # the bus's one read when it has no batch read
    taken = 0
    for _n in range(max_frames):
        if batch is not None:
            if taken == len(batch):
                return out
            msg = batch[taken]
            taken += 1
        else:
            assert recv is not None  # batch is None
            try:
                got = recv(0.0)
            except Exception:  # a bus error, or a bus's own check failing on what arrived
                # (python-can's filters raise TypeError for an ID that is no int): counted, the frame gone
                stats.malformed += 1
                continue
            if got is None:
                return out
            msg = got
        # read untyped (see above), and checked; a python-can Message's slots in one read when compiled
        slots: tuple[object, ...] | None = read(msg) if read is not None else None
        if slots is not None:
            fid_obj: object = slots[F_ARBITRATION_ID]
            data: Any = slots[F_DATA]
            err: object = slots[F_IS_ERROR_FRAME]
            remote: object = slots[F_IS_REMOTE_FRAME]
            ext: object = slots[F_IS_EXTENDED_ID]
            fd: object = slots[F_IS_FD]
        else:
            src: Any = msg  # untyped reads
            fid_obj = src.arbitration_id
            data = src.data
            err = src.is_error_frame
            remote = src.is_remote_frame
            ext = src.is_extended_id
            fd = src.is_fd
        # the ID as the int object the message holds, for the set and dict lookups: the checks below
        # narrow fid_obj to int, which compiled code unboxes and boxes again (a new object) for each
        fid_key = fid_obj
        if (
            type(fid_obj) is not int
            or (type(data) is not bytearray and type(data) is not bytes)
            or (err is not False and err is not True)
            or (remote is not False and remote is not True)
            or (ext is not False and ext is not True)
            or (fd is not False and fd is not True)
        ):
            stats.malformed += 1
            continue
        if tap is not None:
            if keep is not None and slots is not None:  # the recording, with the fields read above
                keep.keep(slots[F_TIMESTAMP], fid_key, data)
            else:
                tap(msg)
        if fd:
            stats.fd_frames += 1
            continue
        if err or remote or ext:
            stats.malformed += 1
            continue
        if fid_key in own_ids:
            if (slots[F_IS_RX] if slots is not None else getattr(msg, "is_rx")) is False:  # noqa: B009
                stats.own_echo += 1
                continue
            if sent is not None:
                key = (cast(int, fid_obj), bytes(data))
                if key in sent:
                    del sent[key]
                    stats.own_echo += 1
                    continue
            stats.foreign += 1
            ids = stats.foreign_ids
            fid = cast(int, fid_obj)
            ids[fid] = ids.get(fid, 0) + 1
            continue
        if fid_key not in wanted:
            if fid_key not in known_ids:
                stats.unknown_id += 1
            continue  # a known frame for somebody else
        # compiled (the C helper there), a bytes: the decoder reads its bytes as machine integers
        decoded = decode(fid_key, TO_BYTES(data) if read is not None else data)
        status = decoded.status
        name = decoded.name
        assert name is not None  # a frame the receiver listens to always has its name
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
