"""A node's edge to the bus: the only place its frames are read and written.

A :class:`BusPort` drains the python-can bus without blocking, decodes every
frame against the DBC with E2E supervision, counts whatever is wrong with it
and never raises for bus data; it puts the frames its node's step returned
on the bus, counting bus errors instead of raising them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import can

from dbc.codec import Codec, Decoded, Receiver
from dbc.e2e import E2EStatus
from dbc.rxstats import RxStats
from harness.buses.frames import tx_frame
from harness.runtime.rx import FrameDecoder, drain


class BusPort:
    """A node's connection to the bus: decode and count on receive, count on send."""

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
    ) -> None:
        self.bus = bus
        self.codec = codec
        self.rx_names = tuple(rx)
        self.tx_names = tuple(tx)
        # the E2E-supervised decoder of the receive set; a wrapper of it may be given (the fuzzer watches it)
        self.receiver: FrameDecoder = receiver if receiver is not None else Receiver(codec, self.rx_names)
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

    def poll(self) -> list[Decoded]:
        """Every usable frame waiting on the bus, in arrival order (non-blocking).

        Returns the decoded frames whose E2E status is OK; everything else is
        counted in :attr:`stats` and dropped.
        """
        # the loop is harness.runtime.rx.drain, compiled with the hot-path modules (tools/build_native.py)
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
        )

    @property
    def own_echoes(self) -> int:
        """Own frames received back: dropped here by ID, plus those the bus dropped itself (udp_multicast)."""
        return self.stats.own_echo + int(getattr(self.bus, "own_dropped", 0))

    def send_frame(self, fid: int, data: bytes | bytearray, now: float) -> can.Message:
        """Put one raw frame on the bus (counted; a bus error is counted, not raised)."""
        msg = tx_frame(now, fid, data)
        try:
            self.bus.send(msg)
        except can.CanError:
            self.tx_errors += 1
        else:
            self.tx_count += 1
            if self.tap is not None:
                self.tap(msg)
        return msg
