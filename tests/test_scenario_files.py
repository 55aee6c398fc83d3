"""Scenario files: the shipped catalogue, a user's own file run and failing (exit 3), the loader's errors.

The shipped files reproducing the catalogue's logs byte for byte is
tests/test_log_hashes.py's job; here: every shipped file loads and is what the
catalogue runs, a user's step sequence with a fault in the middle and a DTC
bound passes as written and fails (exit 3) when a bound cannot be met, and
every kind of mistake in a file is one line naming the file, the line and the key.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest

from dbc.errors import ConfigError
from harness.cli import main
from harness.cli.schemas import SCHEMAS
from harness.experiments.scenario_file import load, shipped_files
from harness.experiments.scenarios import SCENARIOS, get, run_scenario
from harness.experiments.toml_reader import Locator

ROOT = Path(__file__).resolve().parent.parent
USER = ROOT / "tests" / "data" / "scenarios" / "steps-sensor-short.toml"


def test_every_shipped_file_is_a_catalogue_scenario() -> None:
    files = shipped_files()
    assert [p.stem for p in files] == list(SCENARIOS)
    assert len(files) == 25 + 21  # the catalogue's and the fault matrix's rows (tests/test_fault_files.py)
    for path in files:
        scenario = load(path)
        assert scenario.name == path.stem and scenario.source == str(path)
        assert get(scenario.name) == scenario
    assert (ROOT / "scenarios").resolve() == files[0].parent.resolve()  # the repository's scenarios/ link


def test_the_catalogue_files_say_what_the_python_catalogue_said() -> None:
    """Spot checks of what each kind of entry became (the log hashes check the rest)."""
    from ecu.electric import ElectricControllerParams
    from ecu.lambda_pi import LambdaPIParams
    from ecu.softlanding import TighteningParams
    from harness.experiments.figures import JUDGES

    assert get("fig13-notight").controller_params == ElectricControllerParams(
        tightening=TighteningParams(tighten_pct=0.0)
    )
    assert get("fig13-nosl").controller_params == ElectricControllerParams(soft_landing=None)
    assert get("fig17-l1.5").controller_params == LambdaPIParams(lam=1.5)
    assert get("pulsation2400-off").ecu == {"pulsation": None}
    assert get("pulsation2400").reference == "pulsation2400-off"
    assert get("fig11").bench == {"calibration": "autofind", "start_pct": 0.0}
    assert get("fig11").judge is JUDGES["autofind"]
    ramp = get("pulsation-ramp").engine_steps[0]
    assert (ramp.t_s, ramp.speed_rpm, ramp.ramp_rpm_s) == (0.5, 3000.0, 500.0)
    x = [x for x in get("fig19-l0.8").xfail if x.step == 4 and x.figure == "overshoot_pct"]
    assert x and x[0].seeds == (1,)


def test_a_users_file_passes_as_written() -> None:
    result = run_scenario(load(USER), seed=4)
    assert result.passed, [(c.name, c.value, c.verdict) for c in result.checks]
    assert [round(s.t_s, 3) for s in result.steps] == [0.5, 1.0]
    dtc = result.figure("dtc_sensor_range_low_s")
    assert 0.009 <= dtc <= 0.02  # the 10-sample debounce, measured from the HIL_FaultInject frame
    assert result.figure("safe_state_s") <= 0.03 and result.figure("valve_open_s") <= 0.5


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = USER.read_text()
    assert old in text
    path = tmp_path / "mine.toml"
    path.write_text(text.replace(old, new))
    return path


def test_a_users_file_fails_when_its_dtc_bound_is_not_met(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A bound below the monitor's debounce cannot be met: the run says FAIL and exits 3."""
    path = _variant(tmp_path, "within_s = 0.02", "within_s = 0.005")
    path = _variant(tmp_path, "not_before_s = 0.009        # not before the 10th sample\n", "")
    path.write_text(path.read_text().replace("within_s = 0.02", "within_s = 0.005"))
    assert main(["run", str(path), "--json"]) == 3
    doc = json.loads(capsys.readouterr().out)
    jsonschema.validate(doc, SCHEMAS["run"])
    rows = {f["name"]: f for f in doc["figures"]}
    assert rows["dtc_sensor_range_low_s"]["verdict"] == "FAIL" and rows["dtc_sensor_range_low_s"]["value"] > 0.005
    assert rows["safe_state_s"]["verdict"] == "PASS"
    assert doc["passed"] is False


