"""Load the bench DBC once; encode and decode its frames with E2E protection.

The codec is pure: it turns physical values into ``(frame_id, bytes)`` and
received ``(frame_id, bytes)`` back into physical values plus an
:class:`~dbc.e2e.E2EStatus`.  It never touches a bus or a clock.

Encoding is strict (cantools ``strict=True``): an unknown or missing signal,
a NaN/inf or an out-of-range value raises :class:`~dbc.errors.EncodeError`.
Decoding never raises for what a bus can deliver: a wrong length, a bad CRC,
an unknown ID or an out-of-range field become a status, so the node at the
edge can count it and carry on.

The diagnostic messages (DBC attribute ``DiagTransport`` = ISOTP: the UDS
request and response IDs) carry ISO-TP frames, which have no CRC or alive
counter of their own.  They are not :attr:`Codec.specs`; the codec lists
them in :attr:`Codec.raw` and a :class:`Receiver` hands them on as they are
(``Decoded.data``), never E2E-checked.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any, Final, NamedTuple

import cantools
import cantools.database
from cantools.database.can import Message

from dbc import fastpack
from dbc.e2e import E2EStatus, SequenceCheck, counter_of, e2e_crc, e2e_crc_bytes, protect
from dbc.errors import CodecError, EncodeError, UnknownMessageError
from dbc.fastmath import NATIVE
from dbc.fastpack import FastPacker
from dbc.secoc import SecOc

# an event message's first frame after this long starts a new sequence, whatever its counter
EVENT_RESYNC_S: Final = 0.1

# the package's directory, not this module's file: a compiled build of this module lives elsewhere (harness.native)
DBC_PATH = Path(str(resources.files("dbc").joinpath("wastegate.dbc")))


class Decoded(NamedTuple):
    """One received frame as the application sees it."""

    name: str | None
    signals: Mapping[str, float]
    status: E2EStatus
    counter: int = -1
    lost: int = 0
    data: bytes = b""  # the payload of a raw (diagnostic) frame; empty for an E2E message


_EMPTY: Final[Mapping[str, float]] = {}
_new_tuple: Final = tuple.__new__


_DECODED: Final = Decoded  # the class as a C static when compiled


def _tuple_maker() -> Any:
    """The C helper's ``new(cls, *values)`` (``dbc/_ctuple.c``), or None: interpreted, or not built."""
    if not NATIVE:
        return None
    try:
        return importlib.import_module("dbc._ctuple").new  # served only with the compiled modules
    except (ImportError, AttributeError):
        return None


_MAKE_TUPLE: Final = _tuple_maker()


def make_decoded(name: str | None, signals: Mapping[str, float], status: E2EStatus, counter: int, lost: int) -> Decoded:
    """``Decoded(name, signals, status, counter, lost)``, without the class's Python ``__new__`` (half the
    cost of a frame's decode, compiled): the same tuple.  Compiled, the C helper builds it (a third of
    what ``tuple.__new__`` costs through its slot wrapper)."""
    make = _MAKE_TUPLE
    if make is not None:
        made: Decoded = make(_DECODED, name, signals, status, counter, lost, b"")
        return made
    return _new_tuple(_DECODED, (name, signals, status, counter, lost, b""))


@dataclass(frozen=True)
class MessageSpec:
    """What the codec needs to know about one DBC message."""

    name: str
    frame_id: int
    length: int
    data_id: int
    cycle_time_s: float | None
    senders: tuple[str, ...]
    crc_signal: str
    counter_signal: str
    app_signals: tuple[str, ...]
    ranges: Mapping[str, tuple[float, float]] = field(repr=False)
    message: Message = field(repr=False)
    packer: FastPacker | None = field(default=None, repr=False)
    auth_bytes: int = 0  # SecOC: MAC bytes after the payload when a key is used (DBC attribute SecOC_AuthBytes)


