"""The shipped scenario files and their names and descriptions, read without building a scenario.

``wgbench scenarios`` lists them from here: the names and descriptions come
straight from the files (:mod:`tomllib` only), so the listing does not pay
for importing the bench.  :mod:`harness.experiments.scenario_file` loads
and checks a file completely; a test holds the two to the same names and
descriptions.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path


def shipped_files() -> list[Path]:
    """The scenario files shipped with the package (``harness/experiments/scenario_files``), by name."""
    folder = resources.files("harness.experiments") / "scenario_files"
    with resources.as_file(folder) as path:
        return sorted(Path(path).glob("*.toml"), key=lambda p: p.stem)


def names_and_files() -> list[tuple[str, Path]]:
    """``(name, file)`` of every shipped scenario, in the catalogue's order (by file name).

    A file's ``name`` defaults to its stem, as the loader has it.
    """
    return [(name, path) for path, (name, _) in _read_heads()]


def listing() -> list[tuple[str, str]]:
    """``(name, description)`` of every shipped file, in the catalogue's order; the description defaults
    to empty, as the loader has it."""
    return [head for _, head in _read_heads()]


def _read_heads() -> list[tuple[Path, tuple[str, str]]]:
    out: list[tuple[Path, tuple[str, str]]] = []
    for path in shipped_files():
        data = tomllib.loads(path.read_text(encoding="utf-8"))
        name, description = data.get("name", path.stem), data.get("description", "")
        out.append((path, (str(name), str(description))))
    return out
