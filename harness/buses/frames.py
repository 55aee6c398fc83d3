"""python-can Messages for the per-frame paths, built without the constructor's generality.

Every frame the bench sends is built twice (the sender's message, and the
receivers' copy on ``wgsim``).  ``can.Message(...)`` spends most of its
0.6 us on keyword handling and type dispatch of ``data``; setting the slots
directly costs 0.3 us.  The result is the same Message the constructor
gives (the tests compare every slot, and that the slot set is still
python-can's), so anything downstream -- a real interface, a logger, a
reader -- sees no difference.

Compiled, each slot set is still a generic attribute write; there the C
helper ``harness/buses/_msgslots.c`` (built with the hot path, used only
with it: :data:`MAKE`) stores the values at the slots' offsets, which
python-can's class itself gives it.  The interpreted slot sets below are
its reference: ``tests/test_frames.py`` compares both with the
constructor's Message, in either mode.
"""

from __future__ import annotations

import importlib
import math
import time
from collections import deque
from collections.abc import Callable
from copy import deepcopy as _deepcopy
from typing import Any, Final, cast, final

import can

from dbc.fastmath import NATIVE

MAX_TIMESTAMP: Final = 4294967296.0  # s: 2**32, past every wall clock and simulated time the bench sees
# Final: compiled code reads these as C statics, not from the module's dict
_new: Final = object.__new__
_Message: Final = can.Message

# the slots in the order MAKE takes their values
MESSAGE_SLOTS: Final = (
    "timestamp",
    "arbitration_id",
    "is_extended_id",
    "is_remote_frame",
    "is_error_frame",
    "channel",
    "is_fd",
    "is_rx",
    "bitrate_switch",
    "error_state_indicator",
    "data",
    "dlc",
)
# the slots the builders set: the tests check this against can.Message.__slots__
SLOTS = frozenset(MESSAGE_SLOTS)


# where each slot's value is in what READ gives (MESSAGE_SLOTS' order: the tests check it)
F_TIMESTAMP: Final = 0
F_ARBITRATION_ID: Final = 1
F_IS_EXTENDED_ID: Final = 2
F_IS_REMOTE_FRAME: Final = 3
F_IS_ERROR_FRAME: Final = 4
F_CHANNEL: Final = 5
F_IS_FD: Final = 6
F_IS_RX: Final = 7
F_BITRATE_SWITCH: Final = 8
F_ERROR_STATE_INDICATOR: Final = 9
F_DATA: Final = 10
F_DLC: Final = 11


def slot_helper() -> Any:
    """The C helper bound to ``can.Message``'s :data:`MESSAGE_SLOTS`, or None: interpreted, or the
    helper not built or not loaded, or a ``can.Message`` whose slots are not plain object slots."""
    if not NATIVE:
        return None
    try:
        helper = importlib.import_module("harness.buses._msgslots")  # served only with the compiled modules
        helper.bind(can.Message, MESSAGE_SLOTS)
    except (ImportError, TypeError, ValueError, AttributeError):
        return None
    return helper


def read_slots(msg: object) -> tuple[Any, ...] | None:
    """The values of :data:`MESSAGE_SLOTS` of a message of exactly ``can.Message``'s class, in order;
    None for any other object or while a slot is unset.  The reference of the C helper's ``read``."""
    if type(msg) is not can.Message:
        return None
    try:
        return tuple([getattr(msg, name) for name in MESSAGE_SLOTS])
    except AttributeError:
        return None


_HELPER: Final = slot_helper()
# make(*values): a new can.Message, each of MESSAGE_SLOTS set; None: the slots are set one by one
MAKE: Final = _HELPER.make if _HELPER is not None else None
# read(msg): read_slots(msg) in one C call; None: each reader takes the attributes it needs itself
READ: Final = _HELPER.read if _HELPER is not None else None
# bytes(data) and bytearray(data): compiled, the C helper's copies (a call of the type costs about five times as much)
TO_BYTES: Final[Callable[[Any], bytes]] = _HELPER.to_bytes if _HELPER is not None else bytes
TO_BYTEARRAY: Final[Callable[[Any], bytearray]] = _HELPER.to_bytearray if _HELPER is not None else bytearray
_COPY: Final[Callable[[Any], bytearray]] = bytearray.copy


