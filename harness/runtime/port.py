"""A node's edge to the bus: the only place its frames are read and written.

A :class:`BusPort` drains the python-can bus without blocking, decodes every
frame against the DBC with E2E supervision, counts whatever is wrong with it
and never raises for bus data; it puts the frames its node's step returned
on the bus, counting bus errors instead of raising them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any, Final, final

import can

from dbc.codec import Codec, Decoded, Receiver
from dbc.e2e import E2EStatus
from dbc.rxstats import RxStats
from dbc.secoc import TRIES_PER_POLL, SecOc
from harness.buses.frames import Delivery, tx_frame
from harness.runtime.rx import FrameDecoder, drain

SENT_MEMORY: Final = 256  # own frames remembered for echo recognition (a quarter of a second of the ECU's)


@final
class BusPort:
    """A node's connection to the bus: decode and count on receive, count on send.

    Not for subclassing (it is compiled with the hot path); a wrapper of its receiver
    (``receiver``) or a ``tap`` sees what it reads."""

    def __init__(
        self,
        bus: can.BusABC,
        codec: Codec,
        rx: Iterable[str],
        tx: Iterable[str],
        *,
        max_rx_per_poll: int = 256,
        tap: Callable[[can.Message], None] | None = None,
        receiver: FrameDecoder | None = None,
        secoc: SecOc | None = None,
        freshness_clock: Callable[[], float] | None = None,
    ) -> None:
        self.bus = bus
        self.codec = codec
        self.rx_names = tuple(rx)
        self.tx_names = tuple(tx)
        # the E2E-supervised decoder of the receive set; a wrapper of it may be given (the fuzzer watches it)
        self.receiver: FrameDecoder = receiver if receiver is not None else Receiver(codec, self.rx_names, secoc=secoc)
        # authenticated frames (a key): the send side's freshness state; the receive side's is the receiver's
        self.secoc = secoc
        # the freshness time base (seconds): None the bench time of the tick (simulated time: nothing arrives
        # during a tick); in real time the host's CLOCK_MONOTONIC, read at each send and each verification
        self.freshness_clock = freshness_clock
        if secoc is not None and freshness_clock is not None and hasattr(self.receiver, "clock"):
            self.receiver.clock = freshness_clock
        self._timed = hasattr(self.receiver, "now")  # a receiver that re-synchronises event frames by time
        self._own_ids = frozenset(codec.frame_id(n) for n in self.tx_names)
        self.max_rx_per_poll = max_rx_per_poll
        self.tap = tap
        self.stats = RxStats()
        self.tx_count = 0
        self.tx_errors = 0
        self.last_status: dict[str, E2EStatus] = {}
        for name in self.rx_names:
            self.stats.counters(name)
        # a bus that drops FD frames itself (udp_multicast on a classic bus) counts them: folded into stats
        self._fd_source: object | None = getattr(bus, "fd_counter", None)
        self._fd_seen = 0
        # own frames a bus may hand back as received (is_rx true): remembered by ID and bytes until their
        # echo comes, so that only somebody else's frames count as foreign (none for the buses that mark
        # or drop them: wgsim, virtual, the bench's udp_multicast)
        self._sent: dict[tuple[int, bytes], None] | None = None if getattr(bus, "echo_free", False) else {}
        if type(bus).__name__ == "VirtualBus":
            self._sent = None
        # a bus that hands over what waits in one call (wgsim): one call per poll, not one per frame
        self._take: Callable[[int], list[can.Message]] | None = getattr(bus, "take_received", None)
        # a bus whose send has a compiled form (wgsim's send_fast): called without an interpreted frame
        self._send: Callable[[can.Message], None] = getattr(bus, "send_fast", None) or bus.send
        # wgsim's: put() hands it a frame's fields, not a message (when nothing else needs the message)
        fast: object = self._send
        self._delivery: Delivery | None = fast if type(fast) is Delivery else None

    def poll(self, now: float | None = None) -> list[Decoded]:
        """Every usable frame waiting on the bus, in arrival order (non-blocking); ``now`` the bench time.

        Returns the decoded frames whose E2E status is OK; everything else is
        counted in :attr:`stats` and dropped.
        """
        # the loop is harness.runtime.rx.drain, compiled with the hot-path modules (tools/build_native.py)
        if now is not None and self._timed:
            receiver = self.receiver
            receiver.now = now  # type: ignore[attr-defined]  # _timed: it has the attribute
            if self.secoc is not None:
                receiver.now_ms = int(now * 1000.0 + 1e-6)  # type: ignore[attr-defined]
                self.secoc.budget = TRIES_PER_POLL
        source = self._fd_source
        if source is not None:
            n = int(getattr(source, "fd_dropped", 0))
            if n != self._fd_seen:
                self.stats.fd_frames += n - self._fd_seen
                self._fd_seen = n
        return drain(
            self.bus,
            self.receiver,
            self._own_ids,
            self.codec.known_ids,
            self.stats,
            self.last_status,
            self.tap,
            self.max_rx_per_poll,
            self._sent,
            self._take,
        )

    def discard_backlog(self, limit: int = 100_000) -> int:
        """Drop what the bus queued before the node's first tick (a process that took seconds to build its
        node would otherwise start on seconds-old frames); counted in ``stats.backlog``."""
        n = 0
        for _ in range(limit):
            try:
                if self.bus.recv(0.0) is None:
                    break
            except can.CanError:
                pass
            n += 1
        self.stats.backlog += n
        return n

    @property
    def own_echoes(self) -> int:
        """Own frames received back: dropped here by ID, plus those the bus dropped itself (udp_multicast)."""
        return self.stats.own_echo + int(getattr(self.bus, "own_dropped", 0))

    def put(self, fid: Any, data: bytes | bytearray, now: float) -> None:  # fid: an int (kept as its object)
        """:meth:`send_frame` without the sent message (a node's tick): on ``wgsim``, with no tap, no SecOC
        and no echo memory, the receivers' copies are built from the fields directly; the same frames."""
        delivery = self._delivery
        if delivery is None or self.tap is not None or self.secoc is not None or self._sent is not None:
            self.send_frame(fid, data, now)
            return
        try:
            delivery.data_frame(now, fid, data)
        except can.CanError:
            self.tx_errors += 1
        else:
            self.tx_count += 1

    def send_frame(self, fid: int, data: bytes | bytearray, now: float) -> can.Message:
        """Put one raw frame on the bus (counted; a bus error is counted, not raised)."""
        if self.secoc is not None:
            clock = self.freshness_clock
            data = self.secoc.protect(fid, data, int((clock() if clock is not None else now) * 1000.0 + 1e-6))
        sent = self._sent
        if sent is not None and fid in self._own_ids:
            sent[(fid, bytes(data))] = None
            if len(sent) > SENT_MEMORY:  # an echo that never came
                del sent[next(iter(sent))]
        msg = tx_frame(now, fid, data)
        try:
            self._send(msg)
        except can.CanError:
            self.tx_errors += 1
        else:
            self.tx_count += 1
            if self.tap is not None:
                self.tap(msg)
        return msg
