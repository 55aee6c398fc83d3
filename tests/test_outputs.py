"""Every output path and argument: it works, or one clear line and exit 1; never a silent loss."""

from __future__ import annotations

import contextlib
import signal
import sqlite3
import subprocess
from pathlib import Path

import can
import pytest

import harness.cli as cli
from dbc.errors import BenchError, ConfigError
from harness.analysis.plot import plot_format
from harness.analysis.recording import Recorder
from harness.buses import factory as buses
from harness.realtime.procs import block_stop_signals, wgbench_argv
from harness.sim import SimBench

FULL = Path("/dev/full")
needs_full = pytest.mark.skipif(not FULL.exists(), reason="no /dev/full on this machine")


def _frames(n: int) -> list[can.Message]:
    return [
        can.Message(timestamp=i * 0.001, arbitration_id=0x100 + i % 64, data=bytes([i % 256] * 8), is_extended_id=False)
        for i in range(n)
    ]


@needs_full
@pytest.mark.parametrize("ext", [".log", ".asc", ".blf"])
@pytest.mark.asyncio
async def test_a_full_disk_ends_the_run_with_one_error_and_every_bus_shut_down(
    tmp_path: Path, ext: str, caplog: pytest.LogCaptureFixture
) -> None:
    log = tmp_path / f"full{ext}"
    log.symlink_to(FULL)
    with pytest.raises(ConfigError, match=rf"cannot record to .*full\{ext}: No space left on device"):
        async with SimBench(seed=1, start_pct=50.0, record=log) as bench:
            bench.demand(60.0)
            await bench.run_for(1.0)
    assert "not properly shut down" not in caplog.text


@needs_full
@pytest.mark.parametrize("ext", [".log", ".blf"])
def test_wgbench_run_to_a_full_disk_is_one_line_and_exit_1(
    tmp_path: Path, ext: str, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / f"full{ext}"
    log.symlink_to(FULL)
    assert cli.main(["run", "fig14", "--log", str(log)]) == 1
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [f"wgbench run: error: cannot record to {log}: No space left on device"]


def test_sqlite_records_every_frame(tmp_path: Path) -> None:
    path = tmp_path / "all.db"
    frames = _frames(4000)
    with Recorder(path, channel="can0", keep=False) as rec:
        for msg in frames:
            rec.on_message(msg)
    with contextlib.closing(sqlite3.connect(path)) as db:
        (count,) = db.execute("select count(*) from messages").fetchone()
    assert count == len(frames)


def test_mf4_records_every_frame_with_the_extra_or_is_refused_naming_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import can.io.mf4 as mf4

    path = tmp_path / "run.mf4"
    if mf4.asammdf is not None:
        frames = _frames(500)
        with Recorder(path, channel="can0", keep=False) as rec:
            for msg in frames:
                rec.on_message(msg)
        with can.LogReader(str(path)) as reader:
            assert len(list(reader)) == len(frames)
    monkeypatch.setattr(mf4, "asammdf", None)
    with pytest.raises(ConfigError, match=r"wastegate-bench\[mf4\]") as err:
        Recorder(tmp_path / "other.mf4")
    assert "\n" not in str(err.value)


def test_a_directory_is_no_log(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="is a directory"):
        Recorder(tmp_path)


@pytest.mark.parametrize("name", ["plotdir", "noext", "x.nosuchformat"])
def test_a_plot_path_that_names_no_format_or_is_a_directory_is_refused_before_the_run(
    tmp_path: Path, name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / name
    if name == "plotdir":
        path.mkdir()
    assert cli.main(["run", "fig14", "--plot", str(path)]) == 1
    out = capsys.readouterr()
    assert len(out.err.strip().splitlines()) == 1 and f"cannot write plot {path}" in out.err
    assert out.out == ""  # refused before the run
    assert sorted(p.name for p in tmp_path.iterdir()) == (["plotdir"] if name == "plotdir" else [])


def test_dev_full_as_a_plot_is_refused_and_nothing_is_written_beside_it() -> None:
    with pytest.raises(ConfigError, match="no extension"):
        plot_format(FULL)
    assert not Path("/dev/full.png").exists()


def test_a_plot_is_written_to_exactly_the_path_reported(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "step.svg"
    assert cli.main(["run", "fig14", "--plot", str(path)]) == 0
    assert f"plot: {path}" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["step.svg"] and path.read_bytes().startswith(b"<?xml")


@needs_full
def test_a_plot_to_a_full_disk_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "full.png"
    path.symlink_to(FULL)
    assert cli.main(["run", "fig14", "--plot", str(path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"wgbench run: error: cannot write plot {path}: No space left on device"]


@pytest.mark.parametrize("option", ["port=notaport", "port=70000", "port=1.5"])
def test_a_bad_udp_port_is_one_line(option: str) -> None:
    with pytest.raises(BenchError, match="port") as err:
        buses.open_bus(f"udp_multicast:{buses.TEST_GROUP},{option}")
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("option", ["hop_limit=x", "hop_limit=300"])
def test_a_bad_udp_option_is_one_line(loopback_multicast: None, option: str) -> None:
    with pytest.raises(BenchError, match="hop_limit"):
        buses.open_bus(f"udp_multicast:{buses.TEST_GROUP},{option}")


def test_a_bad_port_on_the_command_line_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    code = cli.main(["monitor", "--bus", f"udp_multicast:{buses.TEST_GROUP},port=notaport", "--duration", "0.1"])
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "port" in err[0], err


@pytest.mark.multiproc
@pytest.mark.realtime
@pytest.mark.parametrize("command", ["ecu", "emulator", "record"])
def test_sigterm_before_the_handlers_are_installed_is_a_clean_exit(tmp_path: Path, command: str) -> None:
    """Started as the supervisor starts its children (SIGINT/SIGTERM blocked), stopped at once."""
    args = [command, "--bus", "virtual:early"] if command != "record" else [command, str(tmp_path / "r.log")]
    if command == "record":
        args += ["--bus", "virtual:early"]
    proc = subprocess.Popen(
        wgbench_argv(*args), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, preexec_fn=block_stop_signals
    )
    proc.send_signal(signal.SIGTERM)
    out = proc.communicate(timeout=60)[0].decode()
    assert proc.returncode == 0, out
    assert "Traceback" not in out and "not properly shut down" not in out, out