def test_a_users_file_fails_when_a_step_misses_its_spec(tmp_path: Path) -> None:
    path = _variant(tmp_path, "settling_s = 0.3", "settling_s = 0.1")
    assert main(["run", str(path)]) == 3


def test_a_step_judged_by_its_own_spec_and_a_step_not_judged(tmp_path: Path) -> None:
    own = "spec = { overshoot_pct = 5.0, settling_s = 0.05, steady_state_error_pct = 0.5 }"
    path = _variant(tmp_path, "t_s = 1.0\nposition_pct = 40.0\n", f"t_s = 1.0\nposition_pct = 40.0\n{own}\n")
    result = run_scenario(load(path), seed=4)
    assert [c.verdict for c in result.steps[0].checks if c.name == "settling_s"] == ["PASS"]
    assert [c.verdict for c in result.steps[1].checks if c.name == "settling_s"] == ["FAIL"]  # its own 0.05 s
    path = _variant(tmp_path, "t_s = 1.0\nposition_pct = 40.0\n", "t_s = 1.0\nposition_pct = 40.0\njudged = false\n")
    path.write_text(path.read_text().replace("settling_s = 0.3", "settling_s = 0.175"))  # step 1 0.18 s, step 2 0.17 s
    result = run_scenario(load(path), seed=4)
    assert result.steps[1].checks == () and result.steps[1].metrics.settling_time_s < 0.3
    assert [c.verdict for c in result.steps[0].checks if c.name == "settling_s"] == ["FAIL"]


def test_requests_open_loop_and_standby(tmp_path: Path) -> None:
    """CLEAR_DTC after the fault is cleared: the DTC goes back to not confirmed; open loop and standby run."""
    path = tmp_path / "seq.toml"
    path.write_text(
        USER.read_text()
        + """
[[faults]]
t_s = 1.8
action = "CLEAR_ALL"

[[requests]]
t_s = 1.9
request = "CLEAR_DTC"

[[demand]]
t_s = 2.0
duty_pct = 55.0

[[demand]]
t_s = 2.1
standby = true
"""
    )
    path.write_text(path.read_text().replace("duration_s = 2.2", "duration_s = 2.3"))
    scenario = load(path)
    assert [s.mode for s in scenario.steps] == ["position"] * 3 + ["open_loop", "standby"]
    result = run_scenario(scenario, seed=4)
    assert result.passed, [(c.name, c.value, c.verdict) for c in result.checks]
    t, demand = result.trace.message("WG_Demand")
    assert (demand["Demand_Request"] == 2).any()  # CLEAR_DTC went out
    assert (demand["Demand_Mode"][t > result.t0 + 2.15] == 0).all()  # standby at the end
    td, dtcs = result.trace.message("ECU_Dtc")
    low = (dtcs["Dtc_Index"] == 0) & (td > result.t0 + 1.95)
    assert low.any() and not (dtcs["Dtc_Confirmed"][low] == 1).any()  # cleared