@dataclass(frozen=True)
class RawSpec:
    """A diagnostic message of the DBC: raw frames (ISO-TP), no signals decoded, no E2E."""

    name: str
    frame_id: int
    length: int  # the longest payload; a frame may be shorter (ISO-TP without padding)


def is_raw(msg: Message) -> bool:
    """Whether ``msg`` carries raw diagnostic frames (DBC attribute ``DiagTransport`` = ISOTP)."""
    attrs = msg.dbc.attributes if msg.dbc else {}
    attr = attrs.get("DiagTransport")
    return attr is not None and attr.value in (1, "ISOTP")


def _spec(msg: Message) -> MessageSpec:
    names = [s.name for s in msg.signals]
    crc_name = next(n for n in names if n.endswith("_CRC"))
    ctr_name = next(n for n in names if n.endswith("_Counter"))
    ranges = {
        s.name: (float(s.minimum), float(s.maximum))
        for s in msg.signals
        if s.minimum is not None and s.maximum is not None
    }
    data_id = int(msg.dbc.attributes["E2E_DataID"].value) if msg.dbc else msg.frame_id
    auth = msg.dbc.attributes.get("SecOC_AuthBytes") if msg.dbc else None
    return MessageSpec(
        name=sys.intern(msg.name),  # the same object as the steps' literals: dict lookups by identity
        frame_id=msg.frame_id,
        length=msg.length,
        data_id=data_id,
        cycle_time_s=msg.cycle_time / 1000.0 if msg.cycle_time else None,
        senders=tuple(msg.senders),
        crc_signal=crc_name,
        counter_signal=ctr_name,
        app_signals=tuple(n for n in names if n not in (crc_name, ctr_name)),
        ranges=ranges,
        message=msg,
        packer=FastPacker(msg, crc_name, ctr_name, data_id) if fastpack.supports(msg) else None,
        auth_bytes=int(auth.value) if auth is not None else 0,
    )


