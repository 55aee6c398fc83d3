"""The emulator's step: actuator + sensor + engine behind the DBC, sans-IO.

Per 1 ms step: take the commands that arrived, integrate the plant to now,
sample the sensor, send WG_Feedback; every 10 ms ENG_Status and the HIL
truth; every 100 ms the fault and loop status (a late step past such a turn
sends what was due: :func:`dbc.step.due`).  Commands are taken as
arriving at the step that sees them (a real actuator samples its input too).

Faults (:mod:`emulator.faults`) act at three places: the sensor voltage
before the ADC, the actuator model's hooks, and the frames sent.  When
nothing is injected the step skips the injector entirely.  With a key
(``authenticated``) a fault request is held until its separate
authenticator, HIL_FaultAuth, is delivered: the bus port's
:class:`dbc.secauth.PairedReceiver` delivers it only when it verifies for
the last HIL_FaultInject, and counts the requests it leaves unauthenticated.

:data:`INPUTS` says, as data, which DBC signals drive which model input.
"""

from __future__ import annotations

import random
from collections.abc import Mapping, Sequence
from typing import ClassVar, Final

from dbc.codec import Codec, Decoded
from dbc.errors import ConfigError
from dbc.rxstats import RxCounters, RxStats
from dbc.step import Frame, LoopView, Transmitter, due, loop_stats_values
from emulator.engine import Engine
from emulator.faults import FaultInjector
from emulator.registry import make_actuator
from emulator.sensor import PositionSensor
from emulator.unit import Unit

RX = ("WG_Command", "HIL_EngineCmd", "HIL_FaultInject", "HIL_FaultAuth")
TX = ("WG_Feedback", "ENG_Status", "HIL_Truth", "HIL_TruthAux", "HIL_FaultStatus", "ACT_LoopStats")

# DBC signal -> model input, per received message
INPUTS: dict[str, dict[str, str]] = {
    "WG_Command": {"Command_Duty": "actuator.command(duty_pct)", "Command_Mode": "actuator.command(energised)"},
    "HIL_EngineCmd": {
        "EngineCmd_Speed": "engine.command(speed_rpm)",
        "EngineCmd_Throttle": "engine.command(throttle_pct)",
        "EngineCmd_RampRate": "engine.command(ramp_rpm_s)",
    },
    "HIL_FaultInject": {
        "Fault_Action": "faults.request(action)",
        "Fault_Id": "faults.request(fault_id)",
        "Fault_Mode": "faults.request(mode)",
        "Fault_Param": "faults.request(param)",
        "Fault_Duration": "faults.request(duration_s) x 1e-3",
    },
    # with a key: the held request goes to faults.request when its authenticator is delivered
    "HIL_FaultAuth": {"FaultAuth_Link": "held request's alive counter (check)"},
}


STREAM_ERRORS = 3  # repeated / out-of-sequence WG_Command counters within STREAM_WINDOW_S: two senders
STREAM_WINDOW_S: Final = 0.02
STREAM_QUIET_S: Final = 0.1  # the command is trusted again after this long without such an error


class CommandStream:
    """Whether WG_Command comes from one sender: two interleaved streams on one ID show up as a storm of
    REPEATED and WRONG_SEQUENCE counters (each sender's frame repeats or skips the other's), which
    one sender never makes, not even after a stall (its counter goes on by one per frame)."""

    def __init__(self, errors: int = STREAM_ERRORS) -> None:
        self.errors = errors  # this many errors within STREAM_WINDOW_S: two streams
        self.untrusted = False
        self.episodes = 0  # times the command became untrusted
        self.first_t: float | None = None  # when it first did
        self._errors: list[float] = []  # times of the recent errors
        self.seen = 0

    def sample(self, now: float, errors: int) -> bool:
        """This step's count of WG_Command's repeated + sequence errors so far; returns :attr:`untrusted`."""
        new = errors - self.seen
        if new:
            self.seen = errors
            recent = self._errors
            recent.extend([now] * new)
            while recent and now - recent[0] > STREAM_WINDOW_S:
                recent.pop(0)
            if not self.untrusted and len(recent) >= self.errors:
                self.untrusted = True
                self.episodes += 1
                if self.first_t is None:
                    self.first_t = now
        elif self.untrusted and now - self._errors[-1] >= STREAM_QUIET_S:
            self.untrusted = False
            self._errors.clear()
        return self.untrusted


