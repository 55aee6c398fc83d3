"""The real-time bench as one async context manager: the vehicle side in this process, on a named bus.

:class:`RealtimeBench` has the scenario API of :class:`harness.sim.SimBench`
(``demand``, ``open_loop``, ``engine``, ``request_autofind``, ``run_for``,
``trace``, ``now``) on the wall clock, for a test or a script that drives a
bench whose emulator and ECU are

* ``"local"``: nodes of this process, on this event loop, each on its own
  bus handle (python-can ``virtual``, or any interface that delivers frames
  between handles of one process);
* ``"processes"``: ``wgbench emulator`` and ``wgbench ecu`` child processes
  (:class:`~harness.realtime.procs.Supervisor`), e.g. on ``udp_multicast``;
* ``"external"``: already on the bus (hardware, or ``wgbench bench``
  started elsewhere); only the vehicle side is started here.

Every frame the vehicle side receives is recorded (``trace``, and a log with
``record``).  Entering waits until the vehicle side hears both the ECU
(ECU_Status) and the emulator (HIL_Truth), at most ``ready_timeout_s``, then
``start_s`` more.  Timing in real time is the host's: assert on it in gross
bounds only.
"""

from __future__ import annotations

import asyncio
import contextlib
from pathlib import Path
from types import TracebackType

import can

from dbc.codec import Codec, default_codec
from dbc.errors import BenchTimeoutError, ConfigError
from ecu.app import Request
from harness.analysis.recording import Recorder
from harness.analysis.trace import Trace
from harness.buses.factory import open_bus
from harness.errors import NodeFailedError
from harness.nodes import wiring
from harness.nodes.vehicle import VehicleStep
from harness.realtime.process import build_ecu, build_emulator
from harness.realtime.procs import Child, Supervisor, wgbench_argv
from harness.runtime.drive import Node
from harness.runtime.rtclock import RealtimeClock

NODES = ("local", "processes", "external")


