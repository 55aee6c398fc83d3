"""What a 1 kHz node costs before it computes anything: ``wgbench perf --floor``.

Three stripped-down nodes, one after the other in this process, each
``seconds`` long on the bench's real-time loop and bus:

1. ``wake``: a node whose tick does nothing, the price of 1000 wake-ups a
   second on this machine;
2. ``+ send``: the tick also sends one WG_Command through its BusPort, as
   the ECU does every period;
3. ``+ poll``: the tick also drains its BusPort (here: the echo of its own
   frame, dropped, and the empty queue), as every node does.

The differences are what one 1 kHz frame costs to send and what a poll
costs, so the CPU % of the real nodes (``wgbench perf --realtime``) can be
read as floor + model.  The figures are CPU time over wall time of this
process (``time.process_time``).
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Sequence
from dataclasses import dataclass

from dbc.codec import Codec, Decoded, default_codec
from dbc.rxstats import RxStats
from dbc.step import Frame, LoopView, Transmitter
from harness.buses.factory import TEST_GROUP, open_bus
from harness.runtime.drive import Node, run_lockstep
from harness.runtime.port import BusPort
from harness.runtime.rtclock import (
    DEFAULT_HOLD_S,
    DEFAULT_SLICE_S,
    RealtimeClock,
    apply_scheduling,
    quiet_gc,
    run_realtime,
)

STAGES = ("wake", "+ send", "+ poll")


@dataclass
class Stage:
    """One stage's figures."""

    cpu_pct: float
    ticks: int
    sent: int
    polled_own_echoes: int


class _FloorStep:
    """A step that computes nothing: at most one WG_Command out, and the polled frames dropped."""

    name = "floor"
    period_s = 0.001
    rx = ("WG_Feedback",)
    tx = ("WG_Command",)

    def __init__(self, codec: Codec, send: bool) -> None:
        self.out = Transmitter(codec, self.tx)
        self.send = send

    def step(self, now: float, k: int, frames: Sequence[Decoded], rx: RxStats, loop: LoopView) -> list[Frame]:
        if self.send:
            self.out.send("WG_Command", {"Command_Mode": 1, "Command_Duty": 50.0})
        return self.out.take()


async def measure_floor(seconds: float, bus_spec: str, hold_s: float = DEFAULT_HOLD_S) -> dict[str, Stage]:
    """Each stage of :data:`STAGES`, ``seconds`` long."""
    codec = default_codec()
    bus = open_bus(bus_spec)
    out: dict[str, Stage] = {}
    try:
        for stage, (send, poll) in zip(STAGES, ((False, False), (True, False), (True, True)), strict=True):
            step = _FloorStep(codec, send)
            port = BusPort(bus, codec, step.rx, step.tx)
            clock = RealtimeClock(hold_s=hold_s)
            await clock.start_on_grid()
            node = Node(step, clock, port, reads=poll)  # the stages without a poll read nothing
            port.poll()  # start from an empty queue
            quiet_gc()
            task = asyncio.create_task(run_lockstep(clock, [node], node.period_s))
            await asyncio.sleep(0.2)  # settle
            ticks0, sent0, echo0 = node.loop_stats.ticks, port.tx_count, port.own_echoes
            t0, c0 = time.monotonic(), time.process_time()
            await asyncio.sleep(seconds)
            cpu = 100.0 * (time.process_time() - c0) / (time.monotonic() - t0)
            out[stage] = Stage(cpu, node.loop_stats.ticks - ticks0, port.tx_count - sent0, port.own_echoes - echo0)
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            port.poll()  # what the send-only stage left queued
    finally:
        bus.shutdown()
    return out


def floor_stages(
    seconds: float,
    bus_spec: str | None,
    rt_priority: int = 0,
    slice_s: float = DEFAULT_SLICE_S,
    hold_s: float = DEFAULT_HOLD_S,
) -> tuple[str, str, dict[str, Stage]]:
    """(bus spec, scheduling, each stage's figures) of the floor measurement."""
    spec = bus_spec or f"udp_multicast:{TEST_GROUP}"
    sched = apply_scheduling(rt_priority, slice_s)
    return spec, sched, run_realtime(lambda: measure_floor(seconds, spec, hold_s))


def print_floor(
    seconds: float,
    bus_spec: str | None,
    rt_priority: int = 0,
    slice_s: float = DEFAULT_SLICE_S,
    hold_s: float = DEFAULT_HOLD_S,
) -> None:
    """``wgbench perf --floor``."""
    spec, sched, cpu = floor_stages(seconds, bus_spec, rt_priority, slice_s, hold_s)
    print(
        f"1 kHz node floor on {spec} ({sched}, event loop every {hold_s * 1e3:g} ms of ticks), "
        f"{seconds:g} s per stage, CPU % of one core:"
    )
    prev: Stage | None = None
    for name in STAGES:
        st = cpu[name]
        extra = "      " if prev is None else f" ({st.cpu_pct - prev.cpu_pct:+4.1f})"
        print(
            f"  {name:<8} {st.cpu_pct:5.1f} %{extra}   {st.ticks} ticks, {st.sent} frames sent, "
            f"{st.polled_own_echoes} own echoes polled"
        )
        prev = st
