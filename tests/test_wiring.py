"""The one wiring against the DBC: every message has its one sender, its receivers listen, mappings name real signals.

The DBC is the single source of message and signal names.  Each node's
step declares its receive and transmit sets and, as data, which DBC
signals feed its model (``INPUTS``) and which outputs each sent message
carries (``OUTPUTS``); here they are checked against ``wastegate.dbc``
itself, read with cantools.
"""

from __future__ import annotations

import cantools
import pytest

from dbc.codec import DBC_PATH
from ecu import step as ecu_step
from emulator import step as emulator_step
from harness.nodes import vehicle, wiring

DB = cantools.database.load_file(str(DBC_PATH))
# which node of the bench plays which DBC node (the engine is emulated with the actuator; the diagnostic
# tester is whatever tool a user brings, udsoncan in harness.nodes.tester: not a step of the bench)
PLAYS = {"ECU": "ecu", "ACT": "emulator", "ENG": "emulator", "HIL": "vehicle", "TESTER": "tester"}
STEPS = {"ecu": ecu_step.EcuStep, "emulator": emulator_step.EmulatorStep, "vehicle": vehicle.VehicleStep}


def test_the_wiring_has_every_step_and_each_its_settings() -> None:
    assert set(wiring.NODES) == set(STEPS) == set(wiring.MAX_RX_PER_POLL)
    assert set(wiring.REALTIME_PHASE_S) == set(wiring.SIM_PHASE_S) == set(STEPS)
    assert set(wiring.SIM_LOCKSTEP) <= set(STEPS)
    for name, cls in STEPS.items():
        assert cls.name == name


@pytest.mark.parametrize("message", [m.name for m in DB.messages])
def test_each_message_is_sent_by_the_node_the_dbc_names(message: str) -> None:
    msg = DB.get_message_by_name(message)
    senders = {name for name, cls in STEPS.items() if message in cls.tx}
    assert senders == {PLAYS[s] for s in msg.senders} - {"tester"}, (message, msg.senders)


@pytest.mark.parametrize("name", list(STEPS))
def test_a_step_receives_exactly_what_the_dbc_addresses_to_it(name: str) -> None:
    addressed = set()
    for msg in DB.messages:
        receivers = {PLAYS[r] for sig in msg.signals for r in sig.receivers}
        if name in receivers and name not in {PLAYS[s] for s in msg.senders}:
            addressed.add(msg.name)
    assert set(STEPS[name].rx) == addressed


def _signals(message: str) -> set[str]:
    return {s.name for s in DB.get_message_by_name(message).signals}


@pytest.mark.parametrize(
    ("inputs", "rx"),
    [(ecu_step.INPUTS, ecu_step.RX), (emulator_step.INPUTS, emulator_step.RX)],
    ids=["ecu", "emulator"],
)
def test_input_mappings_name_received_signals(inputs: dict, rx: tuple[str, ...]) -> None:
    assert set(inputs) == {m for m in rx if not m.startswith("UDS_")}  # diagnostic frames are raw ISO-TP
    for message, signals in inputs.items():
        assert set(signals) <= _signals(message), message


def test_ecu_output_mappings_name_signals_of_sent_messages() -> None:
    for message, outputs in ecu_step.OUTPUTS.items():
        assert message in ecu_step.TX
        assert set(outputs.values()) <= _signals(message), message