class EmulatorStep:
    """Plant side of the bench: decoded frames in, frames out."""

    name: ClassVar[str] = "emulator"
    period_s: ClassVar[float] = 0.001
    rx: ClassVar[tuple[str, ...]] = RX
    tx: ClassVar[tuple[str, ...]] = TX
    command_timeout_s: ClassVar[float] = 0.05  # no WG_Command for this long: the actuator de-energises itself

    def __init__(
        self,
        codec: Codec,
        unit: Unit,
        *,
        actuator: str = "electric",
        noise_seed: int = 0,
        theta0: float | None = None,
        engine: Engine | None = None,
        fault_injection: bool = False,
        authenticated: bool = False,
    ) -> None:
        self.unit = unit
        self.kind = actuator
        self.actuator = make_actuator(actuator, unit, theta0)
        self._flutter = hasattr(self.actuator, "sensed_theta")
        # a vacuum actuator's pressures (HIL_TruthAux); asked once: a getattr that fails raises inside
        self._pressures = hasattr(self.actuator, "actuator_kpa")
        self.sensor = PositionSensor(unit.sensor, random.Random(f"sensor-noise-{noise_seed}"))
        self.engine = engine or Engine()
        self.fault_injection = fault_injection
        self.faults = FaultInjector(fault_injection, random.Random(f"faults-{noise_seed}"))
        self.authenticated = authenticated  # a key: a fault request waits for its HIL_FaultAuth
        self._held: Decoded | None = None  # the fault request waiting for it
        self.out = Transmitter(codec, TX)
        self._feedback_data_id = codec.spec("WG_Feedback").data_id
        self._faults_applied = False
        self._last_cmd_t: float | None = None
        self._timed_out = False
        self._t_prev: float | None = None
        self.command_stream = CommandStream()
        self._command_rx: RxCounters | None = None  # WG_Command's receive counters (found at the first step)

        self._k_prev = -1  # the deadline index of the previous step (dbc.step.due)

    def step(self, now: float, k: int, frames: Sequence[Decoded], rx: RxStats, loop: LoopView) -> list[Frame]:
        act = self.actuator
        k_prev, self._k_prev = self._k_prev, k
        cmd_rx = self._command_rx
        if cmd_rx is None:
            cmd_rx = self._command_rx = rx.counters("WG_Command")
        stream = self.command_stream
        if (cmd_rx.repeated + cmd_rx.sequence_errors != stream.seen or stream.untrusted) and stream.sample(
            now, cmd_rx.repeated + cmd_rx.sequence_errors
        ):
            # two senders on WG_Command: obey neither; de-energised, the spring and the exhaust open the valve
            act.command(now, 50.0, False)
            self._last_cmd_t = now
        for frame in frames:
            sig = frame.signals
            if frame.name == "WG_Command":
                if stream.untrusted:
                    continue
                act.command(now, sig["Command_Duty"], sig["Command_Mode"] == 1)
                self._last_cmd_t = now
                self._timed_out = False
            elif frame.name == "HIL_EngineCmd":
                try:
                    self.engine.command(sig["EngineCmd_Speed"], sig["EngineCmd_Throttle"], sig["EngineCmd_RampRate"])
                except ConfigError:  # in the DBC's range, beyond the engine's: counted, not obeyed
                    rx.counters("HIL_EngineCmd").refused += 1
            elif frame.name == "HIL_FaultInject":
                if self.authenticated:
                    self._held = frame  # a request that waited for nothing is the port's to count
                else:
                    self._request(now, sig)
            elif frame.name == "HIL_FaultAuth":
                held = self._held
                if held is not None and self.authenticated and int(sig["FaultAuth_Link"]) == held.counter:
                    self._held = None
                    self._request(now, held.signals)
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
        out = self.out
        busy = faults.busy
        # the sensor sees the flap's flutter on top of the shaft position (emulator.electric)
        theta = act.sensed_theta() if self._flutter else act.theta
        if busy:
            volts = self.sensor.quantise(faults.sensor_voltage(now, self.sensor.analog(theta)))
        else:
            volts = self.sensor.read(theta)
        winding_c = act.winding_c
        feedback = {
            "Feedback_OverTemp": 1 if winding_c > 150.0 else 0,
            "Feedback_MotorFault": 1 if busy and faults.motor_fault_flag else 0,
            "Feedback_CommandTimeout": 1 if self._timed_out else 0,
            "Feedback_SupplyLow": 0,
            "Feedback_SensorVoltage": volts,
            "Feedback_MotorCurrent": min(max(act.current_a, -12.8), 12.7),
            "Feedback_Temperature": min(max(winding_c, -40.0), 215.0),
        }
        if busy:
            fid, data = out.encode_next("WG_Feedback", feedback)
            for out_id, frame_data in faults.transmit(now, "WG_Feedback", fid, data, self._feedback_data_id):
                out.raw(out_id, frame_data)
            for i in range(faults.babble()):
                # a babbling node: the highest-priority ID, full 8 bytes, back to back
                out.raw(0x001, bytes([i & 0xFF] * 8))
        else:
            out.send("WG_Feedback", feedback)
        if due(k_prev, k, 10):
            if not (busy and faults.suppress("ENG_Status")):
                out.send(
                    "ENG_Status",
                    {
                        "Engine_Running": 1 if eng.running else 0,
                        "Engine_Speed": min(eng.speed_rpm, 16383.75),
                        "Engine_Throttle": eng.throttle_pct,
                        "Engine_Load": eng.load_pct,
                    },
                )
            out.send(
                "HIL_Truth",
                {
                    "Truth_AtStop": act.in_contact,
                    "Truth_Position": min(max(act.position_pct, -50.0), 150.0),
                    "Truth_Speed": min(max(act.speed_pct_s, -3000.0), 3000.0),
                    "Truth_AppliedDuty": act.applied_duty_pct,
                },
            )
            out.send(
                "HIL_TruthAux",
                {
                    "TruthAux_Sealed": 1 if act.sealed else 0,
                    "TruthAux_ImpactSpeed": min(act.impact_speed, 6553.5),
                    "TruthAux_SealForce": min(act.seat_force_n, 6553.5),
                    "TruthAux_ActuatorPressure": min(max(act.actuator_kpa if self._pressures else 0.0, 0.0), 127.5),
                    "TruthAux_TankPressure": min(max(act.tank_kpa if self._pressures else 0.0, 0.0), 127.5),
                },
            )
        if due(k_prev, k, 100):
            # every request dropped on receipt counts as refused too (a sequence error, a bad CRC or MAC)
            inject_rx = rx.counters("HIL_FaultInject")
            dropped = inject_rx.errors + inject_rx.auth_failed
            auth_failed = 0
            for c in rx.per_message.values():
                auth_failed += c.auth_failed
            out.send(
                "HIL_FaultStatus",
                {
                    "FaultStatus_Enabled": 1 if self.fault_injection else 0,
                    "FaultStatus_Intrusion": 1 if rx.foreign else 0,
                    "FaultStatus_CommandUntrusted": 1 if stream.untrusted else 0,
                    "FaultStatus_AuthFailed": 1 if auth_failed else 0,
                    "FaultStatus_Active": faults.first_active,
                    "FaultStatus_ActiveCount": min(len(faults.active), 255),
                    "FaultStatus_Accepted": min(faults.accepted, 65535),
                    "FaultStatus_Refused": min(faults.refused + faults.rejected + dropped, 65535),
                },
            )
            out.send("ACT_LoopStats", loop_stats_values("ActLoop", loop))
        return out.take()

    def _request(self, now: float, sig: Mapping[str, float]) -> None:
        """Hand a HIL_FaultInject request to the injector (which accepts or refuses it)."""
        self.faults.request(
            now,
            int(sig["Fault_Action"]),
            int(sig["Fault_Id"]),
            int(sig["Fault_Mode"]),
            sig["Fault_Param"],
            sig["Fault_Duration"] / 1000.0,
        )
