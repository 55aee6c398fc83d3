"""Position controllers by name: the table the ECU and the CLI choose from."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from dbc.errors import ConfigError
from ecu.electric import ElectricController, ElectricControllerParams


class PositionController(Protocol):
    """What the ECU application needs of a control law."""

    x1: float  # speed estimate, %/s
    x2: float  # position estimate, %

    def reset(self, position_pct: float) -> None: ...

    def step(self, measured_pct: float, demand_pct: float) -> float: ...

    def hold_open_loop(self, duty_pct: float, measured_pct: float) -> None: ...


def _lqr(params: Any = None) -> PositionController:
    return ElectricController(params if params is not None else ElectricControllerParams())


CONTROLLERS: dict[str, Callable[[Any], PositionController]] = {
    "lqr": _lqr,
}

# the controller an actuator gets unless told otherwise
DEFAULT_CONTROLLER = {"electric": "lqr"}


def make_controller(name: str, params: Any = None) -> PositionController:
    """A controller by name; ``params`` is the controller's own parameter dataclass."""
    try:
        factory = CONTROLLERS[name]
    except KeyError:
        raise ConfigError(f"unknown controller {name!r}; choose from {', '.join(sorted(CONTROLLERS))}") from None
    return factory(params)