class RealtimeBench:
    """Vehicle side (and, unless ``nodes="external"``, emulator and ECU) on the bus ``bus``, in real time."""

    def __init__(
        self,
        bus: str | None,
        *,
        nodes: str = "local",
        actuator: str = "electric",
        seed: int | None = 1,
        fault_injection: bool = False,
        allow_lan_multicast: bool = False,
        record: Path | str | None = None,
        start_s: float = 0.2,
        ready_timeout_s: float = 30.0,
        codec: Codec | None = None,
        unit: Path | str | None = None,
        calibration: Path | str | None = None,
    ) -> None:
        if nodes not in NODES:
            raise ConfigError(f"nodes must be one of {', '.join(NODES)}, got {nodes!r}")
        self.bus_spec = bus
        self.nodes_mode = nodes
        self.actuator = actuator
        self.seed = seed
        self.fault_injection = fault_injection
        self.allow_lan_multicast = allow_lan_multicast
        self.start_s = start_s
        self.ready_timeout_s = ready_timeout_s
        self.codec = codec or default_codec()
        self.unit = unit  # a unit file for the emulator (and the ECU's EOL sheet); None: the seed's unit
        self.calibration = calibration  # a calibration file the ECU starts from; None: its own
        self.recorder = Recorder(record, keep=True)
        self.clock = RealtimeClock(0.0, 0.0)
        self.nodes: dict[str, Node] = {}
        self._buses: list[can.BusABC] = []
        self._supervisor: Supervisor | None = None
        self._trace: Trace | None = None
        self.vehicle: VehicleStep

    def _open(self) -> can.BusABC:
        bus = open_bus(self.bus_spec, allow_lan_multicast=self.allow_lan_multicast)
        self._buses.append(bus)
        return bus

    async def __aenter__(self) -> RealtimeBench:
        try:
            if self.nodes_mode == "processes":
                await self._start_processes()
            elif self.nodes_mode == "local":
                for build in (
                    build_emulator(self.seed, self.actuator, self.fault_injection, unit=self.unit),
                    build_ecu(self.seed, self.actuator, unit=self.unit, calibration=self.calibration),
                ):
                    node = build(self.clock, self._open())
                    self.nodes[node.name] = node
            self.vehicle = wiring.vehicle_step(self.codec)
            self.nodes["vehicle"] = wiring.node_for(
                self.vehicle, self.clock, self._open(), self.codec, realtime=True, tap=self.recorder.on_frame
            )
            for node in self.nodes.values():
                await node.__aenter__()
            await self._until_ready()
            await self.run_for(self.start_s)
        except BaseException:
            await self.close()
            raise
        return self

    async def _until_ready(self) -> None:
        """Until the vehicle side has heard both the ECU (ECU_Status) and the emulator (HIL_Truth)."""
        wanted = {self.codec.frame_id("ECU_Status"), self.codec.frame_id("HIL_Truth")}
        t_end = self.clock.now() + self.ready_timeout_s
        frames = self.recorder.frames
        seen: set[int] = set()
        k = 0
        while not wanted <= seen:
            if self.clock.now() > t_end:
                names = [self.codec.by_id[i].name for i in sorted(wanted - seen)]
                raise BenchTimeoutError(
                    f"no {' or '.join(names)} on {self.bus_spec or 'the configured bus'} "
                    f"within {self.ready_timeout_s:g} s: are emulator and ECU on it?"
                )
            await self.run_for(0.05)
            seen.update(fid for _, fid, _ in frames[k:])
            k = len(frames)

    async def _start_processes(self) -> None:
        common = ["--bus", self.bus_spec] if self.bus_spec else []
        common += ["--allow-lan-multicast"] * self.allow_lan_multicast
        common += ["--actuator", self.actuator] + (["--seed", str(self.seed)] if self.seed is not None else [])
        common += ["--unit", str(self.unit)] if self.unit is not None else []
        emulator = wgbench_argv("emulator", *common, *(["--fault-injection"] * self.fault_injection))
        ecu = wgbench_argv("ecu", *common, *(["--calibration", str(self.calibration)] if self.calibration else []))
        children = [Child("emulator", emulator), Child("ecu", ecu)]
        self._supervisor = Supervisor(children, echo=False)
        await self._supervisor.__aenter__()

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.close()

    async def close(self) -> None:
        """Stop the nodes (and child processes), close the recording and the buses; safe to call twice."""
        nodes, self.nodes = list(self.nodes.values()), {}
        for node in reversed(nodes):
            with contextlib.suppress(Exception):
                await node.stop()
        supervisor, self._supervisor = self._supervisor, None
        try:
            if supervisor is not None:
                await supervisor.stop()
            self.recorder.close()
        finally:
            for bus in self._buses:
                bus.shutdown()
            self._buses = []
        failed = [n for n in nodes if n.error is not None]
        if failed:
            raise NodeFailedError(f"{failed[0].name} failed: {failed[0].error!r}") from failed[0].error

    # --- the scenario API (as SimBench's) ---------------------------------------
    async def run_for(self, seconds: float) -> None:
        """Let the bench run for ``seconds`` of wall time; a node that failed or a child that exited ends it."""
        if seconds < 0:
            raise ConfigError("run_for needs a duration >= 0")
        await asyncio.sleep(seconds)
        self.recorder.check()
        for node in self.nodes.values():
            if node.error is not None:
                raise NodeFailedError(f"{node.name} failed: {node.error!r}") from node.error
        if self._supervisor is not None:
            for child in self._supervisor.children:
                if child.proc is not None and child.proc.returncode is not None:
                    raise NodeFailedError(f"{child.name} exited with code {child.proc.returncode}")
        self._trace = None

    def demand(self, position_pct: float) -> None:
        """Closed-loop position demand (sent in the next WG_Demand)."""
        self.vehicle.set_demand(position_pct)

    def open_loop(self, duty_pct: float) -> None:
        """Open-loop duty."""
        self.vehicle.set_open_loop(duty_pct)

    def standby(self) -> None:
        """Position control off."""
        self.vehicle.set_standby()

    def request_autofind(self) -> None:
        """Demand_Request AUTOFIND in the next WG_Demand."""
        self.vehicle.send_request(Request.AUTOFIND)

    def engine(self, speed_rpm: float, throttle_pct: float, ramp_rpm_s: float = 0.0) -> None:
        """Engine operating point (sent in the next HIL_EngineCmd)."""
        self.vehicle.set_engine(speed_rpm, throttle_pct, ramp_rpm_s)

    @property
    def now(self) -> float:
        """Seconds since the bench's clock started."""
        return self.clock.now()

    @property
    def trace(self) -> Trace:
        """Every frame the vehicle side received so far, decodable by signal name."""
        if self._trace is None:
            self._trace = Trace(self.codec, list(self.recorder.frames))
        return self._trace
