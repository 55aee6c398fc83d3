"""Fuzzing every receive path: random frames into each node, nothing may escape or corrupt state.

Two checks, both with seeded randomness:

* robustness: a mixture of frames (random IDs and lengths, known IDs with
  random bytes, known IDs with random bytes *and a valid CRC*, error /
  remote / extended / FD frames) is put on the bus of a running emulator,
  ECU and harness node; every tick must complete;
* integrity: only frames that must be rejected (bad CRC, wrong length,
  unknown IDs, bus-level junk, out-of-range values under a valid CRC) are
  added to the nodes' own traffic, and every frame a receive path hands to
  its node's logic must be one a node really sent: no byte of a rejected
  frame reaches the application.  (Rejected frames do change what they are
  meant to change: the error counters and the E2E state machine, which may
  well put the ECU into its safe state under such a storm.)

The nodes are ticked directly (their ``tick(now)`` is synchronous), so a
million frames take seconds, not an event loop's worth of overhead.
"""

from __future__ import annotations

import itertools
import random
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from dbc.codec import Codec, Decoded, Receiver, default_codec
from dbc.e2e import E2EStatus, e2e_crc
from emulator.unit import draw_unit
from harness.nodes.ecu import EcuNode
from harness.nodes.emulator import EmulatorNode
from harness.nodes.vehicle import HilNode
from harness.runtime.drive import Node

_channels = itertools.count(1)


