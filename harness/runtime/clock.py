"""Time for the nodes: simulated (virtual) time and real time, behind one interface.

Nodes never read a wall clock; they ask a :class:`Clock`.  In simulated time
the clock is the event loop's own clock, and the loop is a
:class:`SimEventLoop`: whenever every task is waiting, it jumps straight to
the next timer instead of sleeping, so simulated seconds cost only the CPU
the nodes use and the run is deterministic.  In real time the same node code
runs on an ordinary loop (see :mod:`harness.runtime.rtclock`).
"""

from __future__ import annotations

import asyncio
import collections
import selectors
from typing import Any, Protocol

from harness.errors import SimDeadlockError


class Clock(Protocol):
    """What a node needs of time."""

    def now(self) -> float:
        """Current time in seconds (simulated or monotonic)."""
        ...

    async def sleep_until(self, deadline: float) -> None:
        """Return at (or as soon as possible after) ``deadline``."""
        ...


class LoopClock:
    """The running event loop's clock; in a :class:`SimEventLoop` that is simulated time."""

    def __init__(self, loop: asyncio.AbstractEventLoop | None = None) -> None:
        self._loop = loop or asyncio.get_running_loop()

    def now(self) -> float:
        return self._loop.time()

    async def sleep_until(self, deadline: float) -> None:
        delay = deadline - self._loop.time()
        if delay > 0:
            await asyncio.sleep(delay)
        else:
            await asyncio.sleep(0)


class _VirtualSelector(selectors.BaseSelector):
    """A selector that advances virtual time instead of blocking.

    Real file descriptors (the loop's self-pipe) are still polled without
    blocking, so ``call_soon_threadsafe`` keeps working.
    """

    def __init__(self) -> None:
        self._inner = selectors.SelectSelector()
        self.now = 0.0
        self._polls = 0
        self.thread_wait_s = 30.0

    def register(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._inner.register(fileobj, events, data)

    def unregister(self, fileobj: Any) -> selectors.SelectorKey:
        return self._inner.unregister(fileobj)

    def modify(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._inner.modify(fileobj, events, data)

    def get_map(self) -> Any:
        return self._inner.get_map()

    def close(self) -> None:
        self._inner.close()

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        if timeout is None:
            # no timer pending: only another thread can wake us (to_thread,
            # call_soon_threadsafe); wait for it in real time, time stands still
            ready = self._inner.select(self.thread_wait_s)
            if not ready:
                raise SimDeadlockError("simulated time: all tasks wait and no timer is pending")
            return ready
        self._polls += 1
        if timeout == 0 or self._polls % 64 == 0:
            # real descriptors (the loop's self-pipe) need only be looked at
            # now and then: in simulated time nothing outside the loop drives it
            ready = self._inner.select(0)
            if ready:
                return ready
        if timeout > 0:
            self.now += timeout
        return []

    def advance(self, timeout: float) -> bool:
        """Advance as ``select(timeout)`` does when no descriptor is ready; False if one is."""
        self._polls += 1
        if self._polls % 64 == 0 and self._inner.select(0):
            return False
        self.now += timeout
        return True


# asyncio's own bound on one select() wait (base_events.MAXIMUM_SELECT_TIMEOUT)
_MAX_SELECT_S = 24 * 3600


class SimEventLoop(asyncio.SelectorEventLoop):
    """An asyncio loop whose clock is simulated time, starting at 0.0 s."""

    # BaseEventLoop's run state, read by advance_to (not in the type stubs)
    _ready: collections.deque[asyncio.Handle]
    _scheduled: list[asyncio.TimerHandle]
    _stopping: bool

    def __init__(self) -> None:
        self._virtual = _VirtualSelector()
        super().__init__(self._virtual)
        # timers are due exactly when their time has come, not a clock tick early
        self._clock_resolution = 1e-9

    def time(self) -> float:
        return self._virtual.now

    def advance_to(self, when: float) -> bool:
        """Move simulated time to ``when`` as the loop's next iteration would, if ``when`` is all it would do.

        True when nothing is ready to run and no other timer falls due before
        or with ``when``: time is then exactly where a timer at ``when``
        would have found it, and the caller does now what that timer would
        have done, without the loop iteration.  False: nothing changed,
        schedule the timer.
        """
        if self._ready or self._stopping:
            return False
        now = self._virtual.now
        timeout = when - now  # as _run_once computes it
        if not 0 < timeout <= _MAX_SELECT_S:
            return False
        scheduled = self._scheduled
        # the iteration also runs every timer due within the clock resolution of the new time
        if scheduled and scheduled[0].when() < now + timeout + self._clock_resolution:
            return False
        return self._virtual.advance(timeout)


class SimEventLoopPolicy(asyncio.DefaultEventLoopPolicy):
    """Event loop policy whose new loops run in simulated time (for pytest-asyncio)."""

    def new_event_loop(self) -> asyncio.AbstractEventLoop:
        return SimEventLoop()


def in_simulated_time() -> bool:
    """Whether the running loop is a :class:`SimEventLoop`."""
    return isinstance(asyncio.get_running_loop(), SimEventLoop)
