"""Position controllers by name: the table the ECU and the CLI choose from."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from dbc.errors import ConfigError
from ecu.direction_aware import DirectionAwareController, DirectionAwareParams
from ecu.electric import ElectricController, ElectricControllerParams
from ecu.lambda_pi import LambdaPIController, LambdaPIParams


class PositionController(Protocol):
    """What the ECU application needs of a control law."""

    x1: float  # speed estimate, %/s
    x2: float  # position estimate, %

    def reset(self, position_pct: float) -> None: ...

    def step(self, measured_pct: float, demand_pct: float) -> float: ...

    def hold_open_loop(self, duty_pct: float, measured_pct: float) -> None: ...


def _lqr(params: Any = None) -> PositionController:
    return ElectricController(params if params is not None else ElectricControllerParams())


def _lambda_pi(params: Any = None) -> PositionController:
    return LambdaPIController(params)


def _direction_aware(params: Any = None) -> PositionController:
    return DirectionAwareController(params)


CONTROLLERS: dict[str, Callable[[Any], PositionController]] = {
    "lqr": _lqr,
    "lambda-pi": _lambda_pi,
    "direction-aware": _direction_aware,
}

# each controller's parameter dataclass (what a calibration file's [controller_params] holds)
CONTROLLER_PARAMS: dict[str, type] = {
    "lqr": ElectricControllerParams,
    "lambda-pi": LambdaPIParams,
    "direction-aware": DirectionAwareParams,
}

# the controller an actuator gets unless told otherwise
DEFAULT_CONTROLLER = {"electric": "lqr", "vacuum": "lambda-pi"}


def make_controller(name: str, params: Any = None) -> PositionController:
    """A controller by name; ``params`` is the controller's own parameter dataclass."""
    try:
        factory = CONTROLLERS[name]
    except KeyError:
        raise ConfigError(f"unknown controller {name!r}; choose from {', '.join(sorted(CONTROLLERS))}") from None
    return factory(params)
