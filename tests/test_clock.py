"""Simulated time: the Lockstep driver moves time on itself exactly as the loop's timers would."""

from __future__ import annotations

import asyncio
import asyncio.base_events
from collections.abc import Coroutine
from typing import Any, TypeVar

import can
import pytest

from dbc.codec import default_codec
from dbc.step import Transmitter
from harness.runtime import clock
from harness.runtime.clock import LoopClock, SimEventLoop
from harness.runtime.drive import Lockstep, Node
from harness.runtime.port import BusPort

T = TypeVar("T")


def _in_sim_time(main: Coroutine[Any, Any, T]) -> T:
    """Run ``main`` on a new simulated-time loop, closed after."""
    loop = SimEventLoop()
    try:
        return loop.run_until_complete(main)
    finally:
        loop.close()


class _Recorder:
    """A step that logs when it ran (its node reads no bus and sends nothing)."""

    name, period_s, rx, tx = "counter", 0.001, (), ()

    def __init__(self, log: list[tuple[str, float]]) -> None:
        self.log = log

    def step(self, now: float, *args: object) -> list[tuple[int, bytes]]:
        self.log.append(("tick", now))
        return []


def _run(fast: bool, monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, float]]:
    if not fast:
        monkeypatch.setattr(SimEventLoop, "advance_to", lambda self, when: False)
    log: list[tuple[str, float]] = []

    async def main() -> None:
        loop = asyncio.get_running_loop()
        c = LoopClock()
        bus = can.Bus(interface="virtual", channel="lockstep-times")
        node = Node(_Recorder(log), c, BusPort(bus, default_codec(), (), ()), reads=False)
        async with Lockstep(c, [node], 0.001):
            # other timers: between ticks, on a tick, just after one (within the clock resolution)
            loop.call_later(0.0104, lambda: log.append(("later", loop.time())))
            loop.call_at(0.02, lambda: log.append(("on a tick", loop.time())))
            loop.call_at(0.03 + 5e-10, lambda: log.append(("just after", loop.time())))
            for delay in (0.0037, 0.011, 0.0005, 0.02):
                await asyncio.sleep(delay)
                log.append(("sleep", loop.time()))
        bus.shutdown()
        monkeypatch.undo()

    _in_sim_time(main())
    return log


