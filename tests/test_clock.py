"""Simulated time: the Lockstep driver moves time on itself exactly as the loop's timers would."""

from __future__ import annotations

import asyncio
import asyncio.base_events

import pytest

from harness.runtime import clock
from harness.runtime.clock import LoopClock, SimEventLoop
from harness.runtime.drive import Lockstep, Node


class _Idle:
    """A step that is never called: these nodes' own ``tick`` replaces the bus round."""

    name, period_s, rx, tx = "counter", 0.001, (), ()

    def step(self, *args: object) -> list[tuple[int, bytes]]:
        return []


class _Recorder(Node):
    def __init__(self, c: LoopClock, log: list[tuple[str, float]]) -> None:
        super().__init__(_Idle(), c, None)  # type: ignore[arg-type]  # no bus: the tick only records its time
        self.log = log

    def tick(self, now: float) -> None:
        self.log.append(("tick", now))


def _run(fast: bool, monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, float]]:
    if not fast:
        monkeypatch.setattr(SimEventLoop, "advance_to", lambda self, when: False)
    log: list[tuple[str, float]] = []

    async def main() -> None:
        loop = asyncio.get_running_loop()
        c = LoopClock()
        async with Lockstep(c, [_Recorder(c, log)], 0.001):
            # other timers: between ticks, on a tick, just after one (within the clock resolution)
            loop.call_later(0.0104, lambda: log.append(("later", loop.time())))
            loop.call_at(0.02, lambda: log.append(("on a tick", loop.time())))
            loop.call_at(0.03 + 5e-10, lambda: log.append(("just after", loop.time())))
            for delay in (0.0037, 0.011, 0.0005, 0.02):
                await asyncio.sleep(delay)
                log.append(("sleep", loop.time()))
        monkeypatch.undo()

    loop = SimEventLoop()
    try:
        loop.run_until_complete(main())
    finally:
        loop.close()
    return log


def test_lockstep_ticks_and_other_timers_see_the_same_times_with_and_without_advance(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    slow = _run(False, monkeypatch)
    fast = _run(True, monkeypatch)
    assert len([e for e in slow if e[0] == "tick"]) > 30
    assert fast == slow  # the same events in the same order at the same (bit-identical) times


def test_advance_to_refuses_when_anything_else_is_due() -> None:
    loop = SimEventLoop()
    try:
        assert loop.advance_to(0.001)
        assert loop.time() == 0.001
        assert not loop.advance_to(0.001)  # not later than now
        loop.call_soon(lambda: None)
        assert not loop.advance_to(0.002)  # something ready to run
        loop.run_until_complete(asyncio.sleep(0))
        handle = loop.call_at(0.002 + 5e-10, lambda: None)
        assert not loop.advance_to(0.002)  # a timer the iteration would run with it
        handle.cancel()
        assert loop.time() == 0.001
    finally:
        loop.close()


def test_the_select_bound_is_asyncios() -> None:
    assert clock._MAX_SELECT_S == asyncio.base_events.MAXIMUM_SELECT_TIMEOUT  # type: ignore[attr-defined]