# --- the loader's errors: one line, FILE:LINE: KEY: what ---------------------------------------
# (a change of the user's file above, or lines added at its top or its end; the expected start of the message)
ERRORS = [
    ("top", "colour = 3\n", "{f}:1: colour: unknown key; the top level knows"),
    ("", ("position_pct = 75.0", "position_pct = 120.0"), "{f}:24: demand[1].position_pct: 120.0 is out of range"),
    ("", ('fault = "SENSOR_SHORT_GND"', 'fault = "SENSOR_SHORTED"'), "{f}:32: faults[0].fault: 'SENSOR_SHORTED' is"),
    ("", ('dtc = "SENSOR_RANGE_LOW"', 'dtc = "SENSOR_LOW"'), "{f}:35: dtc[0].dtc: 'SENSOR_LOW' is not one of"),
    ("", ("t_s = 1.0\n", "t_s = 0.4\n"), "{f}:18: demand: steps must be in increasing time"),
    ("", ("duration_s = 2.2\n", ""), "{f}: duration_s: missing (required)"),
    ("", ("duration_s = 2.2", "duration_s = 0.8"), "{f}:7: duration_s: duration must extend past the last step"),
    ("", ("settling_s = 0.3", "settling_s = -0.3"), "{f}:15: spec.settling_s: -0.3 is out of range"),
    ("", ("settling_s = 0.3", "settle_s = 0.3"), "{f}:15: spec.settle_s: unknown key; [spec] knows"),
    ("", ("within_s = 0.03", "within_s = 'soon'"), "{f}:41: safe_state[0].within_s: must be a number, got 'soon'"),
    ("", ('reaction = "DRIVE_OPEN"', 'reaction = "OPEN"'), "{f}:40: safe_state[0].reaction: 'OPEN' is not one of"),
    ("", ("seed = 4", "seed = 4.5"), "{f}:6: seed: must be an integer, got 4.5"),
    ("", ('actuator = "electric"', 'actuator = "hydraulic"'), "{f}:5: actuator: 'hydraulic' is not one of"),
    ("", ("t_s = 0.0\nposition_pct = 20.0\n", "t_s = 0.0\n"), "{f}:18: demand[0]: needs exactly one of"),
    ("", ("t_s = 1.6\n", "t_s = 2.5\n"), "{f}:7: duration_s: an event at 2.5 s lies outside 0 .. duration"),
    ("top", 'unit = "no-such-unit.toml"\n', "{f}:1: unit: no such file"),
    ("top", 'end_stops = "learned"\n', "{f}:1: end_stops: 'learned' is not one of eol, nominal, autofind, config"),
    ("top", 'judge = "landing"\nfigures = [{ name = "ripple_pct" }]\n', "{f}:2: figures[0].name: 'ripple_pct' is not"),
    ("top", 'judge = "ripple"\n', "{f}:1: judge: 'ripple' is not one of autofind, fault_matrix, hold, landing"),
    ("end", "[controller_params]\nlamda = 0.8\n", "{f}:44: controller_params.lamda: unknown key"),
    ("end", "[[dtc]]\ndtc = 'VACUUM_LOW'\n", "{f}:43: dtc[1].within_s: missing (required)"),
    ("end", "[[stalls]]\nt_s = 1.0\nnode = 'bus'\n", "{f}:45: stalls[0].node: 'bus' is not one of emulator, ecu"),
    ("end", "[[stalls]]\nt_s = 1.0\nnode = 'ecu'\n", "{f}:43: stalls[0].duration_s: missing (required)"),
    (
        "end",
        "[[xfail]]\nfigure = 'ripple_pct'\nmeasured = '1'\n",
        "{f}:43: xfail: expected failure of 'ripple_pct', which its spec lacks",
    ),
    ("top", "duration_s = [\n", "{f}: not valid TOML: "),
]


@pytest.mark.parametrize("where, change, expected", ERRORS, ids=[e[2].split(": ", 2)[1] for e in ERRORS])
def test_loader_errors_name_file_line_and_key(
    tmp_path: Path, where: str, change: tuple[str, str] | str, expected: str
) -> None:
    path = tmp_path / "bad.toml"
    text = USER.read_text()
    if where == "top":
        text = str(change) + text
    elif where == "end":
        text = text + str(change)
    else:
        assert change[0] in text
        text = text.replace(change[0], change[1], 1)
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load(path)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(expected.format(f=path)), message


