"""The emulator node: actuator + sensor + engine behind the DBC.

Per 1 ms tick: take the commands that arrived, integrate the plant to now,
sample the sensor, send WG_Feedback; every 10 ms send ENG_Status and the HIL
truth; every 100 ms the fault and loop status.  Commands are taken as
arriving at the tick that sees them (a real actuator samples its input too).

Faults (:mod:`emulator.faults`) act at three places: the sensor voltage
before the ADC, the actuator model's hooks, and the frames sent.  When
nothing is injected the node skips the injector entirely.
"""

from __future__ import annotations

import random

import can

from dbc.codec import Codec
from dbc.errors import ConfigError
from emulator.engine import Engine
from emulator.faults import FaultInjector
from emulator.registry import make_actuator
from emulator.sensor import PositionSensor
from emulator.unit import Unit
from harness.runtime.clock import Clock
from harness.runtime.drive import BusPort, Node, publish_loop_stats

RX = ("WG_Command", "HIL_EngineCmd", "HIL_FaultInject")
TX = ("WG_Feedback", "ENG_Status", "HIL_Truth", "HIL_TruthAux", "HIL_FaultStatus", "ACT_LoopStats")


class EmulatorNode(Node):
    """Plant side of the bench on one bus connection."""

    name = "emulator"
    period_s = 0.001
    command_timeout_s = 0.05  # no WG_Command for this long: the actuator de-energises itself

    def __init__(
        self,
        clock: Clock,
        bus_port: BusPort,
        unit: Unit,
        *,
        actuator: str = "electric",
        noise_seed: int = 0,
        theta0: float | None = None,
        engine: Engine | None = None,
        fault_injection: bool = False,
    ) -> None:
        super().__init__(clock, bus_port)
        self.unit = unit
        self.kind = actuator
        self.actuator = make_actuator(actuator, unit, theta0)
        self._flutter = hasattr(self.actuator, "sensed_theta")
        self.sensor = PositionSensor(unit.sensor, random.Random(f"sensor-noise-{noise_seed}"))
        self.engine = engine or Engine()
        self.fault_injection = fault_injection
        self.faults = FaultInjector(fault_injection, random.Random(f"faults-{noise_seed}"))
        self._faults_applied = False
        self._last_cmd_t: float | None = None
        self._timed_out = False
        self._t_prev: float | None = None

    @staticmethod
    def make_port(bus: can.BusABC, codec: Codec) -> BusPort:
        """The bus port with this node's receive and transmit sets."""
        return BusPort(bus, codec, RX, TX)

    def tick(self, now: float) -> None:
        act = self.actuator
        for frame in self.port.poll():
            sig = frame.signals
            if frame.name == "WG_Command":
                act.command(now, sig["Command_Duty"], sig["Command_Mode"] == 1)
                self._last_cmd_t = now
                self._timed_out = False
            elif frame.name == "HIL_EngineCmd":
                try:
                    self.engine.command(sig["EngineCmd_Speed"], sig["EngineCmd_Throttle"], sig["EngineCmd_RampRate"])
                except ConfigError:  # in the DBC's range, beyond the engine's: counted, not obeyed
                    self.port.stats.counters("HIL_EngineCmd").refused += 1
            elif frame.name == "HIL_FaultInject":
                self.faults.request(
                    now,
                    int(sig["Fault_Action"]),
                    int(sig["Fault_Id"]),
                    int(sig["Fault_Mode"]),
                    sig["Fault_Param"],
                    sig["Fault_Duration"] / 1000.0,
                )
        faults = self.faults
        if faults.active or self._faults_applied:
            faults.expire(now)
            faults.apply_mechanical(act)
            self._faults_applied = bool(faults.active)
        if self._last_cmd_t is not None and not self._timed_out and now - self._last_cmd_t > self.command_timeout_s:
            act.command(now, 50.0, False)
            self._timed_out = True
        dt = 0.0 if self._t_prev is None else now - self._t_prev
        self._t_prev = now
        eng = self.engine
        eng.step(dt)
        act.set_engine(eng.load_pct, eng.pulsation_hz)
        act.advance_to(now)
        port = self.port
        busy = faults.busy
        # the sensor sees the flap's flutter on top of the shaft position (emulator.electric)
        theta = act.sensed_theta() if self._flutter else act.theta
        if busy:
            volts = self.sensor.quantise(faults.sensor_voltage(now, self.sensor.analog(theta)))
        else:
            volts = self.sensor.read(theta)
        feedback = {
            "Feedback_OverTemp": 1 if act.winding_c > 150.0 else 0,
            "Feedback_MotorFault": 1 if busy and faults.motor_fault_flag else 0,
            "Feedback_CommandTimeout": 1 if self._timed_out else 0,
            "Feedback_SupplyLow": 0,
            "Feedback_SensorVoltage": volts,
            "Feedback_MotorCurrent": min(max(act.current_a, -12.8), 12.7),
            "Feedback_Temperature": min(max(act.winding_c, -40.0), 215.0),
        }
        if busy:
            fid, data = port.encode_next("WG_Feedback", feedback)
            spec = port.codec.spec("WG_Feedback")
            for out_id, out in faults.transmit(now, "WG_Feedback", fid, data, spec.data_id):
                port.send_frame(out_id, out, now)
            for i in range(faults.babble()):
                # a babbling node: the highest-priority ID, full 8 bytes, back to back
                port.send_frame(0x001, bytes([i & 0xFF] * 8), now)
        else:
            port.send("WG_Feedback", feedback, now)
        k = self.k
        if k % 10 == 0:
            if not (busy and faults.suppress("ENG_Status")):
                port.send(
                    "ENG_Status",
                    {
                        "Engine_Running": 1 if eng.running else 0,
                        "Engine_Speed": min(eng.speed_rpm, 16383.75),
                        "Engine_Throttle": eng.throttle_pct,
                        "Engine_Load": eng.load_pct,
                    },
                    now,
                )
            port.send(
                "HIL_Truth",
                {
                    "Truth_AtStop": act.in_contact,
                    "Truth_Position": min(max(act.position_pct, -50.0), 150.0),
                    "Truth_Speed": min(max(act.speed_pct_s, -3000.0), 3000.0),
                    "Truth_AppliedDuty": act.applied_duty_pct,
                },
                now,
            )
            port.send(
                "HIL_TruthAux",
                {
                    "TruthAux_Sealed": 1 if act.sealed else 0,
                    "TruthAux_ImpactSpeed": min(act.impact_speed, 6553.5),
                    "TruthAux_SealForce": min(act.seat_force_n, 6553.5),
                    "TruthAux_ActuatorPressure": min(max(getattr(act, "actuator_kpa", 0.0), 0.0), 127.5),
                    "TruthAux_TankPressure": min(max(getattr(act, "tank_kpa", 0.0), 0.0), 127.5),
                },
                now,
            )
        if k % 100 == 0:
            port.send(
                "HIL_FaultStatus",
                {
                    "FaultStatus_Enabled": 1 if self.fault_injection else 0,
                    "FaultStatus_Active": faults.first_active,
                    "FaultStatus_ActiveCount": min(len(faults.active), 255),
                    "FaultStatus_Accepted": min(faults.accepted, 65535),
                    "FaultStatus_Refused": min(faults.refused + faults.rejected, 65535),
                },
                now,
            )
            publish_loop_stats(port, "ACT_LoopStats", "ActLoop", self.loop_stats, now)
