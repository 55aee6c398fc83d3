"""Scripted vehicle side: a demand and engine-speed profile, played on the real-time bench.

A profile is a list of steps ``(time_s, demand_pct, rpm, throttle_pct)``:
from ``time_s`` on, the demand is ``demand_pct`` and the engine runs at
``rpm`` (``None``: unchanged).  Text files hold one step per line, comma or
whitespace separated, ``#`` starts a comment::

    # time_s, demand_pct, rpm[, throttle_pct]
    0.0, 80, 2400
    0.5, 25, 2400
    1.0, 25, 3000, 40

A ``.json`` file holds a list of such rows, or of objects with the keys
``t``, ``demand``, ``rpm``, ``throttle``.  Every bad value is one
ConfigError naming the file and line.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dbc.errors import ConfigError


@dataclass(frozen=True)
class Step:
    """One profile row: from ``t_s`` on, this demand and operating point."""

    t_s: float
    demand_pct: float
    rpm: float | None = None
    throttle_pct: float | None = None


def _number(text: Any, what: str, where: str, low: float, high: float) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: {what} {text!r} is not a number") from None
    if not (math.isfinite(value) and low <= value <= high):
        raise ConfigError(f"{where}: {what} {value:g} outside [{low:g}, {high:g}]")
    return value


def _step(fields: Sequence[Any], where: str) -> Step:
    if not 2 <= len(fields) <= 4:
        raise ConfigError(f"{where}: expected time_s, demand_pct[, rpm[, throttle_pct]], got {len(fields)} fields")
    t = _number(fields[0], "time", where, 0.0, 86400.0)
    demand = _number(fields[1], "demand %", where, 0.0, 100.0)
    given = [f not in ("", None) for f in fields] + [False, False]
    rpm = _number(fields[2], "rpm", where, 0.0, 16383.75) if given[2] else None
    thr = _number(fields[3], "throttle %", where, 0.0, 100.0) if given[3] else None
    return Step(t, demand, rpm, thr)


def parse_profile(text: str, name: str = "profile") -> list[Step]:
    """Steps of a text profile, checked and in time order."""
    steps: list[Step] = []
    for number, line in enumerate(text.splitlines(), start=1):
        body = line.split("#", 1)[0].strip()
        if not body:
            continue
        fields = [f.strip() for f in body.split(",")] if "," in body else body.split()
        steps.append(_step(fields, f"{name}:{number}"))
    return _checked(steps, name)


def parse_json_profile(text: str, name: str = "profile") -> list[Step]:
    """Steps of a JSON profile (rows or objects)."""
    try:
        rows = json.loads(text)
    except json.JSONDecodeError as err:
        raise ConfigError(f"{name}: not JSON: {err}") from err
    if not isinstance(rows, list):
        raise ConfigError(f"{name}: expected a list of steps")
    steps: list[Step] = []
    for i, row in enumerate(rows):
        where = f"{name}[{i}]"
        if isinstance(row, dict):
            unknown = set(row) - {"t", "demand", "rpm", "throttle"}
            if unknown or "t" not in row or "demand" not in row:
                raise ConfigError(f"{where}: need keys t, demand (optional rpm, throttle), got {sorted(row)}")
            row = [row["t"], row["demand"], row.get("rpm"), row.get("throttle")]
        if not isinstance(row, list):
            raise ConfigError(f"{where}: a step is a list or an object")
        steps.append(_step(row, where))
    return _checked(steps, name)


def _checked(steps: list[Step], name: str) -> list[Step]:
    if not steps:
        raise ConfigError(f"{name}: no steps")
    for a, b in itertools.pairwise(steps):
        if b.t_s < a.t_s:
            raise ConfigError(f"{name}: times must not decrease ({b.t_s:g} s after {a.t_s:g} s)")
    return steps


def load_profile(path: Path) -> list[Step]:
    """Read a profile file (``.json`` or text)."""
    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError(f"cannot read profile {path}: {err.strerror}") from err
    if path.suffix.lower() == ".json":
        return parse_json_profile(text, path.name)
    return parse_profile(text, path.name)
