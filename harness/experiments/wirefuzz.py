"""Fuzzing the wire path and the passive consumers: datagrams of every shape, and ill-typed messages.

What an attacker on a udp_multicast group can send is any datagram: python-can's
msgpack layout with fields of the wrong type (an ``arbitration_id`` of
``272.0``, an ``is_extended_id`` of ``0``, data that is a string, a list or an
int), truncated and oversized datagrams, and bytes that are no msgpack at all.
:func:`datagrams` makes them; :class:`FeedSocket` hands them to the udp bus's
reader (:class:`harness.buses.udpwire.Reader`) without a socket, so every
datagram takes the same path as on the wire and comes out as a frame or a
:class:`can.CanOperationError`, and nothing else.

Each frame that comes out -- and ill-typed :class:`can.Message` objects built
directly, as a broken in-process sender would hand them over -- then goes to
every consumer that reads frames: each node's bus port (the electric emulator
with fault injection enabled, the vacuum emulator, the ECU, the vehicle side),
the recorder with each log format the bench writes, and the monitor and
status listeners.  :func:`fuzz_wire` counts what each did; any exception
other than the reader's refusal is a finding.
"""

from __future__ import annotations

import math
import random
import socket
import struct
import tempfile
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import msgpack
from can.interfaces.udp_multicast.bus import SO_TIMESTAMPNS
from can.interfaces.udp_multicast.utils import pack_message

from dbc.codec import default_codec
from dbc.step import Step
from emulator.unit import draw_unit
from harness.analysis.recording import Recorder
from harness.buses import udpwire
from harness.buses.frames import SLOTS, well_typed
from harness.nodes import wiring
from harness.realtime.monitor import SignalTable
from harness.runtime.port import BusPort
from harness.runtime.rx import drain
from harness.runtime.stats import LoopStats

# the log formats the bench records to (harness.analysis.recording; .db and .mf4 are refused or optional)
LOG_FORMATS = (".log", ".asc", ".blf", ".csv")
MAX_BUFFER = 4096  # python-can's udp_multicast receive buffer


class FeedSocket:
    """A socket stand-in for :class:`~harness.buses.udpwire.Reader`: ``recvmsg`` returns the queued datagrams
    (cut to the buffer size, as the kernel does), each with a kernel-style ``SO_TIMESTAMPNS`` stamp."""

    def __init__(self) -> None:
        self.queue: list[bytes] = []
        self.t = 1_700_000_000.0

    def recvmsg(self, bufsize: int, ancbufsize: int, flags: int = 0) -> tuple[bytes, list[Any], int, Any]:
        if not self.queue:
            raise BlockingIOError
        data = self.queue.pop(0)[:bufsize]
        self.t += 0.0001
        sec = int(self.t)
        stamp = struct.pack("@ll", sec, int((self.t - sec) * 1e9))
        return data, [(socket.SOL_SOCKET, SO_TIMESTAMPNS, stamp)], 0, ("127.0.0.1", 1)


class FeedBus(can.BusABC):
    """A python-can bus whose receive is :class:`~harness.buses.udpwire.Reader` on a :class:`FeedSocket`:
    the udp_multicast bus's read, without a network."""

    def __init__(self, fd: bool = False, **kwargs: Any) -> None:
        self.sock = FeedSocket()
        self.reader = udpwire.Reader(self.sock, MAX_BUFFER, 64, fd)  # type: ignore[arg-type]
        self.fd_counter = self.reader
        super().__init__(channel="feed", **kwargs)

    def feed(self, datagram: bytes) -> None:
        self.sock.queue.append(datagram)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass  # the nodes' own frames go nowhere

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.reader.poll()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.reader.poll(), False


def _fields(rng: random.Random, codec_ids: list[int]) -> dict[str, Any]:
    fid = rng.choice(codec_ids)
    data = rng.randbytes(8)
    return {
        "timestamp": rng.uniform(0, 2e9),
        "arbitration_id": fid,
        "is_extended_id": False,
        "is_remote_frame": False,
        "is_error_frame": False,
        "channel": None,
        "dlc": len(data),
        "data": data,
        "is_fd": False,
        "bitrate_switch": False,
        "error_state_indicator": False,
    }


