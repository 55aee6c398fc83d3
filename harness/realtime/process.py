"""One bench node as its own real-time process: emulator, ECU or the vehicle side.

The steps are the ones the simulated-time bench runs, wired by
:mod:`harness.nodes.wiring` (:class:`~emulator.step.EmulatorStep`,
:class:`~ecu.step.EcuStep`, :class:`~harness.nodes.vehicle.VehicleStep`);
here their node gets a :class:`RealtimeClock`, a bus from
:func:`~harness.buses.factory.open_bus` and ``Node.run()``.  SIGINT and
SIGTERM stop the node cleanly; its loop and receive statistics are printed
on exit (and written as JSON with ``stats_out``).

All nodes start on the 10 ms grid of CLOCK_MONOTONIC, which every process of
a host shares, each at its phase of :data:`harness.nodes.wiring.REALTIME_PHASE_S`.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Awaitable, Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TextIO

import can

from dbc.codec import default_codec
from dbc.errors import ConfigError
from ecu.app import Calibration, EcuConfig
from emulator.unit import Unit, draw_unit
from harness.buses.factory import open_bus
from harness.errors import NodeFailedError
from harness.nodes import params, wiring
from harness.nodes.demand_profile import Step
from harness.nodes.vehicle import VehicleStep
from harness.runtime.clock import Clock
from harness.runtime.drive import Node
from harness.runtime.rtclock import (
    DEFAULT_HOLD_S,
    DEFAULT_SLICE_S,
    DEFAULT_SPIN_S,
    RealtimeClock,
    apply_scheduling,
    quiet_gc,
)

NodeBuilder = Callable[[Clock, can.BusABC], Node]
Script = Callable[[Node], Awaitable[None]]


def ecu_calibration(seed: int | None, unit: Unit | None = None) -> Calibration:
    """The ECU's sensor calibration: the EOL sheet of ``unit`` or unit ``seed``, nominal without either."""
    if unit is None and seed is None:
        return Calibration()
    return Calibration(*(unit or draw_unit(seed)).stop_voltages(), source="eol")


def _unit(seed: int | None, unit: Unit | Path | str | None) -> Unit:
    if isinstance(unit, str | Path):
        return params.load_unit(unit)[0]
    return unit if unit is not None else draw_unit(seed)


def build_emulator(
    seed: int | None,
    actuator: str = "electric",
    fault_injection: bool = False,
    unit: Unit | Path | str | None = None,
    key: bytes | None = None,
) -> NodeBuilder:
    """Builder of the emulator node for unit ``seed`` (None: the nominal unit), or ``unit`` (a unit file);
    ``key``: authenticated frames (:mod:`dbc.secoc`)."""
    unit = _unit(seed, unit)

    def build(clock: Clock, bus: can.BusABC) -> Node:
        codec = default_codec()
        step = wiring.emulator_step(
            codec,
            unit,
            actuator=actuator,
            noise_seed=seed or 0,
            fault_injection=fault_injection,
            authenticated=key is not None,
        )
        return wiring.node_for(step, clock, bus, codec, realtime=True, key=key)

    return build


def build_ecu(
    seed: int | None,
    actuator: str = "electric",
    unit: Unit | Path | str | None = None,
    calibration: EcuConfig | Path | str | None = None,
    key: bytes | None = None,
) -> NodeBuilder:
    """Builder of the ECU node: ``calibration`` (a calibration file; default the ECU's own), its stop
    voltages the EOL sheet of ``unit`` or unit ``seed`` (:func:`ecu_calibration`), or the file's without either."""
    if isinstance(calibration, str | Path):
        calibration = params.load_calibration(calibration)
    base = calibration or params.ecu_default(actuator)
    stops = base.calibration if calibration is not None and unit is None and seed is None else None
    the_unit = _unit(seed, unit) if unit is not None else None
    config = replace(
        base, calibration=stops or ecu_calibration(seed, the_unit), actuator=actuator, authenticated=key is not None
    )

    def build(clock: Clock, bus: can.BusABC) -> Node:
        codec = default_codec()
        step = wiring.ecu_step(codec, config, fit_runner=background_runner())
        return wiring.node_for(step, clock, bus, codec, realtime=True, key=key)

    return build