def test_a_bad_file_is_one_line_and_exit_1(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(USER.read_text().replace("position_pct = 75.0", "position_pct = 120.0"))
    proc = subprocess.run(
        [sys.executable, "-m", "harness.cli", "run", str(path)], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"wgbench run: error: {path}:24: demand[1].position_pct: 120.0 is out of range (allowed 0 .. 100)"
    ]
    missing = tmp_path / "missing.toml"
    assert main(["run", str(missing)]) == 1


def test_locator_finds_tables_arrays_and_inline_tables() -> None:
    text = """top = 1
[a]
b = 2
[a.c]
d = 3
[[e]]
f = 4
[[e]]
f = 5
[[e.g]]
h = 6
k = [
    { m = 7, n = 8 },
    { m = 9 },
]
"""
    loc = Locator(text)
    assert loc.line("top") == 1 and loc.line("a.b") == 3 and loc.line("a.c.d") == 5
    assert loc.line("e[0].f") == 7 and loc.line("e[1].f") == 9 and loc.line("e") == 6
    assert loc.line("e[1].g[0].h") == 11 and loc.line("e[1].g[0].x") == 10
    assert loc.line("e[1].g[0].k[1].m") == 14 and loc.line("e[1].g[0].k[0].n") == 13
    assert loc.line("nowhere") == 0


def test_scenarios_lists_the_shipped_files(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("fault-counter-frozen ") and "\nfig14 " in out
    assert f"scenario files: {shipped_files()[0].parent}" in out


def test_the_listing_read_from_the_files_names_the_catalogue() -> None:
    """``wgbench scenarios`` reads names and descriptions from the files alone: the same as the loaded catalogue."""
    from harness.experiments.scenario_list import listing
    from harness.experiments.scenarios import SCENARIOS

    assert listing() == [(name, scenario.description) for name, scenario in SCENARIOS.items()]
    assert len(listing()) == len(shipped_files()) > 40


def test_every_shipped_file_fails_on_a_bound_it_cannot_meet(tmp_path: Path) -> None:
    """The files' bounds are live: fig14 with an impossible settling bound fails."""
    path = tmp_path / "fig14-tight.toml"
    path.write_text(
        shipped_files()[[p.stem for p in shipped_files()].index("fig14")]
        .read_text()
        .replace("settling_s = 0.3", "settling_s = 0.01")
    )
    result = run_scenario(load(path))
    assert not result.passed and [c.verdict for c in result.checks if c.name == "settling_s"] == ["FAIL"]
    assert not math.isnan(result.steps[0].metrics.settling_time_s)


@pytest.mark.multiproc
@pytest.mark.realtime
def test_a_users_file_across_processes_fails_on_its_dtc_bound(loopback_multicast: None, tmp_path: Path) -> None:
    """The same file in real time: emulator and ECU as processes on udp_multicast, the vehicle side plays
    it, the judge reads the bus; a DTC bound below the debounce fails the run (exit 3) while the DTC and
    the safe state are seen (gross bounds: the host's timing)."""
    from harness.buses.factory import TEST_GROUP
    from harness.realtime.procs import wgbench_argv

    path = _variant(tmp_path, "not_before_s = 0.009        # not before the 10th sample\n", "")
    path.write_text(path.read_text().replace("within_s = 0.02", "within_s = 0.005"))
    log = tmp_path / "rt.log"
    argv = wgbench_argv(
        "run", str(path), "--json", "--log", str(log), "--bus", f"udp_multicast:{TEST_GROUP},port=43393"
    )
    out = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert out.returncode == 3, out.stderr[-3000:]
    doc = json.loads(out.stdout)
    rows = {f["name"]: f for f in doc["figures"]}
    dtc = rows["dtc_sensor_range_low_s"]
    assert dtc["verdict"] == "FAIL" and 0.005 < dtc["value"] < 0.5
    assert rows["safe_state_s"]["value"] is not None and rows["safe_state_s"]["value"] < 0.5
    assert len(doc["steps"]) == 2 and log.stat().st_size > 0


@pytest.mark.multiproc
@pytest.mark.realtime
def test_a_fault_row_across_processes_is_judged_as_in_simulated_time(loopback_multicast: None, tmp_path: Path) -> None:
    """A row's file with --bus: emulator and ECU as processes, the judge reads the bus; its bound too tight
    fails the run (exit 3) on the bound alone, while the DTC and the safe state are seen."""
    from harness.buses.factory import TEST_GROUP
    from harness.realtime.procs import wgbench_argv

    row = next(p for p in shipped_files() if p.stem == "fault-sensor-short-to-ground").read_text()
    old = 'within = "electrical"\nnot_before = "electrical"'
    assert old in row
    path = tmp_path / "fault-tight.toml"
    path.write_text(row.replace(old, "within_s = 0.005\nnot_before_s = 0.0"))
    argv = wgbench_argv("run", str(path), "--json", "--bus", f"udp_multicast:{TEST_GROUP},port=43395")
    out = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert out.returncode == 3, out.stderr[-3000:]
    verdicts = {f["name"]: f["verdict"] for f in json.loads(out.stdout)["figures"]}
    assert verdicts == {**dict.fromkeys(("detected", "not_before_debounce", "safe_state", "valve_open"), "PASS"),
                        "within_bound": "FAIL"}  # fmt: skip


def test_the_readme_example_is_the_users_file() -> None:
    blocks = re.findall(r"```toml\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    assert blocks == [USER.read_text()]