# values of the wrong type (or odd value) for any field
_ODD: tuple[Any, ...] = (
    0,
    1,
    1.0,
    272.0,
    -1,
    2**64 - 1,
    -(2**63),
    math.nan,
    math.inf,
    "0x110",
    "",
    b"",
    b"\x00" * 9,
    [1, 2, 3],
    {"a": 1},
    None,
    True,
    False,
)


def datagram(rng: random.Random, ids: list[int]) -> tuple[str, bytes]:
    """One datagram of a random kind, and the kind."""
    kind = rng.choice(("valid", "ill-typed", "ill-typed", "missing-or-extra", "truncated", "oversized", "garbage"))
    fields = _fields(rng, ids)
    if kind == "valid":
        if rng.random() < 0.2:
            fields.update(is_fd=True, bitrate_switch=rng.random() < 0.5, data=rng.randbytes(64), dlc=64)
        return kind, msgpack.packb(fields, use_bin_type=True)
    if kind == "ill-typed":
        for name in rng.sample(sorted(fields), rng.randrange(1, 4)):
            fields[name] = rng.choice(_ODD)
        return kind, msgpack.packb(fields, use_bin_type=True)
    if kind == "missing-or-extra":
        if rng.random() < 0.5:
            del fields[rng.choice(sorted(fields))]
        else:
            fields[rng.choice(("is_rx", "extra", "check", "x" * 40))] = rng.choice(_ODD)
        return kind, msgpack.packb(fields, use_bin_type=True)
    packed = msgpack.packb(fields, use_bin_type=True)
    if kind == "truncated":
        return kind, packed[: rng.randrange(len(packed))]
    if kind == "oversized":
        if rng.random() < 0.5:
            fields["data"] = rng.randbytes(rng.choice((65, 256, 5000)))
            return kind, msgpack.packb(fields, use_bin_type=True)
        return kind, packed + rng.randbytes(rng.choice((1, 100, MAX_BUFFER)))
    return kind, rng.randbytes(rng.randrange(0, 200))


def ill_typed_message(rng: random.Random, ids: list[int]) -> can.Message:
    """A Message with one to three slots set to a value of the wrong type, as a broken sender hands it over."""
    msg = can.Message(arbitration_id=rng.choice(ids), data=rng.randbytes(8), is_extended_id=False)
    for name in rng.sample(sorted(SLOTS - {"channel"}), rng.randrange(1, 4)):
        setattr(msg, name, rng.choice(_ODD))
    return msg


@dataclass
class WireFuzzReport:
    """What :func:`fuzz_wire` did."""

    datagrams: int = 0
    kinds: Counter[str] = field(default_factory=Counter)
    frames: int = 0  # datagrams the reader turned into a frame
    refused: int = 0  # datagrams the reader refused (CanOperationError): counted as malformed
    fd_dropped: int = 0
    ill_typed_frames: int = 0  # frames out of the reader that are not well typed: must stay 0
    messages: int = 0  # ill-typed Message objects handed to the consumers directly
    node_counted: dict[str, int] = field(default_factory=dict)  # malformed + fd + unknown per node
    not_recorded: int = 0  # ill-typed messages the recorders counted and left out (per recorder)
    exceptions: list[str] = field(default_factory=list)


