"""The drivers: a node's pure step on absolute deadlines, through its bus port.

A :class:`Node` is one step (:class:`dbc.step.Step`) behind one
:class:`~harness.runtime.port.BusPort`: each ``tick(now)`` polls the port,
calls the step with the decoded frames and writes the frames it returned.
It ticks on absolute deadlines (``due = t0 + k * period``; never
``sleep(period)``) from a :class:`~harness.runtime.clock.Clock`, so the same
step runs in simulated time and in real time: :meth:`Node.run` in its own
task (a real-time process), :class:`Lockstep` several nodes from one loop
timer (the simulated-time bench).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from types import TracebackType
from typing import Any, Final, final

from dbc.step import Step
from harness.runtime.clock import Clock, SimEventLoop
from harness.runtime.port import BusPort
from harness.runtime.stats import LoopStats


@final
class Node:
    """One step on the bus; a periodic participant and an async context manager that owns one task.

    ``tick`` runs at ``t0 + k * period``; a tick that starts more than a
    period late skips the missed deadlines (counted in
    ``loop_stats.skipped``) rather than bursting to catch up.

    ``reads`` false: a transmit-only node, whose ticks do not read the bus
    (its step gets no frames; what arrives queues on the bus).

    Not for subclassing (it is compiled with the hot path): what a node
    does is its step's.
    """

    def __init__(self, step: Step, clock: Clock, port: BusPort, phase_s: float = 0.0, reads: bool = True) -> None:
        self.step = step
        self.name = step.name
        self.period_s = step.period_s
        self.clock = clock
        self.port = port
        # offset of this node's ticks within the period: in simulated time it
        # fixes the order of nodes that share a period (sensor sample first,
        # then the controller), as sample and compute phases do on hardware
        self.phase_s = phase_s
        self.reads = reads
        self.loop_stats = LoopStats(self.period_s)
        self.k = 0  # tick index
        self._task: asyncio.Task[None] | None = None
        self.error: BaseException | None = None
        # a simulated host stall (:meth:`stall`): no tick before stalled_until; 0.0: none
        self.stalled_until = 0.0
        self._stalled_from = 0.0
        # stopped (:meth:`stop`): not ticked any more, whichever driver ticks it
        self.halted = False

    def stall(self, seconds: float) -> None:
        """Simulate the host not running this node for ``seconds`` from now (a process stall).

        Its ticks until then do not happen: nothing is read or sent, what
        arrives queues on its bus as in a stalled process's socket, and the
        first tick after it runs with the deadlines in between skipped
        (counted) and its lateness recorded, as a real-time node resumes.
        Honoured by the drivers that tick from :func:`_tick_all` (the
        simulated-time :class:`Lockstep` and :meth:`run`).
        """
        now = self.clock.now()
        self._stalled_from = now
        self.stalled_until = now + seconds

    def tick(self, now: float) -> None:
        """One period: poll the port, run the step, send what it returned.  Does not block."""
        port = self.port
        # each ID as the frame's own int object (Any: compiled, a typed int is unboxed here and boxed anew)
        frames: list[tuple[Any, bytes | bytearray]] = self.step.step(
            now, self.k, port.poll(now) if self.reads else [], port.stats, self.loop_stats
        )
        for fid, data in frames:
            port.put(fid, data, now)  # called, not bound: compiled, a direct call

    async def run(self) -> None:
        """Tick on absolute deadlines until cancelled."""
        await run_lockstep(self.clock, [self], self.period_s, self.phase_s)

    @property
    def task(self) -> asyncio.Task[None] | None:
        """The node's running task: None before ``async with`` and after :meth:`stop`."""
        return self._task

    async def __aenter__(self) -> Node:
        self.halted = False
        if self._task is None:
            self._task = asyncio.create_task(self._guarded(), name=self.name)
        return self

    async def _guarded(self) -> None:
        try:
            await self.run()
        except asyncio.CancelledError:
            raise
        except BaseException as err:  # kept for the owner to report
            self.error = err
            raise

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.stop()

    async def stop(self) -> None:
        """No more ticks: the node's task is cancelled and waited for, and a driver that ticks it from its
        own timers (a :class:`Lockstep`'s) skips it from now on; safe to call twice."""
        self.halted = True
        task, self._task = self._task, None
        if task is None:
            return
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def run_lockstep(clock: Clock, nodes: list[Node], period_s: float, phase_s: float = 0.0) -> None:
    """Tick ``nodes`` in list order at ``t0 + phase + k * period`` until cancelled.

    The periodic driver of a node in real time (:meth:`Node.run`, one node
    per task).  A tick that starts a period or more late skips the missed
    deadlines (counted), it does not burst to catch up.
    """
    t0 = first_deadline(clock, period_s, phase_s)
    loop_epoch = getattr(clock, "loop_epoch", None)
    if loop_epoch is not None:
        await _run_on_loop_timers(clock, nodes, period_s, t0, loop_epoch, float(getattr(clock, "hold_s", 0.0)))
        return
    k = 0
    while True:
        await clock.sleep_until(t0 + k * period_s)
        k = _tick_all(nodes, t0, k, period_s, clock.now()) + 1


