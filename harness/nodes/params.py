"""Parameter files (TOML): a unit file describes an actuator, a calibration file what the ECU is flashed with.

* A **unit file** holds every field of :class:`~emulator.unit.Unit`: the end
  stops at the top level, ``[electric]`` (:class:`~emulator.electric.ElectricParams`),
  ``[vacuum]`` (:class:`~emulator.vacuum.VacuumParams`) and ``[sensor]``
  (:class:`~emulator.sensor.SensorParams`, the map g of fig. 10 and its noise).
  ``actuator = "electric"`` or ``"vacuum"`` says which section describes the
  actuator (a file written for one actuator holds only its section).
* A **calibration file** holds every field of :class:`~ecu.app.EcuConfig`:
  ``[calibration]`` (the stop voltages), ``[limits]``, ``[autofind]``,
  ``[pulsation]`` and ``[controller_params]``, whose fields are those of the
  controller the file names (:data:`ecu.registry.CONTROLLER_PARAMS`).
* A **model file** (:class:`Model` in ``[model]``, eq. 1; or
  :class:`~ecu.vacuum.VacuumModel` in ``[vacuum_model]``, eq. 6/7) is what
  ``wgbench identify`` found and ``wgbench design`` reads; a ``[spread]`` section (:class:`Spread`) is the
  population ``wgbench verify`` draws.

The schema is the dataclasses themselves: their fields, types and defaults
(``typing.get_type_hints``); a key left out keeps its default.  ``false``
stands for ``None`` (no pulsation filter, no soft-landing, ...).  The physical
range of each number is declared once, in :data:`~harness.nodes.param_schema.RANGES` (one table per
dataclass, unit included).  Everything read is checked: an unknown key, a
wrong type or a value outside its range is a :class:`~dbc.errors.ConfigError`
whose one line names the file, the key and what is allowed.  Files are read
with :mod:`tomllib` and written with ``tomli_w``; dump then load gives the
same dataclass.

The example files ship in the package (``harness/nodes/params_data/``, the
repository's ``params/`` links to it): :func:`shipped` finds them in an
installed package as well.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import math
import sys
import tomllib
import types
import typing
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

import tomli_w

from dbc.errors import ConfigError
from ecu.app import EcuConfig
from ecu.registry import CONTROLLER_PARAMS, DEFAULT_CONTROLLER
from emulator.unit import Unit
from harness.native import source_path
from harness.nodes.param_schema import ACTUATORS, CHOICES, RANGES, Model, Spread, VacuumModel

__all__ = [
    "RANGES",
    "Model",
    "Spread",
    "VacuumModel",
    "dump_calibration",
    "dump_model",
    "dump_unit",
    "load_any_model",
    "load_calibration",
    "load_model",
    "load_spread",
    "load_unit",
    "load_vacuum_model",
    "shipped",
]

D = TypeVar("D")


# --- reading ----------------------------------------------------------------------------
_HINTS: dict[type, dict[str, Any]] = {}


def field_types(cls: type) -> dict[str, Any]:
    """The annotated type of each field of ``cls``, read from its module's source.

    ``typing.get_type_hints`` is not enough: a class compiled by mypyc (the
    hot-path build, ``tools/build_native.py``) reports ``X | None`` as ``type``.
    """
    cached = _HINTS.get(cls)
    if cached is not None:
        return cached
    module = sys.modules[cls.__module__]
    hints: dict[str, Any] = {}
    try:
        tree: ast.AST = ast.parse(source_path(cls.__module__).read_text())
    except OSError:
        tree = ast.Module(body=[], type_ignores=[])
    node = next((n for n in ast.walk(tree) if isinstance(n, ast.ClassDef) and n.name == cls.__name__), None)
    if node is None:  # no source (an unusual install): the runtime annotations
        hints = typing.get_type_hints(cls)
    else:
        for stmt in node.body:
            if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name):
                hints[stmt.target.id] = eval(ast.unparse(stmt.annotation), vars(module))
    _HINTS[cls] = hints
    return hints


def _type_name(tp: Any) -> str:
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(tp, str(tp))


def _range_text(cls: type, name: str) -> str:
    r = RANGES.get(cls, {}).get(name)
    if r is None:
        return ""
    lo, hi, unit = r
    return f" (allowed {lo:g} .. {hi:g}{' ' + unit if unit else ''})"


class _Reader:
    """Builds dataclasses from a parsed TOML table, naming ``file`` in every error."""

    def __init__(self, file: str) -> None:
        self.file = file

    def fail(self, key: str, what: str) -> ConfigError:
        return ConfigError(f"{self.file}: {key}: {what}")

    def build(self, cls: type[D], data: Any, prefix: str = "", extra: Mapping[str, Any] | None = None) -> D:
        """``cls`` from ``data``, every key checked; ``extra`` fields are given already built."""
        where = prefix.rstrip(".") or "(top level)"
        if not isinstance(data, dict):
            raise self.fail(where, f"must be a table, got {type(data).__name__}")
        hints = field_types(cls)
        fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
        unknown = sorted(set(data) - set(fields) - set(extra or {}))
        if unknown:
            known = ", ".join(fields)
            raise self.fail(prefix + unknown[0], f"unknown key; [{where}] knows {known}")
        kwargs: dict[str, Any] = dict(extra or {})
        for name, value in data.items():
            if name in kwargs:
                continue
            kwargs[name] = self.value(cls, name, hints[name], value, prefix + name)
        for name, f in fields.items():
            if name in kwargs or f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING:
                continue
            if dataclasses.is_dataclass(hints[name]):
                kwargs[name] = hints[name]()  # a section left out: that part's defaults
            else:
                raise self.fail(prefix + name, f"missing (required){_range_text(cls, name)}")
        try:
            return cls(**kwargs)
        except ConfigError as err:
            raise self.fail(where, str(err)) from None

    def value(self, cls: type, name: str, tp: Any, value: Any, key: str) -> Any:
        origin = typing.get_origin(tp)
        if origin in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            if value is False and (len(args) != 1 or args[0] is not bool):
                return None  # false: none / off
            tp = args[0]
            origin = typing.get_origin(tp)
        if dataclasses.is_dataclass(tp) and isinstance(tp, type):
            return self.build(tp, value, key + ".")
        if origin is tuple:
            items = typing.get_args(tp)
            if len(items) == 2 and items[1] is Ellipsis:  # a list of any length (e.g. of pairs)
                if not isinstance(value, list) or not value:
                    raise self.fail(key, f"must be a non-empty list{_range_text(cls, name)}")
                return tuple(self.value(cls, name, items[0], v, f"{key}[{i}]") for i, v in enumerate(value))
            if not isinstance(value, list) or len(value) != len(items):
                raise self.fail(key, f"must be a list of {len(items)} numbers{_range_text(cls, name)}")
            return tuple(self.scalar(cls, name, it, v, key) for it, v in zip(items, value, strict=True))
        return self.scalar(cls, name, tp, value, key)

    def scalar(self, cls: type, name: str, tp: Any, value: Any, key: str) -> Any:
        allowed = _range_text(cls, name)
        if tp is float:
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if ok:
                value = float(value)
                ok = math.isfinite(value)
        elif tp is int or tp is bool or tp is str:
            ok = isinstance(value, tp) and (tp is bool or not isinstance(value, bool))
        else:
            raise self.fail(key, f"cannot be set from a file (type {tp})")
        if not ok:
            raise self.fail(key, f"must be {_type_name(tp)}{allowed}, got {value!r}")
        r = RANGES.get(cls, {}).get(name)
        if r is not None and tp in (float, int) and not r[0] <= value <= r[1]:
            raise self.fail(key, f"{value!r} is out of range{allowed}")
        choices = CHOICES.get((cls, name))
        if choices is not None and value not in choices:
            raise self.fail(key, f"{value!r} is not one of {', '.join(choices)}")
        return value


def _read(path: Path | str) -> tuple[_Reader, dict[str, Any]]:
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except OSError as err:
        raise ConfigError(f"{path}: cannot read: {err.strerror}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None
    return _Reader(str(path)), data


def load_unit(path: Path | str) -> tuple[Unit, str]:
    """(the unit, its actuator) from a unit file."""
    reader, data = _read(path)
    actuator = data.pop("actuator", "electric")
    if actuator not in ACTUATORS:
        raise reader.fail("actuator", f"{actuator!r} is not one of {', '.join(ACTUATORS)}")
    data.pop("spread", None)  # a population file may hold its spread next to the base unit
    unit = reader.build(Unit, data, "", extra={"seed": data.get("seed")})
    if unit.seed is not None:
        reader.scalar(Unit, "seed", int, unit.seed, "seed")
    return unit, actuator


def load_spread(path: Path | str) -> Spread:
    """The ``[spread]`` section of a file (the defaults where it has none)."""
    reader, data = _read(path)
    return reader.build(Spread, data.get("spread", {}), "spread.")


def load_calibration(path: Path | str) -> EcuConfig:
    """An ECU configuration from a calibration file."""
    reader, data = _read(path)
    actuator = reader.value(EcuConfig, "actuator", str, data.get("actuator", "electric"), "actuator")
    controller = data.get("controller")
    if controller is not None:
        controller = reader.value(EcuConfig, "controller", str, controller, "controller")
    name = controller or DEFAULT_CONTROLLER[actuator]
    params: Any = None
    if "controller_params" in data:
        params = reader.build(CONTROLLER_PARAMS[name], data["controller_params"], "controller_params.")
    return reader.build(EcuConfig, data, "", extra={"controller_params": params})


def load_model(path: Path | str) -> Model:
    """An identified model from a model file (its ``[model]`` section)."""
    reader, data = _read(path)
    if "vacuum_model" in data and "model" not in data:
        raise ConfigError(f"{path}: a vacuum model (eq. 6/7), not an electric one (eq. 1)")
    return reader.build(Model, data.get("model", {}), "model.")


def load_vacuum_model(path: Path | str) -> VacuumModel:
    """An identified vacuum model from a model file (its ``[vacuum_model]`` section)."""
    reader, data = _read(path)
    if "vacuum_model" not in data:
        raise ConfigError(f"{path}: no [vacuum_model] section (an electric model file?)")
    return reader.build(VacuumModel, data["vacuum_model"], "vacuum_model.")


def load_any_model(path: Path | str) -> Model | VacuumModel:
    """The model a model file holds, read once: a :class:`VacuumModel` for a ``[vacuum_model]``, else eq. (1)."""
    reader, data = _read(path)
    if "vacuum_model" in data and "model" not in data:
        return reader.build(VacuumModel, data["vacuum_model"], "vacuum_model.")
    return reader.build(Model, data.get("model", {}), "model.")


# --- writing ----------------------------------------------------------------------------
def to_table(obj: Any) -> dict[str, Any]:
    """A dataclass as a TOML table: every field, ``None`` as ``false`` (left out where it is the default)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        if not f.init:
            continue
        value = getattr(obj, f.name)
        if value is None:
            default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
            if default is not None and default is not dataclasses.MISSING:
                out[f.name] = False
            continue
        if dataclasses.is_dataclass(value):
            out[f.name] = to_table(value)
        elif isinstance(value, tuple):
            out[f.name] = list(value)
        else:
            out[f.name] = value
    # plain values first, then the sub-tables (TOML needs them after)
    return dict(sorted(out.items(), key=lambda kv: isinstance(kv[1], dict)))


