"""Reading a TOML text with positions: the line of any key (:class:`Locator`), and the parameter files'
checked reader (:class:`TomlReader`) whose one-line errors name ``FILE:LINE: KEY``.

:mod:`tomllib` parses but keeps no positions, so the lines are found by reading the text once: table
headers (``[a.b]``, ``[[a]]`` with their running index), assignments (dotted keys too) and arrays of inline
tables written one table a line.  A key that is not found is reported at its nearest enclosing table.
"""

from __future__ import annotations

import math
import re
from collections.abc import Collection
from typing import Any

from dbc.errors import ConfigError
from harness.nodes import params

__all__ = ["Locator", "TomlReader"]

_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")
_ASSIGN = re.compile(r"^\s*([A-Za-z0-9_\-\"'. ]+?)\s*=")
_INLINE_KEY = re.compile(r"([A-Za-z0-9_]+)\s*=")


def _parts(dotted: str) -> list[str]:
    return [p.strip().strip("\"'") for p in dotted.split(".")]


def _path(key: str) -> tuple[str | int, ...]:
    """``demand[2].spec.settling_s`` -> ("demand", 2, "spec", "settling_s")."""
    out: list[str | int] = []
    for part in key.split("."):
        m = re.fullmatch(r"(.*?)\[(\d+)\]", part)
        if m:
            out += [m.group(1), int(m.group(2))]
        elif part:
            out.append(part)
    return tuple(out)


class Locator:
    """The line of a key in a TOML text: its assignment, or else the nearest table that holds it."""

    def __init__(self, text: str) -> None:
        self.lines: dict[tuple[str | int, ...], int] = {}
        prefix: tuple[str | int, ...] = ()
        counts: dict[tuple[str | int, ...], int] = {}
        inline: tuple[str | int, ...] | None = None  # an array of inline tables, one a line
        element = 0
        for number, line in enumerate(text.splitlines(), 1):
            stripped = line.split("#", 1)[0].strip()
            if inline is not None:
                if stripped.startswith("]"):
                    inline = None
                elif stripped.startswith("{"):
                    self.lines.setdefault((*inline, element), number)
                    for key in _INLINE_KEY.findall(stripped):
                        self.lines.setdefault((*inline, element, key), number)
                    element += 1
                continue
            header = _HEADER.match(line)
            if header:
                names = _parts(header.group(2))
                # a header's path: the array tables above it with their current index
                path: list[str | int] = []
                for name in names[:-1]:
                    path.append(name)
                    if tuple(path) in counts:
                        path.append(counts[tuple(path)])
                path.append(names[-1])
                if header.group(1) == "[[":
                    index = counts[tuple(path)] = counts.get(tuple(path), -1) + 1
                    self.lines.setdefault(tuple(path), number)  # the array: its first table
                    path.append(index)
                prefix = tuple(path)
                self.lines.setdefault(prefix, number)
                continue
            assign = _ASSIGN.match(line)
            if assign and not line.lstrip().startswith("#"):
                key = prefix + tuple(_parts(assign.group(1)))
                self.lines.setdefault(key, number)
                if stripped.endswith("["):
                    inline, element = key, 0

    def line(self, key: str) -> int:
        """The line of ``key`` (as :func:`_path` reads it), or of its nearest enclosing table; 0: unknown."""
        path = _path(key)
        while path:
            if path in self.lines:
                return self.lines[path]
            path = path[:-1]
        return 0


class TomlReader(params._Reader):
    """The parameter files' reader, its errors with the line of the key."""

    def __init__(self, file: str, text: str) -> None:
        super().__init__(file)
        self.locator = Locator(text)

    def fail(self, key: str, what: str) -> ConfigError:
        line = self.locator.line(key)
        return ConfigError(f"{self.file}:{line}: {key}: {what}" if line else f"{self.file}: {key}: {what}")

    # --- typed values ----------------------------------------------------------------
    def number(self, table: dict[str, Any], key: str, where: str, lo: float = -math.inf, hi: float = math.inf,
               default: float | None = None) -> float:  # fmt: skip
        full = where + key
        if key not in table:
            if default is None:
                raise self.fail(full, "missing (required)")
            return default
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
            raise self.fail(full, f"must be a number, got {value!r}")
        if not lo <= value <= hi:
            raise self.fail(full, f"{value!r} is out of range (allowed {lo:g} .. {hi:g})")
        return float(value)

    def text(self, table: dict[str, Any], key: str, where: str, default: str | None = None) -> str:
        if key not in table:
            if default is None:
                raise self.fail(where + key, "missing (required)")
            return default
        value = table[key]
        if not isinstance(value, str):
            raise self.fail(where + key, f"must be a string, got {value!r}")
        return value

    def flag(self, table: dict[str, Any], key: str, where: str, default: bool) -> bool:
        value = table.get(key, default)
        if not isinstance(value, bool):
            raise self.fail(where + key, f"must be true or false, got {value!r}")
        return value

    def choice(self, table: dict[str, Any], key: str, where: str, choices: Any, default: str | None = None) -> Any:
        """A name of ``choices`` (a list of strings, or an enum whose member it names)."""
        name = self.text(table, key, where, default)
        enum: Any = choices if isinstance(choices, type) else None
        names = [c.name for c in enum] if enum is not None else list(choices)
        if name not in names:
            raise self.fail(where + key, f"{name!r} is not one of {', '.join(names)}")
        return enum[name] if enum is not None else name

    def table(self, data: dict[str, Any], key: str, where: str = "") -> dict[str, Any]:
        value = data.get(key, {})
        if not isinstance(value, dict):
            raise self.fail(where + key, f"must be a table, got {type(value).__name__}")
        return value

    def array(self, data: dict[str, Any], key: str, where: str = "") -> list[dict[str, Any]]:
        value = data.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.fail(where + key, f"must be an array of tables ([[{where}{key}]]), got {value!r}")
        return value

    def only(self, table: dict[str, Any], where: str, known: Collection[str]) -> None:
        unknown = sorted(set(table) - set(known))
        if unknown:
            at = where.rstrip(".") or "the top level"
            raise self.fail(where + unknown[0], f"unknown key; {at} knows {', '.join(sorted(known))}")
