"""What the ECU is flashed with: its configuration and the sensor calibration (:class:`EcuConfig`).

Kept apart from :mod:`ecu.app`, which runs on it, so that a tool can build
and check a configuration (a calibration file, a sweep's factor) without
the controller.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from dbc.errors import ConfigError
from ecu.autofind import AutoFindParams
from ecu.diagnostics import DiagnosticLimits
from ecu.ident import Model
from ecu.plantlearn import PlantLearnParams
from ecu.pulsation import PulsationParams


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

# the complementary features of the paper's electric wastegate (section 5)
FEATURES = {"electric": frozenset({"autofind", "pulsation"})}


@dataclass(frozen=True)
class EcuConfig:
    """What the ECU is flashed with."""

    controller: str | None = None  # None: DEFAULT_CONTROLLER of the actuator
    actuator: str = "electric"
    controller_params: Any = None
    calibration: Calibration = Calibration()
    feedback_timeout_s: float = 0.02  # 20 feedback periods
    safe_open_duty_pct: float | None = None  # drive towards open without feedback; None: SAFE_OPEN_DUTY_PCT
    limits: DiagnosticLimits = field(default_factory=DiagnosticLimits)
    autofind: AutoFindParams = field(default_factory=AutoFindParams)
    autofind_at_start: bool = False  # learn the stops before anything else (nothing stored yet)
    pulsation: PulsationParams | None = field(default_factory=PulsationParams)  # None: no filter
    authenticated: bool = False  # the bench uses a key: the actuator drops forged WG_Command itself (ecu.security)
    plant_learn: PlantLearnParams = field(default_factory=PlantLearnParams)
    plant: Model | None = None  # the motor model learned on this unit (non-volatile memory); None: not learned