def well_typed(msg: object) -> bool:
    """Whether ``msg`` has python-can's types where the bench reads it: an ``int`` ID (no bool), bool
    flags, bytes-like data of at most 64 bytes, an ``int`` DLC and a finite float (or int) timestamp;
    and the ranges of python-can's own check (ID within 11 or 29 bits, DLC 0..64, timestamp >= 0), the
    timestamp below 2**32 s (the year 2106: what every log format can hold).

    A Message is built from anything (python-can's ``check=True`` checks values, not
    types: ``arbitration_id=272.0`` passes); a consumer that relies on the declared
    types -- compiled code, a log writer -- asks this first.  Never raises.
    """
    fid: object = getattr(msg, "arbitration_id", None)
    dlc: object = getattr(msg, "dlc", None)
    if type(fid) is not int or type(dlc) is not int:
        return False
    data: object = getattr(msg, "data", None)
    if type(data) is bytearray:
        n = len(cast(bytearray, data))
    elif type(data) is bytes:
        n = len(cast(bytes, data))
    else:
        return False
    ext: object = getattr(msg, "is_extended_id", None)
    if not (ext is False or ext is True) or not _flag(msg, "is_remote_frame") or not _flag(msg, "is_error_frame"):
        return False
    if not _flag(msg, "is_fd") or not _flag(msg, "bitrate_switch") or not _flag(msg, "error_state_indicator"):
        return False
    if not _flag(msg, "is_rx"):
        return False
    ident = cast(int, fid)
    if not 0 <= ident < (0x20000000 if ext is True else 0x800) or not 0 <= cast(int, dlc) <= 64 or n > 64:
        return False
    ts: object = getattr(msg, "timestamp", None)
    if type(ts) is float:
        return math.isfinite(cast(float, ts)) and 0.0 <= cast(float, ts) < MAX_TIMESTAMP
    return type(ts) is int and 0 <= cast(int, ts) < MAX_TIMESTAMP


def _flag(msg: object, name: str) -> bool:
    """Whether the attribute ``name`` of ``msg`` is a bool."""
    value: object = getattr(msg, name, None)
    return value is True or value is False


def tx_frame(timestamp: float, arbitration_id: int, data: bytes | bytearray) -> can.Message:
    """``can.Message(timestamp=..., arbitration_id=..., is_extended_id=False, data=data)``."""
    return data_frame(timestamp, arbitration_id, False, data if type(data) is bytearray else bytearray(data))


def data_frame(timestamp: float, arbitration_id: int, is_extended_id: bool, data: bytearray) -> can.Message:
    """``can.Message(timestamp=..., arbitration_id=..., is_extended_id=..., data=data)``: a classic data
    frame, no channel (``is_rx`` as the constructor's default)."""
    return classic_frame(timestamp, arbitration_id, is_extended_id, None, True, data)


def classic_frame(
    timestamp: float, arbitration_id: Any, is_extended_id: bool, channel: Any, is_rx: bool, data: bytearray
) -> can.Message:
    """A classic data frame of these fields (the rest python-can's defaults), ``data`` taken as it is."""
    make = MAKE
    if make is not None:
        made: can.Message = make(
            timestamp,
            arbitration_id,
            is_extended_id,
            False,
            False,
            channel,
            False,
            is_rx,
            False,
            False,
            data,
            len(data),
        )
        return made
    msg: can.Message = _new(_Message)
    msg.timestamp = timestamp
    msg.arbitration_id = arbitration_id
    msg.is_extended_id = is_extended_id
    msg.is_remote_frame = False
    msg.is_error_frame = False
    msg.channel = channel
    msg.is_fd = False
    msg.is_rx = is_rx
    msg.bitrate_switch = False
    msg.error_state_indicator = False
    msg.data = data
    msg.dlc = len(data)
    return msg


