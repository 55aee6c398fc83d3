"""python-can's udp_multicast wire format, for the frames a node sends every millisecond.

python-can sends each frame as one datagram: a msgpack map of the
Message's eleven fields (:func:`can.interfaces.udp_multicast.utils.pack_message`)
and builds each received one with ``Message(check=True, **fields)``.  Both
go through a dict and Python-level validation, which at 1 kHz is a visible
share of a node's CPU.  For the common frame -- a classic data frame, no
channel, every flag a real bool -- the map's layout is fixed apart from the
timestamp, the ID, the DLC and the data, so :func:`encode` writes it
straight and :func:`decode` reads it at known offsets.

Anything else (FD, remote or error frames, a channel, another msgpack
encoding, a different python-can field set) gives ``None``, and the caller
uses the library.  The library stays the reference: at import
:data:`ENABLED` is set only if :func:`encode` reproduces ``pack_message``
byte for byte on probe frames, and the tests compare both directions with
the library on random and corrupted datagrams.
"""

from __future__ import annotations

import math
import socket
import struct
from typing import Any, cast

import can
import msgpack
from can.interfaces.udp_multicast.bus import SO_TIMESTAMPNS
from can.interfaces.udp_multicast.utils import pack_message

from harness.buses.frames import data_frame

_DOUBLE = struct.Struct(">d")
_TIMESPEC = struct.Struct("@ll")
_DONTWAIT: int = getattr(socket, "MSG_DONTWAIT", 0)

# msgpack: fixmap of 11, then fixstr keys (0xa0 | length) in pack_message's order
_HEAD = b"\x8b\xa9timestamp\xcb"  # + float64
_K_ID = b"\xaearbitration_id"  # + uint
_K_EXT = b"\xaeis_extended_id"  # + bool
_MID = b"\xafis_remote_frame\xc2\xaeis_error_frame\xc2\xa7channel\xc0\xa3dlc"  # + fixint DLC
_K_DATA = b"\xa4data\xc4"  # bin 8: + length byte + bytes
_TAIL = b"\xa5is_fd\xc2\xaebitrate_switch\xc2\xb5error_state_indicator\xc2"
_FALSE, _TRUE = 0xC2, 0xC3
_T_ID = len(_HEAD) + 8  # offset of the arbitration_id key


def _uint(value: int) -> bytes:
    """msgpack's shortest encoding of an unsigned int below 2**32."""
    if value < 0x80:
        return bytes((value,))
    if value < 0x100:
        return bytes((0xCC, value))
    if value < 0x10000:
        return b"\xcd" + value.to_bytes(2, "big")
    return b"\xce" + value.to_bytes(4, "big")


def encode(msg: can.Message) -> bytes | None:
    """``pack_message(msg)`` for a classic data frame without a channel; None for any other message."""
    if not ENABLED:
        return None
    # read untyped: a compiled build would convert to the annotated types (an int timestamp to a
    # float), and the library packs what the attributes really hold (an int as a msgpack int)
    ts: object = getattr(msg, "timestamp")  # noqa: B009
    ext: object = getattr(msg, "is_extended_id")  # noqa: B009
    data: object = getattr(msg, "data")  # noqa: B009
    fid: object = getattr(msg, "arbitration_id")  # noqa: B009
    dlc: object = getattr(msg, "dlc")  # noqa: B009
    if (
        type(ts) is not float
        or type(fid) is not int
        or (ext is not True and ext is not False)
        or getattr(msg, "is_remote_frame") is not False  # noqa: B009
        or getattr(msg, "is_error_frame") is not False  # noqa: B009
        or getattr(msg, "channel") is not None  # noqa: B009
        or getattr(msg, "is_fd") is not False  # noqa: B009
        or getattr(msg, "bitrate_switch") is not False  # noqa: B009
        or getattr(msg, "error_state_indicator") is not False  # noqa: B009
        or type(data) is not bytearray
        or type(dlc) is not int
    ):
        return None
    payload = cast(bytearray, data)
    ident = cast(int, fid)
    if not 0 <= ident < 0x20000000 or dlc != len(payload) or len(payload) > 8:
        return None
    return b"".join(
        (
            _HEAD,
            _DOUBLE.pack(ts),
            _K_ID,
            _uint(ident),
            _K_EXT,
            b"\xc3" if ext else b"\xc2",
            _MID,
            bytes((len(payload),)),
            _K_DATA,
            bytes((len(payload),)),
            payload,
            _TAIL,
        )
    )


