"""The simulated-time bench: emulator, ECU and harness in one process.

All three nodes run on one event loop and talk over a python-can bus, every
exchange a DBC frame: by default ``wgsim``, the in-process interface of
:mod:`harness.buses.simbus`, or python-can's ``virtual`` on request.  On a
:class:`~harness.runtime.clock.SimEventLoop` time is simulated: no wall-clock sleep
anywhere, and the same seed gives the same frames, byte for byte.

Use it from async code (pytest-asyncio with the simulated-time loop policy)::

    async with SimBench(seed=1) as bench:
        bench.engine(2400, 25)
        bench.demand(80)
        await bench.run_for(1.0)
        t, pos = bench.trace.signal("Truth_Position")

or synchronously with :func:`run_in_sim_time`.  ``unit`` (a :class:`~emulator.unit.Unit` or a
unit file) replaces the unit the seed would draw; the seed still seeds the noise.
``ecu_config`` may be a calibration file.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
from collections.abc import Awaitable, Callable
from dataclasses import replace
from pathlib import Path
from types import TracebackType
from typing import Any, TypeVar

import can

from dbc.codec import Codec, default_codec
from dbc.errors import ConfigError
from ecu.app import Calibration, EcuConfig, Request
from ecu.step import EcuStep
from emulator.engine import Engine
from emulator.step import EmulatorStep
from emulator.unit import Unit, draw_unit
from harness.analysis.recording import Recorder
from harness.analysis.trace import Trace
from harness.errors import LearnTimeoutError, NodeFailedError
from harness.nodes import params, wiring
from harness.nodes.vehicle import VehicleStep
from harness.runtime.clock import LoopClock, SimEventLoop
from harness.runtime.drive import Lockstep, Node

__all__ = ["CALIBRATIONS", "LearnTimeoutError", "NodeFailedError", "SimBench", "run_in_sim_time"]

T = TypeVar("T")
_channels = itertools.count(1)

# how the ECU knows the unit's end stops: "eol" the unit's end-of-line sheet
# (the default: the paper's fig. 14-16 runs start calibrated), "nominal" the
# drawing's values, "autofind" nothing stored, the ECU learns them at
# start-up (eq. 14; :meth:`SimBench.until_learned` waits for it), "config" the
# stop voltages of the ECU configuration (a calibration file's [calibration])
CALIBRATIONS = ("eol", "nominal", "autofind", "config")


class SimBench:
    """Emulator + ECU + harness on one in-process python-can bus."""

    def __init__(
        self,
        *,
        actuator: str = "electric",
        seed: int | None = 1,
        unit: Unit | Path | str | None = None,
        calibration: str = "eol",
        ecu_config: EcuConfig | Path | str | None = None,
        engine_rpm: float = 2400.0,
        throttle_pct: float = 25.0,
        start_pct: float | None = None,
        record: Path | str | None = None,
        interface: str = "wgsim",
        fault_injection: bool = False,
        keep_frames: bool = True,
        codec: Codec | None = None,
        key: bytes | None = None,
    ) -> None:
        if calibration not in CALIBRATIONS:
            raise ConfigError(f"calibration must be one of {', '.join(CALIBRATIONS)}, got {calibration!r}")
        self.codec = codec or default_codec()
        if isinstance(unit, str | Path):
            unit = params.load_unit(unit)[0]
        if isinstance(ecu_config, str | Path):
            ecu_config = params.load_calibration(ecu_config)
        self.unit: Unit = unit if unit is not None else draw_unit(seed)
        self.seed = seed
        self.actuator = actuator
        config = ecu_config or params.ecu_default(actuator)
        cal = {
            "eol": Calibration(*self.unit.stop_voltages(), source="eol"),
            "nominal": Calibration(),
            "autofind": Calibration(),
            "config": config.calibration,
        }[calibration]
        self.calibration = calibration
        self.ecu_config = replace(
            config,
            calibration=cal,
            actuator=actuator,
            autofind_at_start=calibration == "autofind",
            authenticated=key is not None,
        )
        self.key = key  # SecOC (dbc.secoc): every node authenticates its secured messages with it
        self.interface = interface
        self.fault_injection = fault_injection
        self._engine0 = (engine_rpm, throttle_pct)
        self._theta0 = (
            None
            if start_pct is None
            else (self.unit.theta_open + (self.unit.theta_closed - self.unit.theta_open) * start_pct / 100.0)
        )
        self.recorder = Recorder(record, keep=keep_frames)
        self._buses: list[can.BusABC] = []
        self.nodes: dict[str, Node] = {}  # by name (harness.nodes.wiring.NODES), each with its bus port
        self._drivers: list[Lockstep | Node] = []
        self._failure_reported = False
        # the nodes' steps: what a scenario reads and drives
        self.emulator: EmulatorStep
        self.ecu: EcuStep
        self.vehicle: VehicleStep
        self._trace: Trace | None = None
        self.channel = ""  # the in-process bus channel, known once entered

    def _bus(self, channel: str, own: bool = False) -> can.BusABC:
        kwargs: dict[str, Any] = {"interface": self.interface, "channel": channel}
        if self.interface in ("virtual", "wgsim"):
            kwargs.update(preserve_timestamps=True, receive_own_messages=own)
        bus = can.Bus(**kwargs)
        self._buses.append(bus)
        return bus

    async def __aenter__(self) -> SimBench:
        clock = LoopClock()
        channel = self.channel = f"wgsim-{next(_channels)}"
        codec = self.codec
        engine = Engine(speed_rpm=self._engine0[0], throttle_pct=self._engine0[1])
        self.emulator = wiring.emulator_step(
            codec,
            self.unit,
            actuator=self.actuator,
            noise_seed=self.seed or 0,
            theta0=self._theta0,
            engine=engine,
            fault_injection=self.fault_injection,
            authenticated=self.key is not None,
        )
        self.ecu = wiring.ecu_step(codec, self.ecu_config)
        self.vehicle = wiring.vehicle_step(codec, authenticated=self.key is not None)
        self.vehicle.set_engine(*self._engine0)
        taps = {"vehicle": self.recorder.tap}  # a port's tap sees only frames its drain checked
        self.nodes = {
            step.name: wiring.node_for(
                step, clock, self._bus(channel), codec, realtime=False, tap=taps.get(step.name), key=self.key
            )
            for step in (self.emulator, self.ecu, self.vehicle)
        }
        lockstep = [self.nodes[name] for name in wiring.SIM_LOCKSTEP]
        others = [node for name, node in self.nodes.items() if name not in wiring.SIM_LOCKSTEP]
        period, phase = lockstep[0].period_s, lockstep[0].phase_s
        # one driver: the vehicle side at its own 10 ms deadlines from the lockstep's timers, no task of its own
        self._drivers = [Lockstep(clock, lockstep, period, phase, name="+".join(self.nodes), others=others)]
        for driver in self._drivers:
            await driver.__aenter__()
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.close()

    async def close(self) -> None:
        """Stop the nodes, close the recording and the buses; safe to call twice."""
        for driver in reversed(self._drivers):
            with contextlib.suppress(Exception):  # a node that died keeps its error in .error
                await driver.stop()
        failed = [d for d in self._drivers if d.error is not None]
        self._drivers = []
        try:
            self.recorder.close()
        finally:
            for bus in self._buses:
                bus.shutdown()
            self._buses = []
        if failed and not self._failure_reported:
            self._failure_reported = True
            raise NodeFailedError(f"{failed[0].name} failed: {failed[0].error!r}") from failed[0].error

    def open_bus(self) -> can.BusABC:
        """Another bus on the bench's channel (a tester's), closed with the bench; only once entered."""
        if not self.channel:
            raise ConfigError("open_bus needs a running bench (async with SimBench(...) as bench)")
        return self._bus(self.channel)

    # --- the scenario API -------------------------------------------------------
    async def run_for(self, seconds: float) -> None:
        """Let the bench run for ``seconds`` (simulated in a SimEventLoop)."""
        if seconds < 0:
            raise ConfigError("run_for needs a duration >= 0")
        await asyncio.sleep(seconds)
        self.recorder.check()  # a recording that cannot be written ends the run (ConfigError)
        for driver in self._drivers:
            if driver.error is not None:
                self._failure_reported = True
                raise NodeFailedError(f"{driver.name} failed: {driver.error!r}") from driver.error
        self._trace = None

    def stall(self, node: str, seconds: float) -> None:
        """Stall ``node`` (``"emulator"``, ``"ecu"``, ``"vehicle"``) for ``seconds`` from now, as a host does.

        The node neither reads nor sends meanwhile; what is sent to it
        queues on its bus and is read at its first tick after the stall,
        which skips the deadlines in between (:meth:`harness.runtime.drive.Node.stall`).
        """
        if node not in self.nodes:
            raise ConfigError(f"no node {node!r}; the bench has {', '.join(self.nodes) or 'none yet'}")
        if not seconds >= 0:
            raise ConfigError("a stall needs a duration >= 0")
        self.nodes[node].stall(seconds)

    def demand(self, position_pct: float) -> None:
        """Closed-loop position demand (sent in the next WG_Demand)."""
        self.vehicle.set_demand(position_pct)

    def open_loop(self, duty_pct: float) -> None:
        """Open-loop duty (identification runs)."""
        self.vehicle.set_open_loop(duty_pct)

    def standby(self) -> None:
        """Position control off."""
        self.vehicle.set_standby()

    def request_autofind(self) -> None:
        """Ask the ECU to learn the end stops again (Demand_Request AUTOFIND in the next WG_Demand)."""
        self.vehicle.send_request(Request.AUTOFIND)

    async def until_learned(self, timeout_s: float = 10.0) -> float:
        """Wait until no end-stop find is pending or running; returns the bench time it ended.

        Raises :class:`TimeoutError` (a :class:`~dbc.errors.BenchError`) after ``timeout_s``.
        """
        app = self.ecu.app
        t_end = self.now + timeout_s
        while app.autofind is not None or app.autofind_pending:
            if self.now >= t_end:
                raise LearnTimeoutError(f"end-stop find still running after {timeout_s:g} s")
            await self.run_for(0.01)
        return self.now

    def engine(self, speed_rpm: float, throttle_pct: float, ramp_rpm_s: float = 0.0) -> None:
        """Engine operating point (sent in the next HIL_EngineCmd)."""
        self.vehicle.set_engine(speed_rpm, throttle_pct, ramp_rpm_s)

    @property
    def now(self) -> float:
        """Current bench time in seconds."""
        return asyncio.get_running_loop().time()

    @property
    def trace(self) -> Trace:
        """Every frame so far, decodable by signal name."""
        if self._trace is None:
            self._trace = Trace(self.codec, list(self.recorder.frames))
        return self._trace


def run_in_sim_time(main: Callable[[], Awaitable[T]]) -> T:
    """Run ``main()`` to completion on a fresh simulated-time loop."""
    loop = SimEventLoop()
    try:
        return loop.run_until_complete(main())
    finally:
        loop.run_until_complete(loop.shutdown_asyncgens())
        loop.close()