def received_copy(msg: can.Message, channel: str) -> can.Message:
    """The copy of a sent frame that receivers get: ``can.Message`` of its fields on ``channel``, ``is_rx``.

    As the constructor: a remote frame carries no data.  An FD frame keeps its
    bit-rate switch and error state indicator (a log records them).
    """
    copy: can.Message = _new(_Message)
    copy.timestamp = msg.timestamp
    copy.arbitration_id = msg.arbitration_id
    copy.is_extended_id = msg.is_extended_id
    copy.is_remote_frame = remote = msg.is_remote_frame
    copy.is_error_frame = msg.is_error_frame
    copy.channel = channel
    copy.is_fd = msg.is_fd
    copy.is_rx = True
    copy.bitrate_switch = msg.bitrate_switch
    copy.error_state_indicator = msg.error_state_indicator
    data: object = getattr(msg, "data")  # noqa: B009  (untyped: bytes data is well typed too, see well_typed)
    copy.data = bytearray() if remote else bytearray(cast("bytes | bytearray", data))
    copy.dlc = msg.dlc
    return copy


def deliver(
    msg: can.Message,
    channel: Any,
    timestamp: Any,
    peers: list[tuple[Any, Callable[[Any], None]]],
    sender: Any,
    own: bool,
) -> None:
    """``wgsim``'s send (:mod:`harness.buses.simbus`): to each of ``peers`` (bus, its receive queue's append) but
    ``sender`` (and to ``sender`` too if ``own``), what python-can's ``virtual`` hands each receiver,
    appended to its queue.

    That is ``deepcopy(msg)`` with ``timestamp``, ``channel`` and ``is_rx`` (false on
    the sender's own copy) set: every slot carried over as it is (FD's bit-rate
    switch and error state indicator too) and ``data`` a buffer of each
    receiver's own, of the sender's type.  The slots are read and set untyped:
    whatever a sender put in them is passed on, as ``deepcopy`` would, and
    never raises here (the receivers check, :func:`well_typed`).
    """
    src: Any = msg
    read = READ
    slots: tuple[Any, ...] | None = read(msg) if read is not None else None
    if slots is not None:  # a python-can Message's slots in one read (compiled)
        fid = slots[F_ARBITRATION_ID]
        ext = slots[F_IS_EXTENDED_ID]
        remote = slots[F_IS_REMOTE_FRAME]
        error = slots[F_IS_ERROR_FRAME]
        fd = slots[F_IS_FD]
        brs = slots[F_BITRATE_SWITCH]
        esi = slots[F_ERROR_STATE_INDICATOR]
        data = slots[F_DATA]
        dlc = slots[F_DLC]
    else:
        fid = src.arbitration_id
        ext = src.is_extended_id
        remote = src.is_remote_frame
        error = src.is_error_frame
        fd = src.is_fd
        brs = src.bitrate_switch
        esi = src.error_state_indicator
        data = src.data
        dlc = src.dlc
    plain = type(data) is bytearray
    make = MAKE
    for peer, append in peers:
        if peer is sender:
            if not own:
                continue
            is_rx = False
        else:
            is_rx = True
        if make is not None:
            append(make(timestamp, fid, ext, remote, error, channel, fd, is_rx, brs, esi, _copy_data(data, plain), dlc))
            continue
        copy: Any = _new(_Message)
        copy.timestamp = timestamp
        copy.arbitration_id = fid
        copy.is_extended_id = ext
        copy.is_remote_frame = remote
        copy.is_error_frame = error
        copy.channel = channel
        copy.is_fd = fd
        copy.is_rx = is_rx
        copy.bitrate_switch = brs
        copy.error_state_indicator = esi
        copy.data = bytearray(data) if plain else _deepcopy(data)
        copy.dlc = dlc
        append(copy)


def _copy_data(data: Any, plain: bool) -> Any:
    """A receiver's own data buffer, of the sender's type."""
    return TO_BYTEARRAY(data) if plain else _deepcopy(data)


