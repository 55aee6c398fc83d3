"""Authenticated frames in the manner of AUTOSAR SecOC: a truncated AES-CMAC over Data ID, payload and freshness.

Off unless a bench is given a key (``--key FILE``, :func:`load_key`); then
the messages whose DBC attribute ``SecOC_AuthBytes`` is n > 0 are sent as a
*secured PDU*: the message's own bytes as the DBC lays them out (CRC, alive
counter, signals: E2E unchanged) followed by the first n bytes of

    AES-CMAC(key, Data ID (2 bytes, big-endian) || payload || freshness (8 bytes, big-endian))

(RFC 4493, the ``cryptography`` package; one cipher object per key, copied
per frame).  The DBC's messages already fill their frames but for a few
spare bytes up to the classic 8, so the authenticator goes there rather
than into a separate message: a second message per 1 ms frame would double
the control loop's frames and push the bus past 100 %.  The spare bytes
decide the MAC length: WG_Command 4 bytes (32 bits), WG_Feedback and
WG_Demand 2 bytes (16 bits).

**Freshness** is a time stamp, not transmitted: the sender's millisecond on
the host's CLOCK_MONOTONIC, read as the frame is sent (bench time in
simulated time; the receiver reads the clock as it verifies), made strictly
increasing per message (two frames of one message in one millisecond take
the next value).  The receiver tries the values after the last one it
accepted for that message and up to now + :data:`FUTURE_MS` of its own
clock, no further back than now - :data:`PAST_MS`, oldest first: a genuine
frame verifies at the first or second try, frames queued while the
receiver was held up each at the next few; a replayed frame (an old
freshness) verifies at none.  A forged frame is tried against every value
of that window: 4 on a steady 1 ms stream, so that with a 16-bit MAC one
forgery in about 16 000 passes by chance, with 32 bits one in
1 000 000 000; every one that fails is counted and raises a DTC.  Once the
genuine sender has been silent the window is 250 values (about 0.4 ms of
CPU per forged frame), so a poll computes at most :data:`TRIES_PER_POLL`
MACs and drops (counts) the rest: a flood cannot stall the node.  Nodes must share
the time base: every process of one host does; across hosts a synchronised
clock is needed (AUTOSAR's StbM), which the bench does not provide.

A secured message received without its authenticator (the DBC's length),
with a wrong one, or outside the freshness window is ``WRONG_MAC``: counted
(``RxCounters.auth_failed``) and dropped before its alive counter is looked
at, so forged frames cannot disturb the receiver's sequence.  Any other
length is ``WRONG_LENGTH`` as without a key.

**A separate authenticator** (:class:`Authenticator`) for a message without
a spare byte (HIL_FaultInject, 8 bytes): a message of its own (DBC attribute
``SecOC_AuthenticPduId`` names the message it authenticates: HIL_FaultAuth),
sent right after it, as AUTOSAR SecOC's cryptographic PDU beside the
authentic one.  Its 8 bytes: E2E as every message (byte 0 CRC, bits 8-11
its alive counter), bits 12-15 the alive counter of the frame it
authenticates (the message link), byte 2 the low 8 bits of the freshness
value, bytes 3-7 the first 5 bytes of

    AES-CMAC(key, Data ID of the authenticated message || its 8 bytes || freshness (8 bytes, big-endian))

The freshness is the same millisecond time stamp, but with its low bits
sent: the receiver takes the one value of its window (now - PAST_MS ... now
+ FUTURE_MS, 254 values) with those bits, so a frame costs one MAC and a
forgery passes by chance once in 2**40 (10**12).  The sender's step queues
the authenticator with zeros in those fields, and :meth:`SecOc.protect`
fills in link, freshness and MAC (and the CRC again) from the authenticated
frame it sent last, at transmission, where the freshness clock is.  The
receive side, which holds the authenticated frame until its authenticator
comes, is :class:`dbc.secauth.PairedReceiver`.
"""

from __future__ import annotations

import binascii
import hmac
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dbc.e2e import e2e_crc
from dbc.errors import ConfigError

