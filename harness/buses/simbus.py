"""``wgsim``: an in-process python-can interface for simulated time.

It behaves as python-can's ``virtual`` interface does, field for field
(every bus on the same channel name receives what the others send,
optionally its own frames too; each receiver gets a message object and a
``data`` of its own, with every flag of the sent one, FD's ``bitrate_switch``
and ``error_state_indicator`` included; ``channel`` the channel name as given,
``is_rx`` false on the sender's own copy; the timestamp ``time.time()`` at
send, or the sender's with ``preserve_timestamps=True``, as the bench's
simulated-time runs open it), with two differences that matter in a
single-threaded simulated-time loop:

* a copy is made by :func:`harness.buses.frames.deliver` (the slots set
  directly, what ``deepcopy`` gives without its cost: measured, send to two
  receivers 17 us -> 3 us);
* ``recv`` never blocks: in simulated time nothing can arrive while the only
  thread waits, so an empty queue returns ``None`` at once.

Registered with python-can as the interface ``wgsim`` (entry point), so
``can.Bus(interface="wgsim", channel="x")`` works; the tests put the same
messages through it and through ``virtual`` and compare every attribute.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any, ClassVar

import can

from harness.buses.frames import Delivery, Taker, passes_filters


class SimBus(can.BusABC):
    """In-process bus for the simulated-time runtime (single-threaded)."""

    # each channel's buses, each with its receive queue's append (the delivery calls it without a lookup)
    _channels: ClassVar[dict[str, list[tuple[SimBus, Callable[[can.Message], None]]]]] = {}
    echo_free: ClassVar[bool] = True  # own copies come back with is_rx false (a bus port needs no memory of them)

    def __init__(
        self,
        channel: Any = "wgsim",
        receive_own_messages: bool = False,
        preserve_timestamps: bool = False,
        **kwargs: Any,
    ) -> None:
        self._queue: deque[can.Message] = deque()
        self._own = receive_own_messages
        self._preserve = preserve_timestamps
        self._channel_id = channel  # what virtual puts in each copy's channel
        self._channel_name = str(channel)
        super().__init__(channel=channel, **kwargs)
        self.channel_info = f"wgsim in-process channel {self._channel_name!r}"
        self._peers = SimBus._channels.setdefault(self._channel_name, [])
        self._entry = (self, self._queue.append)
        self._peers.append(self._entry)
        # compiled: what send does, which a bus port calls without this class's interpreted frame; its
        # ``open`` is this bus's own (false once shut down)
        self.send_fast = Delivery(self, self._peers, self._channel_id, self._preserve, self._own)
        # what up to ``limit`` calls of recv would return, without the None: the messages waiting that
        # pass the filters, at most ``limit`` (a bus port's poll reads them in one call); compiled
        self.take_received: Callable[[int], list[can.Message]] = Taker(self._queue, self)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        # as virtual: a copy per receiver, stamped now unless timestamps are preserved (send_fast)
        self.send_fast(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        # the hot path of every node's poll: skip BusABC's timeout loop, which
        # cannot help when nothing can arrive while we wait
        queue = self._queue
        while queue:
            msg = queue.popleft()
            if self._filters is None or passes_filters(self, msg):
                return msg
        return None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._queue:
            return self._queue.popleft(), False
        return None, False

    def shutdown(self) -> None:
        if self.send_fast.open:
            self.send_fast.open = False
            self._peers.remove(self._entry)
            if not self._peers:
                SimBus._channels.pop(self._channel_name, None)
        super().shutdown()

    @staticmethod
    def _detect_available_configs() -> list[can.typechecking.AutoDetectedConfig]:
        return []
