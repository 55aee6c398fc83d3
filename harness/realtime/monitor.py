"""``wgbench monitor``: the latest decoded value of every signal, live, on any python-can bus.

What ``cantools monitor`` shows, but it works on every python-can interface
(udp_multicast included) and judges each message's E2E protection too:
status of the last frame, frames lost (alive-counter gaps), CRC errors.
:class:`SignalTable` is the pure part (frames in, table text out); the
loop around it redraws a terminal or, with a duration, prints once.

Without a key a secured PDU (a bench with ``--key``) is shown with its MAC
unchecked.  With the bench key (``--key FILE``) every authenticated frame is
verified (:class:`~harness.realtime.maccheck.MacCheck`): a frame that fails
is shown as ``E2E WRONG_MAC`` and counted (``mac failed`` on its message's
line, and a last line with the totals); its values are not taken.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TextIO

import can
from cantools.database.can import Signal

from dbc import values
from dbc.codec import Codec, Receiver, default_codec
from dbc.e2e import E2EStatus
from dbc.rxstats import RxCounters
from harness.buses.factory import open_bus
from harness.buses.frames import well_typed
from harness.realtime.capture import drain, stop_on_signals
from harness.realtime.maccheck import MacCheck

CLEAR = "\x1b[H\x1b[2J"


@dataclass
class MessageView:
    """What the monitor knows about one message."""

    name: str
    frame_id: int
    count: int = 0
    t_first: float = 0.0
    t_last: float = 0.0
    status: E2EStatus | None = None
    values: dict[str, float] = field(default_factory=dict)
    counters: RxCounters = field(default_factory=RxCounters)

    @property
    def rate_hz(self) -> float:
        """Mean frame rate over the frames seen (0 before the second frame)."""
        span = self.t_last - self.t_first
        return (self.count - 1) / span if self.count > 1 and span > 0 else 0.0


class SignalTable:
    """Latest value of every signal of every message seen, with E2E counts; with ``key`` MACs verified too.

    ``clock``: the freshness time base of the MAC check (:class:`~harness.realtime.maccheck.MacCheck`;
    None: the frames' timestamps).
    """

    def __init__(
        self,
        codec: Codec | None = None,
        key: bytes | None = None,
        clock: Callable[[], float] | None = time.monotonic,
    ) -> None:
        self.codec = codec or default_codec()
        self.mac = MacCheck(self.codec, key, clock) if key is not None else None
        self.receiver = Receiver(self.codec)
        self.views: dict[int, MessageView] = {}
        self.unknown: dict[int, int] = {}
        self.malformed = 0

    def update(self, t: float, frame_id: int, data: bytes | bytearray) -> None:
        """Account one frame received at ``t``."""
        spec = self.codec.by_id.get(frame_id)
        if spec is None:
            self.unknown[frame_id] = self.unknown.get(frame_id, 0) + 1
            return
        view = self.views.get(frame_id)
        if view is None:
            view = self.views[frame_id] = MessageView(spec.name, frame_id, t_first=t)
        view.count += 1
        view.t_last = t
        if self.mac is not None:
            decoded = self.mac.decode(t, frame_id, data)
        else:
            if spec.auth_bytes and len(data) == spec.length + spec.auth_bytes:
                data = data[: spec.length]  # a secured PDU (a bench with --key): shown, its MAC not checked
            decoded = self.receiver.decode(frame_id, data)
        view.status = decoded.status
        view.counters.count(decoded.status, decoded.lost)
        if decoded.status is E2EStatus.OK:
            view.values = dict(decoded.signals)

    def on_message(self, msg: can.Message) -> None:
        """Listener form of :meth:`update` (an ill-typed message counts as malformed)."""
        if not well_typed(msg) or msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            self.malformed += 1
            return
        self.update(msg.timestamp, msg.arbitration_id, msg.data)

    def value(self, signal: str) -> float | None:
        """The latest value of ``signal`` (None if its message has not been seen)."""
        for view in self.views.values():
            if signal in view.values:
                return view.values[signal]
        return None

    def render(self) -> str:
        """The table as text: one header line per message, one line per signal."""
        lines: list[str] = []
        for fid in sorted(self.views):
            view = self.views[fid]
            c = view.counters
            status = view.status.value if view.status is not None else "-"
            mac = self.mac
            mac_text = f"  mac failed {mac.failed(view.name)}" if mac is not None and fid in mac.ids else ""
            lines.append(
                f"{view.name} (0x{fid:03X})  {view.count} frames  {view.rate_hz:7.1f} Hz  E2E {status}  "
                f"lost {c.lost}  crc {c.crc_errors}  repeated {c.repeated}  sequence {c.sequence_errors}{mac_text}"
            )
            message = self.codec.spec(view.name).message
            for sig in message.signals:
                value = view.values.get(sig.name)
                lines.append(f"    {sig.name:<32} {self._format(sig, value)}")
        if self.unknown:
            ids = ", ".join(f"0x{i:03X} x{n}" for i, n in sorted(self.unknown.items()))
            lines.append(f"IDs not in the DBC: {ids}")
        if self.malformed:
            lines.append(f"error/remote/extended or ill-typed frames: {self.malformed}")
        if not lines:
            lines.append("no frames yet")
        if self.mac is not None:
            lines.append(self.mac.summary())
        return "\n".join(lines)

    @staticmethod
    def _format(sig: Signal, value: float | None) -> str:
        if value is None:
            return "-"
        choices = sig.choices
        if choices and int(value) in choices:
            return f"{choices[int(value)]} ({int(value)})"
        return f"{value:.{_decimals(sig.scale)}f} {sig.unit or ''}".rstrip()


def _decimals(scale: float) -> int:
    """Digits after the point that show every step of ``scale`` (0.25 -> 2, 0.0001 -> 4)."""
    for d in range(7):
        if abs(scale * 10**d - round(scale * 10**d)) < 1e-9:
            return d
    return 6


def monitor(
    bus_spec: str | None,
    *,
    duration_s: float | None = None,
    refresh_s: float = 0.25,
    out: TextIO | None = None,
    allow_lan_multicast: bool = False,
    key: bytes | None = None,
) -> SignalTable:
    """Show the table on ``out`` (None: the current ``sys.stdout``): redrawn every ``refresh_s`` until Ctrl-C,
    or printed once after ``duration_s``; ``key``: verify the authenticated frames (their freshness on this
    host's CLOCK_MONOTONIC)."""
    stream = out if out is not None else sys.stdout
    table = SignalTable(key=key)
    bus = open_bus(bus_spec, allow_lan_multicast=allow_lan_multicast)
    last = [0.0]

    def redraw() -> None:
        now = time.monotonic()
        if now - last[0] >= refresh_s:
            last[0] = now
            stream.write(CLEAR + table.render() + "\n")
            stream.flush()

    try:
        with stop_on_signals() as flag:
            drain(bus, table.on_message, flag, duration_s, tick=None if duration_s is not None else redraw)
    finally:
        bus.shutdown()
    if duration_s is not None:
        stream.write(table.render() + "\n")
        stream.flush()
    return table


def status(bus_spec: str | None, *, duration_s: float = 0.6, allow_lan_multicast: bool = False) -> str:
    """``wgbench status``: the nodes' published loop statistics and the ECU's receive counters."""
    table = SignalTable()
    rows: dict[str, dict[str, float]] = {}
    rx_names = {int(m): m.name for m in values.RxStatsMessage}  # the DBC's value table of RxStats_Message
    rx_id = table.codec.spec("ECU_RxStats").frame_id

    def handle(msg: can.Message) -> None:
        table.on_message(msg)
        view = table.views.get(rx_id)
        if msg.arbitration_id == rx_id and view is not None and view.status is E2EStatus.OK:
            row = view.values
            rows[rx_names.get(int(row["RxStats_Message"]), str(row["RxStats_Message"]))] = row

    bus = open_bus(bus_spec, allow_lan_multicast=allow_lan_multicast)
    try:
        with stop_on_signals() as flag:
            drain(bus, handle, flag, duration_s)
    finally:
        bus.shutdown()
    lines = []
    for message, prefix, who in (("ECU_LoopStats", "EcuLoop", "ecu"), ("ACT_LoopStats", "ActLoop", "emulator")):
        view = table.views.get(table.codec.spec(message).frame_id)
        if view is None or not view.values:
            lines.append(f"{who}: no {message} seen in {duration_s:g} s")
            continue
        v = view.values
        lines.append(
            f"{who}: lateness p50 {v[f'{prefix}_LatenessP50']:.2f} ms, p99 {v[f'{prefix}_LatenessP99']:.2f} ms "
            f"(last 1000 ticks), max {v[f'{prefix}_LatenessMax']:.2f} ms, late ticks {v[f'{prefix}_LateTicks']:.0f}"
        )
    for name, row in sorted(rows.items()):
        if name == values.RxStatsMessage.OTHER.name:
            lines.append(
                f"ecu rx other: foreign on own IDs {row['RxStats_Lost']:.0f}, fd {row['RxStats_CrcErrors']:.0f}, "
                f"unknown IDs {row['RxStats_Repeated']:.0f}, overflow {row['RxStats_SequenceErrors']:.0f}, "
                f"malformed {row['RxStats_Malformed']:.0f} (mod 512)"
            )
            continue
        lines.append(
            f"ecu rx {name}: lost {row['RxStats_Lost']:.0f}, crc {row['RxStats_CrcErrors']:.0f}, "
            f"repeated {row['RxStats_Repeated']:.0f}, sequence {row['RxStats_SequenceErrors']:.0f}, "
            f"malformed {row['RxStats_Malformed']:.0f} (mod 512)"
        )
    return "\n".join(lines)