def _background_init() -> None:
    """A background process of the ECU: it dies with the ECU (Linux), runs the compiled hot path if
    built, at the lowest CPU priority."""
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    from harness import native

    native.single_threaded_blas()
    native.activate()
    with contextlib.suppress(OSError, AttributeError):
        os.nice(19)


def background_runner() -> Callable[..., Any]:
    """The real-time ECU's background worker: the plant learning's fit runs there, beside the control
    loop, in a process of its own (at the lowest CPU priority): a thread of the ECU's process would
    share its interpreter lock, and held it for up to 12 ms at a time here.  The process starts for
    each job and is shut down with the job's end, so nothing of it outlives the learning (no thread
    left behind in a process that may fork later, no process left behind if the ECU dies)."""

    def submit(job: Callable[..., Any], *args: Any) -> Any:
        ctx = multiprocessing.get_context("spawn")  # not fork: the ECU's process has an event loop and threads
        pool = ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=_background_init)
        future = pool.submit(job, *args)
        future.add_done_callback(lambda _: pool.shutdown(wait=False))
        return future

    return submit


def build_vehicle(tap: Callable[[can.Message], None] | None = None, key: bytes | None = None) -> NodeBuilder:
    """Builder of the vehicle-side node (demand, engine operating point); ``key``: authenticated WG_Demand, and
    fault requests followed by their authenticator."""

    def build(clock: Clock, bus: can.BusABC) -> Node:
        codec = default_codec()
        step = wiring.vehicle_step(codec, authenticated=key is not None)
        return wiring.node_for(step, clock, bus, codec, realtime=True, tap=tap, key=key)

    return build


@dataclass
class NodeReport:
    """What a node process reports on exit."""

    name: str
    wall_s: float = 0.0
    cpu_s: float = 0.0
    loop: dict[str, float] = field(default_factory=dict)
    rx: dict[str, dict[str, int]] = field(default_factory=dict)
    tx: int = 0
    tx_errors: int = 0
    sched: str = ""  # the scheduling the process got (harness.runtime.rtclock.apply_scheduling)

    @property
    def cpu_pct(self) -> float:
        """CPU time over wall time, in % of one core."""
        return 100.0 * self.cpu_s / self.wall_s if self.wall_s > 0 else 0.0

    def to_json(self) -> dict[str, Any]:
        """Plain-dict view (what ``stats_out`` holds)."""
        return {**vars(self), "cpu_pct": self.cpu_pct}

    def print(self, out: TextIO = sys.stdout) -> None:
        """Human-readable summary."""
        lp = self.loop
        print(
            f"{self.name}: {lp.get('ticks', 0):.0f} ticks in {self.wall_s:.1f} s, lateness "
            f"p50 {lp.get('p50_ms', 0):.3f} ms, p99 {lp.get('p99_ms', 0):.3f} ms, max {lp.get('max_ms', 0):.3f} ms, "
            f"late > 1.5 ms {lp.get('late', 0):.0f} ({lp.get('late_pct', 0):.3f} %), "
            f"skipped {lp.get('skipped', 0):.0f}; "
            f"cpu {self.cpu_pct:.1f} %; tx {self.tx} (errors {self.tx_errors})"
            + (f"; {self.sched}" if self.sched else ""),
            file=out,
        )
        for name, c in self.rx.items():
            fields = ", ".join(f"{k} {v}" for k, v in c.items())
            print(f"{self.name}:   rx {name}: {fields}", file=out)
        out.flush()


def report_of(node: Node, wall_s: float, cpu_s: float) -> NodeReport:
    """The exit report of ``node``."""
    port = node.port
    rx = port.stats.summary()
    rx["_other"]["overflow"] = port.stats.dropped_overflow
    rx["_other"]["own_echo"] = port.own_echoes
    return NodeReport(
        name=node.name,
        wall_s=wall_s,
        cpu_s=cpu_s,
        loop=node.loop_stats.summary(),
        rx=rx,
        tx=port.tx_count,
        tx_errors=port.tx_errors,
    )


