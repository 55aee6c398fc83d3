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
