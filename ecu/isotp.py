"""ISO 15765-2 (ISO-TP) on classic CAN, sans-IO: the ECU's end of its diagnostic connection.

Received CAN payloads and ``now`` go in (:meth:`IsoTp.on_frame`), complete
messages come out (:meth:`IsoTp.take`); a message to send goes in
(:meth:`IsoTp.send`) and :meth:`IsoTp.poll` gives, once per step, the CAN
payloads to put on the bus now.  No bus, clock or thread: the ECU's 1 ms
step drives it, so it runs the same in simulated and in real time.

What it does (normal addressing, 11-bit IDs, 8-byte frames):

* single frames (SF), first frame (FF) + consecutive frames (CF) up to
  4095 bytes, flow control (FC) with ContinueToSend / Wait / Overflow;
* on receive it answers a FF with FC(CTS, ``block_size``, ``st_min_ms``),
  and again after every block; a wrong sequence number or N_Cr (no CF for
  1 s) drops the message; a FF longer than ``max_size`` gets FC(Overflow);
* on send it honours the tester's block size and STmin (0..127 ms,
  0xF1..0xF9 = 100..900 µs, reserved values as 127 ms), waits N_Bs (1 s)
  for each FC and gives up after it; every frame it sends is padded to 8
  bytes with ``padding`` (0xCC);
* functional requests are single frames only (ISO 15765-2), so a FF or CF
  on the functional ID is ignored.

Bounded work: one :meth:`poll` returns at most one FC and one data frame,
so a response of n bytes takes about n/7 steps (1 ms each) at STmin 0; a
received frame costs O(8).  Why not can-isotp's ``TransportLayerLogic``:
it imports ``can``, ``threading`` and ``queue`` (the ECU may import only
``dbc``), reads ``time.perf_counter`` for STmin and its timeouts (wall
time, which would break simulated time), and one ``process()`` sends every
CF a FC allows, not one per step.  The tests check this module against
can-isotp's own ``TransportLayer`` on a python-can ``virtual`` bus.
"""

from __future__ import annotations

import enum

SF, FF, CF, FC = 0x0, 0x1, 0x2, 0x3
FS_CTS, FS_WAIT, FS_OVERFLOW = 0, 1, 2
MAX_SIZE = 4095  # the 12-bit FF_DL of classic CAN
TOLERANCE_S = 1e-6  # a step due "at" a time may see it a rounding error early


def st_min_s(raw: int) -> float:
    """The separation time of an FC's STmin byte, in seconds (ISO 15765-2 table)."""
    if raw <= 0x7F:
        return raw / 1000.0
    if 0xF1 <= raw <= 0xF9:
        return (raw - 0xF0) / 10000.0
    return 0.127  # reserved: the longest defined


class _Rx(enum.Enum):
    IDLE = 0
    RECEIVING = 1


class _Tx(enum.Enum):
    IDLE = 0
    WAIT_FC = 1
    SENDING = 2


