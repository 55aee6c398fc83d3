"""The scenario catalogue: the paper's figures 11 and 13-19, the pulsation runs, the fault matrix's rows, as files.

Each scenario is a file of ``harness/experiments/scenario_files/`` (the
repository's ``scenarios/`` links to it), read by
:mod:`harness.experiments.scenario_file`: :data:`BY_NAME` maps every name
to its scenario; :mod:`harness.experiments.scenarios` runs them.  A file is
loaded (and checked) the first time its scenario is asked for, so that
``wgbench run fig14`` reads one file, not all of them; the names come from
the files' ``name`` keys (:func:`harness.experiments.scenario_list.listing`).
:data:`CATALOGUE` (every scenario, loaded) and the constants below are
read back from the files when first used, for the code and tests that name them.
"""

from __future__ import annotations

from collections.abc import Iterator, MutableMapping
from pathlib import Path
from typing import Any

from dbc.errors import ConfigError
from harness.experiments.scenario_file import load
from harness.experiments.scenario_list import names_and_files
from harness.experiments.spec import Scenario

# the vacuum wastegate's figs. 17-19: the lambda-tuned PI (eq. 19/20) for each lam of the paper, and the
# direction-aware controller; one step spec per figure, which both are judged by
VACUUM_LAMBDAS = (0.6, 0.8, 1.0, 1.5)


class Catalogue(MutableMapping[str, Scenario]):
    """Scenarios by name, each loaded from its file when first asked for; in the files' order.

    A scenario set here (a test's own) is kept as it is; deleting a name
    forgets it.
    """

    def __init__(self, files: dict[str, Path]) -> None:
        self._files: dict[str, Path | None] = dict(files)
        self._loaded: dict[str, Scenario] = {}

    def __getitem__(self, name: str) -> Scenario:
        scenario = self._loaded.get(name)
        if scenario is None:
            path = self._files[name]  # KeyError: no such scenario
            assert path is not None  # a name without a file was set, and so is loaded
            scenario = self._loaded[name] = load(path)
        return scenario

    def __setitem__(self, name: str, scenario: Scenario) -> None:
        self._loaded[name] = scenario
        self._files.setdefault(name, None)

    def __delitem__(self, name: str) -> None:
        del self._files[name]
        self._loaded.pop(name, None)

    def __iter__(self) -> Iterator[str]:
        return iter(self._files)

    def __len__(self) -> int:
        return len(self._files)

    def __contains__(self, name: object) -> bool:
        return name in self._files


def _index() -> Catalogue:
    files: dict[str, Path] = {}
    for name, path in names_and_files():
        if name in files:
            raise ConfigError(f"scenario {name!r} defined twice: {files[name]} and {path}")
        files[name] = path
    return Catalogue(files)


BY_NAME: Catalogue = _index()


def __getattr__(name: str) -> Any:
    """The catalogue's derived constants, computed (and their files loaded) when first used."""
    if name == "CATALOGUE":  # every scenario, loaded
        value: Any = [BY_NAME[n] for n in BY_NAME]
    elif name == "VACUUM_SPECS":
        value = {fig: BY_NAME[f"fig{fig}-da"].spec for fig in ("17", "18", "19")}
    elif name == "FIG19_STEPS":
        value = BY_NAME["fig19-da"].steps
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value
