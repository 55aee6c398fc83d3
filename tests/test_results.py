"""``--json`` documents validated against their JSON Schemas, JUnit reports parsed, the HTML report and
the plots' marks: each also shown to fail where a run fails."""

from __future__ import annotations

import base64
import dataclasses
import importlib.util
import json
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import jsonschema
import pytest

from harness.analysis.metrics import StepSpec
from harness.cli import main
from harness.cli.schemas import SCHEMAS
from harness.experiments import faultmatrix, scenarios


def _doc(capsys: pytest.CaptureFixture[str], command: str, argv: list[str], code: int = 0) -> dict:
    assert main(argv) == code
    out = capsys.readouterr().out
    doc = json.loads(out)  # nothing else on stdout
    jsonschema.validate(doc, SCHEMAS[command])
    assert (doc["schema"], doc["schema_version"]) == (f"wgbench.{command}", 1)
    return doc


def test_every_schema_is_a_valid_json_schema() -> None:
    for schema in SCHEMAS.values():
        jsonschema.Draft202012Validator.check_schema(schema)


def test_a_schema_refuses_a_document_missing_a_key() -> None:
    doc = {"schema": "wgbench.busload", "schema_version": 1, "bitrate": 500000}
    with pytest.raises(jsonschema.ValidationError, match="nominal_pct"):
        jsonschema.validate(doc, SCHEMAS["busload"])


def test_schema_command_prints_each_schema(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["schema", "run"]) == 0
    assert json.loads(capsys.readouterr().out) == SCHEMAS["run"]


def test_busload_json(capsys: pytest.CaptureFixture[str]) -> None:
    doc = _doc(capsys, "busload", ["busload", "--json"])
    assert doc["nominal_pct"] == pytest.approx(48.6, abs=0.05) and doc["bitrate"] == 500_000
    assert {m["name"] for m in doc["messages"]} >= {"WG_Command", "WG_Feedback", "ECU_Status"}


def _tight(monkeypatch: pytest.MonkeyPatch) -> None:
    """A scenario ``tight``: fig14 with a settling bound no valve meets."""
    tight = dataclasses.replace(scenarios.get("fig14"), name="tight", spec=StepSpec(settling_s=0.001), xfail=())
    monkeypatch.setitem(scenarios.SCENARIOS, "tight", tight)


def test_run_json_and_junit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junit = tmp_path / "run.xml"
    doc = _doc(capsys, "run", ["run", "fig14", "--json", "--junit", str(junit)])
    assert doc["passed"] and doc["scenario"]["name"] == "fig14" and doc["verdicts"]["FAIL"] == 0
    assert len(doc["steps"]) == 1 and doc["steps"][0]["end_pct"] == 25.0
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite is not None and suite.get("failures") == "0"
    assert int(suite.get("tests", "0")) == sum(len(s["checks"]) for s in doc["steps"]) == 3


def test_a_failing_run_fails_in_json_and_junit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    _tight(monkeypatch)
    junit = tmp_path / "run.xml"
    doc = _doc(capsys, "run", ["run", "tight", "--json", "--junit", str(junit)], code=3)
    assert not doc["passed"] and doc["verdicts"]["FAIL"] == 1
    failures = ET.parse(junit).getroot().findall(".//failure")
    assert len(failures) == 1 and all("settling_s" in (f.get("message") or "") for f in failures)


def test_faults_json_and_junit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    two = faultmatrix.CASES[:2]
    broken = dataclasses.replace(two[1], bound_s=0.0)  # no monitor confirms within 0 s
    monkeypatch.setattr(faultmatrix, "CASES", (two[0], broken))
    junit = tmp_path / "faults.xml"
    doc = _doc(capsys, "faults", ["faults", "--json", "--junit", str(junit)], code=3)
    assert doc["summary"] == {"cases": 2, "passed": 1}
    assert doc["cases"][0]["passed"] and not doc["cases"][1]["checks"]["within bound"]
    cases = ET.parse(junit).getroot().findall(".//testcase")
    assert [c.get("name") for c in cases] == [two[0].name, two[1].name]
    assert cases[0].find("failure") is None
    assert "within bound" in (cases[1].find("failure").get("message") or "")  # type: ignore[union-attr]


def test_identify_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model, log = tmp_path / "model.toml", tmp_path / "pulses.log"
    doc = _doc(capsys, "identify", ["identify", "--seed", "2", "--json", "-o", str(model), "--record", str(log)])
    assert doc["source"]["kind"] == "bench" and doc["model_file"] == str(model) and model.exists()
    assert doc["model"]["K_motor"] < 0 and doc["fit"]["ident_pct"] > 80  # eq. 1's sign; a gross fit bound
    again = _doc(
        capsys, "identify", ["identify", "--log", str(log), "--position", "HIL_Truth.Truth_Position", "--json"]
    )
    assert again["source"] == {"kind": "log", "log": str(log)} and again["samples"] > 1000
    assert again["model"]["K_motor"] == pytest.approx(doc["model"]["K_motor"], rel=0.05)  # the same pulses


def test_fuzz_json(capsys: pytest.CaptureFixture[str]) -> None:
    doc = _doc(capsys, "fuzz", ["fuzz", "--frames", "2000", "--datagrams", "300", "--json"])
    assert doc["passed"] and doc["robustness"]["frames"] == doc["integrity"]["frames"] == 2000
    assert doc["wire"]["datagrams"] == 300 and doc["integrity"]["foreign"] == 0