async def serve_node(
    build: NodeBuilder,
    bus_spec: str | None,
    *,
    allow_lan_multicast: bool = False,
    spin_s: float = DEFAULT_SPIN_S,
    script: Script | None = None,
    stats_out: Path | None = None,
    quiet: bool = False,
    rt_priority: int = 0,
    slice_s: float = DEFAULT_SLICE_S,
    hold_s: float = DEFAULT_HOLD_S,
) -> NodeReport:
    """Run one node on the bus until SIGINT/SIGTERM (or until ``script`` returns).

    Once the bus is open, the process is scheduled as ``rt_priority`` and
    ``slice_s`` ask (:func:`~harness.runtime.rtclock.apply_scheduling`).  Its
    ticks go through the event loop once per ``hold_s`` (the rest sleep in
    the tick callback, :func:`~harness.runtime.drive.run_lockstep`), so a signal is
    handled within ``hold_s``.
    """
    loop = asyncio.get_running_loop()
    clock = RealtimeClock(spin_s, hold_s)
    bus = open_bus(bus_spec, allow_lan_multicast=allow_lan_multicast)
    stop = asyncio.Event()
    signals = (signal.SIGINT, signal.SIGTERM)
    try:
        sched = apply_scheduling(rt_priority, slice_s)
        node = build(clock, bus)
        for sig in signals:
            loop.add_signal_handler(sig, stop.set)
        quiet_gc()
        await clock.start_on_grid()
        node.port.discard_backlog()  # what queued while the node was built: stale before its first tick
        t0, c0 = time.monotonic(), time.process_time()
        helper: asyncio.Task[None] | None = None
        try:
            async with node:
                if script is not None:
                    helper = asyncio.create_task(_run_script(script, node), name=f"{node.name}-script")
                    helper.add_done_callback(lambda _t: stop.set())
                # until a signal (or the script's end) sets stop, or the node's task ends with its error
                stopping = asyncio.ensure_future(stop.wait())
                try:
                    watched: set[asyncio.Future[Any]] = {stopping}
                    if node.task is not None:
                        watched.add(node.task)
                    await asyncio.wait(watched, return_when=asyncio.FIRST_COMPLETED)
                finally:
                    stopping.cancel()
                if helper is not None and not helper.done():
                    helper.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await helper
        except Exception:
            if node.error is None:
                raise
        if helper is not None and not helper.cancelled() and helper.exception() is not None:
            raise helper.exception()  # type: ignore[misc]
        report = report_of(node, time.monotonic() - t0, time.process_time() - c0)
        report.sched = sched
    finally:
        for sig in signals:
            loop.remove_signal_handler(sig)
        bus.shutdown()
    if node.error is not None:
        raise NodeFailedError(f"{node.name} failed: {node.error!r}") from node.error
    if not quiet:
        report.print()
    if stats_out is not None:
        try:
            stats_out.write_text(json.dumps(report.to_json(), indent=1))
        except OSError as err:
            raise ConfigError(f"cannot write {stats_out}: {err.strerror}") from err
    return report


async def _run_script(script: Script, node: Node) -> None:
    await script(node)


async def play(node: Node, steps: list[Step], throttle_pct: float, end_s: float | None) -> None:
    """Apply profile ``steps`` to a vehicle-side node at their times; return at ``end_s`` (None: never)."""
    vehicle = node.step
    if not isinstance(vehicle, VehicleStep):
        raise TypeError("play() drives the vehicle side")
    clock = node.clock
    t0 = clock.now()
    throttle = throttle_pct
    try:
        for step in steps:
            await clock.sleep_until(t0 + step.t_s)
            vehicle.set_demand(step.demand_pct)
            if step.rpm is not None:
                throttle = step.throttle_pct if step.throttle_pct is not None else throttle
                vehicle.set_engine(step.rpm, throttle)
        if end_s is None:
            await asyncio.Event().wait()
        else:
            await clock.sleep_until(t0 + end_s)
    finally:
        status = vehicle.latest.get("ECU_Status")
        if status is not None:
            print(
                f"vehicle: last ECU_Status: mode {int(status['Status_Mode'])}, "
                f"position {status['Status_Position']:.2f} %, "
                f"duty {status['Status_Duty']:.1f} % (demand {vehicle.demand_pct:g} %)",
                flush=True,
            )
