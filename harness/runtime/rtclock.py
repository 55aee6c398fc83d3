"""Real time for the nodes: a Clock on the monotonic clock with a timer fine enough for 1 kHz.

asyncio's default loop on Linux waits in ``epoll_wait``, whose timeout is in
whole milliseconds (Python rounds up), so a 1 ms periodic task wakes up to
1 ms late: measured p50 0.56 ms, p99 1.16 ms.  ``select()`` takes a
microsecond timeout, so :func:`new_realtime_loop` is a selector loop on
``SelectSelector`` (p50 0.15 ms, p99 0.44 ms), and the process's timer slack
is cut from the default 50 us to 1 us (``prctl(PR_SET_TIMERSLACK)``).
:class:`RealtimeClock` can also wake ``spin_s`` early and busy-wait the
rest: on an idle machine 100 us brings the p99 to ~0.2 ms for ~3 % more CPU,
but on a busy one the scheduler then treats the node as CPU-bound (p99 3-4
ms) and under SCHED_FIFO it was far worse, so the default is 0.  What does
bound the wake-up latency on a busy machine is the scheduler: a 0.1 ms
fair-scheduler slice (:func:`set_fair_slice`, the default, no privilege
needed) or SCHED_FIFO (:func:`set_fifo_priority`: p99 0.25 ms with both
cores loaded, needs root).

Nodes use it unchanged (``Node.run()`` / ``run_lockstep``), on absolute
deadlines: a late tick only delays the tick, the emulator integrates over
the time actually elapsed.
"""

from __future__ import annotations

import asyncio
import ctypes
import ctypes.util
import gc
import os
import selectors
import sys
import time
from collections.abc import Awaitable, Callable, Coroutine
from dataclasses import dataclass
from typing import Any, TypeVar

from dbc.errors import ConfigError

T = TypeVar("T")

DEFAULT_SPIN_S = 0.0
DEFAULT_SLICE_S = 100e-6  # the shortest slice the kernel grants a fair task
DEFAULT_HOLD_S = 0.01  # node processes: ticks per pass through the event loop, 10 ms of them
MAX_HOLD_S = 0.1
GRID_S = 0.01  # a multiple of every node period
TIMER_SLACK_NS = 1000
_PR_SET_TIMERSLACK = 29


class RealtimeClock:
    """The monotonic clock, counted from an epoch, with an optional spin before each deadline.

    Time starts at 0 like simulated time: the plant integrates from its
    first tick, not from the host's boot.  :meth:`start_on_grid` puts the
    epoch on a multiple of 10 ms of CLOCK_MONOTONIC, which every process of
    a host shares, so nodes in different processes keep a fixed phase to
    each other (the emulator samples first, the controller ``phase_s``
    later), as sample and compute phases do on hardware.
    """

    def __init__(self, spin_s: float = DEFAULT_SPIN_S, hold_s: float = 0.0) -> None:
        if not 0.0 <= spin_s <= 1e-3:
            raise ConfigError(f"the spin must be within 0..1000 us, got {spin_s * 1e6:g} us")
        if not 0.0 <= hold_s <= MAX_HOLD_S:
            raise ConfigError(f"the hold must be within 0..{MAX_HOLD_S * 1e3:g} ms, got {hold_s * 1e3:g} ms")
        self.spin_s = spin_s
        # periodic drivers run the ticks due within hold_s in one loop callback (harness.runtime.drive.run_lockstep);
        # with a spin they sleep in a task instead and hold nothing
        self.hold_s = hold_s
        self.epoch = time.monotonic()
        self.on_grid = False  # set by start_on_grid: periodic drivers then keep their phase on the grid

    def now(self) -> float:
        return time.monotonic() - self.epoch

    @property
    def loop_epoch(self) -> float | None:
        """Where this clock's 0 is on the event loop's clock (``time.monotonic()``), None when it spins.

        Periodic drivers (:func:`~harness.runtime.drive.run_lockstep`) then run their
        ticks from loop timers instead of sleeping tasks.  With a spin the
        busy wait has to happen in :meth:`sleep_until`, so they sleep.
        """
        return self.epoch if self.spin_s == 0.0 else None

    async def sleep_until(self, deadline: float) -> None:
        due = deadline + self.epoch
        delay = due - time.monotonic() - self.spin_s
        if delay > 0:
            await asyncio.sleep(delay)
        else:
            await asyncio.sleep(0)
        while time.monotonic() < due:  # the last <= spin_s, on the CPU
            pass

    async def start_on_grid(self, grid_s: float = GRID_S) -> None:
        """Sleep to the next multiple of ``grid_s`` of CLOCK_MONOTONIC and count time from there."""
        grid = (int(time.monotonic() / grid_s) + 2) * grid_s
        self.epoch = 0.0
        await self.sleep_until(grid)
        self.epoch = grid
        self.on_grid = True