def _write(path: Path | str, table: dict[str, Any], header: str) -> Path:
    path = Path(path)
    text = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines()) + "\n" + tomli_w.dumps(table)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    except OSError as err:
        raise ConfigError(f"{path}: cannot write: {err.strerror}") from None
    return path


def unit_table(unit: Unit, actuator: str | None = "electric") -> dict[str, Any]:
    """The unit file's table; ``actuator`` None keeps both actuator sections."""
    table = to_table(unit)
    if actuator is not None:
        table = {"actuator": actuator, **table}
        table.pop("vacuum" if actuator == "electric" else "electric", None)
    return table


def dump_unit(unit: Unit, path: Path | str, actuator: str | None = "electric", header: str = "") -> Path:
    """Write a unit file (``actuator``: which section it describes; None: both)."""
    return _write(path, unit_table(unit, actuator), header or "wastegate actuator unit (wgbench unit file)")


def dump_calibration(config: EcuConfig, path: Path | str, header: str = "") -> Path:
    """Write a calibration file."""
    return _write(path, to_table(config), header or "ECU calibration (wgbench calibration file)")


def dump_model(model: Model | VacuumModel, path: Path | str, header: str = "") -> Path:
    """Write a model file (``[model]``: eq. 1; ``[vacuum_model]``: eq. 6/7)."""
    key = "vacuum_model" if isinstance(model, VacuumModel) else "model"
    return _write(path, {key: to_table(model)}, header or "identified actuator model (wgbench model file)")


