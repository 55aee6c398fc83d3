"""Unit-to-unit spread: what one particular actuator off the line looks like.

A seed draws the end-stop positions (mechanical tolerance of the valve seat
and the stop in the housing), the sensor offset and the motor gain, so that
two seeds are two different units and the same seed is the same unit.  Seed
``None`` is the nominal unit with no spread.  The vacuum actuator's spring,
EPC hysteresis and bleed orifice are drawn from a stream of their own, so
adding them left every electric unit as it was.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field, replace

from emulator.electric import ElectricParams
from emulator.sensor import SensorParams, g
from emulator.vacuum import VacuumParams


@dataclass(frozen=True)
class UnitSpread:
    """1-sigma tolerances of a production batch."""

    stop_pct: float = 1.5  # end-stop position, % of nominal travel
    sensor_offset_v: float = 0.03
    gain_rel: float = 0.05  # K_motor, relative
    spring_rel: float = 0.04  # vacuum spring preload and rate, relative
    epc_hyst_rel: float = 0.25  # EPC hysteresis varies much between units (paper, ref. [3])
    bleed_rel: float = 0.1  # EPC bleed orifice, relative


@dataclass(frozen=True)
class Unit:
    """One actuator unit: its stop positions and its parameters."""

    seed: int | None
    theta_open: float
    theta_closed: float
    electric: ElectricParams
    sensor: SensorParams
    vacuum: VacuumParams = field(default_factory=VacuumParams)

    def stop_voltages(self) -> tuple[float, float]:
        """(closed, open) sensor voltages at this unit's end stops: its end-of-line calibration sheet."""
        return g(self.theta_closed, self.sensor), g(self.theta_open, self.sensor)


def draw_unit(
    seed: int | None,
    electric: ElectricParams | None = None,
    sensor: SensorParams | None = None,
    spread: UnitSpread | None = None,
    vacuum: VacuumParams | None = None,
) -> Unit:
    """The unit with serial ``seed`` (``None``: the nominal unit)."""
    electric = electric or ElectricParams()
    sensor = sensor or SensorParams()
    vacuum = vacuum or VacuumParams()
    if seed is None:
        return Unit(None, 0.0, 100.0, electric, sensor, vacuum)
    spread = spread or UnitSpread()
    rng = random.Random(f"unit-{seed}")
    theta_open = rng.gauss(0.0, spread.stop_pct)
    theta_closed = 100.0 + rng.gauss(0.0, spread.stop_pct)
    offset = rng.gauss(0.0, spread.sensor_offset_v)
    gain = 1.0 + rng.gauss(0.0, spread.gain_rel)
    vrng = random.Random(f"unit-{seed}-vacuum")
    spring = 1.0 + vrng.gauss(0.0, spread.spring_rel)
    hyst = max(0.0, 1.0 + vrng.gauss(0.0, spread.epc_hyst_rel))
    bleed = max(0.5, 1.0 + vrng.gauss(0.0, spread.bleed_rel))
    return Unit(
        seed,
        theta_open,
        theta_closed,
        replace(electric, K_motor=electric.K_motor * gain),
        replace(sensor, v_open=sensor.v_open + offset, v_closed=sensor.v_closed + offset),
        replace(
            vacuum,
            preload_kpa=vacuum.preload_kpa * spring,
            span_kpa=vacuum.span_kpa * spring,
            epc_hyst_pct=vacuum.epc_hyst_pct * hyst,
            tau_bleed_s=vacuum.tau_bleed_s * bleed,
        ),
    )