@final
class Delivery:
    """A ``wgsim`` bus's send (:meth:`harness.buses.simbus.SimBus.send`), compiled: a copy for each
    receiver by :func:`deliver`, stamped with ``time.time()`` unless timestamps are preserved; after
    the bus's shutdown (``open`` false) ``CanOperationError``.  A bus port calls it directly."""

    def __init__(
        self, bus: Any, peers: list[tuple[Any, Callable[[Any], None]]], channel: Any, preserve: bool, own: bool
    ) -> None:
        self.bus = bus
        self.peers = peers
        self.channel = channel
        self.preserve = preserve
        self.own = own
        self.open = True

    def __call__(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self.open:
            raise can.CanOperationError("wgsim bus is shut down")
        src: Any = msg
        deliver(msg, self.channel, src.timestamp if self.preserve else time.time(), self.peers, self.bus, self.own)

    def data_frame(self, timestamp: float, arbitration_id: Any, data: bytes | bytearray) -> None:
        """What a call with ``tx_frame(timestamp, arbitration_id, data)`` delivers, without that message:
        each receiver's copy built from the fields (by the C helper when compiled).  ``arbitration_id``
        is an int, kept as its object (a typed int would be boxed anew for each copy)."""
        if not self.open:
            raise can.CanOperationError("wgsim bus is shut down")
        stamp = timestamp if self.preserve else time.time()
        channel = self.channel
        # interpreted, a bytearray's own copy() is a third of what a call of the type costs
        dup: Callable[[Any], bytearray] = TO_BYTEARRAY if MAKE is not None or type(data) is not bytearray else _COPY
        for peer, append in self.peers:
            if peer is self.bus:
                if not self.own:
                    continue
                is_rx = False
            else:
                is_rx = True
            append(classic_frame(stamp, arbitration_id, False, channel, is_rx, dup(data)))


@final
class Taker:
    """A ``wgsim`` bus's batch read (``take_received``), compiled: :func:`take` of its queue."""

    def __init__(self, queue: deque[Any], bus: Any) -> None:
        self.queue = queue
        self.bus = bus

    def __call__(self, limit: int) -> list[Any]:
        return take(self.queue, self.bus, limit)


@final
class KeepFrames:
    """A bus port's tap that keeps ``(timestamp, id, data)`` of every frame in :attr:`frames`: what
    :meth:`harness.analysis.recording.Recorder.on_frame` keeps when it writes no file, compiled.

    The fields are read untyped and kept as they are (a drain checked the ID and the data; the
    timestamp is the sender's, whatever it put there).
    """

    def __init__(self, frames: list[tuple[float, int, bytes]]) -> None:
        self.frames = frames

    def __call__(self, msg: can.Message) -> None:
        read = READ
        slots: tuple[Any, ...] | None = read(msg) if read is not None else None
        if slots is not None:  # a python-can Message's slots in one read (compiled)
            self.keep(slots[F_TIMESTAMP], slots[F_ARBITRATION_ID], slots[F_DATA])
            return
        src: Any = msg
        self.keep(src.timestamp, src.arbitration_id, src.data)

    def keep(self, timestamp: Any, arbitration_id: Any, data: Any) -> None:
        """What a call with a message of these fields keeps (a receive loop that read them calls this)."""
        self.frames.append((timestamp, arbitration_id, TO_BYTES(data)))


def take(queue: deque[Any], bus: Any, limit: int) -> list[Any]:
    """Up to ``limit`` messages off ``queue`` that pass ``bus``'s filters, in order (``wgsim``'s
    :meth:`~harness.buses.simbus.SimBus.take_received`): what ``limit`` calls of its ``recv`` return
    but the ``None`` of an empty queue; a message the filters refuse is dropped, as ``recv`` drops it."""
    filters: object = bus._filters
    if filters is None and len(queue) <= limit:  # all of it, in two calls
        out: list[Any] = list(queue)
        queue.clear()
        return out
    out = []
    while queue and len(out) < limit:
        msg = queue.popleft()
        if filters is None or passes_filters(bus, msg):
            out.append(msg)
    return out


def passes_filters(bus: Any, msg: object) -> bool:
    """``bus._matches_filters(msg)`` (python-can's filter check), which never raises: a message it cannot
    judge (an ID that is no int: python-can's check raises ``TypeError``) passes, for the receiver to
    count it malformed, as it would without filters."""
    try:
        return bool(bus._matches_filters(msg))
    except Exception:  # whatever the sender put in the message
        return True
