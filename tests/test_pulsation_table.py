"""The pulsation filter's stored design table (ecu/pulsation_table.json) is scipy.signal's, and spares a run
scipy.signal's import."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
from conftest import load_tool

from ecu.pulsation import PulsationFilter, PulsationParams, design_table, scipy_table, stored_table
from harness.nodes.params import load_calibration

ROOT = Path(__file__).resolve().parents[1]


def test_stored_table_is_scipys_design_of_the_default_parameters() -> None:
    gen = load_tool("gen_pulsation_table")
    assert gen.differences() == [], f"regenerate it: {gen.COMMAND}"
    stored = stored_table(PulsationParams())
    assert stored is not None and len(stored) == 171  # 30 to 200 Hz in 1 Hz steps
    assert design_table(PulsationParams()) == stored


def test_a_changed_coefficient_is_a_difference(monkeypatch: pytest.MonkeyPatch) -> None:
    from ecu import pulsation

    gen = load_tool("gen_pulsation_table")
    table = list(stored_table(PulsationParams()) or ())
    d = table[7]
    b0, *rest = d.sections[0]
    table[7] = replace(d, sections=((b0 + 1e-9, *rest),))
    monkeypatch.setattr(pulsation, "stored_table", lambda p: tuple(table))
    assert gen.differences() == [f"{d.f_hz} Hz: differs by 1e-09"]


def test_the_shipped_calibration_uses_the_stored_table() -> None:
    config = load_calibration(ROOT / "params" / "ecu-electric.toml")
    assert config.pulsation is not None and stored_table(config.pulsation) is not None


def test_other_parameters_are_designed_with_scipy() -> None:
    p = PulsationParams(dN_margin=1200.0, f_step_hz=2.0)
    assert stored_table(p) is None
    table = design_table(p)
    assert len(table) == 86 and table == scipy_table(p)
    filt = PulsationFilter(p)
    filt.tune_from_engine(3000.0, 0.0)
    assert filt.cutoff_hz == 60.0  # eq. (13): 2 (3000 - 1200) / 60


def test_a_simulated_run_does_not_import_scipy_signal() -> None:
    probe = (
        "import sys\n"
        "from harness import native\n"
        "native.activate()\n"
        "from harness.experiments.scenarios import get, run_scenario\n"
        "result = run_scenario(get('fig14'), seed=1)\n"
        "print('STEPS', len(result.steps), 'SIGNAL', 'scipy.signal' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, check=False)
    line = [x for x in done.stdout.splitlines() if x.startswith("STEPS")]
    assert line, done.stdout[-2000:] + done.stderr[-2000:]
    steps, signal = line[-1].split()[1], line[-1].split()[3]
    assert int(steps) == 1 and signal == "False"
