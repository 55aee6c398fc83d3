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

The fuzzer is the nodes' driver here: it polls each node's bus port, runs
its step (the same sans-IO step every runtime runs) and sends what it
returned, noting every frame it sends; a receiver wrapped around each
port's own notes every frame the port accepts.  No event loop, so a million
frames take seconds.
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
from dbc.step import Step
from emulator.unit import draw_unit
from harness.nodes import wiring
from harness.runtime.port import BusPort
from harness.runtime.stats import LoopStats

_channels = itertools.count(1)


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
    """Emulator, ECU and vehicle-side steps on one wgsim channel, driven by hand."""

    def __init__(self, codec: Codec, seed: int) -> None:
        self.channel = f"fuzz-{next(_channels)}"
        self.buses = [can.Bus(interface="wgsim", channel=self.channel, preserve_timestamps=True) for _ in range(4)]
        self.emulator = wiring.emulator_step(codec, draw_unit(seed), noise_seed=seed, fault_injection=False)
        self.ecu = wiring.ecu_step(codec)
        self.vehicle = wiring.vehicle_step(codec)
        self.vehicle.set_demand(40.0)
        self.vehicle.set_engine(2400.0, 25.0)
        self.injector = self.buses[3]
        self.k = 0
        self.sent: set[tuple[int, bytes]] = set()
        self.foreign: list[tuple[str, int, bytes]] = []
        self.ports: dict[str, BusPort] = {}
        self.loops: dict[str, LoopStats] = {}
        steps: tuple[Step, ...] = (self.emulator, self.ecu, self.vehicle)
        for step, bus in zip(steps, self.buses, strict=False):
            receiver = _WatchedReceiver(Receiver(codec, step.rx), self._accepted(step.name))
            port = wiring.port_for(step, bus, codec, receiver=receiver)
            self.ports[step.name] = port
            self.loops[step.name] = LoopStats(step.period_s)

    def _accepted(self, name: str) -> Callable[[int, bytes | bytearray], None]:
        def accepted(fid: int, data: bytes | bytearray) -> None:
            if (fid, bytes(data)) not in self.sent:
                self.foreign.append((name, fid, bytes(data)))

        return accepted

    def _run(self, step: Step, k: int, t: float) -> None:
        port = self.ports[step.name]
        for fid, data in step.step(t, k, port.poll(), port.stats, self.loops[step.name]):
            self.sent.add((fid, bytes(data)))
            port.send_frame(fid, data, t)

    def tick(self) -> None:
        t = self.k * 0.001
        self._run(self.emulator, self.k, t)
        self._run(self.ecu, self.k, t)
        if self.k % 10 == 5:
            self._run(self.vehicle, self.k // 10, t)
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
        while must_reject and fid in codec.known_ids:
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


def fuzz(
    frames: int,
    seed: int = 0,
    per_tick: int = 8,
    integrity: bool = True,
    progress: Callable[[int], None] | None = None,
) -> FuzzReport:
    """Put ``frames`` fuzz frames on a running bench; ``integrity``: only must-reject frames, provenance checked.

    ``progress(n)`` is told every 10000 frames (and the rest at the end)."""
    codec = default_codec()
    rng = random.Random(f"fuzz-{seed}")
    report = FuzzReport()
    specs = list(codec.specs.values())
    bench = _Bench(codec, seed)
    told = 0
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
            if progress is not None and report.frames - told >= 10_000:
                progress(report.frames - told)
                told = report.frames
        stats = [port.stats for port in bench.ports.values()]
        report.rejected = sum(s.unknown_id + s.malformed + sum(c.errors for c in s.per_message.values()) for s in stats)
        report.accepted = sum(sum(c.ok for c in s.per_message.values()) for s in stats)
        if integrity:
            report.foreign = [f"{n} accepted {fid:03X}#{d.hex()}" for n, fid, d in bench.foreign[:5]]
            report.foreign += [f"... {len(bench.foreign) - 5} more"] if len(bench.foreign) > 5 else []
        if progress is not None:
            progress(report.frames - told)
    finally:
        bench.close()
    return report
