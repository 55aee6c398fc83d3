"""Fault injection on the plant side: the catalogue and what each fault does.

A fault is requested through HIL_FaultInject (fault id, action, mode,
parameter, duration) and honoured only when the emulator was started with
injection enabled: on a vehicle bus that frame must not be a way in.  Refused
requests are counted and reported in HIL_FaultStatus.

Three families, one table (:data:`CATALOGUE`):

* electrical / sensor: the sensor voltage the ECU sees (open circuit with the
  ECU's pull-down, shorts to ground and supply, stuck, offset, drift, excess
  noise), applied before the ADC;
* mechanical / actuator: hooks on the actuator model (jammed valve, motor
  open with the driver's open-load flag, raised friction, over-temperature,
  vacuum leak, EPC stuck);
* bus: what the emulator puts on the bus (feedback dropped, delayed,
  replayed, counter or CRC manipulated, wrong length, engine speed lost, a
  babbling node).  Counter and CRC manipulation follow the semantics of
  commercial E2E test tools: VALUE (set to the parameter), FREEZE (keep the
  first manipulated value), RANDOM, OFFSET (add the parameter); the CRC is
  recomputed after a counter manipulation, so only the counter is wrong.

Pure: time is an argument; randomness comes from the seeded generator given.
"""

from __future__ import annotations

import math
import random
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

from dbc import values
from dbc.e2e import e2e_crc

# the value tables of HIL_FaultInject in the DBC (dbc/values.py, generated from it)
FaultId = values.FaultId  # Fault_Id
FaultMode = values.FaultMode  # Fault_Mode: how a value is disturbed
FaultAction = values.FaultAction  # Fault_Action


@dataclass(frozen=True)
class FaultKind:
    """Catalogue entry: family, the parameter's meaning and its default."""

    family: str  # electrical | mechanical | bus
    param: str
    default: float


CATALOGUE: dict[FaultId, FaultKind] = {
    FaultId.SENSOR_OPEN: FaultKind("electrical", "voltage read with the line open, V", 0.05),
    FaultId.SENSOR_SHORT_GND: FaultKind("electrical", "unused", 0.0),
    FaultId.SENSOR_SHORT_SUPPLY: FaultKind("electrical", "unused", 0.0),
    FaultId.SENSOR_STUCK: FaultKind("electrical", "voltage (VALUE mode), V; FREEZE holds the last", 0.0),
    FaultId.SENSOR_OFFSET: FaultKind("electrical", "offset, V", 0.3),
    FaultId.SENSOR_DRIFT: FaultKind("electrical", "drift rate, V/s", 0.5),
    FaultId.SENSOR_NOISE: FaultKind("electrical", "extra noise 1 sigma, V", 0.05),
    FaultId.VALVE_JAMMED: FaultKind("mechanical", "unused", 0.0),
    FaultId.MOTOR_OPEN: FaultKind("mechanical", "unused", 0.0),
    FaultId.FRICTION_HIGH: FaultKind("mechanical", "friction factor", 4.0),
    FaultId.OVER_TEMPERATURE: FaultKind("mechanical", "winding temperature, degC", 170.0),
    FaultId.VACUUM_LEAK: FaultKind("mechanical", "leak rate, kPa/s", 20.0),
    FaultId.EPC_STUCK: FaultKind("mechanical", "stuck EPC duty, %", 100.0),
    FaultId.FEEDBACK_DROP: FaultKind("bus", "drop probability 0..1", 1.0),
    FaultId.FEEDBACK_DELAY: FaultKind("bus", "delay, s", 0.005),
    FaultId.FEEDBACK_REPEAT: FaultKind("bus", "unused (replays the frame captured at injection)", 0.0),
    FaultId.COUNTER_FROZEN: FaultKind("bus", "counter value / offset", 0.0),
    FaultId.CRC_CORRUPT: FaultKind("bus", "CRC value / offset", 1.0),
    FaultId.WRONG_LENGTH: FaultKind("bus", "length in bytes", 4.0),
    FaultId.ENGINE_SPEED_LOST: FaultKind("bus", "unused", 0.0),
    FaultId.BABBLING_NODE: FaultKind("bus", "frames per ms on ID 0x001", 4.0),
}