def decode(datagram: bytes, timestamp: float) -> can.Message | None:
    """``unpack_message(datagram, replace={"timestamp": timestamp}, check=True)`` for a datagram
    :func:`encode` could have written with a finite timestamp; None for any other datagram, valid or not.

    Never raises: whatever is not exactly that layout is left to the library.
    """
    if not ENABLED or not datagram.startswith(_HEAD) or not datagram.startswith(_K_ID, _T_ID):
        return None
    if timestamp < 0.0 or not math.isfinite(timestamp):
        return None  # the library refuses it: let it say so
    if not math.isfinite(_DOUBLE.unpack_from(datagram, len(_HEAD))[0]):
        return None  # the sender's own timestamp is replaced, but one that is no number makes no frame (unpack)
    pos = _T_ID + len(_K_ID)
    n = len(datagram)
    if pos >= n:
        return None
    first = datagram[pos]
    if first < 0x80:
        fid = first
        pos += 1
    elif first == 0xCC and pos + 2 <= n:
        fid = datagram[pos + 1]
        pos += 2
    elif first == 0xCD and pos + 3 <= n:
        fid = int.from_bytes(datagram[pos + 1 : pos + 3], "big")
        pos += 3
    elif first == 0xCE and pos + 5 <= n:
        fid = int.from_bytes(datagram[pos + 1 : pos + 5], "big")
        pos += 5
    else:
        return None
    if not datagram.startswith(_K_EXT, pos):
        return None
    pos += len(_K_EXT)
    if pos >= n:
        return None
    flag = datagram[pos]
    if flag == _TRUE:
        ext = True
        if fid >= 0x20000000:
            return None
    elif flag == _FALSE:
        ext = False
        if fid >= 0x800:
            return None
    else:
        return None
    pos += 1
    if not datagram.startswith(_MID, pos):
        return None
    pos += len(_MID)
    if pos >= n:
        return None
    dlc = datagram[pos]
    if dlc > 8 or not datagram.startswith(_K_DATA, pos + 1):
        return None
    pos += 1 + len(_K_DATA)
    if pos >= n or datagram[pos] != dlc:
        return None
    start = pos + 1
    end = start + dlc
    if n != end + len(_TAIL) or not datagram.startswith(_TAIL, end):
        return None
    return data_frame(timestamp, fid, ext, bytearray(datagram[start:end]))


# the fields python-can's pack_message writes, and the type each must have on the wire
_FLAGS = ("is_extended_id", "is_remote_frame", "is_error_frame", "is_fd", "bitrate_switch", "error_state_indicator")
_FIELDS = frozenset({"timestamp", "arbitration_id", "channel", "dlc", "data", *_FLAGS})
MAX_DATA = 64  # bytes: a CAN FD frame's largest payload


def ill_typed(fields: object) -> str | None:
    """Why ``fields`` (an unpacked datagram) is no frame python-can's ``pack_message`` could have written;
    None when every field has its type.

    python-can's ``unpack_message(check=True)`` checks values, not types: it takes an
    ``arbitration_id`` of ``272.0`` or an ``is_extended_id`` of ``0``, and such a message
    breaks every consumer that relies on the declared types (a compiled one raises).
    The rule: ``arbitration_id`` an ``int`` (not a bool); every flag a ``bool``;
    ``data`` bytes of at most 64 (or nil for a remote frame); ``dlc`` an ``int``;
    ``timestamp`` a finite number (an int too: python-can packs what the sender's
    attribute holds; the receiver stamps its own time anyway); ``channel`` nil, a
    str or an int; no other key.
    """
    if type(fields) is not dict:
        return "not a map"
    mapping = cast(dict[Any, Any], fields)
    if not mapping.keys() <= _FIELDS:
        return "unknown field"
    fid = mapping.get("arbitration_id", 0)
    if type(fid) is not int:
        return "arbitration_id not an int"
    for name in _FLAGS:
        flag = mapping.get(name, False)
        if flag is not True and flag is not False:
            return f"{name} not a bool"
    data = mapping.get("data")
    if data is not None and (type(data) is not bytes or len(data) > MAX_DATA):
        return "data not bytes of at most 64"
    dlc = mapping.get("dlc")
    if dlc is not None and type(dlc) is not int:
        return "dlc not an int"
    ts = mapping.get("timestamp", 0.0)
    if (type(ts) is not float and type(ts) is not int) or not math.isfinite(ts):
        return "timestamp not a finite number"
    channel = mapping.get("channel")
    if channel is not None and type(channel) is not str and type(channel) is not int:
        return "channel not a str or an int"
    return None


def message_ill_typed(msg: can.Message) -> bool:
    """Whether a Message's fields are not of python-can's types (the :func:`ill_typed` rule, on a Message)."""
    fields = {name: getattr(msg, name) for name in _FIELDS}
    fields["data"] = bytes(fields["data"]) if type(fields["data"]) is bytearray else fields["data"]
    return ill_typed(fields) is not None