PAST_MS = 250  # a frame older than this no longer verifies (host stalls of 100 ms were seen on a loaded 2-core VM)
FUTURE_MS = 3  # a sender's freshness may run this far ahead (ticks that bunch after a late one: frames in one ms)
TRIES_PER_POLL = 1000  # MACs one poll may compute (about 0.5 ms); the bus port renews it before each
KEY_BYTES = (16, 24, 32)  # AES-128, -192, -256
AUTHENTICATOR_LENGTH = 8  # a separate authenticator's frame (HIL_FaultAuth)
AUTHENTICATOR_MAC_BYTES = 5  # its MAC: 40 bits, bytes 3..7
FRESHNESS_LOW_BITS = 8  # the freshness bits it carries: 256 values cover the window of PAST_MS + FUTURE_MS + 1
PAIR_S = 0.1  # an authenticated frame waits this long (the receiver's time) for its separate authenticator

if PAST_MS + FUTURE_MS + 1 > 1 << FRESHNESS_LOW_BITS:
    raise ConfigError("the freshness window must fit the freshness bits a separate authenticator carries")


@dataclass(frozen=True)
class Authenticator:
    """A separate authenticator message (the cryptographic PDU) and the message it authenticates (the authentic PDU).

    ``frame_id``/``data_id`` the authenticator's own (HIL_FaultAuth), ``authentic_id``/``authentic_data_id``/
    ``authentic_length`` those of the message it authenticates (HIL_FaultInject); the layout is the module's.
    """

    name: str
    frame_id: int
    data_id: int
    authentic_name: str
    authentic_id: int
    authentic_data_id: int
    authentic_length: int


def load_key(path: Path | str) -> bytes:
    """The AES key in ``path``: one line of 32, 48 or 64 hex digits.  A missing or malformed file is one
    :class:`ConfigError` line (the CLI prints it and exits 1)."""
    try:
        text = Path(path).read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as err:
        reason = err.strerror if isinstance(err, OSError) and err.strerror else "not ASCII text"
        raise ConfigError(f"--key {path}: cannot read the key file: {reason}") from None
    try:
        key = binascii.unhexlify(text)
    except (binascii.Error, ValueError):
        key = b""
    if len(key) not in KEY_BYTES:
        raise ConfigError(f"--key {path}: expected one line of 32, 48 or 64 hex digits (an AES key)")
    return key


