"""The thin shell around the pure models: a bus port and a periodic node.

A :class:`BusPort` is the node's edge.  It drains the python-can bus without
blocking, decodes every frame against the DBC with E2E supervision, counts
whatever is wrong with it and never raises for bus data; it encodes and
sends the node's own messages with their alive counters.

A :class:`Node` runs ``tick(now)`` on absolute deadlines (``due = t0 + k *
period``; never ``sleep(period)``) from a :class:`~harness.runtime.clock.Clock`, so
the same node runs in simulated time and in real time.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Callable, Iterable, Mapping
from types import TracebackType

import can

from dbc.codec import Codec, Decoded, Receiver
from dbc.e2e import E2EStatus
from harness.buses.frames import tx_frame
from harness.runtime.clock import Clock, SimEventLoop
from harness.runtime.rx import drain
from harness.runtime.stats import LoopStats, RxStats


class BusPort:
    """A node's connection to the bus: decode/count on receive, encode/count on send."""

    def __init__(
        self,
        bus: can.BusABC,
        codec: Codec,
        rx: Iterable[str],
        tx: Iterable[str],
        *,
        max_rx_per_poll: int = 256,
        tap: Callable[[can.Message], None] | None = None,
    ) -> None:
        self.bus = bus
        self.codec = codec
        self.rx_names = tuple(rx)
        self.tx_names = tuple(tx)
        self.receiver = Receiver(codec, self.rx_names)
        self._own_ids = frozenset(codec.spec(n).frame_id for n in self.tx_names)
        self._counters = dict.fromkeys(self.tx_names, 0)
        self.max_rx_per_poll = max_rx_per_poll
        self.tap = tap
        self.stats = RxStats()
        self.tx_count = 0
        self.tx_errors = 0
        self.last_status: dict[str, E2EStatus] = {}
        for name in self.rx_names:
            self.stats.counters(name)

    def poll(self) -> list[Decoded]:
        """Every usable frame waiting on the bus, in arrival order (non-blocking).

        Returns the decoded frames whose E2E status is OK; everything else is
        counted in :attr:`stats` and dropped.
        """
        # the loop is harness.runtime.rx.drain, compiled with the hot-path modules (dbc.native)
        return drain(
            self.bus,
            self.receiver,
            self._own_ids,
            self.codec.by_id,
            self.stats,
            self.last_status,
            self.tap,
            self.max_rx_per_poll,
        )

    @property
    def own_echoes(self) -> int:
        """Own frames received back: dropped here by ID, plus those the bus dropped itself (udp_multicast)."""
        return self.stats.own_echo + int(getattr(self.bus, "own_dropped", 0))

    def send(self, name: str, values: Mapping[str, float], now: float) -> can.Message:
        """Encode ``name`` with the next alive counter and put it on the bus."""
        counter = self._counters[name]
        self._counters[name] = (counter + 1) & 0x0F
        # the payload goes into the frame as it is: the encoder made it for this frame alone
        fid, data = self.codec.encode_payload(name, values, counter)
        return self.send_frame(fid, data, now)

    def encode_next(self, name: str, values: Mapping[str, float]) -> tuple[int, bytes]:
        """Encode ``name`` with the next alive counter, without sending it."""
        counter = self._counters[name]
        self._counters[name] = (counter + 1) & 0x0F
        return self.codec.encode(name, values, counter)

    def send_frame(self, fid: int, data: bytes | bytearray, now: float) -> can.Message:
        """Put one raw frame on the bus (counted; a bus error is counted, not raised)."""
        msg = tx_frame(now, fid, data)
        try:
            self.bus.send(msg)
        except can.CanError:
            self.tx_errors += 1
        else:
            self.tx_count += 1
            if self.tap is not None:
                self.tap(msg)
        return msg


