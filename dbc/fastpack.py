"""Compiled bit packing for the hot path, checked against cantools.

cantools is the reference codec of the bench; for the 1 kHz messages its
generic path costs ~10 us an encode.  For messages whose signals are all
little-endian integers (every message of ``wastegate.dbc``), the frame is one
little-endian integer and each signal a masked shift of it.  This module
writes, once per message, a straight-line Python function for each
direction (range checks folded in) and compiles it; encode drops from ~10 us
to ~2 us.  A decode range check that no raw value of the field can fail (a
1-bit flag, a full-range scaled field) is left out.  The tests encode and decode every message with both paths and
require identical bytes, values and rejections.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from cantools.database.can import Message

from dbc.errors import EncodeError

EncodeFn = Callable[[Mapping[str, float], int], bytearray]
DecodeFn = Callable[[bytes | bytearray], "dict[str, float] | None"]


def supports(message: Message) -> bool:
    """Whether ``message`` can be compiled by this module."""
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
    return all(low - 1e-9 <= v <= high + 1e-9 for v in values)


class FastPacker:
    """Compiled encoder/decoder of one message.

    ``fixed`` names the signals the caller supplies raw: the CRC (always 0
    at encode time, filled in afterwards) and the alive counter.
    """

    def __init__(self, message: Message, crc: str, counter: str) -> None:
        if not supports(message):
            raise ValueError(f"{message.name}: only non-multiplexed little-endian integer signals are supported")
        self.name = message.name
        self.length = message.length
        enc: list[str] = ["def encode(values, counter):"]
        enc.append("    try:")
        terms: list[str] = []
        dec: list[str] = ["def decode(data):", "    w = from_bytes(data, 'little')"]
        out_items: list[str] = []
        app: list[str] = []
        env: dict[str, Any] = {"EncodeError": EncodeError, "from_bytes": int.from_bytes, "round": round}
        for i, s in enumerate(message.signals):
            mask = (1 << s.length) - 1
            scale, offset = s.conversion.scale, s.conversion.offset
            identity = scale == 1 and offset == 0
            low = float(s.minimum) if s.minimum is not None else float("-inf")
            high = float(s.maximum) if s.maximum is not None else float("inf")
            env[f"lo{i}"], env[f"hi{i}"], env[f"sc{i}"], env[f"of{i}"] = low, high, scale, offset
            # decode: shift, mask, sign, scale; range check with a half-step tolerance for float rounding
            dec.append(f"    r{i} = (w >> {s.start}) & {mask}")
            if s.is_signed:
                dec.append(f"    if r{i} >> {s.length - 1}: r{i} -= {1 << s.length}")
            dec.append(f"    v{i} = r{i}" if identity else f"    v{i} = r{i} * sc{i} + of{i}")
            if not _always_in_range(s.length, s.is_signed, scale, offset, identity, low, high):
                dec.append(f"    if not lo{i} - 1e-9 <= v{i} <= hi{i} + 1e-9: return None")
            out_items.append(f"{s.name!r}: v{i}")
            if s.name == crc:
                continue  # zero at encode time
            if s.name == counter:
                terms.append(f"((counter & {mask}) << {s.start})")
                continue
            app.append(s.name)
            enc.append(f"        v{i} = values[{s.name!r}]")
            # the limits with a 1e-9 tolerance, so that a value computed from the
            # extreme raw step (65535 * 0.0001 = 6.5535000000000005) is accepted;
            # the comparison is also false for NaN
            enc.append(f"        if not lo{i} - 1e-9 <= v{i} <= hi{i} + 1e-9:")
            enc.append(f"            raise EncodeError(f'{self.name}.{s.name}: {{v{i}!r}} outside [{low}, {high}]')")
            raw = f"v{i}" if identity else f"round((v{i} - of{i}) / sc{i})"
            if identity:
                enc.append(f"        if type(v{i}) is not int: v{i} = round(v{i})")
            terms.append(f"(({raw} & {mask}) << {s.start})")
        enc.append("    except KeyError as err:")
        enc.append(f"        raise EncodeError(f'{self.name}: missing signal {{err.args[0]!r}}') from None")
        enc.append(f"    if len(values) != {len(app)}:")
        enc.append(f"        raise EncodeError(f'{self.name}: unknown signals {{sorted(set(values) - APP)}}')")
        enc.append(f"    return bytearray(({' | '.join(terms) or '0'}).to_bytes({self.length}, 'little'))")
        dec.append("    return {" + ", ".join(out_items) + "}")
        env["APP"] = frozenset(app)
        exec(compile("\n".join(enc), f"<encode {self.name}>", "exec"), env)
        exec(compile("\n".join(dec), f"<decode {self.name}>", "exec"), env)
        self.encode: EncodeFn = env["encode"]
        self.decode: DecodeFn = env["decode"]