class _FixedClock:
    """Time set by the fuzzer (nodes are ticked directly)."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    async def sleep_until(self, deadline: float) -> None:  # never awaited: ticks are called directly
        raise RuntimeError("the fuzzer ticks nodes directly")


@dataclass
class FuzzReport:
    """What a fuzz run did."""

    frames: int = 0
    ticks: int = 0
    exceptions: list[str] = field(default_factory=list)
    kinds: Counter[str] = field(default_factory=Counter)
    rejected: int = 0
    accepted: int = 0
    foreign: list[str] = field(default_factory=list)  # accepted frames no node had sent


class _Bench:
    """Emulator, ECU and harness node on one wgsim channel, ticked by hand."""

    def __init__(self, codec: Codec, seed: int) -> None:
        self.channel = f"fuzz-{next(_channels)}"
        self.clock = _FixedClock()
        self.buses = [can.Bus(interface="wgsim", channel=self.channel) for _ in range(4)]
        self.emulator = EmulatorNode(
            self.clock,
            EmulatorNode.make_port(self.buses[0], codec),
            draw_unit(seed),
            noise_seed=seed,
            fault_injection=False,
        )
        self.ecu = EcuNode(self.clock, EcuNode.make_port(self.buses[1], codec))
        self.hil = HilNode(self.clock, HilNode.make_port(self.buses[2], codec))
        self.hil.set_demand(40.0)
        self.hil.set_engine(2400.0, 25.0)
        self.injector = self.buses[3]
        self.k = 0
        self.sent: set[tuple[int, bytes]] = set()
        self.foreign: list[tuple[str, int, bytes]] = []
        for node in (self.emulator, self.ecu, self.hil):
            self._watch(node)

    def _watch(self, node: Node) -> None:
        """Record what the node sends, and flag accepted frames that nobody sent."""
        port = node.port
        send_frame = port.send_frame

        def sending(fid: int, data: bytes | bytearray, now: float) -> can.Message:
            self.sent.add((fid, bytes(data)))
            return send_frame(fid, data, now)

        def accepted(fid: int, data: bytes | bytearray) -> None:
            if (fid, bytes(data)) not in self.sent:
                self.foreign.append((node.name, fid, bytes(data)))

        port.send_frame = sending  # type: ignore[method-assign]
        port.receiver = _WatchedReceiver(port.receiver, accepted)  # type: ignore[assignment]

    def tick(self) -> None:
        t = self.k * 0.001
        self.clock.t = t
        nodes: list[Node] = [self.emulator, self.ecu]
        if self.k % 10 == 5:
            nodes.append(self.hil)
        for node in nodes:
            node.k = self.k if node is not self.hil else self.k // 10
            node.tick(t)
        self.k += 1

    def close(self) -> None:
        for bus in self.buses:
            bus.shutdown()


class _WatchedReceiver:
    """A node's receiver that reports every frame it accepts (a compiled Receiver's methods cannot be replaced)."""

    def __init__(self, inner: Receiver, on_accept: Callable[[int, bytes | bytearray], None]) -> None:
        self.inner = inner
        self.frame_ids = inner.frame_ids
        self.accepts = inner.accepts
        self._on_accept = on_accept

    def decode(self, fid: int, data: bytes | bytearray) -> Decoded:
        decoded = self.inner.decode(fid, data)
        if decoded.status is E2EStatus.OK:
            self._on_accept(fid, data)
        return decoded


def _random_frame(rng: random.Random, codec: Codec, specs: list, must_reject: bool) -> tuple[str, can.Message]:
    kind = rng.choice(
        ("garbage", "bad-crc", "bad-length", "bus-junk", "out-of-range")
        if must_reject
        else ("garbage", "bad-crc", "valid-crc", "bus-junk", "bad-length")
    )
    if kind == "garbage":
        fid = rng.randrange(0x800)
        while must_reject and fid in codec.by_id:
            fid = rng.randrange(0x800)
        return kind, can.Message(arbitration_id=fid, data=rng.randbytes(rng.randrange(9)), is_extended_id=False)
    spec = rng.choice(specs)
    if kind == "bus-junk":
        pick = rng.randrange(4)
        if pick == 0:
            return kind, can.Message(is_error_frame=True, arbitration_id=0, is_extended_id=False)
        if pick == 1:
            return kind, can.Message(
                arbitration_id=spec.frame_id, is_remote_frame=True, dlc=spec.length, is_extended_id=False
            )
        if pick == 2:
            return kind, can.Message(arbitration_id=spec.frame_id, data=rng.randbytes(spec.length), is_extended_id=True)
        return kind, can.Message(arbitration_id=spec.frame_id, data=rng.randbytes(12), is_fd=True, is_extended_id=False)
    if kind == "bad-length":
        n = rng.choice([n for n in range(9) if n != spec.length])
        return kind, can.Message(arbitration_id=spec.frame_id, data=rng.randbytes(n), is_extended_id=False)
    data = bytearray(rng.randbytes(spec.length))
    good = e2e_crc(spec.data_id, data)
    if kind == "bad-crc":
        data[0] = good ^ rng.randrange(1, 256)
    elif kind == "valid-crc":
        data[0] = good
    else:  # out-of-range under a valid CRC: only fields whose raw range exceeds the DBC limits
        for _ in range(64):
            data = bytearray(rng.randbytes(spec.length))
            data[0] = e2e_crc(spec.data_id, data)
            if spec.packer is not None and spec.packer.decode(data) is None:
                break
        else:
            data[0] ^= 0x5A  # no out-of-range value found: make it a CRC error instead
    return kind, can.Message(arbitration_id=spec.frame_id, data=bytes(data), is_extended_id=False)


def fuzz(frames: int, seed: int = 0, per_tick: int = 8, integrity: bool = True) -> FuzzReport:
    """Put ``frames`` fuzz frames on a running bench; ``integrity``: only must-reject frames, provenance checked."""
    codec = default_codec()
    rng = random.Random(f"fuzz-{seed}")
    report = FuzzReport()
    specs = list(codec.specs.values())
    bench = _Bench(codec, seed)
    try:
        while report.frames < frames:
            for _ in range(min(per_tick, frames - report.frames)):
                kind, msg = _random_frame(rng, codec, specs, must_reject=integrity)
                report.kinds[kind] += 1
                bench.injector.send(msg)
                report.frames += 1
            try:
                bench.tick()
            except Exception as err:  # the finding the fuzzer exists for
                report.exceptions.append(f"tick {bench.k}: {err!r}")
                bench.k += 1
            report.ticks += 1
        stats = [bench.emulator.port.stats, bench.ecu.port.stats, bench.hil.port.stats]
        report.rejected = sum(s.unknown_id + s.malformed + sum(c.errors for c in s.per_message.values()) for s in stats)
        report.accepted = sum(sum(c.ok for c in s.per_message.values()) for s in stats)
        if integrity:
            report.foreign = [f"{n} accepted {fid:03X}#{d.hex()}" for n, fid, d in bench.foreign[:5]]
            report.foreign += [f"... {len(bench.foreign) - 5} more"] if len(bench.foreign) > 5 else []
    finally:
        bench.close()
    return report