class SecOc:
    """One node's secured send and receive side: its own freshness state per message, one key.

    ``secured`` maps a frame ID to ``(data_id, pdu_length, auth_bytes)``; ``authenticators`` are the separate
    authenticators (:func:`dbc.secauth.authenticators` reads them from the DBC).
    """

    def __init__(
        self,
        key: bytes,
        secured: dict[int, tuple[int, int, int]],
        authenticators: Iterable[Authenticator] = (),
    ) -> None:
        if len(key) not in KEY_BYTES:
            raise ConfigError("SecOC key: 16, 24 or 32 bytes")
        # imported here: a bench without a key does not load the cryptography package
        from cryptography.hazmat.primitives.ciphers import algorithms
        from cryptography.hazmat.primitives.cmac import CMAC

        self._base: Any = CMAC(algorithms.AES(key))  # copied per frame: the key schedule is done once
        self.secured = dict(secured)
        self.authenticators = {a.frame_id: a for a in authenticators}  # by the authenticator's ID
        self.authentic = {a.authentic_id: a for a in self.authenticators.values()}  # by the authenticated ID
        self._linked = frozenset(self.authenticators) | frozenset(self.authentic)  # both: one look-up per frame sent
        self._last_authentic: dict[int, bytes] = {}  # send side: the authenticated frame sent last, by its ID
        self._tx_fv: dict[int, int] = {}
        self._rx_fv: dict[int, int] = {}
        self.tries = 0  # MACs computed on receive (a forged frame costs up to the window's width)
        self.budget = TRIES_PER_POLL  # MACs left for this poll

    def mac(self, data_id: int, pdu: bytes | bytearray, freshness: int) -> bytes:
        """The full 16-byte CMAC of one PDU."""
        c = self._base.copy()
        c.update(data_id.to_bytes(2, "big") + bytes(pdu) + freshness.to_bytes(8, "big"))
        return c.finalize()

    def protect(self, frame_id: int, data: bytes | bytearray, now_ms: int) -> bytes | bytearray:
        """The secured PDU of ``data`` sent at ``now_ms``; other IDs and lengths as they are (a fault may
        send a frame of the wrong length: the receiver judges it as without a key)."""
        entry = self.secured.get(frame_id)
        if entry is None:
            return self._protect_linked(frame_id, data, now_ms) if frame_id in self._linked else data
        if len(data) != entry[1]:
            return data
        data_id, _, n = entry
        return bytes(data) + self.mac(data_id, data, self._next_fv(frame_id, now_ms))[:n]

    def _next_fv(self, frame_id: int, now_ms: int) -> int:
        """The freshness of a frame sent at ``now_ms``: the millisecond, strictly increasing per message."""
        fv = self._tx_fv.get(frame_id, -1) + 1
        if now_ms > fv:
            fv = now_ms
        self._tx_fv[frame_id] = fv
        return fv

    def _protect_linked(self, frame_id: int, data: bytes | bytearray, now_ms: int) -> bytes | bytearray:
        """An authenticated frame goes as it is and is remembered; its authenticator gets link, freshness, MAC."""
        if frame_id in self.authentic:
            self._last_authentic[frame_id] = bytes(data)
            return data
        auth = self.authenticators[frame_id]
        pdu = self._last_authentic.pop(auth.authentic_id, None)
        if pdu is None or len(data) != AUTHENTICATOR_LENGTH:
            return data  # nothing sent to authenticate (or a fault's length): as the step made it
        fv = self._next_fv(frame_id, now_ms)
        out = bytearray(data)
        out[1] = (out[1] & 0x0F) | ((pdu[1] & 0x0F) << 4)  # the link: the authenticated frame's alive counter
        out[2] = fv & 0xFF
        out[3:8] = self.mac(auth.authentic_data_id, pdu, fv)[:AUTHENTICATOR_MAC_BYTES]
        out[0] = e2e_crc(auth.data_id, out)
        return out

    def check_authenticator(self, frame_id: int, data: bytes | bytearray, pdu: bytes, now_ms: int) -> bool:
        """Whether ``data``, a frame on separate authenticator ``frame_id`` received at ``now_ms``, authenticates
        ``pdu`` (the authenticated frame it follows): link, a fresh freshness value, MAC.  Costs one MAC at most."""
        auth = self.authenticators[frame_id]
        if len(data) != AUTHENTICATOR_LENGTH or len(pdu) != auth.authentic_length:
            return False
        if data[1] >> 4 != pdu[1] & 0x0F:
            return False  # not the frame it is linked to
        # the newest value up to now + FUTURE_MS with the low bits sent: the window's only one, if it is in it
        top = now_ms + FUTURE_MS
        fv = top - ((top - data[2]) & ((1 << FRESHNESS_LOW_BITS) - 1))
        last = self._rx_fv.get(frame_id)
        if fv < now_ms - PAST_MS or fv < 0 or (last is not None and fv <= last):
            return False  # stale, or not after the last one accepted: a replay
        if self.budget <= 0:
            return False
        self.budget -= 1
        self.tries += 1
        tag = self.mac(auth.authentic_data_id, pdu, fv)[:AUTHENTICATOR_MAC_BYTES]
        if not hmac.compare_digest(tag, bytes(data[3:8])):
            return False
        self._rx_fv[frame_id] = fv
        return True

    def verify(self, frame_id: int, data: bytes | bytearray, now_ms: int) -> bytes | bytearray | None:
        """The authentic PDU of a received frame, None if it does not verify (WRONG_MAC); a frame of
        another length than the PDU's or the secured PDU's comes back as it is (WRONG_LENGTH downstream)."""
        entry = self.secured.get(frame_id)
        if entry is None:
            return data
        data_id, length, n = entry
        size = len(data)
        if size != length + n:
            return None if size == length else data
        pdu = bytes(data[:length])
        tag = bytes(data[length:])
        last = self._rx_fv.get(frame_id)
        lo = now_ms - PAST_MS if last is None or last < now_ms - PAST_MS else last + 1
        if lo < 0:
            lo = 0  # freshness starts at 0
        for fv in range(lo, now_ms + FUTURE_MS + 1):
            if self.budget <= 0:
                return None  # this poll's tries are spent: a flood of bad frames does not stall the node
            self.budget -= 1
            self.tries += 1
            if hmac.compare_digest(self.mac(data_id, pdu, fv)[:n], tag):
                self._rx_fv[frame_id] = fv
                return pdu
        return None