class Node:
    """A periodic bus participant; an async context manager that owns one task.

    Subclasses implement :meth:`tick`.  ``tick`` runs at ``t0 + k * period``;
    a tick that starts more than a period late skips the missed deadlines
    (counted in ``loop_stats.skipped``) rather than bursting to catch up.
    """

    period_s: float = 0.001
    name: str = "node"

    def __init__(self, clock: Clock, port: BusPort, phase_s: float = 0.0) -> None:
        self.clock = clock
        self.port = port
        # offset of this node's ticks within the period: in simulated time it
        # fixes the order of nodes that share a period (sensor sample first,
        # then the controller), as sample and compute phases do on hardware
        self.phase_s = phase_s
        self.loop_stats = LoopStats(self.period_s)
        self.k = 0  # tick index
        self._task: asyncio.Task[None] | None = None
        self.error: BaseException | None = None

    def tick(self, now: float) -> None:
        """One period of work: poll, compute, send.  Must not block."""
        raise NotImplementedError

    async def run(self) -> None:
        """Tick on absolute deadlines until cancelled."""
        await run_lockstep(self.clock, [self], self.period_s, self.phase_s)

    @property
    def task(self) -> asyncio.Task[None] | None:
        """The node's running task: None before ``async with`` and after :meth:`stop`."""
        return self._task

    async def __aenter__(self) -> Node:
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
        """Cancel the node's task and wait for it; safe to call twice."""
        task, self._task = self._task, None
        if task is None:
            return
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


def publish_loop_stats(port: BusPort, message: str, prefix: str, stats: LoopStats, now: float) -> None:
    """Send a node's loop statistics (recent p50/p99, max and late ticks since start)."""
    p50, p99 = stats.recent_percentiles()
    port.send(
        message,
        {
            f"{prefix}_LatenessP50": min(p50 * 1e3, 40.95),
            f"{prefix}_LatenessP99": min(p99 * 1e3, 40.95),
            f"{prefix}_LatenessMax": min(stats.max_s * 1e3, 40.95),
            f"{prefix}_LateTicks": min(stats.late, 4095),
        },
        now,
    )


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
        node.loop_stats.record(lateness)
        node.loop_stats.skipped += missed
        node.k = k
        node.tick(now)
    return k


class Lockstep:
    """The simulated-time driver: nodes of one period ticked in list order from loop timers.

    Emulator and ECU share the 1 ms period; ticking them from one timer in the
    fixed order sensor sample -> controller is deterministic and costs one
    loop iteration per period instead of a task wake-up per node (this is
    what keeps simulated time fast).  The nodes' ``tick`` is the same code a
    real-time process runs with :meth:`Node.run`.  An exception in a tick
    stops the driver and is kept in :attr:`error` for the owner to raise.
    """

    def __init__(
        self, clock: Clock, nodes: list[Node], period_s: float, phase_s: float = 0.0, name: str = "lockstep"
    ) -> None:
        if any(n.period_s != period_s for n in nodes):
            raise ValueError("lockstep nodes must share one period")
        self.clock, self.nodes, self.period_s, self.phase_s, self.name = clock, nodes, period_s, phase_s, name
        self.error: BaseException | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._handle: asyncio.TimerHandle | None = None
        self._t0 = 0.0
        self._k = 0

    async def __aenter__(self) -> Lockstep:
        if self._handle is None:
            self._loop = loop = asyncio.get_running_loop()
            self._t0 = loop.time() + self.phase_s
            self._k = 0
            self._handle = loop.call_at(self._t0, self._fire)
        return self

    def _fire(self) -> None:
        loop = self._loop
        assert loop is not None  # set before the first timer is scheduled
        nodes, t0, period = self.nodes, self._t0, self.period_s
        # on a SimEventLoop, the periods until the next other timer need no
        # loop iteration each: the loop moves time on as its timer would
        advance = loop.advance_to if isinstance(loop, SimEventLoop) else None
        try:
            self._k = _tick_all(nodes, t0, self._k, period, loop.time()) + 1
            while advance is not None and advance(t0 + self._k * period):
                self._k = _tick_all(nodes, t0, self._k, period, loop.time()) + 1
        except Exception as err:  # kept for the owner; the bench stops ticking
            self.error = err
            self._handle = None
            return
        self._handle = loop.call_at(t0 + self._k * period, self._fire)

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.stop()

    async def stop(self) -> None:
        """Stop ticking; safe to call twice."""
        handle, self._handle = self._handle, None
        if handle is not None:
            handle.cancel()
