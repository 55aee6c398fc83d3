"""Table-driven bit packing for the hot path, checked against cantools.

cantools is the reference codec of the bench; for the 1 kHz messages its
generic path costs ~10 us an encode.  For messages whose signals are all
little-endian integers (every message of ``wastegate.dbc``), the frame is one
little-endian integer and each signal a masked shift of it.  Each message
gets, once, a tuple of per-signal specs (:class:`Field`: name, start bit,
length, signedness, scale, offset, limits, and whether the decoder's range
check can fail at all) built from the cantools ``Message``; :meth:`FastPacker.encode`
and :meth:`FastPacker.decode` loop over it.  The module is plain typed
Python, compiled with the other hot-path modules by ``tools/build_native.py``.
A decode range check that no raw value of the field can fail (a 1-bit flag,
a full-range scaled field) is left out.  The tests encode and decode every
message with both paths and require identical bytes, values and rejections.

Compiled (:data:`NATIVE`), the frame is packed in two 32-bit halves and
unpacked byte by byte, so that every operation stays on machine integers (a
64-bit frame as one integer is a heap object in compiled code as in Python),
and ``round`` is :func:`dbc.fastmath.round_half_even`.  Interpreted, each
message's encoder and decoder are straight-line Python written once from the
same specs (:func:`generated`), on the one integer with the builtin ``round``;
the table-driven loop on the one integer (:meth:`FastPacker.decode_word`,
``_pack``) is their reference.  The tests compare the ways on every message.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from typing import Any, Final, final

from cantools.database.can import Message

from dbc.e2e import E2EStatus, crc_terms, e2e_crc_bytes, protect
from dbc.errors import EncodeError
from dbc.fastmath import NATIVE, round_half_even

TOLERANCE: Final = 1e-9  # the limits' tolerance, so that the extreme raw step (65535 * 0.0001) passes


def supports(message: Message) -> bool:
    """Whether ``message`` can be packed by this module."""
    return not message.is_multiplexed() and all(
        s.byte_order == "little_endian" and not s.is_float for s in message.signals
    )


def _always_in_range(
    length: int, signed: bool, scale: float, offset: float, identity: bool, low: float, high: float
) -> bool:
    """Whether every raw value of a field decodes within its limits (the decoder's check can go).

    ``r * scale + offset`` in floats is monotonic in ``r`` (rounding is), so
    the two extreme raw values decide; they are evaluated with the decoder's
    own expression.
    """
    raws = (-(1 << (length - 1)), (1 << (length - 1)) - 1) if signed else (0, (1 << length) - 1)
    values = [r if identity else r * scale + offset for r in raws]
    return all(low - TOLERANCE <= v <= high + TOLERANCE for v in values)


@final
class Field:
    """One signal of a message, as the packer needs it."""

    def __init__(
        self,
        name: str,
        start: int,
        length: int,
        signed: bool,
        scale: Any,  # int or float, as cantools has it
        offset: Any,
        identity: bool,
        low: float,
        high: float,
        check: bool,
    ) -> None:
        self.name = sys.intern(name)  # the same object as the literals a step keys its values with: lookups by identity
        self.start = start
        self.length = length
        self.signed = signed
        self.scale: float = float(scale)
        self.offset: float = float(offset)
        self.identity = identity  # scale 1, offset 0: the raw integer is the value
        # an integer scale and offset (as the DBC parser gives them, e.g. 1 and -40) decode to an int, as in Python
        self.ints = type(scale) is int and type(offset) is int
        self.int_scale = int(scale) if self.ints else 0
        self.int_offset = int(offset) if self.ints else 0
        self.low = low
        self.high = high
        self.check = check  # whether a decoded value can fall outside [low, high]
        self.mask = (1 << length) - 1
        self.sign_bit = length - 1
        self.span = 1 << length
        self.low_tol = low - TOLERANCE
        self.high_tol = high + TOLERANCE
        # where it lies in the payload: first byte, the shift within it, and the bytes it spans
        self.byte = start >> 3
        self.shift = start & 7
        self.nbytes = (self.shift + length + 7) >> 3


def fields_of(message: Message) -> tuple[Field, ...]:
    """The per-signal specs of ``message``, in the DBC's signal order."""
    out = []
    for s in message.signals:
        # through Any, not cantools' declared float: an int scale/offset (1, -40) must stay an int, which a
        # compiled read of a float attribute would convert
        conversion: Any = s.conversion
        scale, offset = conversion.scale, conversion.offset
        identity = scale == 1 and offset == 0
        low = float(s.minimum) if s.minimum is not None else float("-inf")
        high = float(s.maximum) if s.maximum is not None else float("inf")
        check = not _always_in_range(s.length, s.is_signed, scale, offset, identity, low, high)
        out.append(Field(s.name, s.start, s.length, s.is_signed, scale, offset, identity, low, high, check))
    return tuple(out)


def generated(message: Message, crc: str, counter: str) -> tuple[Callable[..., bytearray], Callable[..., Any]]:
    """Straight-line Python of :meth:`FastPacker.encode` and :meth:`FastPacker.decode_word` for
    ``message``, written and compiled once: the interpreted way (a loop over the fields costs twice
    as much in the interpreter; compiled, the loop is the faster).  The same bytes, values, errors and
    rejections; the tests compare the three ways on every message."""
    return _generate(message, crc, counter, None)


def generated_e2e(
    message: Message, crc: str, counter: str, data_id: int
) -> tuple[Callable[..., bytearray], Callable[..., Any]]:
    """:func:`generated` with E2E, for ``data_id``: ``encode(values, counter)`` is :meth:`FastPacker.encode`
    then :func:`dbc.e2e.protect`; ``decode(data)`` is :data:`E2EStatus.WRONG_CRC` for a payload
    whose byte 0 is not its :func:`dbc.e2e.e2e_crc`, else what the plain decoder returns.  The CRC
    is computed on the payload as one integer (:func:`dbc.e2e.crc_terms`); for a payload of 2 bytes
    or more."""
    return _generate(message, crc, counter, data_id)


def _e2e_layout(fields: tuple[Field, ...], crc: str, counter: str) -> bool:
    """Whether the CRC signal is byte 0, the counter bits 8..11 and no other signal in bits 0..11."""
    for f in fields:
        if f.name == crc:
            if (f.start, f.length) != (0, 8):
                return False
        elif f.name == counter:
            if (f.start, f.length) != (8, 4):
                return False
        elif f.start < 12:
            return False
    return True


def _generate(
    message: Message, crc: str, counter: str, data_id: int | None
) -> tuple[Callable[..., bytearray], Callable[..., Any]]:
    name = message.name
    fields = fields_of(message)
    enc = ["def encode(values, counter):", "    try:"]
    dec = ["def decode(data):", "    w = from_bytes(data, 'little')"]
    terms: list[str] = []
    items: list[str] = []
    app: list[str] = []
    env: dict[str, Any] = {
        "EncodeError": EncodeError, "from_bytes": int.from_bytes, "round": round, "fround": float.__round__
    }  # fmt: skip
    crc_expr = ""
    if data_id is not None:
        if message.length < 2:
            raise ValueError(f"{name}: an E2E payload of {message.length} byte(s) has no counter")
        const, crc_parts = crc_terms(data_id, message.length)
        parts = [str(const)]
        for j, (shift, mask, table) in enumerate(crc_parts):
            env[f"crc{j}"] = table
            parts.append(f"crc{j}[(w >> {shift}) & {mask}]")
        crc_expr = " ^ ".join(parts)
        env["WRONG_CRC"] = E2EStatus.WRONG_CRC
        dec.append(f"    if w & 255 != {crc_expr}: return WRONG_CRC")
    for i, f in enumerate(fields):
        env[f"lo{i}"], env[f"hi{i}"] = f.low_tol, f.high_tol
        env[f"sc{i}"], env[f"of{i}"] = (f.int_scale, f.int_offset) if f.ints else (f.scale, f.offset)
        dec.append(f"    r{i} = (w >> {f.start}) & {f.mask}")
        if f.signed:
            dec.append(f"    if r{i} >> {f.sign_bit}: r{i} -= {f.span}")
        dec.append(f"    v{i} = r{i}" if f.identity else f"    v{i} = r{i} * sc{i} + of{i}")
        if f.check:
            dec.append(f"    if not lo{i} <= v{i} <= hi{i}: return None")
        items.append(f"{f.name!r}: v{i}")
        if f.name == crc:
            continue  # zero at encode time
        if f.name == counter:
            terms.append(f"((counter & {f.mask}) << {f.start})")
            continue
        app.append(f.name)
        enc.append(f"        v{i} = values[{f.name!r}]")
        enc.append(f"        if not lo{i} <= v{i} <= hi{i}:")  # also false for NaN
        enc.append(f"            raise EncodeError(f'{name}.{f.name}: {{v{i}!r}} outside [{f.low}, {f.high}]')")
        # round() of a float is float.__round__ (called directly: half the cost), of anything else its own
        if f.identity:
            rounded = f"(fround(v{i}) if type(v{i}) is float else round(v{i}))"
            enc.append(f"        r{i} = v{i} if type(v{i}) is int else {rounded}")
        else:
            enc.append(f"        y{i} = (v{i} - of{i}) / sc{i}")
            enc.append(f"        r{i} = fround(y{i}) if type(y{i}) is float else round(y{i})")
        terms.append(f"((r{i} & {f.mask}) << {f.start})")
    enc.append("    except KeyError as err:")
    enc.append(f"        raise EncodeError(f'{name}: missing signal {{err.args[0]!r}}') from None")
    enc.append(f"    if len(values) != {len(app)}:")
    enc.append(f"        raise EncodeError(f'{name}: unknown signals {{sorted(set(values) - APP)}}')")
    if data_id is None:
        enc.append(f"    return bytearray(({' | '.join(terms) or '0'}).to_bytes({message.length}, 'little'))")
    else:
        # what protect() writes: the counter in bits 8..11 and the CRC in byte 0 (already so in the E2E layout)
        packed = " | ".join(terms) or "0"
        if _e2e_layout(fields, crc, counter):
            enc.append(f"    w = {packed}")
        else:
            enc.append(f"    w = (({packed}) & ~0xFFF) | ((counter & 15) << 8)")
        enc.append(f"    return bytearray((w | ({crc_expr})).to_bytes({message.length}, 'little'))")
    dec.append("    return {" + ", ".join(items) + "}")
    env["APP"] = frozenset(app)
    # our own text, written from the DBC's numbers
    exec(compile("\n".join(enc), f"<encode {name}>", "exec"), env)
    exec(compile("\n".join(dec), f"<decode {name}>", "exec"), env)
    return env["encode"], env["decode"]


@final
class FastPacker:
    """Encoder/decoder of one message.

    ``crc`` and ``counter`` name the signals the caller supplies raw: the
    CRC (always 0 at encode time, filled in afterwards) and the alive counter.
    """

    def __init__(self, message: Message, crc: str, counter: str, data_id: int | None = None) -> None:
        if not supports(message):
            raise ValueError(f"{message.name}: only non-multiplexed little-endian integer signals are supported")
        self.name: str = message.name
        self.length: int = message.length
        self.fields: tuple[Field, ...] = fields_of(message)
        self.app: tuple[Field, ...] = tuple(f for f in self.fields if f.name not in (crc, counter))
        self.app_names: frozenset[str] = frozenset(f.name for f in self.app)
        # every signal's name, in order: a decode copies it (a dict of its size, built without resizing)
        self._names: dict[str, Any] = dict.fromkeys(f.name for f in self.fields)
        # interpreted, the straight-line functions (see generated); compiled, the loops below
        self._gen_encode: Callable[..., bytearray] | None = None
        self._gen_decode: Callable[..., Any] | None = None
        # and with E2E for data_id (the CRC on the packed integer): encode_e2e and decode_e2e for that Data
        # ID, which the codec's hot paths call directly (None compiled)
        self.data_id = data_id
        self.e2e_encoder: Callable[[Mapping[str, Any], int], bytearray] | None = None
        self.e2e_decoder: Callable[[bytes | bytearray], dict[str, float] | E2EStatus | None] | None = None
        if not NATIVE:
            self._gen_encode, self._gen_decode = generated(message, crc, counter)
            if data_id is not None and self.length >= 2:
                self.e2e_encoder, self.e2e_decoder = generated_e2e(message, crc, counter, data_id)
        self.counter_start = 0
        self.counter_mask = 0  # no counter signal: nothing of the counter goes in
        for f in self.fields:
            if f.name == counter and f.name != crc:
                self.counter_start, self.counter_mask = f.start, f.mask

    def encode(self, values: Mapping[str, Any], counter: int) -> bytearray:
        """The payload of ``values`` (every application signal) with ``counter``; CRC zero.

        Raises :class:`~dbc.errors.EncodeError` for the first signal, in DBC
        order, that is missing or outside its limits (also NaN), then for
        unknown signals.
        """
        gen = self._gen_encode
        if gen is not None:
            return gen(values, counter)
        lo, hi = self._pack(values, counter)
        return self._payload(lo, hi)

    def encode_e2e(self, values: Mapping[str, Any], counter: int, data_id: int) -> bytearray:
        """:meth:`encode` protected as :func:`dbc.e2e.protect` does it (the counter in bits 8..11, the CRC
        of ``data_id`` and bytes 1.. in byte 0), computed on the packed integers."""
        if not NATIVE or self.length < 2:  # interpreted, protect() is the faster (and it has the short frames)
            gen = self.e2e_encoder
            if gen is not None and data_id == self.data_id:  # interpreted: the straight-line one
                return gen(values, counter)
            payload = self.encode(values, counter)
            protect(data_id, payload, counter)
            return payload
        lo, hi = self._pack(values, counter)
        return self.protect_packed(lo, hi, counter, data_id)

    def protect_packed(self, lo: int, hi: int, counter: int, data_id: int) -> bytearray:
        """The payload of packed bits ``lo`` (0..31) and ``hi`` (32..63) with what :func:`dbc.e2e.protect`
        writes into it (``counter`` in bits 8..11, the CRC of ``data_id`` and bytes 1.. in byte 0); for a
        payload of 2 bytes or more."""
        pdu = self._bytes((lo & 0xFFFFF0FF) | (counter & 0x0F) << 8, hi)
        out = bytearray(pdu)
        out[0] = e2e_crc_bytes(data_id, pdu)  # the CRC read off a bytes: its bytes are machine integers
        return out

    def _payload(self, lo: int, hi: int) -> bytearray:
        return bytearray(self._bytes(lo, hi))

    def _bytes(self, lo: int, hi: int) -> bytes:
        if self.length <= 4:
            return lo.to_bytes(self.length, "little")
        return (lo | hi << 32).to_bytes(self.length, "little")

    def _pack(self, values: Mapping[str, Any], counter: int) -> tuple[int, int]:
        """Bits 0..31 and 32..63 of the payload (CRC zero); the errors of :meth:`encode`."""
        lo = 0
        hi = 0
        plain: dict[str, Any] | None = values if type(values) is dict else None  # compiled: a dict's own lookup
        for f in self.app:
            try:
                v = plain[f.name] if plain is not None else values[f.name]
            except KeyError as err:
                raise EncodeError(f"{self.name}: missing signal {err.args[0]!r}") from None
            # the raw integer (written out here: a call per signal is a fifth of an interpreted encode)
            if type(v) is float:  # the common case, in native floats when compiled
                x: float = v
                if not f.low_tol <= x <= f.high_tol:
                    raise EncodeError(f"{self.name}.{f.name}: {v!r} outside [{f.low}, {f.high}]")
                y = x if f.identity else (x - f.offset) / f.scale
                raw = round_half_even(y) if NATIVE else round(y)
            elif type(v) is int:
                i: int = v
                if not f.low_tol <= i <= f.high_tol:
                    raise EncodeError(f"{self.name}.{f.name}: {v!r} outside [{f.low}, {f.high}]")
                if f.identity:
                    raw = i
                else:
                    y = (i - f.offset) / f.scale
                    raw = round_half_even(y) if NATIVE else round(y)
            else:
                if not f.low_tol <= v <= f.high_tol:
                    raise EncodeError(f"{self.name}.{f.name}: {v!r} outside [{f.low}, {f.high}]")
                raw = (v if type(v) is int else round(v)) if f.identity else round((v - f.offset) / f.scale)
            raw &= f.mask
            start = f.start
            if start >= 32:
                hi |= raw << (start - 32)
            else:
                lo |= raw << start
                if start + f.length > 32:
                    hi |= raw >> (32 - start)
        if len(values) != len(self.app):
            raise EncodeError(f"{self.name}: unknown signals {sorted(set(values) - self.app_names)}")
        ctr, start = counter & self.counter_mask, self.counter_start
        if start >= 32:
            hi |= ctr << (start - 32)
        else:
            lo |= ctr << start
            hi |= ctr >> (32 - start)
        return lo & 0xFFFFFFFF, hi

    def decode(self, data: bytes | bytearray) -> dict[str, float] | None:
        """Every signal's value (the CRC and counter included); None if one is outside its limits."""
        gen = self._gen_decode
        if gen is not None:  # interpreted: the straight-line decoder
            decoded: dict[str, float] | None = gen(data)
            return decoded
        # compiled byte reads need a bytes (a bytearray's are a Python call each)
        return self.decode_bytes(data if type(data) is bytes else bytes(data))

    def decode_e2e(self, data: bytes | bytearray, data_id: int) -> dict[str, float] | E2EStatus | None:
        """:meth:`decode` of a payload whose byte 0 is its :func:`dbc.e2e.e2e_crc` for ``data_id``, else
        :data:`E2EStatus.WRONG_CRC`; ``data`` of the message's length (2 bytes or more)."""
        gen = self.e2e_decoder
        if gen is not None and data_id == self.data_id:  # interpreted: the straight-line one
            return gen(data)
        pdu = data if type(data) is bytes else bytes(data)
        if e2e_crc_bytes(data_id, pdu) != pdu[0]:
            return E2EStatus.WRONG_CRC
        return self.decode(pdu)

    def decode_word(self, data: bytes | bytearray) -> dict[str, float] | None:
        """:meth:`decode` with the payload as one integer, table-driven: the reference of the interpreted
        straight-line decoder (:func:`generated`)."""
        return self._unpack(data, b"", False)

    def decode_bytes(self, data: bytes) -> dict[str, float] | None:
        """:meth:`decode` of a ``bytes`` byte by byte (the faster compiled: machine integers only)."""
        return self._unpack(data, data, True)

    def _unpack(self, data: bytes | bytearray, pdu: bytes, bytewise: bool) -> dict[str, float] | None:
        word = 0 if bytewise else int.from_bytes(data, "little")
        out: dict[str, Any] = self._names.copy()
        for f in self.fields:
            if bytewise:  # the field's bytes of pdu, lowest first
                i = f.byte
                r = pdu[i]
                n = f.nbytes
                s = 8
                while n > 1:
                    i += 1
                    r |= pdu[i] << s
                    s += 8
                    n -= 1
                r = (r >> f.shift) & f.mask
            else:
                r = (word >> f.start) & f.mask
            if f.signed and r >> f.sign_bit:
                r -= f.span
            if f.identity or f.ints:
                if not f.identity:
                    r = r * f.int_scale + f.int_offset
                if f.check and not f.low_tol <= r <= f.high_tol:
                    return None
                out[f.name] = r
            else:
                v = r * f.scale + f.offset
                if f.check and not f.low_tol <= v <= f.high_tol:
                    return None
                out[f.name] = v
        return out
