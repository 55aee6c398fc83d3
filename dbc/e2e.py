"""End-to-end protection in the style of AUTOSAR E2E Profile 1.

Layout used by every message of ``wastegate.dbc``:

* byte 0: CRC-8 SAE J1850 (poly 0x1D, init 0xFF, final xor 0xFF) computed over
  the 16-bit Data ID (low byte first, then high byte) followed by bytes
  1..DLC-1 of the payload;
* bits 8..11: a 4-bit alive counter, incremented by one per transmission
  (wrapping 15 -> 0).

The CRC is table driven for speed; the table is generated from the ``crc``
library's definition of the polynomial, and the tests check the result
against that library and the AUTOSAR known-answer vectors.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Final

import crc

COUNTER_MODULO: Final = 16


def _make_table() -> tuple[int, ...]:
    # One-byte CRCs with zero init/xor of the J1850 polynomial are exactly the
    # lookup table of the byte-wise algorithm.
    cfg = crc.Crc8.SAEJ1850.value
    raw = crc.Configuration(
        width=cfg.width,
        polynomial=cfg.polynomial,
        init_value=0,
        final_xor_value=0,
        reverse_input=cfg.reverse_input,
        reverse_output=cfg.reverse_output,
    )
    calc = crc.Calculator(raw)
    return tuple(calc.checksum(bytes([i])) for i in range(256))


# Final: compiled code reads these as C statics, not from the module's dict
CRC_TABLE: Final[tuple[int, ...]] = _make_table()
CRC_BYTES: Final[bytes] = bytes(CRC_TABLE)  # the same table, whose entries compiled code reads as machine integers
CRC_INIT: Final[int] = crc.Crc8.SAEJ1850.value.init_value
CRC_XOR: Final[int] = crc.Crc8.SAEJ1850.value.final_xor_value


def crc8_j1850(data: bytes | bytearray, init: int = CRC_INIT) -> int:
    """CRC-8 SAE J1850 of ``data`` (check value of b"123456789" is 0x4B)."""
    value = init
    table = CRC_TABLE
    for byte in data:
        value = table[value ^ byte]
    return value ^ CRC_XOR


def e2e_crc(data_id: int, payload: bytes | bytearray) -> int:
    """The E2E CRC of a frame: over the Data ID and payload bytes 1..n-1."""
    table = CRC_TABLE
    value = table[CRC_INIT ^ (data_id & 0xFF)]
    value = table[value ^ ((data_id >> 8) & 0xFF)]
    for byte in payload[1:]:
        value = table[value ^ byte]
    return value ^ CRC_XOR


def e2e_crc_bytes(data_id: int, payload: bytes) -> int:
    """:func:`e2e_crc` of a ``bytes`` (compiled, its bytes and the table's are read as machine integers)."""
    table = CRC_BYTES
    value = table[CRC_INIT ^ (data_id & 0xFF)]
    value = table[value ^ ((data_id >> 8) & 0xFF)]
    for i in range(1, len(payload)):
        value = table[value ^ payload[i]]
    return value ^ CRC_XOR


# The CRC is linear over GF(2) in the register and the bytes (the table of zero init and final xor is),
# so the CRC of a payload of fixed length is a constant (the Data ID's bytes and the init value, carried
# through the payload's length) xor one table entry per payload byte, the table of that byte's distance
# from the end; two bytes at a time, one entry of a 64 KiB table per byte pair.
_POWERS: list[bytes] = [bytes(range(256)), CRC_BYTES]  # [k]: the table applied k times
_PAIRS: dict[int, bytes] = {}  # [k]: a byte pair, its first byte k bytes from the end, the last one 1


def _power(k: int) -> bytes:
    powers = _POWERS
    while len(powers) <= k:
        powers.append(powers[-1].translate(CRC_BYTES))
    return powers[k]


def _pair(k: int) -> bytes:
    table = _PAIRS.get(k)
    if table is None:
        first, second = _power(k), _power(k - 1)
        # the row of second byte h: the first byte's table, each entry xor the second byte's
        xors = [bytes(v ^ c for v in range(256)) for c in range(256)]
        table = _PAIRS[k] = b"".join(first.translate(xors[second[h]]) for h in range(256))
    return table


def crc_terms(data_id: int, length: int) -> tuple[int, tuple[tuple[int, int, bytes], ...]]:
    """:func:`e2e_crc` of a ``length``-byte payload ``w`` (as one little-endian integer) is
    ``const ^ table[(w >> shift) & mask]`` xored over the terms ``(shift, mask, table)``: (const, terms).

    Bytes 1.. two at a time (mask 0xFFFF), the last one alone when their count is odd (mask 0xFF);
    :func:`crc_of_word` evaluates it, and straight-line code can (:func:`dbc.fastpack.generated_e2e`).
    """
    if length < 1:
        raise ValueError("an E2E payload has at least its CRC byte")
    value = CRC_TABLE[CRC_INIT ^ (data_id & 0xFF)]
    value = CRC_TABLE[value ^ ((data_id >> 8) & 0xFF)]
    const = _power(length - 1)[value] ^ CRC_XOR
    terms: list[tuple[int, int, bytes]] = []
    i = 1
    while i + 1 < length:
        terms.append((8 * i, 0xFFFF, _pair(length - i)))
        i += 2
    if i < length:
        terms.append((8 * i, 0xFF, CRC_BYTES))
    return const, tuple(terms)


def crc_of_word(const: int, terms: tuple[tuple[int, int, bytes], ...], word: int) -> int:
    """The CRC :func:`crc_terms` describes, of the payload ``word``: the reference of the generated code."""
    value = const
    for shift, mask, table in terms:
        value ^= table[(word >> shift) & mask]
    return value


def protect(data_id: int, payload: bytearray, counter: int) -> None:
    """Write ``counter`` (bits 8..11) and the CRC (byte 0) into ``payload`` in place."""
    payload[1] = (payload[1] & 0xF0) | (counter & 0x0F)
    payload[0] = e2e_crc(data_id, payload)


def counter_of(payload: bytes | bytearray) -> int:
    """The alive counter carried in ``payload``."""
    return payload[1] & 0x0F


class E2EStatus(enum.Enum):
    """What the receiver concludes about one received frame."""

    OK = "OK"
    REPEATED = "REPEATED"
    WRONG_SEQUENCE = "WRONG_SEQUENCE"
    WRONG_CRC = "WRONG_CRC"
    WRONG_LENGTH = "WRONG_LENGTH"
    UNKNOWN_ID = "UNKNOWN_ID"
    OUT_OF_RANGE = "OUT_OF_RANGE"
    WRONG_MAC = "WRONG_MAC"  # an authenticated frame (dbc.secoc) whose MAC does not verify

    @property
    def usable(self) -> bool:
        """Whether the frame's values may be used by the application."""
        return self is E2EStatus.OK


@dataclass
class SequenceCheck:
    """Alive-counter supervision of one received message.

    ``max_delta`` is the largest counter step still accepted: a step of 1 is
    the normal case, steps 2..max_delta mean that ``step - 1`` frames were
    lost (accepted, counted), larger steps are WRONG_SEQUENCE and a step of 0
    is REPEATED.  After a WRONG_SEQUENCE the next frame re-synchronises.
    """

    max_delta: int = 3
    last: int | None = None

    def check(self, counter: int) -> tuple[E2EStatus, int]:
        """Classify ``counter``; returns (status, frames lost before it)."""
        last = self.last
        if last is None:
            self.last = counter
            return E2EStatus.OK, 0
        delta = (counter - last) % COUNTER_MODULO
        if delta == 0:
            return E2EStatus.REPEATED, 0
        self.last = counter
        if delta > self.max_delta:
            return E2EStatus.WRONG_SEQUENCE, 0
        return E2EStatus.OK, delta - 1

    def reset(self) -> None:
        """Forget the last counter (next frame is accepted as the first)."""
        self.last = None