class IsoTp:
    """One ISO-TP endpoint (the ECU's): receive on the physical and functional IDs, send on the response ID."""

    def __init__(
        self,
        *,
        block_size: int = 0,
        st_min_ms: int = 0,
        padding: int = 0xCC,
        n_bs_s: float = 1.0,
        n_cr_s: float = 1.0,
        max_size: int = MAX_SIZE,
    ) -> None:
        self.block_size = block_size
        self.st_min_ms = st_min_ms
        self.padding = padding
        self.n_bs_s = n_bs_s
        self.n_cr_s = n_cr_s
        self.max_size = max_size
        # receive side
        self._rx = _Rx.IDLE
        self._rx_buf = bytearray()
        self._rx_len = 0
        self._rx_sn = 0
        self._rx_block = 0
        self._rx_deadline = 0.0
        self._fc_out: bytes | None = None  # the FC to send with the next poll
        self._done: list[tuple[bytes, bool]] = []  # complete messages: (payload, functional)
        # send side
        self._tx = _Tx.IDLE
        self._tx_data = b""
        self._tx_pos = 0
        self._tx_sn = 0
        self._tx_block_left = 0  # CFs left in this block; 0 = no limit
        self._tx_stmin = 0.0
        self._tx_next = 0.0  # earliest time of the next CF
        self._tx_last = -1.0  # when the last CF went out
        self._tx_deadline = 0.0
        self._tx_first: bytes | None = None
        # counters (for the statistics and the tests)
        self.errors = 0
        self.frames_in = 0
        self.frames_out = 0

    # --- receive -----------------------------------------------------------
    def on_frame(self, now: float, data: bytes | bytearray, functional: bool = False) -> None:
        """One received CAN payload on the physical (or the functional) request ID."""
        self.frames_in += 1
        if not data:
            return
        pci = data[0] >> 4
        if pci == SF:
            n = data[0] & 0x0F
            if 1 <= n <= 7 and len(data) >= 1 + n:
                self._rx = _Rx.IDLE  # a new SF ends a message being received (ISO 15765-2)
                self._done.append((bytes(data[1 : 1 + n]), functional))
            else:
                self.errors += 1
        elif functional:
            self.errors += 1  # functional addressing is single frames only
        elif pci == FF:
            self._on_first(now, data)
        elif pci == CF:
            self._on_consecutive(now, data)
        elif pci == FC:
            self._on_flow_control(now, data)
        else:
            self.errors += 1

    def _on_first(self, now: float, data: bytes | bytearray) -> None:
        size = ((data[0] & 0x0F) << 8) | data[1] if len(data) >= 2 else 0
        if size <= 7 or len(data) < 8:
            self.errors += 1  # a FF must carry more than a SF could, in a full frame
            return
        if size > self.max_size:
            self._rx = _Rx.IDLE
            self._fc_out = bytes((0x30 | FS_OVERFLOW, 0, 0))
            return
        self._rx = _Rx.RECEIVING
        self._rx_len = size
        self._rx_buf = bytearray(data[2:8])
        self._rx_sn = 1
        self._rx_block = 0
        self._rx_deadline = now + self.n_cr_s
        self._fc_out = bytes((0x30 | FS_CTS, self.block_size, self.st_min_ms))

    def _on_consecutive(self, now: float, data: bytes | bytearray) -> None:
        if self._rx is not _Rx.RECEIVING:
            return  # not expected: ignored (ISO 15765-2)
        if data[0] & 0x0F != self._rx_sn:
            self.errors += 1
            self._rx = _Rx.IDLE
            return
        self._rx_sn = (self._rx_sn + 1) & 0x0F
        need = self._rx_len - len(self._rx_buf)
        self._rx_buf += data[1 : 1 + min(need, 7)]
        self._rx_deadline = now + self.n_cr_s
        if len(self._rx_buf) >= self._rx_len:
            self._rx = _Rx.IDLE
            self._done.append((bytes(self._rx_buf), False))
            return
        self._rx_block += 1
        if self.block_size and self._rx_block >= self.block_size:
            self._rx_block = 0
            self._fc_out = bytes((0x30 | FS_CTS, self.block_size, self.st_min_ms))

    def _on_flow_control(self, now: float, data: bytes | bytearray) -> None:
        if self._tx is not _Tx.WAIT_FC or len(data) < 3:
            return
        status = data[0] & 0x0F
        if status == FS_CTS:
            self._tx = _Tx.SENDING
            self._tx_block_left = data[1]
            self._tx_stmin = st_min_s(data[2])
            self._tx_next = self._tx_last + self._tx_stmin  # STmin holds across the flow control too
        elif status == FS_WAIT:
            self._tx_deadline = now + self.n_bs_s
        else:  # overflow or invalid: the message is not sent
            self.errors += 1
            self._tx = _Tx.IDLE

    def take(self) -> tuple[bytes, bool] | None:
        """The oldest complete received message and whether it came functionally addressed; None if none."""
        return self._done.pop(0) if self._done else None

    @property
    def receiving(self) -> bool:
        """A multi-frame message is being received."""
        return self._rx is _Rx.RECEIVING

    # --- send --------------------------------------------------------------
    @property
    def sending(self) -> bool:
        """A message is being sent."""
        return self._tx is not _Tx.IDLE or self._tx_first is not None

    def send(self, now: float, payload: bytes | bytearray) -> bool:
        """Start sending ``payload``; False (nothing sent) while another is under way or if it is too long."""
        if self.sending or not 0 < len(payload) <= MAX_SIZE:
            return False
        if len(payload) <= 7:
            self._tx_first = self._pad(bytes((len(payload),)) + bytes(payload))
            return True
        self._tx_data = bytes(payload)
        self._tx_first = self._pad(bytes((0x10 | (len(payload) >> 8), len(payload) & 0xFF)) + self._tx_data[:6])
        self._tx_pos = 6
        self._tx_sn = 1
        self._tx = _Tx.WAIT_FC
        self._tx_deadline = now + self.n_bs_s
        return True

    def poll(self, now: float) -> list[bytes]:
        """The CAN payloads to send at ``now``: at most one flow control and one data frame."""
        out: list[bytes] = []
        if self._rx is _Rx.RECEIVING and now > self._rx_deadline:
            self.errors += 1  # N_Cr: the tester stopped sending
            self._rx = _Rx.IDLE
        if self._fc_out is not None:
            out.append(self._pad(self._fc_out))
            self._fc_out = None
        if self._tx_first is not None:
            out.append(self._tx_first)
            self._tx_first = None
            if self._tx is _Tx.WAIT_FC:
                self._tx_deadline = now + self.n_bs_s
        elif self._tx is _Tx.WAIT_FC:
            if now > self._tx_deadline:
                self.errors += 1  # N_Bs: no flow control
                self._tx = _Tx.IDLE
        elif self._tx is _Tx.SENDING and now + TOLERANCE_S >= self._tx_next:
            chunk = self._tx_data[self._tx_pos : self._tx_pos + 7]
            out.append(self._pad(bytes((0x20 | self._tx_sn,)) + chunk))
            self._tx_pos += len(chunk)
            self._tx_sn = (self._tx_sn + 1) & 0x0F
            self._tx_next = now + self._tx_stmin
            self._tx_last = now
            if self._tx_pos >= len(self._tx_data):
                self._tx = _Tx.IDLE
            elif self._tx_block_left:
                self._tx_block_left -= 1
                if not self._tx_block_left:
                    self._tx = _Tx.WAIT_FC
                    self._tx_deadline = now + self.n_bs_s
        self.frames_out += len(out)
        return out

    def _pad(self, frame: bytes) -> bytes:
        return frame + bytes((self.padding,)) * (8 - len(frame))

    def reset(self) -> None:
        """Drop whatever is being received or sent."""
        self._rx = _Rx.IDLE
        self._tx = _Tx.IDLE
        self._tx_first = None
        self._fc_out = None
        self._done.clear()