def test_perf_json(capsys: pytest.CaptureFixture[str]) -> None:
    doc = _doc(capsys, "perf", ["perf", "--seconds", "0.2", "--repeat", "1", "--json"])
    assert doc["mode"] == "sim" and doc["realtime"] is None
    assert doc["sim"]["frames_per_run"] == pytest.approx(0.2e3 * (2 + 0.6 + 0.06), abs=40)


@pytest.mark.skipif(
    importlib.util.find_spec("control") is None, reason="the optional extra wastegate-bench[bench] (python-control)"
)
def test_perf_peer_json(capsys: pytest.CaptureFixture[str]) -> None:
    """The bench beside python-control's loop of the same plant: both ran, and the peer's loop reached its demand."""
    doc = _doc(capsys, "perf", ["perf", "--peer", "--seconds", "1", "--repeat", "1", "--json"])
    assert doc["mode"] == "peer" and doc["sim"] is None and doc["startup"] is None
    peer = doc["peer"]
    assert len(peer["bench_wall_s"]) == len(peer["peer_wall_s"]) == 1
    # the demand: 80 % until 0.5 s, then 25 % to the end at 1 s
    assert peer["peer_final_position_pct"] == pytest.approx(25.0, abs=0.5)
    assert peer["ratio"] == pytest.approx(peer["bench_realtime_factor_best"] / peer["peer_realtime_factor_best"])


def test_perf_peer_without_python_control_is_one_line(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "control", None)  # as if not installed
    assert main(["perf", "--peer", "--seconds", "0.1", "--repeat", "1"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "wastegate-bench[bench]" in err[0]


def test_perf_startup_json(capsys: pytest.CaptureFixture[str]) -> None:
    doc = _doc(capsys, "perf", ["perf", "--startup", "--repeat", "1", "--json"])
    startup = doc["startup"]
    assert doc["mode"] == "startup" and {"--help", "scenarios", "run no-such-scenario", "perf --help"} <= set(
        startup["commands_s"]
    )
    assert startup["slowest_s"] == max(startup["commands_s"].values()) > startup["interpreter_s"] > 0


def test_report_page_is_self_contained(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    _tight(monkeypatch)
    page = tmp_path / "report.html"
    assert main(["report", "fig14", "tight", "fig17-da", "-o", str(page), "--quiet"]) == 3
    assert "report: " in capsys.readouterr().out
    text = page.read_text()
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    assert len(images) == 3 and all(base64.b64decode(i)[:8] == b"\x89PNG\r\n\x1a\n" for i in images)
    assert "http" not in text.replace("https://json-schema", "")  # nothing fetched from elsewhere
    assert text.count('<span class="FAIL">FAIL</span>') >= 2  # tight's verdict, in the index and its section
    assert "1 of 3 scenarios pass" in text or "2 of 3 scenarios pass" in text


def test_the_plot_draws_the_spec_and_labels_the_actuator() -> None:
    import matplotlib.pyplot as plt

    from harness.analysis.plot import figure
    from harness.experiments.htmlreport import marks_of, title_of

    for name, lower in (("fig14", "PWM duty [%]"), ("fig17-da", "EPC duty [%]")):
        result = scenarios.run_scenario(name, seed=1)
        fig = figure(result.trace, title_of(result), actuator=result.scenario.actuator, marks=marks_of(result))
        try:
            top, bottom = fig.axes
            labels = [t.get_text() for t in top.get_legend().get_texts()]
            assert any("settling band" in s for s in labels) and "step" in labels
            truth = next(line for line in top.lines if line.get_label().startswith("position: truth"))
            estimate = next(line for line in top.lines if line.get_label() == "position: ECU estimate")
            assert truth.get_linestyle() == "-" and estimate.get_linestyle() != "-"
            assert truth.get_color() != estimate.get_color()
            assert bottom.get_ylabel().startswith(lower)
            no_torque = [line for line in bottom.lines if "no torque" in str(line.get_label())]
            assert len(no_torque) == (1 if result.scenario.actuator == "electric" else 0)
        finally:
            plt.close(fig)


def test_docs_name_every_key_of_every_schema() -> None:
    text = (Path(__file__).resolve().parents[1] / "docs" / "json.md").read_text()
    for command, schema in SCHEMAS.items():
        assert f"`wgbench.{command}`" in text, command
        missing = [k for k in schema["properties"] if f"`{k}`" not in text]
        assert missing == [], (command, missing)


def test_run_report_and_report_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    page = tmp_path / "one.html"
    doc = _doc(capsys, "run", ["run", "fig15", "--json", "--report", str(page)])
    assert doc["passed"] and page.read_text().count("data:image/png;base64,") == 1
    both = tmp_path / "both.html"
    doc = _doc(capsys, "report", ["report", "fig14", "fig15", "-o", str(both), "--json"])
    assert doc["report"] == str(both) and [r["scenario"]["name"] for r in doc["runs"]] == ["fig14", "fig15"]


@pytest.mark.multiproc
@pytest.mark.realtime
def test_perf_realtime_json_across_processes(loopback_multicast: None) -> None:
    """The node processes' exit reports go to stderr: stdout is the document alone."""
    import subprocess

    from harness.buses.factory import TEST_GROUP
    from harness.realtime.procs import wgbench_argv

    argv = wgbench_argv(
        "perf", "--realtime", "--seconds", "1", "--json", "--bus", f"udp_multicast:{TEST_GROUP},port=43391"
    )
    out = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    jsonschema.validate(doc, SCHEMAS["perf"])
    assert doc["mode"] == "realtime" and len(doc["realtime"]) == 1 and "ecu: " in out.stderr
