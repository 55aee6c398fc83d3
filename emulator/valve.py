"""What every actuator model shares: the valve's travel, as the truth and as the sensor sees it.

Both actuators keep ``theta`` (shaft position, nominal travel %, 100 =
nominal closed), ``omega`` (%/s, positive = closing) and their unit's stop
positions; this mixin turns them into the unit's own 0-100 % and adds the
flap flutter the position sensor sees (see :mod:`emulator.electric`).
"""

from __future__ import annotations

import math
from typing import Any


class ValveTravel:
    """Mixin: position and speed in the unit's own travel, and the sensed position."""

    theta: float
    omega: float
    theta_open: float
    theta_closed: float
    in_contact: int
    load_pct: float
    pulsation_hz: float
    pulsation_phase: float
    p: Any  # the model's parameters: needs flutter_pct_at_full_load

    @property
    def position_pct(self) -> float:
        """True position % of this unit: 0 at its open stop, 100 at its closed stop (the seat)."""
        return 100.0 * (self.theta - self.theta_open) / (self.theta_closed - self.theta_open)

    @property
    def speed_pct_s(self) -> float:
        """True speed in %/s of this unit's travel, positive = closing."""
        return 100.0 * self.omega / (self.theta_closed - self.theta_open)

    def sensed_theta(self) -> float:
        """The position the sensor sees now (nominal %): the shaft plus the flap flutter."""
        if self.in_contact == 2 or self.pulsation_hz <= 0.0:
            return self.theta  # pressed on its seat, or no exhaust pulsation
        amp = self.p.flutter_pct_at_full_load * self.load_pct * (self.theta_closed - self.theta_open) * 1e-4
        return self.theta + amp * math.sin(self.pulsation_phase)
