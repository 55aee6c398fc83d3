"""The vehicle side of the bench, sans-IO: what the rest of the car asks of the wastegate.

Every 10 ms its step sends WG_Demand with the current demand; HIL_EngineCmd
goes out on every change of the operating point and every 100 ms; fault
requests (HIL_FaultInject) go out with the next step, with a key
(``authenticated``) each followed by its separate authenticator
HIL_FaultAuth, whose link, freshness and MAC the bus port's SecOC fills in
as it sends it (:mod:`dbc.secoc`).  It keeps the latest
values of every message it receives (:attr:`VehicleStep.latest`).  Its bus
port hands every frame it sees or sends to the recorder
(:class:`harness.analysis.recording.Recorder`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import ClassVar, Final

from dbc.codec import Codec, Decoded
from dbc.errors import ConfigError
from dbc.rxstats import RxStats
from dbc.step import Frame, LoopView, Transmitter, due
from dbc.values import DemandMode, DemandRequest, FaultAction, FaultId, FaultMode

RX: Final = (
    "ECU_Status",
    "ECU_Learn",
    "ECU_Dtc",
    "ECU_RxStats",
    "ECU_LoopStats",
    "ENG_Status",
    "HIL_Truth",
    "HIL_TruthAux",
    "HIL_FaultStatus",
    "ACT_LoopStats",
)
TX: Final = ("WG_Demand", "HIL_EngineCmd", "HIL_FaultInject", "HIL_FaultAuth")
# HIL_FaultAuth as the step queues it: the sender's SecOC writes link, freshness and MAC at transmission
AUTH_SLOT: Final = {"FaultAuth_Link": 0, "FaultAuth_Freshness": 0, "FaultAuth_Mac": 0}


class VehicleStep:
    """Vehicle side: demand, engine operating point, fault requests; decoded frames in, frames out."""

    name: ClassVar[str] = "vehicle"
    period_s: ClassVar[float] = 0.01
    rx: ClassVar[tuple[str, ...]] = RX
    tx: ClassVar[tuple[str, ...]] = TX

    def __init__(self, codec: Codec, authenticated: bool = False) -> None:
        self.out = Transmitter(codec, TX)
        self.authenticated = authenticated  # a key: each fault request is followed by its HIL_FaultAuth
        self.demand_mode: int = DemandMode.STANDBY
        self.demand_pct = 0.0
        self.demand_duty_pct = 50.0
        self.request: int = DemandRequest.NONE
        self._engine: tuple[float, float, float] | None = None
        self._faults: list[dict[str, float]] = []
        self._engine_dirty = False
        self.latest: dict[str, dict[str, float]] = {}
        self._k_prev = -1  # the deadline index of the previous step (dbc.step.due)

    # --- what a test or the CLI asks for --------------------------------------
    def set_demand(self, position_pct: float) -> None:
        """Closed-loop position demand."""
        _check(position_pct, 0.0, 100.0, "demand position %")
        self.demand_mode, self.demand_pct = DemandMode.POSITION, position_pct

    def set_open_loop(self, duty_pct: float) -> None:
        """Open-loop duty demand (identification)."""
        _check(duty_pct, 0.0, 100.0, "open-loop duty %")
        self.demand_mode, self.demand_duty_pct = DemandMode.OPEN_LOOP, duty_pct

    def set_standby(self) -> None:
        """No control: the ECU de-energises the actuator."""
        self.demand_mode = DemandMode.STANDBY

    def set_engine(self, speed_rpm: float, throttle_pct: float, ramp_rpm_s: float = 0.0) -> None:
        """New engine operating point (sent with the next tick)."""
        _check(speed_rpm, 0.0, 16383.75, "engine speed rpm")
        _check(throttle_pct, 0.0, 100.0, "throttle %")
        _check(ramp_rpm_s, 0.0, 65535.0, "ramp rpm/s")
        self._engine = (speed_rpm, throttle_pct, ramp_rpm_s)
        self._engine_dirty = True

    def inject(
        self,
        fault_id: int,
        *,
        mode: int = FaultMode.VALUE,
        param: float = 0.0,
        duration_s: float = 0.0,
        action: int = FaultAction.INJECT,
    ) -> None:
        """Queue a HIL_FaultInject request (sent with the next tick); duration 0 = until cleared."""
        _check(param, -327.68, 327.67, "fault parameter")
        _check(duration_s, 0.0, 65.535, "fault duration s")
        self._faults.append(
            {
                "Fault_Action": action,
                "Fault_Id": int(fault_id),
                "Fault_Mode": mode,
                "Fault_Param": round(param * 100) / 100,
                "Fault_Duration": round(duration_s * 1000),
            }
        )

    def clear_faults(self) -> None:
        """Queue a CLEAR_ALL request."""
        self.inject(FaultId.NONE, action=FaultAction.CLEAR_ALL)

    def send_request(self, request: int) -> None:
        """Send Demand_Request once (1 AUTOFIND, 2 CLEAR_DTC, 3 RESET_STATS, 4 PLANT_LEARN) in the next WG_Demand."""
        _check(request, 0, max(DemandRequest), "demand request")
        self.request = request

    def step(self, now: float, k: int, frames: Sequence[Decoded], rx: RxStats, loop: LoopView) -> list[Frame]:
        k_prev, self._k_prev = self._k_prev, k
        for frame in frames:
            self.latest[frame.name or ""] = dict(frame.signals)
        out = self.out
        out.send(
            "WG_Demand",
            {
                "Demand_Mode": self.demand_mode,
                "Demand_Position": self.demand_pct,
                "Demand_Request": self.request,
                "Demand_Duty": round(self.demand_duty_pct * 2) / 2,
            },
        )
        self.request = DemandRequest.NONE
        for values in self._faults:
            out.send("HIL_FaultInject", values)
            if self.authenticated:
                out.send("HIL_FaultAuth", AUTH_SLOT)
        self._faults.clear()
        if self._engine is not None and (self._engine_dirty or due(k_prev, k, 10)):
            speed, throttle, ramp = self._engine
            out.send(
                "HIL_EngineCmd",
                {"EngineCmd_Speed": speed, "EngineCmd_RampRate": ramp, "EngineCmd_Throttle": round(throttle * 2) / 2},
            )
            self._engine_dirty = False
        return out.take()


def _check(value: float, low: float, high: float, what: str) -> None:
    if not (math.isfinite(value) and low <= value <= high):
        raise ConfigError(f"{what} must be within [{low}, {high}], got {value}")
