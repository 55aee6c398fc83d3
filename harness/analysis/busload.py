"""Bus load implied by the DBC's cycle times, nominal and with worst-case bit stuffing.

A classic CAN data frame with an 11-bit identifier and ``n`` data bytes is
``47 + 8 n`` bits on the wire (SOF, identifier, RTR, IDE, r0, DLC, data,
CRC, delimiters, ACK, EOF, intermission).  Bit stuffing covers the
``34 + 8 n`` bits from SOF to the end of the CRC and adds at most
``floor((34 + 8 n - 1) / 4)`` bits (Davis et al., "Controller Area Network
(CAN) schedulability analysis: refuted, revisited and revised", 2007,
eq. (3)), so 111 bits nominal and 135 bits worst case for 8 bytes.
Event messages (no cycle time) are listed but not counted.
"""

from __future__ import annotations

from dataclasses import dataclass

from dbc.codec import Codec, default_codec


def frame_bits(n_bytes: int, worst_case: bool = False) -> int:
    """Bits on the wire of one standard-ID data frame with ``n_bytes`` of data."""
    if not 0 <= n_bytes <= 8:
        raise ValueError("classic CAN carries 0..8 data bytes")
    bits = 47 + 8 * n_bytes
    if worst_case:
        bits += (34 + 8 * n_bytes - 1) // 4
    return bits


@dataclass(frozen=True)
class MessageLoad:
    """One message's share of the bus."""

    name: str
    frame_id: int
    length: int
    cycle_s: float | None
    nominal_bps: float
    worst_bps: float


@dataclass(frozen=True)
class BusLoad:
    """The whole DBC's load at ``bitrate``."""

    bitrate: int
    messages: tuple[MessageLoad, ...]

    @property
    def nominal_pct(self) -> float:
        """Load in % without stuff bits."""
        return 100.0 * sum(m.nominal_bps for m in self.messages) / self.bitrate

    @property
    def worst_pct(self) -> float:
        """Load in % with worst-case stuffing in every frame."""
        return 100.0 * sum(m.worst_bps for m in self.messages) / self.bitrate

    @property
    def frames_per_s(self) -> float:
        """Cyclic frames per second."""
        return sum(1.0 / m.cycle_s for m in self.messages if m.cycle_s)


def dbc_bitrate(codec: Codec) -> int:
    """The DBC's ``Baudrate`` attribute (500 kbit/s if absent)."""
    attr = codec.database.dbc.attributes.get("Baudrate") if codec.database.dbc else None
    return int(attr.value) if attr is not None else 500_000


def bus_load(codec: Codec | None = None, bitrate: int | None = None, secoc: bool = False) -> BusLoad:
    """Load of every message of the DBC at its cycle time; ``secoc``: with a key (secured PDUs carry their MAC,
    DBC attribute ``SecOC_AuthBytes``)."""
    codec = codec or default_codec()
    rate = bitrate or dbc_bitrate(codec)
    rows = []
    for spec in sorted(codec.specs.values(), key=lambda s: s.frame_id):
        cycle = spec.cycle_time_s
        per_s = 1.0 / cycle if cycle else 0.0
        length = spec.length + (spec.auth_bytes if secoc else 0)
        rows.append(
            MessageLoad(
                spec.name,
                spec.frame_id,
                length,
                cycle,
                per_s * frame_bits(length),
                per_s * frame_bits(length, worst_case=True),
            )
        )
    return BusLoad(rate, tuple(rows))


def format_bus_load(load: BusLoad) -> str:
    """The load table as text."""
    lines = [f"{'message':<16} {'id':>5} {'dlc':>3} {'cycle':>8} {'nominal':>12} {'worst case':>12}"]
    for m in load.messages:
        cycle = f"{m.cycle_s * 1e3:g} ms" if m.cycle_s else "event"
        lines.append(
            f"{m.name:<16} 0x{m.frame_id:03X} {m.length:>3} {cycle:>8} "
            f"{m.nominal_bps / 1e3:>7.1f} kbit/s {m.worst_bps / 1e3:>7.1f} kbit/s"
        )
    lines.append(
        f"total at {load.bitrate / 1e3:g} kbit/s: {load.frames_per_s:.0f} frames/s, "
        f"{load.nominal_pct:.1f} % nominal, {load.worst_pct:.1f} % with worst-case stuffing"
    )
    return "\n".join(lines)
