"""Engine model: speed with steps and ramps, throttle, load, exhaust pulsation.

The engine is what loads the wastegate: exhaust back-pressure pushes the
valve open with a force that grows with load, and every exhaust-valve opening
sends a pressure pulse, n_v per revolution (n_v = 2 for the paper's inline
four), so the valve sees a pulsation at n_v * N_e / 60 Hz (the frequency the
paper's eq. (13) filters below).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dbc.errors import ConfigError


@dataclass(frozen=True)
class EngineParams:
    """Engine constants."""

    n_v: int = 2  # exhaust-valve openings per revolution: inline four
    idle_rpm: float = 800.0
    max_rpm: float = 6500.0
    # Load is taken as a function of speed and throttle: the relative air
    # charge of a turbo gasoline engine rises with both; 25 % throttle at
    # 2400 rpm is a part-load point (about 40 % load).
    load_at_full_throttle: float = 100.0


class Engine:
    """Speed follows a target with an optional ramp rate; load follows throttle and speed."""

    def __init__(
        self, params: EngineParams | None = None, speed_rpm: float = 2400.0, throttle_pct: float = 25.0
    ) -> None:
        self.p = params or EngineParams()
        self.speed_rpm = speed_rpm
        self.target_rpm = speed_rpm
        self.ramp_rpm_s = 0.0
        self.throttle_pct = throttle_pct
        self.running = True
        self.phase_rad = 0.0  # pulsation phase, integrated so ramps stay continuous

    def command(self, speed_rpm: float, throttle_pct: float, ramp_rpm_s: float = 0.0) -> None:
        """New operating point; ``ramp_rpm_s`` = 0 is a step."""
        if not (0.0 <= speed_rpm <= self.p.max_rpm and 0.0 <= throttle_pct <= 100.0 and ramp_rpm_s >= 0.0):
            raise ConfigError(
                f"engine: speed {speed_rpm} rpm / throttle {throttle_pct} % / ramp {ramp_rpm_s} out of range"
            )
        self.target_rpm = speed_rpm
        self.ramp_rpm_s = ramp_rpm_s
        self.throttle_pct = throttle_pct
        if ramp_rpm_s == 0.0:
            self.speed_rpm = speed_rpm
        self.running = speed_rpm > 0.0

    def step(self, dt_s: float) -> None:
        """Advance speed and pulsation phase by ``dt_s``."""
        if self.speed_rpm != self.target_rpm:
            delta = self.target_rpm - self.speed_rpm
            limit = self.ramp_rpm_s * dt_s
            self.speed_rpm = self.target_rpm if abs(delta) <= limit else self.speed_rpm + math.copysign(limit, delta)
        self.phase_rad = (self.phase_rad + 2.0 * math.pi * self.pulsation_hz * dt_s) % (2.0 * math.pi)

    @property
    def pulsation_hz(self) -> float:
        """Exhaust pulsation frequency n_v * N_e / 60 (the basis of eq. 13)."""
        return self.p.n_v * self.speed_rpm / 60.0

    @property
    def load_pct(self) -> float:
        """Relative engine load, 0..100 %."""
        if not self.running:
            return 0.0
        speed_factor = min(1.0, 0.5 + 0.5 * self.speed_rpm / 4000.0)
        throttle_factor = min(1.0, self.throttle_pct / 60.0)
        return self.p.load_at_full_throttle * speed_factor * throttle_factor