class Codec:
    """Encode/decode every message of one DBC file, with E2E protection.

    ``fast=True`` packs bits with :class:`~dbc.fastpack.FastPacker` where the
    message allows it; ``fast=False`` uses cantools for everything (the
    reference the fast path is tested against).
    """

    def __init__(self, path: Path | str = DBC_PATH, fast: bool = True) -> None:
        self.path = Path(path)
        self.fast = fast
        try:
            database = cantools.database.load_file(str(self.path), strict=True)
        except (OSError, cantools.database.UnsupportedDatabaseFormatError) as err:
            raise CodecError(f"cannot load {self.path}: {err}") from err
        if not isinstance(database, cantools.database.can.Database):
            raise CodecError(f"{self.path} is not a CAN database")
        self.database: cantools.database.can.Database = database
        self.specs: dict[str, MessageSpec] = {}  # the E2E-protected messages
        self.by_id: dict[int, MessageSpec] = {}
        self.raw: dict[str, RawSpec] = {}  # the diagnostic messages (raw ISO-TP frames)
        for msg in self.database.messages:
            if is_raw(msg):
                name = sys.intern(msg.name)
                self.raw[name] = RawSpec(name, msg.frame_id, msg.length)
                continue
            spec = _spec(msg)
            if not fast:
                spec = replace(spec, packer=None)
            self.specs[spec.name] = spec
            self.by_id[spec.frame_id] = spec
        # every identifier of the DBC, E2E and raw: a frame at any other is an unknown ID
        self.known_ids: frozenset[int] = frozenset(self.by_id) | {r.frame_id for r in self.raw.values()}

    def secured(self) -> dict[int, tuple[int, int, int]]:
        """SecOC layout of the messages that carry a MAC with a key: frame ID -> (Data ID, length, MAC bytes)."""
        return {s.frame_id: (s.data_id, s.length, s.auth_bytes) for s in self.specs.values() if s.auth_bytes}

    def frame_id(self, name: str) -> int:
        """The identifier of message ``name``, E2E or raw; raises UnknownMessageError."""
        raw = self.raw.get(name)
        return raw.frame_id if raw is not None else self.spec(name).frame_id

    def spec(self, name: str) -> MessageSpec:
        """The spec of message ``name``; raises UnknownMessageError."""
        try:
            return self.specs[name]
        except KeyError:
            raise UnknownMessageError(f"no message {name!r} in {self.path.name}") from None

    def encode(self, name: str, values: Mapping[str, float], counter: int) -> tuple[int, bytes]:
        """Frame ``name`` from physical ``values`` with alive ``counter``.

        ``values`` must hold every application signal (not the CRC or the
        counter).  Returns ``(frame_id, payload)``.
        """
        frame_id, payload = self.encode_payload(name, values, counter)
        return frame_id, bytes(payload)

    def encode_payload(self, name: str, values: Mapping[str, float], counter: int) -> tuple[int, bytearray]:
        """:meth:`encode` without its final copy: the payload is a new bytearray that the caller owns."""
        spec = self.specs.get(name) or self.spec(name)
        if spec.packer is not None:
            return spec.frame_id, spec.packer.encode_e2e(values, counter, spec.data_id)
        payload = self._encode_reference(spec, values, counter)
        protect(spec.data_id, payload, counter)
        return spec.frame_id, payload

    def e2e_encoder(self, name: str) -> tuple[int, Callable[[Mapping[str, Any], int], bytearray]] | None:
        """Interpreted, ``(frame_id, encode)`` of message ``name``: ``encode(values, counter)`` is the payload
        :meth:`encode_payload` returns, straight-line (:func:`dbc.fastpack.generated_e2e`); None compiled, or
        for a message without a fast packer.  Raises UnknownMessageError."""
        spec = self.spec(name)
        packer = self._straight_packer(spec)
        return None if packer is None or packer.e2e_encoder is None else (spec.frame_id, packer.e2e_encoder)

    def e2e_decoder(self, name: str) -> Callable[[bytes | bytearray], dict[str, float] | E2EStatus | None] | None:
        """Interpreted, the straight-line :meth:`dbc.fastpack.FastPacker.decode_e2e` of message ``name`` for its
        Data ID; None compiled, or for a message without a fast packer.  Raises UnknownMessageError."""
        packer = self._straight_packer(self.spec(name))
        return None if packer is None else packer.e2e_decoder

    @staticmethod
    def _straight_packer(spec: MessageSpec) -> FastPacker | None:
        """The spec's packer if its straight-line E2E functions are for the spec's own Data ID."""
        packer = spec.packer
        return packer if packer is not None and packer.data_id == spec.data_id else None

    def _encode_reference(self, spec: MessageSpec, values: Mapping[str, float], counter: int) -> bytearray:
        name = spec.name
        full: dict[str, float] = {spec.crc_signal: 0, spec.counter_signal: counter & 0x0F}
        for key, value in values.items():
            if key not in spec.ranges or key in (spec.crc_signal, spec.counter_signal):
                raise EncodeError(f"{name}: unknown signals {[key]}")
            low, high = spec.ranges[key]
            if not low - 1e-9 <= value <= high + 1e-9:  # as the fast path; also false for NaN
                raise EncodeError(f"{name}.{key}: {value!r} outside [{low}, {high}]")
            full[key] = min(max(value, low), high)  # cantools' strict check has no tolerance
        if len(full) != len(spec.ranges):
            missing = sorted(set(spec.app_signals) - set(values))
            raise EncodeError(f"{name}: missing signal {missing[0]!r}")
        try:
            raw = spec.message.encode(full, scaling=True, padding=False, strict=True)
        except (cantools.database.EncodeError, ValueError, KeyError) as err:
            raise EncodeError(f"{name}: {err}") from err
        return bytearray(raw)

    def decode(self, frame_id: int, data: bytes | bytearray, secured: bool = False) -> Decoded:
        """Physical values of a received frame and its stateless E2E verdict.

        The counter sequence is judged by :class:`Receiver`; here the status
        is one of OK, WRONG_LENGTH, WRONG_CRC, UNKNOWN_ID, OUT_OF_RANGE.  With
        ``secured`` a secured PDU (:mod:`dbc.secoc`: DLC = length +
        ``auth_bytes``) is decoded as a listener without the key sees it: its
        MAC unchecked (a recording's reader).
        """
        spec = self.by_id.get(frame_id)
        if spec is None:
            return Decoded(None, _EMPTY, E2EStatus.UNKNOWN_ID)
        if len(data) != spec.length:
            if not secured or not spec.auth_bytes or len(data) != spec.length + spec.auth_bytes:
                return Decoded(spec.name, _EMPTY, E2EStatus.WRONG_LENGTH)
            data = data[: spec.length]  # a secured PDU: its MAC is the receiver's business (Receiver, secoc)
        if e2e_crc(spec.data_id, data) != data[0]:
            return Decoded(spec.name, _EMPTY, E2EStatus.WRONG_CRC)
        signals = spec.packer.decode(data) if spec.packer is not None else self._decode_reference(spec, data)
        if signals is None:
            return Decoded(spec.name, _EMPTY, E2EStatus.OUT_OF_RANGE, counter_of(data))
        return Decoded(spec.name, signals, E2EStatus.OK, counter_of(data))

    @staticmethod
    def _decode_reference(spec: MessageSpec, data: bytes | bytearray) -> dict[str, float] | None:
        decoded = spec.message.decode(bytes(data), decode_choices=False, scaling=True)
        if not isinstance(decoded, dict):
            return None  # container messages are not part of this DBC
        signals: dict[str, float] = dict(decoded)  # type: ignore[arg-type]  # all signals are numeric
        for key, (low, high) in spec.ranges.items():
            if not low - 1e-9 <= signals[key] <= high + 1e-9:
                return None
        return signals

    def cycle_time_s(self, name: str) -> float | None:
        """The DBC cycle time of ``name`` in seconds (None: event message)."""
        return self.spec(name).cycle_time_s


