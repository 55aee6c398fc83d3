"""The ``wgbench`` command line: output, exit codes, one-line errors."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import can
import pytest

from harness.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_scenarios_lists_the_paper_figures(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in ("fig14", "fig15", "fig16"):
        assert name in out


def test_run_prints_metrics_and_writes_a_candump_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "fig15.log"
    assert main(["run", "fig15", "--seed", "2", "--log", str(log)]) == 0
    out = capsys.readouterr().out
    assert "PASS" in out and "FAIL" not in out
    assert "20.1 ->  75.0" in out  # from where the valve truly was, not from the previous demand (20 %)
    frames = list(can.LogReader(str(log)))
    assert len(frames) > 3000
    assert {0x110, 0x120, 0x200, 0x210, 0x300, 0x610} <= {m.arbitration_id for m in frames}
    assert frames[-1].timestamp == pytest.approx(1.5, abs=0.011)  # simulated time in the log
    first = log.read_text().splitlines()[0]
    assert first.startswith("(") and " vcan0 " in first  # candump -L format


def test_unknown_scenario_is_one_clear_line() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "harness.cli", "run", "no-such-scenario"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [
        "wgbench run: error: unknown scenario 'no-such-scenario'; `wgbench scenarios` lists them"
        " (or give a scenario file, FILE.toml)"
    ]
    assert "Traceback" not in proc.stderr


def test_unwritable_log_is_one_clear_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "fig14", "--log", str(tmp_path / "missing-dir" / "x.log")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("wgbench run: error: cannot record to")


def test_plot_is_written(tmp_path: Path) -> None:
    png = tmp_path / "fig15.png"
    assert main(["run", "fig15", "--plot", str(png)]) == 0
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_perf_prints_the_real_time_factor(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["perf", "--seconds", "0.5", "--repeat", "1"]) == 0
    out = capsys.readouterr().out
    assert "real-time factor" in out
    frames = re.search(r"frames on the bus per run: (\d+)", out)
    # DBC cycle times: 2 frames per ms, 6 per 10 ms, 6 per 100 ms, plus the DTC status changes at start
    assert frames and int(frames.group(1)) == pytest.approx(0.5e3 * (2 + 0.6 + 0.06), abs=40)


def test_every_command_prints_its_help(capsys: pytest.CaptureFixture[str]) -> None:
    from harness.cli import command_names

    names = command_names()
    assert len(names) >= 15
    for name in names:
        with pytest.raises(SystemExit) as exit_:
            main([name, "--help"])
        assert exit_.value.code == 0, name
        assert capsys.readouterr().out.startswith("usage: wgbench " + name), name


def test_no_cli_module_imports_the_cli_package() -> None:
    """The parent loads its command modules; none of them imports it back (no import cycle)."""
    import ast

    import harness.cli

    package = Path(harness.cli.__file__).parent
    offenders = []
    for path in sorted(package.glob("*.py")):
        if path.name in ("__init__.py", "__main__.py"):  # the package itself, and `python -m harness.cli`
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative to harness.cli
                    base = ".".join(["harness", "cli"][: 3 - node.level] + ([base] if base else []))
                names = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            offenders += [f"{path.name}:{node.lineno}" for n in names if n == "harness.cli"]
    assert offenders == []
    assert len(list(package.glob("*.py"))) >= 10


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["perf", "--seconds", "nan"], "--seconds"),
        (["perf", "--seconds", "inf"], "--seconds"),
        (["perf", "--seconds", "0"], "--seconds"),
        (["perf", "--seconds", "-1"], "--seconds"),
        (["perf", "--repeat", "0"], "--repeat"),
        (["perf", "--repeat", "two"], "--repeat"),
        (["status", "--duration", "nan"], "--duration"),
        (["status", "--duration", "0"], "--duration"),
        (["monitor", "--duration", "-1"], "--duration"),
        (["record", "never.log", "--duration", "inf"], "--duration"),
        (["demand", "50", "--duration", "nan"], "--duration"),
        (["busload", "--bitrate", "0"], "--bitrate"),
        (["busload", "--bitrate", "-5"], "--bitrate"),
        (["busload", "--bitrate", "fast"], "--bitrate"),
        (["fuzz", "--frames", "0"], "--frames"),
        (["bench", "--grace", "-1"], "--grace"),
        (["bench", "--grace", "nan"], "--grace"),
        (["demand", "--profile", "steps.csv", "--hold", "-0.5"], "--hold"),
        (["emulator", "--spin-us", "-1"], "--spin-us"),
        (["perf", "--spin-us", "nan"], "--spin-us"),
        (["ecu", "--slice-us", "nan"], "--slice-us"),
        (["ecu", "--slice-us", "-100"], "--slice-us"),
        (["demand", "50", "--loop-every-ms", "-1"], "--loop-every-ms"),
        (["bench", "--loop-every-ms", "inf"], "--loop-every-ms"),
        (["bench", "--rt-priority", "100"], "--rt-priority"),
        (["perf", "--rt-priority", "-1"], "--rt-priority"),
        (["emulator", "--rt-priority", "1.5"], "--rt-priority"),
        (["demand", "50", "--rpm", "-100"], "--rpm"),
        (["demand", "50", "--rpm", "nan"], "--rpm"),
        (["demand", "50", "--throttle", "101"], "--throttle"),
        (["demand", "50", "--throttle", "-1"], "--throttle"),
        (["demand", "101"], "position"),
        (["demand", "-1"], "position"),
        (["demand", "nan"], "position"),
    ],
)
def test_a_bad_number_is_refused_in_one_line(argv: list[str], option: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    # argparse's usage, then the one error line
    assert lines[0].startswith(f"usage: wgbench {argv[0]} ")
    errors = [line for line in lines if "error:" in line]
    assert errors == [lines[-1]], captured.err
    assert lines[-1].startswith(f"wgbench {argv[0]}: error: argument {option}: "), lines[-1]
    assert repr(argv[argv.index(option) + 1] if option.startswith("-") else argv[1]) in lines[-1]


@pytest.mark.parametrize(
    "argv",
    [
        ["perf", "--seconds", "0.5", "--repeat", "1", "--spin-us", "0", "--slice-us", "0", "--loop-every-ms", "0"],
        ["demand", "0", "--rpm", "0", "--throttle", "100", "--hold", "0"],
        ["demand", "100", "--throttle", "0", "--rt-priority", "99"],
        ["bench", "--grace", "0", "--rt-priority", "0"],
        ["status", "--duration", "1e-3"],
    ],
)
def test_the_edge_numbers_are_accepted(argv: list[str]) -> None:
    from harness.cli import build_parser

    build_parser().parse_args(argv)  # no SystemExit


def test_version_is_the_installed_distributions(capsys: pytest.CaptureFixture[str]) -> None:
    from importlib.metadata import version

    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out == f"wgbench {version('wastegate-bench')}\n"


def test_demo_names_the_folder_it_wrote(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_dir = tmp_path / "demo-out"
    assert main(["demo", "--out", str(out_dir)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert {p.name for p in out_dir.iterdir()} == {"fig14.log", "fig14.png", "fig15.log", "fig15.png"}
    assert lines[-1] == f"decode a log with:  cantools decode dbc/wastegate.dbc < {out_dir / 'fig14.log'} | less"
