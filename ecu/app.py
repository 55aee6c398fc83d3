"""The ECU application: modes, sensor calibration and the position controller.

Pure and clock-free: the node hands in what it received with the time, and
asks for the command once per sample.

Modes (ECU_Status.Status_Mode):

* INIT: no valid feedback yet; output de-energised.
* STANDBY: demand mode STANDBY (or no demand yet); de-energised.
* POSITION_CONTROL: closed-loop position control on the demanded position.
* OPEN_LOOP: the demanded duty is applied as is (identification runs, eq. 2).
* SAFE_STATE: feedback lost; the valve is driven open (open limits boost).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

from dbc.errors import ConfigError
from ecu.registry import DEFAULT_CONTROLLER, make_controller


class Mode(enum.IntEnum):
    """ECU operating modes, as in the DBC value table of Status_Mode."""

    INIT = 0
    STANDBY = 1
    AUTOFIND = 2
    POSITION_CONTROL = 3
    SAFE_STATE = 4
    OPEN_LOOP = 5


class DemandMode(enum.IntEnum):
    """Demand_Mode values of WG_Demand."""

    STANDBY = 0
    POSITION = 1
    OPEN_LOOP = 2


@dataclass(frozen=True)
class Calibration:
    """Sensor voltages at the end stops; maps voltage to position % (100 = closed)."""

    v_closed: float = 0.5
    v_open: float = 4.5
    source: str = "nominal"  # nominal | eol | autofind

    def __post_init__(self) -> None:
        if not 0.0 < self.v_closed < self.v_open:
            raise ConfigError("calibration: need 0 < v_closed < v_open (g decreasing)")

    def position(self, voltage_v: float) -> float:
        """Position % of a sensor voltage (inverse of g between the stops)."""
        return 100.0 * (self.v_open - voltage_v) / (self.v_open - self.v_closed)


# the duty that drives each actuator open: the electric motor opens above
# 50 %; the vacuum EPC applies full vacuum (opens) at 0 %
SAFE_OPEN_DUTY_PCT = {"electric": 65.0, "vacuum": 0.0}


@dataclass(frozen=True)
class EcuConfig:
    """What the ECU is flashed with."""

    controller: str | None = None  # None: DEFAULT_CONTROLLER of the actuator
    actuator: str = "electric"
    controller_params: Any = None
    calibration: Calibration = Calibration()
    feedback_timeout_s: float = 0.02  # 20 feedback periods
    safe_open_duty_pct: float | None = None  # drive towards open without feedback; None: SAFE_OPEN_DUTY_PCT


class EcuApp:
    """Modes and control of the ECU; one :meth:`step` per 1 ms sample."""

    def __init__(self, config: EcuConfig | None = None) -> None:
        self.cfg = cfg = config or EcuConfig()
        name = cfg.controller or DEFAULT_CONTROLLER.get(cfg.actuator)
        if name is None:
            raise ConfigError(f"no default controller for actuator {cfg.actuator!r}")
        self.controller = make_controller(name, cfg.controller_params)
        safe = cfg.safe_open_duty_pct if cfg.safe_open_duty_pct is not None else SAFE_OPEN_DUTY_PCT.get(cfg.actuator)
        if safe is None:
            raise ConfigError(f"no safe-state duty for actuator {cfg.actuator!r}")
        self.safe_open_duty_pct = safe
        self.calibration = cfg.calibration
        self.mode = Mode.INIT
        self.demand_mode = DemandMode.STANDBY
        self.demand_pct = 0.0
        self.demand_duty_pct = 50.0
        self.request = 0
        self.voltage_v: float | None = None
        self.t_feedback: float | None = None
        self.engine_rpm = 0.0
        self.engine_load_pct = 0.0
        self.t_engine: float | None = None
        self.duty_pct = 50.0
        self.energised = False
        self.position_pct = 0.0

    # --- inputs ---------------------------------------------------------
    def on_feedback(self, t: float, voltage_v: float) -> None:
        self.voltage_v = voltage_v
        self.t_feedback = t

    def on_demand(self, t: float, mode: int, position_pct: float, request: int, duty_pct: float) -> None:
        self.demand_mode = DemandMode(mode)
        self.demand_pct = position_pct
        self.request = request
        self.demand_duty_pct = duty_pct

    def on_engine(self, t: float, speed_rpm: float, load_pct: float) -> None:
        self.engine_rpm = speed_rpm
        self.engine_load_pct = load_pct
        self.t_engine = t

    # --- one sample -----------------------------------------------------------
    def step(self, t: float) -> tuple[bool, float]:
        """The command for this sample: (energised, duty %)."""
        fresh = self.t_feedback is not None and t - self.t_feedback <= self.cfg.feedback_timeout_s
        if self.voltage_v is None:
            return self._output(Mode.INIT, False, 50.0)
        if not fresh:
            return self._output(Mode.SAFE_STATE, True, self.safe_open_duty_pct)
        measured = self.calibration.position(self.voltage_v)
        self.position_pct = measured
        ctl = self.controller
        if self.demand_mode is DemandMode.POSITION:
            if self.mode is not Mode.POSITION_CONTROL:
                ctl.reset(measured)
            duty = ctl.step(measured, self.demand_pct)
            self.position_pct = ctl.x2
            return self._output(Mode.POSITION_CONTROL, True, duty)
        if self.demand_mode is DemandMode.OPEN_LOOP:
            ctl.hold_open_loop(self.demand_duty_pct, measured)
            return self._output(Mode.OPEN_LOOP, True, self.demand_duty_pct)
        return self._output(Mode.STANDBY, False, 50.0)

    def _output(self, mode: Mode, energised: bool, duty: float) -> tuple[bool, float]:
        self.mode = mode
        self.energised = energised
        self.duty_pct = duty
        return energised, duty

    @property
    def speed_pct_s(self) -> float:
        """Observer speed estimate (0 outside position control)."""
        return self.controller.x1 if self.mode is Mode.POSITION_CONTROL else 0.0
