"""python-can's ``udp_multicast`` bus with a cheaper receive for 1 kHz nodes.

On udp_multicast every process receives every datagram of the group, its
own included, and python-can's receive waits in ``select()`` before every
``recvmsg()`` even when asked not to wait.  A node that drains the bus each
millisecond pays that for each of its own frames and once more for the
empty queue.  :class:`LoopbackUdpMulticastBus` keeps python-can's socket,
wire format (msgpack, :func:`~can.interfaces.udp_multicast.utils.pack_message`)
and timestamps, and changes only the receive path:

- a non-blocking ``recvmsg(MSG_DONTWAIT)`` first, ``select()`` only when the
  caller does want to wait; the read, its checks and the unpacking are
  :class:`harness.buses.udpwire.Reader`, compiled with the hot-path modules;
- the node's own datagrams never reach it: on Linux the bus sends from a
  socket of its own (an ephemeral port) and a socket filter (classic BPF) on
  the receiving socket drops datagrams from that port in the kernel, so an
  echo costs no system call at all; elsewhere, or if the filter cannot be
  attached, every datagram this bus sent is remembered until its echo comes
  back and is dropped before it is unpacked (:attr:`own_dropped` counts
  those).

Other programs on the group (``can.logger``, ``cantools monitor``, another
bus of this process) see exactly what python-can's bus would send.  The
library's bus stays the reference: tests feed both the same datagrams and
compare the messages.
"""

from __future__ import annotations

import ctypes
import logging
import select
import socket
import struct
import sys
import time
from typing import Any, ClassVar

import can
from can.interfaces.udp_multicast import UdpMulticastBus
from can.interfaces.udp_multicast.utils import pack_message

from harness.buses import udpwire

SENT_MEMORY = 512  # datagrams remembered for own-echo recognition (~0.4 s of a node's traffic)
_SO_ATTACH_FILTER = 26  # Linux, asm-generic/socket.h
_LOG = logging.getLogger("can.bus")  # where python-can's BusABC.recv logs each frame


def own_port_filter(port: int) -> list[tuple[int, int, int, int]]:
    """Classic BPF: drop a UDP datagram whose source port is ``port``, accept the rest.

    A UDP socket's filter sees the datagram from its UDP header on, whose
    first two bytes are the source port.
    """
    return [
        (0x28, 0, 0, 0),  # ldh [0]         A = source port
        (0x15, 0, 1, port),  # jeq #port       next if equal, else skip one
        (0x06, 0, 0, 0),  # ret #0          drop
        (0x06, 0, 0, 0xFFFFFFFF),  # ret #-1    accept the whole datagram
    ]


def _attach_filter(sock: socket.socket, program: list[tuple[int, int, int, int]]) -> None:
    code = ctypes.create_string_buffer(b"".join(struct.pack("HBBI", *ins) for ins in program))
    sock.setsockopt(socket.SOL_SOCKET, _SO_ATTACH_FILTER, struct.pack("HL", len(program), ctypes.addressof(code)))


class LoopbackUdpMulticastBus(UdpMulticastBus):
    """A :class:`~can.interfaces.udp_multicast.UdpMulticastBus` that drops its own echoes at the socket."""

    echo_free: ClassVar[bool] = True  # no own echo is ever delivered (a bus port needs no memory of them)

    def __init__(self, *args: Any, kernel_filter: bool = True, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        mc = self._multicast
        self._sock: socket.socket = mc._socket
        # without SO_TIMESTAMPNS (not Linux) the library's own receive is used
        self._fast = bool(mc.timestamp_nanosecond) and hasattr(socket, "MSG_DONTWAIT")
        self._reader = udpwire.Reader(
            self._sock, mc.max_buffer, mc.received_ancillary_buffer_size, self.protocol is can.CanProtocol.CAN_FD
        )
        self._sent: dict[bytes, None] = self._reader.sent  # what this bus sent, until its echo is read
        self._dest: tuple[str, int] = mc._send_destination
        self._tx: socket.socket | None = self._open_filtered_sender(mc.hop_limit) if kernel_filter else None
        self._tx_timeout: float | None = None

    @property
    def own_dropped(self) -> int:
        """Own echoes read and dropped by their bytes (0 with the kernel filter: none is read)."""
        return self._reader.own_dropped

    @property
    def fd_dropped(self) -> int:
        """FD frames read on a classic bus and not delivered (python-can drops them too)."""
        return self._reader.fd_dropped

    @property
    def fd_counter(self) -> udpwire.Reader:
        """What holds :attr:`fd_dropped` (a bus port reads it each poll)."""
        return self._reader

    @property
    def kernel_filter(self) -> bool:
        """Whether own echoes are dropped in the kernel (else: recognised by their bytes)."""
        return self._tx is not None

    def _open_filtered_sender(self, hop_limit: int) -> socket.socket | None:
        if not sys.platform.startswith("linux"):
            return None
        rx = self._sock
        tx = socket.socket(rx.family, socket.SOCK_DGRAM)
        try:
            ttl = struct.pack("@I", hop_limit)
            if rx.family == socket.AF_INET:
                tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, ttl)
                tx.bind(("", 0))
            else:
                tx.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, ttl)
                tx.bind(("::", 0))
            _attach_filter(rx, own_port_filter(tx.getsockname()[1]))
        except OSError:
            tx.close()
            return None
        return tx

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.protocol is not can.CanProtocol.CAN_FD and msg.is_fd:
            raise can.CanOperationError("cannot send FD message over bus with CAN FD disabled")
        data = udpwire.encode(msg)
        if data is None:
            data = pack_message(msg)
        tx = self._tx
        if tx is None:
            sent = self._sent
            sent[data] = None
            if len(sent) > SENT_MEMORY:  # an echo that never came back (overflowed queue)
                del sent[next(iter(sent))]
            self._multicast.send(data, timeout)
            return
        # as python-can's GeneralPurposeUdpMulticastBus.send, on the filtered socket
        if timeout != self._tx_timeout:
            self._tx_timeout = timeout
            tx.settimeout(timeout)
        try:
            if tx.sendto(data, self._dest) < len(data):
                raise TimeoutError
        except TimeoutError:
            raise can.CanTimeoutError() from None
        except OSError as error:
            raise can.CanOperationError("failed to send via socket") from error

    def shutdown(self) -> None:
        if self._tx is not None:
            self._tx.close()
        super().shutdown()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if timeout != 0.0 or self._filters is not None or not self._fast:
            return super().recv(timeout)
        # a poll without filters: BusABC.recv's loop and clock would only wrap this one call
        msg = self._reader.poll()
        if msg is not None and _LOG.isEnabledFor(self.RECV_LOGGING_LEVEL):
            _LOG.log(self.RECV_LOGGING_LEVEL, "Received: %s", msg)
        return msg

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._fast:
            msg, filtered = super()._recv_internal(timeout)
            if msg is not None and udpwire.message_ill_typed(msg):
                raise can.CanOperationError("malformed message: a field of the wrong type")
            return msg, filtered
        deadline = None if not timeout else time.monotonic() + timeout
        while True:
            msg = self._reader.poll()
            if msg is not None:
                return msg, False
            if timeout == 0.0:  # a poll: the queue is empty
                return None, False
            if deadline is None:
                wait: float | None = None
            else:
                wait = deadline - time.monotonic()
                if wait <= 0.0:
                    return None, False
            try:
                ready, _, _ = select.select([self._sock], [], [], wait)
            except OSError as exc:
                raise can.CanOperationError(f"Failed to wait for IP/UDP socket: {exc}") from exc
            if not ready:
                return None, False