def fuzz_wire(
    datagrams: int, seed: int = 0, out_dir: Path | None = None, progress: Callable[[int], None] | None = None
) -> WireFuzzReport:
    """``datagrams`` wire datagrams (and a tenth as many ill-typed messages) through every consumer
    (``progress(n)`` told every 1000 datagrams)."""
    rng = random.Random(f"wire-{seed}")
    codec = default_codec()
    ids = [*sorted(codec.known_ids), 0x7FF, 0x000]
    report = WireFuzzReport()
    steps: dict[str, Step] = {
        "emulator": wiring.emulator_step(codec, draw_unit(seed), noise_seed=seed, fault_injection=True),
        "emulator-vacuum": wiring.emulator_step(
            codec, draw_unit(seed), actuator="vacuum", noise_seed=seed, fault_injection=True
        ),
        "ecu": wiring.ecu_step(codec),
        "vehicle": wiring.vehicle_step(codec),
    }
    feed = FeedBus()
    null_buses = {name: FeedBus() for name in steps}
    ports = {name: wiring.port_for(step, null_buses[name], codec) for name, step in steps.items()}
    loops = {name: LoopStats(step.period_s) for name, step in steps.items()}
    table = SignalTable(codec)
    with tempfile.TemporaryDirectory() as tmp:
        where = out_dir or Path(tmp)
        recorders = {ext: Recorder(where / f"wire{ext}", channel="can0", keep=False) for ext in LOG_FORMATS}
        try:
            k = 0
            while report.datagrams < datagrams:
                kind, data = datagram(rng, ids)
                report.kinds[kind] += 1
                report.datagrams += 1
                feed.feed(data)
                try:
                    msg = feed.recv(0.0)
                except can.CanOperationError:
                    report.refused += 1
                    msg = None
                except Exception as err:
                    report.exceptions.append(f"reader: {err!r} on {data[:40]!r}")
                    msg = None
                batch: list[can.Message] = []
                if msg is not None:
                    report.frames += 1
                    if not well_typed(msg):
                        report.ill_typed_frames += 1
                    batch.append(msg)
                if report.datagrams % 10 == 0:
                    report.messages += 1
                    batch.append(ill_typed_message(rng, ids))
                _consume(batch, ports, loops, null_buses, steps, recorders, table, report, k)
                k += 1
                if progress is not None and k % 1000 == 0:
                    progress(1000)
        finally:
            for ext, recorder in recorders.items():
                try:
                    recorder.close()
                except Exception as err:
                    report.exceptions.append(f"recorder {ext} close: {err!r}")
            report.fd_dropped = feed.reader.fd_dropped
            report.not_recorded = recorders[LOG_FORMATS[0]].ill_typed
            for bus in (feed, *null_buses.values()):
                bus.shutdown()
    for name, port in ports.items():
        s = port.stats
        report.node_counted[name] = s.malformed + s.fd_frames + s.unknown_id + s.foreign
    return report


def _consume(
    batch: list[can.Message],
    ports: dict[str, BusPort],
    loops: dict[str, LoopStats],
    buses: dict[str, FeedBus],
    steps: dict[str, Step],
    recorders: dict[str, Recorder],
    table: SignalTable,
    report: WireFuzzReport,
    k: int,
) -> None:
    for msg in batch:
        # to each node as the bus would hand it over: packed back when it can be, else the object itself
        for name, port in ports.items():
            try:
                datagram = pack_message(msg)
            except Exception:
                datagram = None
            if datagram is not None:
                buses[name].feed(datagram)
            try:
                frames = port.poll()
                steps[name].step(k * 0.001, k, frames, port.stats, loops[name])
            except Exception as err:
                report.exceptions.append(f"{name}: {err!r}")
            try:
                _direct(port, msg)
            except Exception as err:
                report.exceptions.append(f"{name} (direct): {err!r}")
        for ext, recorder in recorders.items():
            try:
                recorder.on_message(msg)
            except Exception as err:
                report.exceptions.append(f"recorder {ext}: {err!r} on {msg!r}"[:300])
        try:
            table.on_message(msg)
            table.render()
        except Exception as err:
            report.exceptions.append(f"monitor: {err!r}"[:300])


def _direct(port: BusPort, msg: can.Message) -> None:
    """``msg`` itself through the port's drain (a bus that hands over Message objects as they are)."""

    class _One(can.BusABC):
        def __init__(self) -> None:
            self.left = [msg]
            super().__init__(channel="one")

        def send(self, m: can.Message, timeout: float | None = None) -> None:
            pass

        def recv(self, timeout: float | None = None) -> can.Message | None:
            return self.left.pop() if self.left else None

        def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
            return self.recv(), False

    bus = _One()
    try:
        drain(bus, port.receiver, port._own_ids, port.codec.known_ids, port.stats, port.last_status, None, 4)
    finally:
        bus.shutdown()