def test_lockstep_ticks_and_other_timers_see_the_same_times_with_and_without_advance(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    slow = _run(False, monkeypatch)
    fast = _run(True, monkeypatch)
    assert len([e for e in slow if e[0] == "tick"]) > 30
    assert fast == slow  # the same events in the same order at the same (bit-identical) times


@pytest.mark.parametrize("way", ["loop", "compiled"])
def test_advance_to_refuses_when_anything_else_is_due(way: str) -> None:
    """The loop's advance_to and the lockstep's compiled copy (drive.SimAdvance) on the same cases."""
    from harness.runtime.drive import SimAdvance, advancer

    loop = SimEventLoop()
    fast = advancer(loop)
    assert isinstance(fast, SimAdvance)
    advance, now = (loop.advance_to, loop.time) if way == "loop" else (fast, fast.time)
    try:
        assert advance(0.001)
        assert now() == loop.time() == 0.001
        assert not advance(0.001)  # not later than now
        assert not advance(0.0005)
        assert not advance(0.001 + 24 * 3600.0 + 1.0)  # beyond asyncio's longest wait
        loop.call_soon(lambda: None)
        assert not advance(0.002)  # something ready to run
        loop.run_until_complete(asyncio.sleep(0))
        handle = loop.call_at(0.002 + 5e-10, lambda: None)
        assert not advance(0.002)  # a timer the iteration would run with it
        handle.cancel()
        loop.run_until_complete(asyncio.sleep(0))  # the iteration drops the cancelled timer
        later = loop.call_at(0.0021, lambda: None)
        assert advance(0.002)  # one after it is no obstacle
        later.cancel()
        loop.run_until_complete(asyncio.sleep(0))
        assert now() == loop.time() == 0.002
        polls = loop._virtual._polls
        for _ in range(200):  # every 64th call looks at the loop's real descriptors, as select() does
            assert advance(now() + 0.001)
        assert loop._virtual._polls - polls == 200 and now() == loop.time() == pytest.approx(0.202, abs=1e-12)
        loop.stop()
        assert not advance(now() + 0.001)  # a loop told to stop
    finally:
        loop.close()


def test_the_compiled_advance_is_left_out_for_a_loop_of_another_advance_or_time() -> None:
    from harness.runtime.drive import advancer

    class Own(SimEventLoop):
        def advance_to(self, when: float) -> bool:
            return False

    class Clock(SimEventLoop):
        def time(self) -> float:
            return super().time()

    for loop in (Own(), Clock(), asyncio.SelectorEventLoop()):
        try:
            assert advancer(loop) is None
        finally:
            loop.close()


def test_the_select_bound_is_asyncios() -> None:
    from harness.runtime import drive

    assert clock._MAX_SELECT_S == asyncio.base_events.MAXIMUM_SELECT_TIMEOUT  # type: ignore[attr-defined]
    assert drive.MAX_SELECT_S == clock._MAX_SELECT_S


class _Count:
    """A step that counts the frames it is handed."""

    name, period_s, rx, tx = "counter", 0.001, ("WG_Command",), ()

    def __init__(self) -> None:
        self.frames = 0

    def step(self, now: float, k: int, frames: list[object], *args: object) -> list[tuple[int, bytes]]:
        self.frames += len(frames)
        return []


@pytest.mark.parametrize("reads", [True, False], ids=["reads", "transmit-only"])
def test_a_transmit_only_node_leaves_what_arrives_on_its_bus(reads: bool) -> None:
    codec = default_codec()
    out = Transmitter(codec, ("WG_Command",))
    out.send("WG_Command", {"Command_Mode": 1, "Command_Duty": 50.0})
    ((fid, data),) = out.take()
    step = _Count()

    async def main() -> int:
        bus = can.Bus(interface="virtual", channel=f"reads-{reads}")
        other = can.Bus(interface="virtual", channel=f"reads-{reads}")
        try:
            port = BusPort(bus, codec, step.rx, ())
            other.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            c = LoopClock()
            async with Lockstep(c, [Node(step, c, port, reads=reads)], 0.001):
                await asyncio.sleep(0.0035)
            return len(port.poll())  # what the ticks left queued
        finally:
            bus.shutdown()
            other.shutdown()

    left = _in_sim_time(main())
    assert (step.frames, left) == ((1, 0) if reads else (0, 1))


class _Tagged:
    """A step that logs its name and when it ran."""

    rx, tx = (), ()

    def __init__(self, name: str, period_s: float, log: list[tuple[str, float]]) -> None:
        self.name, self.period_s, self.log = name, period_s, log

    def step(self, now: float, *args: object) -> list[tuple[int, bytes]]:
        self.log.append((self.name, round(now, 9)))
        return []


def _two_rates(folded: bool, fast: bool, monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, float]]:
    if not fast:
        monkeypatch.setattr(SimEventLoop, "advance_to", lambda self, when: False)
    log: list[tuple[str, float]] = []

    async def main() -> None:
        loop = asyncio.get_running_loop()
        c = LoopClock()
        bus = can.Bus(interface="virtual", channel=f"two-rates-{folded}-{fast}")
        port = BusPort(bus, default_codec(), (), ())
        fast_node = Node(_Tagged("1ms", 0.001, log), c, port, reads=False)
        slow_node = Node(_Tagged("10ms", 0.01, log), c, port, phase_s=0.0005, reads=False)
        # a timer of somebody else's, between the slow node's deadlines
        loop.call_at(0.0253, lambda: log.append(("other", round(loop.time(), 9))))
        if folded:
            async with Lockstep(c, [fast_node], 0.001, others=[slow_node]):
                await asyncio.sleep(0.0401)
        else:
            async with Lockstep(c, [fast_node], 0.001), slow_node:
                await asyncio.sleep(0.0401)
        bus.shutdown()
        monkeypatch.undo()

    _in_sim_time(main())
    return log


def test_a_node_of_its_own_rate_ticks_from_the_lockstep_as_its_own_task_would(monkeypatch: pytest.MonkeyPatch) -> None:
    own_task = _two_rates(False, True, monkeypatch)
    assert [t for name, t in own_task if name == "10ms"] == [0.0005, 0.0105, 0.0205, 0.0305]
    assert len([1 for name, _ in own_task if name == "1ms"]) == 41
    for fast in (True, False):
        assert _two_rates(True, fast, monkeypatch) == own_task
