"""The fault matrix's rows as scenario files: the same rows, the same logs and verdicts alone, checked keys.

``scenarios/fault-*.toml`` are the rows ``wgbench faults`` runs
(:data:`harness.experiments.faultmatrix.CASES`).  Here: the files give
exactly the table the matrix had in Python (frozen below as it was, with the
ECU limits' names for its bounds), each file run alone (``wgbench run
fault-...``) writes the matrix's log and reaches its verdict, a bound in a
file is live (too tight: the run fails, exit 3), and every mistake in a
row's file is one line naming the file, the line and the key.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from dbc.errors import ConfigError
from ecu.diagnostics import DtcId
from ecu.monitors import Reaction
from emulator.faults import FaultId, FaultMode
from harness.cli import main
from harness.experiments import faultmatrix
from harness.experiments.faultcases import (
    ACTUATOR_FLAG_MIN_S,
    ACTUATOR_FLAG_S,
    ECU_STALL_S,
    ENGINE_MIN_S,
    ENGINE_S,
    FEEDBACK_LOST_MIN_S,
    FEEDBACK_MIN_S,
    FEEDBACK_S,
    HOST_STALL_S,
    PERIOD_S,
    PLAUSIBILITY_MIN_S,
    PLAUSIBILITY_S,
    VACUUM_PLAUSIBILITY_MIN_S,
    VACUUM_PLAUSIBILITY_S,
    FaultCase,
)
from harness.experiments.faultmatrix import CASES, run_case
from harness.experiments.scenario_file import load, shipped_files
from harness.experiments.scenarios import SCENARIOS, get, run_scenario

SHIPPED = {p.stem: p for p in shipped_files()}
FILES = {stem: p for stem, p in SHIPPED.items() if stem.startswith("fault-")}

# the matrix's rows as harness/experiments/faultcases.py defined them in Python before they became files
PYTHON_ROWS: tuple[FaultCase, ...] = (
    FaultCase("sensor open circuit", FaultId.SENSOR_OPEN, "electrical", DtcId.SENSOR_RANGE_LOW, Reaction.DRIVE_OPEN),
    FaultCase(
        "sensor short to ground", FaultId.SENSOR_SHORT_GND, "electrical", DtcId.SENSOR_RANGE_LOW, Reaction.DRIVE_OPEN
    ),
    FaultCase(
        "sensor short to supply",
        FaultId.SENSOR_SHORT_SUPPLY,
        "electrical",
        DtcId.SENSOR_RANGE_HIGH,
        Reaction.DRIVE_OPEN,
    ),
    FaultCase(
        "sensor drift 8 V/s",
        FaultId.SENSOR_DRIFT,
        "electrical",
        DtcId.SENSOR_RANGE_HIGH,
        Reaction.DRIVE_OPEN,
        param=8.0,
        bound_from="out_of_range",
    ),
    FaultCase(
        "sensor stuck in range",
        FaultId.SENSOR_STUCK,
        "mechanical",
        DtcId.POSITION_PLAUSIBILITY,
        Reaction.DEENERGISE,
        mode=FaultMode.FREEZE,
        step_to_pct=25.0,
        bound_s=PLAUSIBILITY_S,
        min_s=PLAUSIBILITY_MIN_S,
    ),
    FaultCase(
        "valve jammed",
        FaultId.VALVE_JAMMED,
        "mechanical",
        DtcId.POSITION_PLAUSIBILITY,
        Reaction.DEENERGISE,
        step_to_pct=25.0,
        can_open=False,
        bound_s=PLAUSIBILITY_S,
        min_s=PLAUSIBILITY_MIN_S,
    ),
    FaultCase(
        "motor open circuit",
        FaultId.MOTOR_OPEN,
        "mechanical",
        DtcId.ACTUATOR_FAULT,
        Reaction.DEENERGISE,
        bound_s=ACTUATOR_FLAG_S,
        min_s=ACTUATOR_FLAG_MIN_S,
    ),
    FaultCase(
        "over-temperature",
        FaultId.OVER_TEMPERATURE,
        "mechanical",
        DtcId.ACTUATOR_OVERTEMP,
        Reaction.DEENERGISE,
        bound_s=ACTUATOR_FLAG_S,
        min_s=ACTUATOR_FLAG_MIN_S,
    ),
    FaultCase(
        "feedback lost",
        FaultId.FEEDBACK_DROP,
        "comms",
        DtcId.FEEDBACK_TIMEOUT,
        Reaction.DRIVE_OPEN,
        param=1.0,
        bound_s=FEEDBACK_S,
        min_s=FEEDBACK_LOST_MIN_S,
    ),
    FaultCase(
        "feedback replayed",
        FaultId.FEEDBACK_REPEAT,
        "comms",
        DtcId.FEEDBACK_E2E,
        Reaction.DRIVE_OPEN,
        bound_s=FEEDBACK_S,
        min_s=FEEDBACK_MIN_S,
    ),
    FaultCase(
        "counter frozen",
        FaultId.COUNTER_FROZEN,
        "comms",
        DtcId.FEEDBACK_E2E,
        Reaction.DRIVE_OPEN,
        mode=FaultMode.FREEZE,
        bound_s=FEEDBACK_S,
        min_s=FEEDBACK_MIN_S,
    ),
    FaultCase(
        "CRC corrupted",
        FaultId.CRC_CORRUPT,
        "comms",
        DtcId.FEEDBACK_E2E,
        Reaction.DRIVE_OPEN,
        mode=FaultMode.RANDOM,
        bound_s=FEEDBACK_S,
        min_s=FEEDBACK_MIN_S,
    ),
    FaultCase(
        "wrong length",
        FaultId.WRONG_LENGTH,
        "comms",
        DtcId.FEEDBACK_E2E,
        Reaction.DRIVE_OPEN,
        param=4.0,
        bound_s=FEEDBACK_S,
        min_s=FEEDBACK_MIN_S,
    ),
    FaultCase(
        "engine speed lost",
        FaultId.ENGINE_SPEED_LOST,
        "comms",
        DtcId.ENGINE_SPEED_LOST,
        Reaction.NONE,
        bound_s=ENGINE_S,
        min_s=ENGINE_MIN_S,
    ),
    # vacuum wastegate: the valve closes by its spring when vacuum is missing, so a lost vacuum can only be
    # answered by the engine (boost-limit request); an EPC stuck venting holds the valve closed likewise
    FaultCase(
        "vacuum leak",
        FaultId.VACUUM_LEAK,
        "mechanical",
        DtcId.VACUUM_LOW,
        Reaction.BOOST_LIMIT,
        param=300.0,
        step_to_pct=20.0,
        can_open=False,
        actuator="vacuum",
        bound_s=VACUUM_PLAUSIBILITY_S,
        min_s=VACUUM_PLAUSIBILITY_MIN_S,
        bound_from="tracking",
        run_s=5.0,
    ),
    # without a pressure sensor an EPC stuck venting looks exactly like a lost vacuum
    FaultCase(
        "EPC stuck venting",
        FaultId.EPC_STUCK,
        "mechanical",
        DtcId.VACUUM_LOW,
        Reaction.BOOST_LIMIT,
        param=100.0,
        step_to_pct=20.0,
        can_open=False,
        actuator="vacuum",
        bound_s=VACUUM_PLAUSIBILITY_S,
        min_s=VACUUM_PLAUSIBILITY_MIN_S,
        bound_from="tracking",
        run_s=5.0,
    ),
    FaultCase(
        "vacuum sensor open circuit",
        FaultId.SENSOR_OPEN,
        "electrical",
        DtcId.SENSOR_RANGE_LOW,
        Reaction.DRIVE_OPEN,
        actuator="vacuum",
    ),
    # host stalls: tolerated up to 15 ms; an ECU stalled for 200 ms is the ECU's own DTC, not a safe state
    FaultCase(
        "emulator stalled 15 ms", FaultId.NONE, "host", None, Reaction.NONE, param=HOST_STALL_S, stall="emulator"
    ),
    FaultCase("ECU stalled 15 ms", FaultId.NONE, "host", None, Reaction.NONE, param=HOST_STALL_S, stall="ecu"),
    FaultCase(
        "feedback held 15 ms, burst",
        FaultId.FEEDBACK_DELAY,
        "host",
        None,
        Reaction.NONE,
        param=1.0,  # held far longer than the fault lasts: released together when it ends
        duration_s=HOST_STALL_S,
    ),
    FaultCase(
        "ECU stalled 200 ms",
        FaultId.NONE,
        "host",
        DtcId.ECU_WATCHDOG,
        Reaction.BOOST_LIMIT,
        param=ECU_STALL_S,
        stall="ecu",
        bound_s=ECU_STALL_S + 2 * PERIOD_S,
        min_s=ECU_STALL_S,
    ),
)


# the bounds in ms, as `wgbench faults` prints them (not before .. within), per row
BOUNDS_MS = [
    *[(9, 20)] * 4,
    (299, 310),
    (299, 310),
    (9, 20),
    (9, 20),
    (19, 23),
    *[(2, 23)] * 4,
    (90, 130),
    (1999, 2020),
    (1999, 2020),
    (9, 20),
    (9, 20),
    (9, 20),
    (9, 20),
    (200, 202),
]


def test_the_files_are_the_rows_the_matrix_had_in_python() -> None:
    assert len(FILES) == 21 and len(CASES) == 21
    assert CASES == PYTHON_ROWS  # every field: fault, mode, param, bounds, step, run time, stall
    assert [c.row for c in CASES] == list(range(1, 22))
    assert [(round(c.min_s * 1e3), round(c.bound_s * 1e3)) for c in CASES] == BOUNDS_MS
    by_file = {get(stem).fault_case: stem for stem in FILES}
    assert set(by_file) == set(CASES) and all(SCENARIOS[stem].source == str(FILES[stem]) for stem in FILES)


def test_the_rows_must_be_numbered_once_each(monkeypatch: pytest.MonkeyPatch) -> None:
    scenarios = [get("fault-valve-jammed"), get("fault-sensor-open-circuit")]
    twice = dataclasses.replace(scenarios[0], fault_case=dataclasses.replace(scenarios[0].fault_case, row=1))
    monkeypatch.setattr(faultmatrix, "CATALOGUE", [scenarios[1], twice])
    with pytest.raises(ConfigError, match=r"fault-valve-jammed.toml: fault_case.row: 1 where row 2 is due"):
        faultmatrix._rows()


# one of each kind: a demand step, a named lower bound of its own, a fault with a duration, a node stall
ALONE = (
    "fault-sensor-stuck-in-range",
    "fault-feedback-lost",
    "fault-feedback-held-15-ms-burst",
    "fault-ecu-stalled-200-ms",
)


@pytest.mark.parametrize("stem", ALONE)
def test_a_row_run_alone_writes_the_matrixs_log_and_verdict(stem: str, tmp_path: Path) -> None:
    scenario = get(stem)
    case = scenario.fault_case
    assert case is not None
    matrix = run_case(case, seed=1, record=tmp_path / "matrix.log")
    alone = run_scenario(stem, seed=1, record=tmp_path / "alone.log")
    assert (tmp_path / "alone.log").read_bytes() == (tmp_path / "matrix.log").read_bytes()
    assert {c.name: c.value for c in alone.figures} == {k.lower().replace(" ", "_"): 1.0 for k in matrix.checks}
    assert alone.passed and matrix.passed


def test_wgbench_run_judges_a_row_as_the_matrix_does(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "fault-ecu-stalled-200-ms", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["passed"] is True
    assert {f["name"]: f["verdict"] for f in doc["figures"]} == dict.fromkeys(
        ("detected", "no_other_confirmed_dtc", "no_safe_state", "within_bound", "not_before_debounce"), "PASS"
    )
    assert main(["run", str(FILES["fault-sensor-open-circuit"])]) == 0  # the file's path alike


def _row_file(tmp_path: Path, stem: str, old: str, new: str) -> Path:
    text = SHIPPED[stem].read_text()
    assert old in text, old
    path = tmp_path / f"{stem}.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("old", "new", "failed"),
    [
        # below the 10-sample debounce
        ('within = "electrical"\nnot_before = "electrical"', "within_s = 0.005\nnot_before_s = 0.0", "within_bound"),
        ('not_before = "electrical"', "not_before_s = 0.015", "not_before_debounce"),  # confirmed at ~9.5 ms
    ],
)
def test_a_row_whose_bound_is_too_tight_fails(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], old: str, new: str, failed: str
) -> None:
    path = _row_file(tmp_path, "fault-sensor-short-to-ground", old, new)
    assert main(["run", str(path), "--json"]) == 3
    doc = json.loads(capsys.readouterr().out)
    assert doc["passed"] is False
    assert [f["name"] for f in doc["figures"] if f["verdict"] != "PASS"] == [failed]
    case = load(path).fault_case
    assert case is not None and not run_case(case, seed=1).passed  # and so does the matrix's run of it


# --- a row's file: its mistakes are one line, FILE:LINE: KEY: what -------------------------------------
ROW_ERRORS = [
    ("fault-feedback-lost", ("family = ", "familly = "), "{f}:30: fault_case.familly: unknown key; fault_case knows"),
    (
        "fault-feedback-lost",
        ('within = "feedback"', 'within = "soon"'),
        "{f}:33: fault_case.within: 'soon' is not one of",
    ),
    (
        "fault-feedback-lost",
        ('within = "feedback"', 'within = "stall"'),
        "{f}:33: fault_case.within: 'stall' bounds a row that stalls a node",
    ),
    (
        "fault-feedback-lost",
        ('within = "feedback"', 'within = "feedback"\nwithin_s = 0.02'),
        "{f}:34: fault_case.within_s: give within (a bound's name) or within_s (seconds), not both",
    ),
    (
        "fault-feedback-lost",
        ('not_before = "feedback_lost"\n', ""),
        "{f}:27: fault_case.not_before: missing (required with a dtc)",
    ),
    (
        "fault-feedback-lost",
        ('\nnot_before = "feedback_lost"', "\nnot_before_s = 0.5"),
        "{f}:34: fault_case.not_before_s: 0.5 s is after within 0.023 s",
    ),
    (
        "fault-ecu-stalled-15-ms",
        ('reaction = "NONE"', 'reaction = "NONE"\nwithin = "electrical"'),
        "{f}:30: fault_case.within: a row without a dtc confirms nothing",
    ),
    ("fault-feedback-lost", ("row = 9", "row = 9.5"), "{f}:28: fault_case.row: must be a whole number >= 1, got 9.5"),
    (
        "fault-feedback-lost",
        ('dtc = "FEEDBACK_TIMEOUT"', 'dtc = "FEEDBACK_LOST"'),
        "{f}:31: fault_case.dtc: 'FEEDBACK_LOST' is not one of",
    ),
    (
        "fault-feedback-lost",
        ("{ t_s = 0.5, fault", "{ t_s = 0.6, fault"),
        "{f}:16: faults[0]: a fault matrix row injects",
    ),
    (
        "fault-ecu-stalled-15-ms",
        ('node = "ecu"', 'node = "engine"'),
        "{f}:16: stalls[0].node: 'engine' is not one of emulator, ecu, vehicle",
    ),
    (
        "fault-ecu-stalled-15-ms",
        ("stalls = [", 'faults = [\n    { t_s = 0.5, fault = "SENSOR_OPEN" },\n]\nstalls = ['),
        "{f}:15: faults: a fault matrix row injects one fault ([[faults]]) or stalls one node",
    ),
    (
        "fault-valve-jammed",
        ("position_pct = 25.0", "position_pct = 25.0, spec = { settling_s = 1.0 }"),
        "{f}:14: demand[1].spec: a fault matrix row judges its checks, not its steps",
    ),
    (
        "fault-valve-jammed",
        ("t_s = 0.5, position_pct = 25.0", "t_s = 0.6, position_pct = 25.0"),
        "{f}:14: demand[1]: a",
    ),
    (
        "fault-valve-jammed",
        ("t_s = 0.0, position_pct = 60.0", "t_s = 0.0, position_pct = 50.0"),
        "{f}:13: demand[0]: a",
    ),
    (
        "fault-feedback-lost",
        ('{ name = "valve_open", lo = 1.0, hi = 1.0 },\n', ""),
        "{f}:18: figures: a fault matrix row bounds its checks (detected, within_bound, not_before_debounce, "
        "safe_state, valve_open; each lo = 1.0, hi = 1.0): valve_open is missing",
    ),
    (
        "fault-feedback-lost",
        (
            '{ name = "valve_open", lo = 1.0, hi = 1.0 },',
            '{ name = "valve_open", lo = 1.0, hi = 1.0 },\n    { name = "no_safe_state", lo = 1.0 },',
        ),
        "{f}:18: figures: a fault matrix row bounds its checks",
    ),
    (
        "fault-feedback-lost",
        ('{ name = "valve_open", lo = 1.0, hi = 1.0 }', '{ name = "valve_open", lo = 0.0, hi = 1.0 }'),
        "{f}:18: figures: a fault matrix row bounds its checks",
    ),
    ("fault-feedback-lost", ("fault_injection = true", "fault_injection = false"), "{f}:10: fault_injection: missing"),
    (
        "fault-feedback-lost",
        ("duration_s = 2.5", "duration_s = 2.5\nseed = 3"),
        "{f}:10: seed: a fault matrix row cannot",
    ),
    (
        "fault-feedback-lost",
        ("\n[fault_case]\n", "\n[engine]\nspeed_rpm = 3000.0\n\n[fault_case]\n"),
        "{f}:27: engine: a",
    ),
    (
        "fig14",
        ('actuator = "electric"', 'actuator = "electric"\njudge = "fault_matrix"'),
        "{f}:7: judge: 'fault_matrix' judges a",
    ),
]


@pytest.mark.parametrize(("stem", "change", "expected"), ROW_ERRORS, ids=[e[2][5:40] for e in ROW_ERRORS])
def test_a_rows_file_errors_name_file_line_and_key(
    tmp_path: Path, stem: str, change: tuple[str, str], expected: str
) -> None:
    path = _row_file(tmp_path, stem, *change)
    with pytest.raises(ConfigError) as err:
        load(path)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(expected.format(f=path)), message