def first_deadline(clock: Clock, period_s: float, phase_s: float) -> float:
    """When a periodic driver's first tick is due: ``phase_s`` from now.

    On a real-time clock started on the shared grid
    (:meth:`~harness.runtime.rtclock.RealtimeClock.start_on_grid`) it is the next
    multiple of the period plus the phase instead, whenever the driver
    starts, so nodes of different processes keep their phases to each other
    (sensor sample at 0, controller at +0.5 ms).  In simulated time drivers
    start at 0 and both are the same.
    """
    now = clock.now()
    if not getattr(clock, "on_grid", False):
        return now + phase_s
    return phase_s + math.ceil((now - phase_s) / period_s - 1e-9) * period_s


async def _run_on_loop_timers(
    clock: Clock, nodes: list[Node], period_s: float, t0: float, loop_epoch: float, hold_s: float = 0.0
) -> None:
    """:func:`run_lockstep` from loop timer callbacks, for a clock that is the loop's clock + ``loop_epoch``.

    A periodic task that sleeps costs a future, a timer and a task step per
    period; a timer callback that re-arms itself costs only the timer, which
    at 1 kHz is a measurable share of a real-time node's CPU.

    With ``hold_s`` > 0 one callback runs the ticks due within ``hold_s`` of
    its first, sleeping (``time.sleep``, the same absolute deadlines) in
    between, and hands the loop back only then: a pass through the event
    loop costs more than the sleep, but the loop's other callbacks, tasks and
    signal handlers wait up to ``hold_s``.
    """
    loop = asyncio.get_running_loop()
    done: asyncio.Future[None] = loop.create_future()
    k = 0
    handle: asyncio.TimerHandle | None = None
    now = clock.now
    sleep = time.sleep

    def fire() -> None:
        nonlocal k, handle
        try:
            first = now()
            k = _tick_all(nodes, t0, k, period_s, first) + 1
            if hold_s > 0.0:
                hand_back = first + hold_s
                due = t0 + k * period_s
                while due < hand_back:
                    delay = due - now()
                    if delay > 0.0:
                        sleep(delay)
                    k = _tick_all(nodes, t0, k, period_s, now()) + 1
                    due = t0 + k * period_s
        except Exception as err:  # ends run_lockstep with the tick's exception
            if not done.done():
                done.set_exception(err)
            return
        handle = loop.call_at(loop_epoch + t0 + k * period_s, fire)

    handle = loop.call_at(loop_epoch + t0, fire)
    try:
        await done
    finally:
        if handle is not None:
            handle.cancel()


def _tick_all(nodes: list[Node], t0: float, k: int, period_s: float, now: float) -> int:
    """Run one period of ``nodes`` at ``now`` for deadline ``k``; returns the deadline index used."""
    lateness = now - (t0 + k * period_s)
    missed = int(lateness / period_s) if lateness >= period_s else 0
    k += missed
    for node in nodes:
        if node.halted:
            continue
        stats = node.loop_stats
        if node.stalled_until:  # a simulated stall: no tick until it ends, then a late one
            if now < node.stalled_until:
                continue
            node.stalled_until = 0.0
            stats.record(now - node._stalled_from)
            stats.skipped += max(0, k - node.k - 1)
        else:
            stats.record(lateness)
            stats.skipped += missed
        node.k = k
        node.tick(now)
    return k


_REFERENCE_ADVANCE: Final = SimEventLoop.advance_to
_REFERENCE_TIME: Final = SimEventLoop.time
MAX_SELECT_S: Final = 24 * 3600.0  # asyncio's own bound on one select() wait (clock._MAX_SELECT_S)


@final
class SimAdvance:
    """:meth:`SimEventLoop.advance_to` and :meth:`SimEventLoop.time` of one loop, compiled: the lockstep
    calls them every period, and interpreted they cost about 5 % of a period.

    The same decisions on the same state (``tests/test_clock.py`` runs both on the same cases); a
    loop whose class has its own ``advance_to`` or ``time`` (a subclass's, a test's) is not given
    one (:func:`advancer`).
    """

    def __init__(self, loop: Any) -> None:
        self.loop = loop
        self.ready: Any = loop._ready  # the loop's own deque, never replaced (its _scheduled list may be)
        self.virtual: Any = loop._virtual
        self.resolution: float = loop._clock_resolution

    def time(self) -> float:
        now: float = self.virtual.now
        return now

    def __call__(self, when: float) -> bool:
        if self.ready or self.loop._stopping:
            return False
        v = self.virtual
        now: float = v.now
        timeout = when - now  # as _run_once computes it
        if not 0.0 < timeout <= MAX_SELECT_S:
            return False
        scheduled: list[Any] = self.loop._scheduled
        # the iteration also runs every timer due within the clock resolution of the new time
        if scheduled and scheduled[0]._when < now + timeout + self.resolution:
            return False
        # _VirtualSelector.advance: the loop's real descriptors looked at now and then
        polls: int = v._polls + 1
        v._polls = polls
        if polls % 64 == 0 and v._inner.select(0):
            return False
        v.now = now + timeout
        return True


