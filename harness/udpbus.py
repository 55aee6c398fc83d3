"""python-can's ``udp_multicast`` bus with a cheaper receive for 1 kHz nodes.

On udp_multicast every process receives every datagram of the group, its
own included, and python-can's receive waits in ``select()`` before every
``recvmsg()`` even when asked not to wait.  A node that drains the bus each
millisecond pays that for each of its own frames and once more for the
empty queue.  :class:`LoopbackUdpMulticastBus` keeps python-can's socket,
wire format (msgpack, :func:`~can.interfaces.udp_multicast.utils.pack_message`)
and timestamps, and changes only the receive path:

- a non-blocking ``recvmsg(MSG_DONTWAIT)`` first, ``select()`` only when the
  caller does want to wait;
- the node's own datagrams are recognised by their bytes (every datagram
  this bus sent is remembered until its echo comes back) and dropped before
  they are unpacked; :attr:`own_dropped` counts them.

Other programs on the group (``can.logger``, ``cantools monitor``, another
bus of this process) see exactly what python-can's bus would send.  The
library's bus stays the reference: tests feed both the same datagrams and
compare the messages.
"""

from __future__ import annotations

import select
import socket
import struct
import time
from typing import Any

import can
from can.interfaces.udp_multicast import UdpMulticastBus
from can.interfaces.udp_multicast.bus import SO_TIMESTAMPNS
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

SENT_MEMORY = 512  # datagrams remembered for own-echo recognition (~0.4 s of a node's traffic)
_TIMESPEC = struct.Struct("@ll")


class LoopbackUdpMulticastBus(UdpMulticastBus):
    """A :class:`~can.interfaces.udp_multicast.UdpMulticastBus` that drops its own echoes at the socket."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        mc = self._multicast
        self._sock: socket.socket = mc._socket
        self._max_buffer: int = mc.max_buffer
        self._anc_size: int = mc.received_ancillary_buffer_size
        # without SO_TIMESTAMPNS (not Linux) the library's own receive is used
        self._fast = bool(mc.timestamp_nanosecond) and hasattr(socket, "MSG_DONTWAIT")
        self._sent: dict[bytes, None] = {}
        self.own_dropped = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.protocol is not can.CanProtocol.CAN_FD and msg.is_fd:
            raise can.CanOperationError("cannot send FD message over bus with CAN FD disabled")
        data = pack_message(msg)
        sent = self._sent
        sent[data] = None
        if len(sent) > SENT_MEMORY:  # an echo that never came back (overflowed queue)
            del sent[next(iter(sent))]
        self._multicast.send(data, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._fast:
            return super()._recv_internal(timeout)
        sock, sent = self._sock, self._sent
        deadline = None if not timeout else time.monotonic() + timeout
        while True:
            try:
                data, ancillary, _flags, _addr = sock.recvmsg(self._max_buffer, self._anc_size, socket.MSG_DONTWAIT)
            except BlockingIOError:
                if timeout == 0.0:  # a poll: the queue is empty
                    return None, False
                if deadline is None:
                    wait: float | None = None
                else:
                    wait = deadline - time.monotonic()
                    if wait <= 0.0:
                        return None, False
                try:
                    ready, _, _ = select.select([sock], [], [], wait)
                except OSError as exc:
                    raise can.CanOperationError(f"Failed to wait for IP/UDP socket: {exc}") from exc
                if not ready:
                    return None, False
                continue
            except OSError as exc:
                raise can.CanOperationError(f"Failed to receive from IP/UDP socket: {exc}") from exc
            if data in sent:
                del sent[data]
                self.own_dropped += 1
                continue
            msg = self._unpack(data, ancillary)
            if msg is not None:
                return msg, False

    def _unpack(self, data: bytes, ancillary: list[tuple[int, int, bytes]]) -> can.Message | None:
        if len(ancillary) != 1 or ancillary[0][:2] != (socket.SOL_SOCKET, SO_TIMESTAMPNS):
            raise can.CanOperationError("received control message type that was not requested")
        seconds, nanoseconds = _TIMESPEC.unpack(ancillary[0][2])
        if nanoseconds >= 1_000_000_000:
            raise can.CanOperationError(f"Timestamp nanoseconds field was out of range: {nanoseconds}")
        try:
            msg = unpack_message(data, replace={"timestamp": seconds + nanoseconds * 1.0e-9}, check=True)
        except Exception as exc:
            raise can.CanOperationError("could not unpack received message") from exc
        if self.protocol is not can.CanProtocol.CAN_FD and msg.is_fd:
            return None  # an FD frame on a classic bus: not delivered (as python-can does)
        return msg