def unpack(datagram: bytes, timestamp: float) -> can.Message:
    """``unpack_message(datagram, replace={"timestamp": timestamp}, check=True)``, with the types checked.

    Raises :class:`can.CanOperationError` for whatever is not a frame: no msgpack,
    a truncated or oversized datagram, a field of the wrong type (:func:`ill_typed`)
    or value (the library's check).
    """
    try:
        fields = msgpack.unpackb(datagram, raw=False)
    except Exception as exc:
        raise can.CanOperationError("could not unpack received message") from exc
    why = ill_typed(fields)
    if why is not None:
        raise can.CanOperationError(f"malformed message: {why}")
    mapping = cast(dict[str, Any], fields)
    mapping["timestamp"] = timestamp
    try:
        return can.Message(check=True, **mapping)
    except Exception as exc:
        raise can.CanOperationError("could not unpack received message") from exc


class Reader:
    """Reads a udp_multicast bus's socket without waiting, as python-can's receive does.

    :meth:`poll` is every node's per-tick read of
    :class:`~harness.buses.udp.LoopbackUdpMulticastBus` (Linux: the kernel's
    ``SO_TIMESTAMPNS`` stamps each datagram).  A datagram in ``sent`` is this
    bus's own echo: removed from ``sent``, counted in :attr:`own_dropped`,
    skipped.  The checks and errors are python-can's
    (``GeneralPurposeUdpMulticastBus.recv`` and ``UdpMulticastBus._recv_internal``),
    and the types of the fields are checked too (:func:`unpack`): a datagram that is
    no frame raises :class:`can.CanOperationError`, which the bench counts as
    malformed.  An FD frame on a classic bus is not delivered (as python-can does)
    and counted in :attr:`fd_dropped`.
    """

    def __init__(self, sock: socket.socket, max_buffer: int, ancillary_size: int, fd: bool) -> None:
        self.sock = sock
        self.max_buffer = max_buffer
        self.ancillary_size = ancillary_size
        self.fd = fd
        self.sent: dict[bytes, None] = {}
        self.own_dropped = 0
        self.fd_dropped = 0

    def poll(self) -> can.Message | None:
        """The next message waiting on the socket; None when none is."""
        while True:
            try:
                data, ancillary, _flags, _addr = self.sock.recvmsg(self.max_buffer, self.ancillary_size, _DONTWAIT)
            except BlockingIOError:
                return None
            except OSError as exc:
                raise can.CanOperationError(f"Failed to receive from IP/UDP socket: {exc}") from exc
            sent = self.sent
            if sent and data in sent:
                del sent[data]
                self.own_dropped += 1
                continue
            if len(ancillary) != 1 or ancillary[0][0] != socket.SOL_SOCKET or ancillary[0][1] != SO_TIMESTAMPNS:
                raise can.CanOperationError("received control message type that was not requested")
            seconds, nanoseconds = _TIMESPEC.unpack(ancillary[0][2])
            if nanoseconds >= 1_000_000_000:
                raise can.CanOperationError(f"Timestamp nanoseconds field was out of range: {nanoseconds}")
            timestamp = seconds + nanoseconds * 1.0e-9
            msg = decode(data, timestamp)
            if msg is not None:
                return msg
            msg = unpack(data, timestamp)
            if msg.is_fd and not self.fd:
                self.fd_dropped += 1
                continue  # an FD frame on a classic bus: not delivered (as python-can does)
            return msg


def _probes() -> list[can.Message]:
    out = []
    for fid, ext in ((0x000, False), (0x07F, False), (0x080, False), (0x0FF, False), (0x100, False), (0x7FF, False)):
        out.append(can.Message(timestamp=1234.5678, arbitration_id=fid, is_extended_id=ext, data=b"\x01\x02"))
    for fid in (0x800, 0xFFFF, 0x10000, 0x1FFFFFFF):
        out.append(can.Message(timestamp=0.0, arbitration_id=fid, is_extended_id=True, data=bytes(range(8))))
    out.append(can.Message(timestamp=0.25, arbitration_id=0x123, is_extended_id=False, data=b""))
    return out


def _self_check() -> bool:
    """Whether :func:`encode` writes what this python-can's ``pack_message`` writes."""
    global ENABLED
    ENABLED = True
    try:
        return all(encode(m) == pack_message(m) for m in _probes())
    except Exception:  # a python-can whose fields differ: the library path only
        return False
    finally:
        ENABLED = False


ENABLED: bool = False
ENABLED = _self_check()