def advancer(loop: object) -> SimAdvance | None:
    """The compiled advance of a :class:`SimEventLoop` whose ``advance_to`` and ``time`` are the class's
    own; None for any other loop (the lockstep then asks the loop itself)."""
    if not isinstance(loop, SimEventLoop):
        return None
    cls = type(loop)
    if getattr(cls, "advance_to") is not _REFERENCE_ADVANCE or getattr(cls, "time") is not _REFERENCE_TIME:  # noqa: B009
        return None
    return SimAdvance(loop)


@final
class Lockstep:
    """The simulated-time driver: nodes of one period ticked in list order from loop timers.

    Emulator and ECU share the 1 ms period; ticking them from one timer in the
    fixed order sensor sample -> controller is deterministic and costs one
    loop iteration per period instead of a task wake-up per node (this is
    what keeps simulated time fast).  The nodes' ``tick`` is the same code a
    real-time process runs with :meth:`Node.run`.  An exception in a tick
    stops the driver and is kept in :attr:`error` for the owner to raise.

    ``others``: nodes of their own period and phase (the vehicle side's 10 ms
    at +0.5 ms), ticked from the same timers at their own deadlines
    ``t0 + phase + k * period`` as :meth:`Node.run` would tick them, without a
    task of their own; at the same instant the lockstep's nodes go first.
    """

    def __init__(
        self,
        clock: Clock,
        nodes: list[Node],
        period_s: float,
        phase_s: float = 0.0,
        name: str = "lockstep",
        others: list[Node] | None = None,
    ) -> None:
        if any(n.period_s != period_s for n in nodes):
            raise ValueError("lockstep nodes must share one period")
        self.clock, self.nodes, self.period_s, self.phase_s, self.name = clock, nodes, period_s, phase_s, name
        self.others: list[Node] = list(others or ())
        self.error: BaseException | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._handle: asyncio.TimerHandle | None = None
        self._t0 = 0.0
        self._k = 0
        # each other node: its first deadline, its deadline index, and itself in a list of one (for _tick_all)
        self._other_t0: list[float] = []
        self._other_k: list[int] = []
        self._other_lists: list[list[Node]] = [[n] for n in self.others]
        self._advance: SimAdvance | None = None  # the compiled advance of the loop it runs on (advancer)

    async def __aenter__(self) -> Lockstep:
        if self._handle is None:
            self._loop = loop = asyncio.get_running_loop()
            self._t0 = loop.time() + self.phase_s
            self._k = 0
            self._other_t0 = [loop.time() + n.phase_s for n in self.others]
            self._other_k = [0] * len(self.others)
            self._handle = loop.call_at(min([self._t0, *self._other_t0]), self._fire)
        return self

    def _next_other(self) -> tuple[int, float]:
        """The other node due first, and its deadline (-1, inf: none)."""
        first, when = -1, math.inf
        others, t0s, ks = self.others, self._other_t0, self._other_k
        for i in range(len(others)):
            due = t0s[i] + ks[i] * others[i].period_s
            if due < when:
                first, when = i, due
        return first, when

    def _fire(self) -> None:
        loop = self._loop
        assert loop is not None  # set before the first timer is scheduled
        nodes, t0, period = self.nodes, self._t0, self.period_s
        # on a SimEventLoop, the deadlines until the next other timer need no
        # loop iteration each: the loop moves time on as its timer would
        fast = self._advance  # compiled, for a SimEventLoop of the class's own (advancer)
        if fast is None or fast.loop is not loop:
            fast = self._advance = advancer(loop)
        advance = None if fast is not None or not isinstance(loop, SimEventLoop) else loop.advance_to
        try:
            i, other_due = self._next_other()  # changes only when an other node ticks
            while True:
                now = fast.time() if fast is not None else loop.time()
                if t0 + self._k * period <= other_due:  # the lockstep's nodes first at the same instant
                    self._k = _tick_all(nodes, t0, self._k, period, now) + 1
                else:
                    node = self.others[i]
                    self._other_k[i] = (
                        _tick_all(self._other_lists[i], self._other_t0[i], self._other_k[i], node.period_s, now) + 1
                    )
                    i, other_due = self._next_other()
                due = min(t0 + self._k * period, other_due)
                if fast is not None:
                    if not fast(due):
                        break
                elif advance is None or not advance(due):
                    break
        except Exception as err:  # kept for the owner; the bench stops ticking
            self.error = err
            self._handle = None
            return
        self._handle = loop.call_at(due, self._fire)

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.stop()

    async def stop(self) -> None:
        """Stop ticking; safe to call twice."""
        handle, self._handle = self._handle, None
        if handle is not None:
            handle.cancel()
