"""The scenario catalogue: the paper's figures 11 and 13-19, the pulsation runs, and their specs, as files.

Each scenario is a file of ``harness/experiments/scenario_files/`` (the
repository's ``scenarios/`` links to it), read by
:mod:`harness.experiments.scenario_file`: :data:`CATALOGUE` lists them by
name; :mod:`harness.experiments.scenarios` indexes them and runs them.  The
files carry their bounds and the reasons for them in their comments; the
constants below are read back from them, for the code and tests that name them.
"""

from __future__ import annotations

from harness.experiments.scenario_file import load, shipped_files
from harness.experiments.spec import Scenario

CATALOGUE: list[Scenario] = [load(path) for path in shipped_files()]
_BY_NAME = {s.name: s for s in CATALOGUE}

# the vacuum wastegate's figs. 17-19: the lambda-tuned PI (eq. 19/20) for each lam of the paper, and the
# direction-aware controller; one step spec per figure, which both are judged by
VACUUM_LAMBDAS = (0.6, 0.8, 1.0, 1.5)
VACUUM_SPECS = {fig: _BY_NAME[f"fig{fig}-da"].spec for fig in ("17", "18", "19")}
FIG19_STEPS = _BY_NAME["fig19-da"].steps
