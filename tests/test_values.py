"""The named values of the code are the DBC's value tables (dbc/values.py, generated from the DBC)."""

from __future__ import annotations

from pathlib import Path

import cantools
from conftest import load_tool

from dbc import values
from dbc.codec import DBC_PATH
from ecu.app import DemandMode, Mode, Request
from ecu.autofind import LearnState
from ecu.diagnostics import DtcId, E2EState
from ecu.step import RXSTATS_INDEX
from emulator.faults import FaultAction, FaultId, FaultMode

ROOT = Path(__file__).resolve().parents[1]


def test_values_py_is_generated_from_the_dbc() -> None:
    gen = load_tool("gen_values")
    assert (ROOT / "dbc" / "values.py").read_text() == gen.render(), (
        f"dbc/values.py does not match {DBC_PATH.name}; regenerate it: {gen.COMMAND}"
    )


def test_every_value_table_is_an_enum_with_its_names_and_values() -> None:
    database = cantools.database.load_file(str(DBC_PATH))
    tables = [s for m in database.messages for s in m.signals if s.choices]
    assert len(tables) >= 13
    for signal in tables:
        enum = getattr(values, signal.name.replace("_", ""))
        assert {m.name: int(m) for m in enum} == {str(v): k for k, v in signal.choices.items()}, signal.name


def test_the_code_s_enums_are_the_dbc_s() -> None:
    assert Mode is values.StatusMode and Request is values.DemandRequest and DemandMode is values.DemandMode
    assert LearnState is values.LearnState
    assert DtcId is values.DtcIndex and E2EState is values.StatusFeedbackE2E
    assert FaultId is values.FaultId and FaultMode is values.FaultMode and FaultAction is values.FaultAction
    assert RXSTATS_INDEX == {"WG_Feedback": 0, "ENG_Status": 1, "WG_Demand": 2}