@dataclass
class ActiveFault:
    """One injected fault."""

    fault: FaultId
    mode: FaultMode
    param: float
    t_start: float
    t_end: float  # inf: until cleared
    frozen: float | None = None  # FREEZE mode memory
    replay: bytes | None = None


class FaultInjector:
    """Accepts or refuses requests, keeps the active faults, applies them."""

    def __init__(self, enabled: bool, rng: random.Random) -> None:
        self.enabled = enabled
        self.rng = rng
        self.active: dict[FaultId, ActiveFault] = {}
        self.accepted = 0
        self.refused = 0
        self.rejected = 0  # enabled, but the request made no sense (unknown id)
        self._delayed: deque[tuple[float, int, bytes]] = deque()

    # --- requests -------------------------------------------------------------
    def request(self, t: float, action: int, fault_id: int, mode: int, param: float, duration_s: float) -> bool:
        """Handle one HIL_FaultInject request; returns whether it was honoured."""
        if not self.enabled:
            self.refused += 1
            return False
        if action == FaultAction.CLEAR_ALL:
            self.active.clear()
        else:
            try:
                fid = FaultId(fault_id)
                fmode = FaultMode(mode)
            except ValueError:
                fid = FaultId.NONE
            if fid not in CATALOGUE or action not in (FaultAction.CLEAR, FaultAction.INJECT):
                self.rejected += 1
                return False
            if action == FaultAction.CLEAR:
                self.active.pop(fid, None)
            else:
                value = param if param != 0.0 else CATALOGUE[fid].default
                end = t + duration_s if duration_s > 0 else math.inf
                self.active[fid] = ActiveFault(fid, fmode, value, t, end)
        self.accepted += 1
        return True

    def expire(self, t: float) -> None:
        """Drop faults whose duration has run out."""
        for fid in [f for f, a in self.active.items() if t >= a.t_end]:
            del self.active[fid]

    @property
    def busy(self) -> bool:
        """Whether anything is injected or held back (the node's fast path skips the injector otherwise)."""
        return bool(self.active or self._delayed)

    @property
    def first_active(self) -> int:
        """Lowest active fault id (0 if none), for HIL_FaultStatus."""
        return min((int(f) for f in self.active), default=0)

    # --- electrical -------------------------------------------------------------
    def sensor_voltage(self, t: float, v: float) -> float:
        """The analogue voltage at the ADC with the electrical faults applied."""
        a = self.active
        if not a:
            return v
        if FaultId.SENSOR_SHORT_GND in a:
            return 0.0
        if FaultId.SENSOR_SHORT_SUPPLY in a:
            return 5.0
        if (f := a.get(FaultId.SENSOR_OPEN)) is not None:
            return f.param
        if (f := a.get(FaultId.SENSOR_STUCK)) is not None:
            if f.mode == FaultMode.VALUE and f.param > 0.0:
                return f.param
            if f.frozen is None:
                f.frozen = v
            return f.frozen
        if (f := a.get(FaultId.SENSOR_OFFSET)) is not None:
            v += f.param
        if (f := a.get(FaultId.SENSOR_DRIFT)) is not None:
            v += f.param * (t - f.t_start)
        if (f := a.get(FaultId.SENSOR_NOISE)) is not None:
            v += self.rng.gauss(0.0, f.param)
        return v

    # --- mechanical -------------------------------------------------------------
    def apply_mechanical(self, act: object) -> None:
        """Set the actuator's fault hooks from the active faults (idempotent)."""
        a = self.active
        _set(act, "jammed", FaultId.VALVE_JAMMED in a)
        _set(act, "motor_open", FaultId.MOTOR_OPEN in a)
        f = a.get(FaultId.FRICTION_HIGH)
        _set(act, "friction_scale", f.param if f else 1.0)
        f = a.get(FaultId.OVER_TEMPERATURE)
        if f is not None and hasattr(act, "winding_c"):
            act.winding_c = max(act.winding_c, f.param)
        f = a.get(FaultId.VACUUM_LEAK)
        if hasattr(act, "leak_rate"):
            act.leak_rate = f.param if f else 0.0
        f = a.get(FaultId.EPC_STUCK)
        if hasattr(act, "epc_stuck"):
            act.epc_stuck = f.param if f else None

    @property
    def motor_fault_flag(self) -> bool:
        """The driver's open-load detection sees a disconnected motor."""
        return FaultId.MOTOR_OPEN in self.active

    # --- bus ----------------------------------------------------------------------
    def suppress(self, name: str) -> bool:
        """Whether message ``name`` is not sent at all now."""
        return name == "ENG_Status" and FaultId.ENGINE_SPEED_LOST in self.active

    def transmit(self, t: float, name: str, fid: int, data: bytes, data_id: int) -> Iterable[tuple[int, bytes]]:
        """The frames actually put on the bus for one WG_Feedback (others pass unchanged)."""
        yield from self._release(t)
        if name != "WG_Feedback" or not self.active:
            yield fid, data
            return
        a = self.active
        if (f := a.get(FaultId.FEEDBACK_DROP)) is not None and self.rng.random() < f.param:
            return
        if (f := a.get(FaultId.FEEDBACK_REPEAT)) is not None:
            if f.replay is None:
                f.replay = data
            yield fid, f.replay
            return
        frame = bytearray(data)
        if (f := a.get(FaultId.COUNTER_FROZEN)) is not None:
            counter = int(_disturb(f, frame[1] & 0x0F, self.rng, 16)) & 0x0F
            frame[1] = (frame[1] & 0xF0) | counter
            frame[0] = e2e_crc(data_id, frame)
        if (f := a.get(FaultId.CRC_CORRUPT)) is not None:
            crc = int(_disturb(f, frame[0], self.rng, 256)) & 0xFF
            frame[0] = crc if crc != frame[0] else crc ^ 0x01
        if (f := a.get(FaultId.WRONG_LENGTH)) is not None:
            n = max(0, min(8, int(f.param)))
            frame = frame[:n] if n <= len(frame) else frame + bytes(n - len(frame))
        if (f := a.get(FaultId.FEEDBACK_DELAY)) is not None:
            self._delayed.append((t + f.param, fid, bytes(frame)))
            return
        yield fid, bytes(frame)

    def _release(self, t: float) -> Iterable[tuple[int, bytes]]:
        delayed = self._delayed
        if delayed and FaultId.FEEDBACK_DELAY not in self.active:
            while delayed:  # the delay was cleared: what was held goes out now
                _, fid, data = delayed.popleft()
                yield fid, data
        while delayed and delayed[0][0] <= t:
            _, fid, data = delayed.popleft()
            yield fid, data

    def babble(self) -> int:
        """Frames the babbling node sends this 1 ms tick (0 when not injected)."""
        f = self.active.get(FaultId.BABBLING_NODE)
        return max(0, int(f.param)) if f else 0


def _disturb(f: ActiveFault, value: int, rng: random.Random, modulo: int) -> float:
    if f.mode == FaultMode.VALUE:
        return f.param
    if f.mode == FaultMode.FREEZE:
        if f.frozen is None:
            f.frozen = value
        return f.frozen
    if f.mode == FaultMode.RANDOM:
        return rng.randrange(modulo)
    return (value + int(f.param)) % modulo


def _set(obj: object, name: str, value: object) -> None:
    if hasattr(obj, name):
        setattr(obj, name, value)