class Receiver:
    """Stateful receive side: stateless decode plus per-message counter supervision.

    Event messages (no DBC cycle time: HIL_FaultInject, HIL_EngineCmd) re-synchronise: a frame that
    arrives :data:`EVENT_RESYNC_S` or more after the last accepted one of its message is accepted as the
    first of a new sequence whatever its counter (a new sender starts at 0), as AUTOSAR E2E's state
    machine re-synchronises after a timeout; within that time the counter is checked as for any message.
    The time is :attr:`now`, which the bus port sets before it drains the bus.

    With ``secoc`` (a key), secured messages are verified (:mod:`dbc.secoc`) before anything else.
    """

    def __init__(
        self, codec: Codec, names: tuple[str, ...] | None = None, max_delta: int = 3, secoc: SecOc | None = None
    ) -> None:
        self.codec = codec
        self.now = 0.0  # bench time of the poll (set by the bus port)
        self.now_ms = 0  # freshness time of the poll, ms (set by the bus port when secoc is used)
        self.clock: Callable[[], float] | None = None  # or a clock (s) read at each verification (real time)
        self.secoc = secoc
        wanted = names if names is not None else tuple(codec.specs)
        raw = tuple(n for n in wanted if n in codec.raw)
        e2e = tuple(n for n in wanted if n not in codec.raw)
        self._seq = {codec.spec(n).frame_id: SequenceCheck(max_delta) for n in e2e}
        self._rx = {codec.spec(n).frame_id: (codec.spec(n), self._seq[codec.spec(n).frame_id]) for n in e2e}
        # interpreted: per frame ID the straight-line E2E decoder (empty compiled)
        self._straight = {codec.spec(n).frame_id: dec for n in e2e if (dec := codec.e2e_decoder(n)) is not None}
        self._raw = {codec.raw[n].frame_id: codec.raw[n] for n in raw}
        # event messages: the time of the last accepted frame (-inf: none yet)
        self._event_t: dict[int, float] = {
            codec.spec(n).frame_id: float("-inf") for n in e2e if codec.spec(n).cycle_time_s is None
        }
        # the IDs this receiver listens to
        self.frame_ids: frozenset[int] = frozenset(self._seq) | frozenset(self._raw)

    def accepts(self, frame_id: int) -> bool:
        """Whether this receiver listens to ``frame_id``."""
        return frame_id in self.frame_ids

    def decode(self, frame_id: int, data: bytes | bytearray) -> Decoded:
        """Decode and supervise the counter; never raises for bus data.

        The same checks as :meth:`Codec.decode` in the same order, written
        out here because this is every node's per-frame hot path.
        """
        entry = self._rx.get(frame_id)
        if entry is None:
            raw = self._raw.get(frame_id)
            if raw is None:
                return Decoded(None, _EMPTY, E2EStatus.UNKNOWN_ID)
            if not 0 < len(data) <= raw.length:
                return Decoded(raw.name, _EMPTY, E2EStatus.WRONG_LENGTH)
            return Decoded(raw.name, _EMPTY, E2EStatus.OK, -1, 0, bytes(data))  # ISO-TP: passed on as it is
        spec, seq = entry
        secoc = self.secoc
        if secoc is not None and frame_id in secoc.secured:
            clock = self.clock
            pdu = secoc.verify(frame_id, data, self.now_ms if clock is None else int(clock() * 1000.0 + 1e-6))
            if pdu is None:
                return Decoded(spec.name, _EMPTY, E2EStatus.WRONG_MAC)
            data = pdu
        if spec.packer is None:
            decoded = self.codec.decode(frame_id, data)
            if decoded.status is not E2EStatus.OK:
                return decoded
            signals = decoded.signals
            counter = data[1] & 0x0F
        else:
            if len(data) != spec.length:
                return Decoded(spec.name, _EMPTY, E2EStatus.WRONG_LENGTH)
            if NATIVE:  # compiled: one bytes, whose bytes the CRC and the unpacking read as machine integers
                pdu = data if type(data) is bytes else bytes(data)
                if e2e_crc_bytes(spec.data_id, pdu) != pdu[0]:
                    return Decoded(spec.name, _EMPTY, E2EStatus.WRONG_CRC)
                unpacked = spec.packer.decode_bytes(pdu)
                counter = pdu[1] & 0x0F
            else:  # interpreted: the straight-line decoder, the CRC checked on the packed integer
                straight = self._straight.get(frame_id)
                got = straight(data) if straight is not None else spec.packer.decode_e2e(data, spec.data_id)
                if isinstance(got, E2EStatus):
                    return Decoded(spec.name, _EMPTY, got)
                unpacked = got
                counter = data[1] & 0x0F
            if unpacked is None:
                return Decoded(spec.name, _EMPTY, E2EStatus.OUT_OF_RANGE, counter)
            signals = unpacked
        event_t = self._event_t
        if event_t and frame_id in event_t:
            now = self.now
            if now - event_t[frame_id] >= EVENT_RESYNC_S:
                seq.reset()
            status, lost = seq.check(counter)
            if status is E2EStatus.OK:
                event_t[frame_id] = now
                return make_decoded(spec.name, signals, status, counter, lost)
            return Decoded(spec.name, _EMPTY, status, counter)
        status, lost = seq.check(counter)
        if status is E2EStatus.OK:
            return make_decoded(spec.name, signals, status, counter, lost)
        return Decoded(spec.name, _EMPTY, status, counter)


@cache
def default_codec() -> Codec:
    """The bench DBC, loaded once per process."""
    return Codec()