def set_timer_slack(ns: int = TIMER_SLACK_NS) -> bool:
    """Cut this process's timer slack (Linux); False where it cannot be set."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        return int(libc.prctl(_PR_SET_TIMERSLACK, ns, 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def set_fifo_priority(priority: int) -> None:
    """Run this process SCHED_FIFO at ``priority`` (1..99): woken timers preempt ordinary tasks.

    Needs root or CAP_SYS_NICE; the kernel's RT throttling
    (``sched_rt_runtime_us``, 95 % by default) still leaves the CPU to others
    should a node ever spin.
    """
    if not 1 <= priority <= 99:
        raise ConfigError(f"real-time priority must be within 1..99, got {priority}")
    if not hasattr(os, "sched_setscheduler"):
        raise ConfigError("SCHED_FIFO is not available on this platform")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        raise ConfigError("--rt-priority needs root or CAP_SYS_NICE") from None
    except OSError as err:
        raise ConfigError(f"cannot set SCHED_FIFO priority {priority}: {err.strerror}") from err


class _SchedAttr(ctypes.Structure):
    # struct sched_attr, SCHED_ATTR_SIZE_VER0 (include/uapi/linux/sched/types.h)
    _fields_ = [
        ("size", ctypes.c_uint32),
        ("sched_policy", ctypes.c_uint32),
        ("sched_flags", ctypes.c_uint64),
        ("sched_nice", ctypes.c_int32),
        ("sched_priority", ctypes.c_uint32),
        ("sched_runtime", ctypes.c_uint64),
        ("sched_deadline", ctypes.c_uint64),
        ("sched_period", ctypes.c_uint64),
    ]


_SYS_SCHED_SETATTR = {"x86_64": 314, "aarch64": 274}
_SYS_SCHED_GETATTR = {"x86_64": 315, "aarch64": 275}


def set_fair_slice(slice_s: float = DEFAULT_SLICE_S) -> float | None:
    """Ask the fair scheduler (EEVDF, Linux >= 6.12) for a ``slice_s`` time slice; the slice granted, or None.

    A task with a short slice gets an early virtual deadline, so when its
    timer fires on a busy machine it preempts the running task instead of
    waiting for that task's slice (~3 ms) to end.  A node works ~0.1 ms per
    1 ms tick, well inside 0.1 ms of slice most of the time.  Unlike
    SCHED_FIFO this needs no privilege and can't starve anything: the node's
    share of the CPU stays that of any other task.  Older kernels ignore the
    request (None); the kernel clamps the slice to 0.1..100 ms.
    """
    import platform

    machine = platform.machine()
    if not sys.platform.startswith("linux") or machine not in _SYS_SCHED_SETATTR:
        return None
    ns = round(slice_s * 1e9)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        attr = _SchedAttr(size=ctypes.sizeof(_SchedAttr), sched_policy=os.SCHED_OTHER, sched_runtime=ns)
        if libc.syscall(_SYS_SCHED_SETATTR[machine], 0, ctypes.byref(attr), 0) != 0:
            return None
        got = _SchedAttr()
        if libc.syscall(_SYS_SCHED_GETATTR[machine], 0, ctypes.byref(got), ctypes.sizeof(got), 0) != 0:
            return None
    except (OSError, AttributeError):
        return None
    return got.sched_runtime * 1e-9 if got.sched_runtime > 0 else None


def apply_scheduling(rt_priority: int = 0, slice_s: float = DEFAULT_SLICE_S) -> str:
    """Schedule this process for a real-time node; returns what it got, for the node's report.

    ``rt_priority`` > 0: SCHED_FIFO (ConfigError without the privilege);
    otherwise the fair scheduler with a ``slice_s`` slice where the kernel
    grants one (``slice_s`` 0: the kernel's default).
    """
    if rt_priority:
        set_fifo_priority(rt_priority)
        return f"SCHED_FIFO {rt_priority}"
    granted = set_fair_slice(slice_s) if slice_s > 0.0 else None
    return "SCHED_OTHER" if granted is None else f"SCHED_OTHER, {granted * 1e3:.3g} ms slice"


def new_realtime_loop() -> asyncio.AbstractEventLoop:
    """An event loop whose timers have microsecond resolution (select() instead of epoll)."""
    set_timer_slack()
    return asyncio.SelectorEventLoop(selectors.SelectSelector())


def quiet_gc() -> None:
    """Move everything allocated so far out of the collector's reach.

    A full collection walks every object (cantools' database, numpy, scipy:
    some 10^5 of them) and pauses the loop for milliseconds; after
    ``gc.freeze()`` only what the running nodes allocate is ever scanned.
    """
    gc.collect()
    gc.freeze()


def run_realtime(main: Callable[[], Coroutine[Any, Any, T]] | Callable[[], Awaitable[T]]) -> T:
    """Run ``main()`` to completion on a fresh realtime loop."""
    with asyncio.Runner(loop_factory=new_realtime_loop) as runner:
        return runner.run(main())  # type: ignore[arg-type]


@dataclass(frozen=True)
class Scheduling:
    """How a node process is scheduled, in seconds (the options are in us and ms)."""

    spin_s: float = DEFAULT_SPIN_S
    rt_priority: int = 0
    slice_s: float = DEFAULT_SLICE_S
    hold_s: float = DEFAULT_HOLD_S

    def argv(self) -> list[str]:
        """The node commands' options for this scheduling, for a launcher to pass on to its children."""
        return [
            "--spin-us",
            f"{self.spin_s * 1e6:g}",
            "--rt-priority",
            str(self.rt_priority),
            "--slice-us",
            f"{self.slice_s * 1e6:g}",
            "--loop-every-ms",
            f"{self.hold_s * 1e3:g}",
        ]
