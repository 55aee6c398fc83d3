"""``wgsim``: an in-process python-can interface for simulated time.

It behaves like python-can's ``virtual`` interface (every bus on the same
channel name receives what the others send, optionally its own frames too)
with two differences that matter in a single-threaded simulated-time loop:

* a frame is copied once (:func:`harness.buses.frames.received_copy`, the Message
  constructor's result without its cost), and that copy is shared by the
  receivers, instead of a ``deepcopy`` per receiver (measured: send to two
  receivers 17 us -> 2.5 us); receivers must not modify it;
* ``recv`` never blocks: in simulated time nothing can arrive while the only
  thread waits, so an empty queue returns ``None`` at once.

Timestamps are the sender's (simulated) timestamps.  Registered with
python-can as the interface ``wgsim`` (entry point), so ``can.Bus(interface=
"wgsim", channel="x")`` works; the tests check that it delivers the same
frames as ``virtual``.
"""

from __future__ import annotations

from collections import deque
from typing import Any, ClassVar

import can

from harness.buses.frames import received_copy


class SimBus(can.BusABC):
    """In-process bus for the simulated-time runtime (single-threaded)."""

    _channels: ClassVar[dict[str, list[SimBus]]] = {}

    def __init__(self, channel: Any = "wgsim", receive_own_messages: bool = False, **kwargs: Any) -> None:
        self._queue: deque[can.Message] = deque()
        self._own = receive_own_messages
        self._channel_name = str(channel)
        super().__init__(channel=channel, **kwargs)
        self.channel_info = f"wgsim in-process channel {self._channel_name!r}"
        self._peers = SimBus._channels.setdefault(self._channel_name, [])
        self._peers.append(self)
        self._open = True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            raise can.CanOperationError("wgsim bus is shut down")
        # one copy, shared by every receiver: receivers must treat received
        # frames as read-only (the bench's nodes and recorder do)
        copy = received_copy(msg, self._channel_name)
        own = self._own
        for peer in self._peers:
            if peer is not self or own:
                peer._queue.append(copy)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        # the hot path of every node's poll: skip BusABC's timeout loop, which
        # cannot help when nothing can arrive while we wait
        queue = self._queue
        while queue:
            msg = queue.popleft()
            if self._filters is None or self._matches_filters(msg):
                return msg
        return None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._queue:
            return self._queue.popleft(), False
        return None, False

    def shutdown(self) -> None:
        if self._open:
            self._open = False
            self._peers.remove(self)
            if not self._peers:
                SimBus._channels.pop(self._channel_name, None)
        super().shutdown()

    @staticmethod
    def _detect_available_configs() -> list[can.typechecking.AutoDetectedConfig]:
        return []
