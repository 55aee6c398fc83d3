"""Position sensor g(.) of fig. 10: position % -> voltage, with noise and a 12-bit ADC.

g is strictly positive and monotonically decreasing: about 4.5 V fully open
(0 %) down to about 0.5 V fully closed (100 %), as OEM wastegate position
sensors are specified, so that 0 V and 5 V stay free to mean a wiring fault.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from dbc.errors import ConfigError
from dbc.fastmath import NATIVE, gauss, round_half_even


@dataclass(frozen=True)
class SensorParams:
    """Sensor characteristic; voltages in V, positions in nominal travel %."""

    v_open: float = 4.5  # V at nominal 0 % (fully open)
    v_closed: float = 0.5  # V at nominal 100 % (fully closed)
    noise_v: float = 0.0015  # 1 sigma, V: ~0.04 % of travel, a typical Hall sensor
    adc_bits: int = 12
    adc_ref_v: float = 5.0  # ratiometric 5 V supply

    def __post_init__(self) -> None:
        if not 0.0 < self.v_closed < self.v_open < self.adc_ref_v:
            raise ConfigError("sensor: need 0 < v_closed < v_open < adc_ref_v (g strictly positive, decreasing)")
        if self.noise_v < 0 or not 1 <= self.adc_bits <= 24:
            raise ConfigError("sensor: noise_v must be >= 0 and adc_bits in 1..24")


def g(position_pct: float, p: SensorParams) -> float:
    """Ideal sensor voltage at ``position_pct`` (fig. 10), clamped to the supply."""
    v = p.v_open + (p.v_closed - p.v_open) * position_pct / 100.0
    return min(max(v, 0.0), p.adc_ref_v)


def g_inv(voltage_v: float, p: SensorParams) -> float:
    """Position % whose ideal voltage is ``voltage_v`` (inverse of :func:`g`)."""
    return 100.0 * (p.v_open - voltage_v) / (p.v_open - p.v_closed)


class PositionSensor:
    """g(.) plus seeded Gaussian noise and ADC quantisation."""

    def __init__(self, params: SensorParams, rng: random.Random) -> None:
        self.p = params
        self.rng = rng
        self._lsb = params.adc_ref_v / ((1 << params.adc_bits) - 1)
        self._full = (1 << params.adc_bits) - 1

    def quantise(self, voltage_v: float) -> float:
        """What the ADC reports for an analogue ``voltage_v``."""
        x = voltage_v / self._lsb
        code = round_half_even(x) if NATIVE else round(x)
        code = min(max(code, 0), self._full)
        return code * self._lsb

    def analog(self, position_pct: float) -> float:
        """The noisy analogue voltage at ``position_pct``, before the ADC."""
        noise = gauss(self.rng, 0.0, self.p.noise_v) if NATIVE else self.rng.gauss(0.0, self.p.noise_v)
        return g(position_pct, self.p) + noise

    def read(self, position_pct: float) -> float:
        """One noisy, quantised sample of the sensor voltage at ``position_pct``."""
        return self.quantise(self.analog(position_pct))