def shipped(name: str) -> Path:
    """The path of a parameter file shipped with the package, e.g. ``shipped("ecu-electric.toml")``."""
    ref = resources.files("harness.nodes") / "params_data" / name
    with resources.as_file(ref) as path:
        if not path.is_file():
            known = sorted(p.name for p in (resources.files("harness.nodes") / "params_data").iterdir())
            raise ConfigError(f"no shipped parameter file {name!r}; shipped: {', '.join(known)}")
        return Path(path)


def ecu_default(actuator: str = "electric") -> EcuConfig:
    """What the ECU is flashed with when nobody says otherwise: for the electric actuator the shipped
    calibration (``ecu-electric.toml``: identified on the reference unit and designed from it, ``make
    calibration``), not the controller's built-in parameters; for the vacuum actuator
    ``ecu-vacuum.toml``, designed the same way from the vacuum reference unit's eq. (6)/(7)."""
    if actuator == "electric":
        return _shipped_electric()
    return _shipped_vacuum() if actuator == "vacuum" else EcuConfig(actuator=actuator)


@functools.cache
def _shipped_vacuum() -> EcuConfig:
    """``ecu-vacuum.toml``, read once per process."""
    return load_calibration(shipped("ecu-vacuum.toml"))


@functools.cache
def _shipped_electric() -> EcuConfig:
    """``ecu-electric.toml``, read once per process (an EcuConfig is frozen: one instance serves all)."""
    return load_calibration(shipped("ecu-electric.toml"))
