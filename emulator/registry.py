"""Actuator models by name: the table the emulator and the CLI choose from."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from dbc.errors import ConfigError
from emulator.electric import ElectricActuator
from emulator.unit import Unit
from emulator.vacuum import VacuumActuator


def _electric(unit: Unit, theta0: float | None) -> ElectricActuator:
    return ElectricActuator(unit.electric, unit.theta_open, unit.theta_closed, theta0)


def _vacuum(unit: Unit, theta0: float | None) -> VacuumActuator:
    return VacuumActuator(unit.vacuum, unit.theta_open, unit.theta_closed, theta0)


ACTUATORS: dict[str, Callable[[Unit, float | None], Any]] = {
    "electric": _electric,
    "vacuum": _vacuum,
}


def make_actuator(kind: str, unit: Unit, theta0: float | None = None) -> Any:
    """An actuator model of ``kind`` for ``unit``, resting at ``theta0`` (nominal %)."""
    try:
        factory = ACTUATORS[kind]
    except KeyError:
        raise ConfigError(f"unknown actuator {kind!r}; choose from {', '.join(sorted(ACTUATORS))}") from None
    return factory(unit, theta0)
