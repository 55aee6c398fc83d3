"""Passive bus consumers: draining a bus in batches, and ``wgbench record``.

A listener does not need to wake for every frame: the bus stamps each frame
when it arrives (SocketCAN and udp_multicast in the kernel), so draining
every 10 ms keeps exact times and costs a tenth of the wake-ups.  SIGINT
and SIGTERM end the loop after one last drain of everything already queued,
so a recording is flushed and closed with nothing lost.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

import can

from harness.analysis.recording import Recorder
from harness.buses.factory import open_bus, parse_bus
from harness.buses.frames import well_typed

if TYPE_CHECKING:  # loaded only with a key: a recorder without one does not load the DBC
    from harness.realtime.maccheck import MacCheck

BATCH_S = 0.01


@dataclass
class StopFlag:
    """Set by SIGINT/SIGTERM while :func:`stop_on_signals` is active."""

    set: bool = False
    signum: int = 0


@contextmanager
def stop_on_signals() -> Iterator[StopFlag]:
    """Turn SIGINT/SIGTERM into a flag for the duration of the block."""
    flag = StopFlag()

    def handler(signum: int, frame: FrameType | None) -> None:
        flag.set, flag.signum = True, signum

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield flag
    finally:
        for sig, previous in old.items():
            signal.signal(sig, previous)


@dataclass
class DrainStats:
    """What a drain loop saw."""

    frames: int = 0
    bad: int = 0  # datagrams the interface could not turn into a frame
    not_recorded: int = 0  # frames the log could not hold (ill-typed, or a value its format cannot store)
    mac: MacCheck | None = None  # with a key: what failed verification (the frames are recorded all the same)


def drain(
    bus: can.BusABC,
    handle: Callable[[can.Message], None],
    flag: StopFlag,
    duration_s: float | None = None,
    batch_s: float = BATCH_S,
    tick: Callable[[], None] | None = None,
) -> DrainStats:
    """Hand every frame to ``handle`` until the flag is set or ``duration_s`` passed."""
    stats = DrainStats()
    end = None if duration_s is None else time.monotonic() + duration_s
    while not flag.set:
        _drain_once(bus, handle, stats)
        if tick is not None:
            tick()
        if end is not None and time.monotonic() >= end:
            break
        time.sleep(batch_s if end is None else max(0.0, min(batch_s, end - time.monotonic())))
    _drain_once(bus, handle, stats)
    return stats


def _drain_once(bus: can.BusABC, handle: Callable[[can.Message], None], stats: DrainStats) -> None:
    while True:
        try:
            msg = bus.recv(0.0)
        except can.CanError:
            stats.bad += 1
            continue
        if msg is None:
            return
        stats.frames += 1
        handle(msg)


def log_channel_name(bus_spec: str | None) -> str:
    """The channel name written into a log: the bus channel when it is one token, else ``can0``."""
    channel = parse_bus(bus_spec).channel
    if channel and channel.replace(".", "").replace("_", "").replace("-", "").isalnum():
        return channel
    return "can0"


def record(
    path: Path,
    bus_spec: str | None,
    *,
    duration_s: float | None = None,
    allow_lan_multicast: bool = False,
    key: bytes | None = None,
) -> DrainStats:
    """``wgbench record``: every frame on the bus into ``path`` (format by extension); with ``key`` the
    authenticated frames are verified as well (:class:`~harness.realtime.maccheck.MacCheck`, in ``stats.mac``),
    and recorded whatever the verdict, as they were on the bus."""
    bus = open_bus(bus_spec, allow_lan_multicast=allow_lan_multicast)
    try:
        with Recorder(path, channel=log_channel_name(bus_spec), keep=False) as recorder, stop_on_signals() as flag:
            handle: Callable[[can.Message], None] = recorder.on_message
            check = None
            if key is not None:
                from dbc.codec import default_codec
                from harness.realtime.maccheck import MacCheck

                check = MacCheck(default_codec(), key)
                handle = _checked(recorder.on_message, check)
            stats = drain(bus, handle, flag, duration_s, tick=recorder.check)  # a write error ends it
            stats.not_recorded = recorder.ill_typed + recorder.unwritable
            stats.mac = check
            return stats
    finally:
        bus.shutdown()


def _checked(record_frame: Callable[[can.Message], None], check: MacCheck) -> Callable[[can.Message], None]:
    """``record_frame``, and the MAC check of each authenticated frame after it."""
    ids = check.ids

    def handle(msg: can.Message) -> None:
        record_frame(msg)
        if (
            well_typed(msg)
            and msg.arbitration_id in ids
            and not (msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.is_fd)
        ):
            check.decode(msg.timestamp, msg.arbitration_id, msg.data)

    return handle
