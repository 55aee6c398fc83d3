"""``wgbench send`` and the named commands: E2E-correct frames, one clear line for bad input, and each
command seen acting on a running bench (in process on python-can ``virtual``; across processes on
udp_multicast in the loopback-only namespace)."""

from __future__ import annotations

import itertools
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import can
import pytest

from dbc.codec import Receiver, default_codec
from dbc.e2e import E2EStatus
from ecu.diagnostics import DtcId
from emulator.faults import FaultId
from harness.buses import factory as buses
from harness.cli import main
from harness.realtime.procs import wgbench_argv
from harness.sim import SimBench

_channels = itertools.count()


def _virtual() -> str:
    return f"wgbench-send-{next(_channels)}"


def test_send_fills_in_counter_and_crc() -> None:
    channel = _virtual()
    listener = can.Bus(interface="virtual", channel=channel)
    try:
        argv = ["send", "WG_Demand", "Demand_Mode=POSITION", "Demand_Position=42.5", "--repeat", "3"]
        assert main([*argv, "--period", "0", "--counter", "14", "--bus", f"virtual:{channel}", "-q"]) == 0
        frames = [listener.recv(1.0) for _ in range(3)]
    finally:
        listener.shutdown()
    rx = Receiver(default_codec(), ("WG_Demand",))
    decoded = [rx.decode(m.arbitration_id, m.data) for m in frames if m is not None]
    assert [d.status for d in decoded] == [E2EStatus.OK] * 3
    assert [d.counter for d in decoded] == [14, 15, 0]  # counting up from --counter, modulo 16
    assert decoded[0].signals["Demand_Position"] == pytest.approx(42.5)
    assert decoded[0].signals["Demand_Mode"] == 1 and decoded[0].signals["Demand_Request"] == 0  # the rest: 0


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (["send", "WG_Demand", "Foo=1"], "WG_Demand has no signal 'Foo' (its signals: Demand_Mode,"),
        (["send", "WG_Demand", "Demand_Mode=FAST"], "Demand_Mode=FAST: not a number or one of STANDBY, POSITION"),
        (["send", "WG_Demand", "Demand_Position=101"], "Demand_Position=101: outside 0..100 %"),
        (["send", "WG_Demand", "Demand_Position=nan"], "Demand_Position=nan: outside 0..100 %"),
        (["send", "WG_Demand", "Demand_CRC=3"], "the codec fills in counter and CRC"),
        (["send", "WG_Demand", "Demand_Mode"], "'Demand_Mode': give signals as NAME=VALUE"),
        (["send", "NO_SUCH"], "no message 'NO_SUCH'"),
        (["send", "WG_Demand", "--counter", "16"], "--counter must be from 0 to 15"),
        (["fault", "inject", "NO_SUCH_FAULT"], "Fault_Id=NO_SUCH_FAULT: not a number or one of NONE, SENSOR_OPEN"),
        (["fault", "inject"], "fault inject needs a fault name"),
        (["fault", "clear-all", "SENSOR_OPEN"], "fault clear-all takes no fault name"),
        (["fault", "inject", "SENSOR_OFFSET", "--param", "x"], "Fault_Param=x: not a number"),
    ],
)
def test_bad_input_is_one_clear_line(argv: list[str], line: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*argv, "--bus", f"virtual:{_virtual()}"]) == 1
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1 and line in captured.err, captured.err


def _observe(bus: can.BusABC, seen: dict[str, list[dict[str, float]]]) -> None:
    codec = default_codec()
    while (msg := bus.recv(0.0)) is not None:
        d = codec.decode(msg.arbitration_id, msg.data)
        if d.status is E2EStatus.OK and d.name in ("ECU_Status", "ECU_Dtc", "HIL_FaultStatus"):
            seen.setdefault(d.name, []).append(dict(d.signals))


@pytest.mark.asyncio
async def test_named_commands_act_on_a_running_bench(capsys: pytest.CaptureFixture[str]) -> None:
    """Fault injected and cleared, CLEAR_DTC, auto-find, open loop: each in the ECU's own frames."""
    async with SimBench(seed=3, start_pct=60.0, interface="virtual", fault_injection=True) as bench:
        bench.demand(60.0)
        await bench.run_for(0.5)
        await bench.nodes["vehicle"].stop()  # the shell is the only vehicle side from here on
        observer = bench.open_bus()
        seen: dict[str, list[dict[str, float]]] = {}
        spec = ["--bus", f"virtual:{bench.channel}"]

        async def shell(*argv: str, then_s: float) -> None:
            _observe(observer, seen)
            seen.clear()
            assert main([*argv, *spec]) == 0
            await bench.run_for(then_s)
            _observe(observer, seen)

        low = int(DtcId.SENSOR_RANGE_LOW)
        await shell("fault", "inject", "SENSOR_SHORT_GND", then_s=0.3)
        assert any(d["Dtc_Index"] == low and d["Dtc_Confirmed"] for d in seen["ECU_Dtc"])
        assert seen["ECU_Status"][-1]["Status_Mode"] == 4  # SAFE_STATE
        assert seen["HIL_FaultStatus"][-1]["FaultStatus_Active"] == int(FaultId.SENSOR_SHORT_GND)
        await shell("fault", "clear", "SENSOR_SHORT_GND", then_s=0.3)
        assert seen["HIL_FaultStatus"][-1]["FaultStatus_Active"] == 0
        assert seen["ECU_Status"][-1]["Status_DtcConfirmed"] == 1  # a confirmed DTC stays until cleared
        await shell("clear-dtc", "--position", "60", then_s=0.3)
        assert seen["ECU_Status"][-1]["Status_DtcConfirmed"] == 0
        assert seen["ECU_Status"][-1]["Status_Mode"] == 3  # POSITION_CONTROL again
        await shell("autofind", "--position", "60", then_s=0.2)
        assert 2 in {s["Status_Mode"] for s in seen["ECU_Status"]}  # AUTOFIND
        await bench.until_learned(10.0)
        await shell("open-loop", "55", then_s=0.2)
        assert seen["ECU_Status"][-1]["Status_Mode"] == 5 and seen["ECU_Status"][-1]["Status_Duty"] == 55.0
    out = capsys.readouterr().out
    assert "sent HIL_FaultInject inject SENSOR_SHORT_GND: 3 frame(s)" in out
    assert "sent WG_Demand with Demand_Request CLEAR_DTC (position 60 %)" in out


def _until(cond: Callable[[], bool], timeout_s: float, what: str, poll: Callable[[], None]) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        poll()
        if cond():
            return
        time.sleep(0.02)
    pytest.fail(f"no {what} within {timeout_s:g} s")


@pytest.mark.multiproc
@pytest.mark.realtime
def test_send_drives_a_bench_across_processes(loopback_multicast: None, tmp_path: Path) -> None:
    spec = f"udp_multicast:{buses.TEST_GROUP},port=43390"
    log = open(tmp_path / "bench.out", "wb")  # noqa: SIM115
    bench = subprocess.Popen(
        wgbench_argv("bench", "--bus", spec, "--seed", "3", "--fault-injection"), stdout=log, stderr=subprocess.STDOUT
    )
    observer = buses.open_bus(spec)
    seen: dict[str, list[dict[str, float]]] = {}

    def shell(*argv: str) -> None:
        out = subprocess.run(wgbench_argv(*argv, "--bus", spec), capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr

    def poll() -> None:
        _observe(observer, seen)

    def any_status(key: str, value: float) -> Callable[[], bool]:
        return lambda: any(st[key] == value for st in seen.get("ECU_Status", []))

    # each check: some frame after the command (a host stall can confirm FEEDBACK_E2E again at any time)
    try:
        _until(lambda: "ECU_Status" in seen and "HIL_FaultStatus" in seen, 30.0, "bench", poll)
        shell("clear-dtc", "--position", "60")
        _until(any_status("Status_Mode", 3), 5.0, "position control", poll)
        seen.clear()
        shell("fault", "inject", "SENSOR_SHORT_GND")
        low = int(DtcId.SENSOR_RANGE_LOW)
        _until(lambda: any(d["Dtc_Index"] == low and d["Dtc_Confirmed"] for d in seen.get("ECU_Dtc", [])), 5.0,
               "SENSOR_RANGE_LOW confirmed", poll)  # fmt: skip
        seen.clear()
        shell("fault", "clear-all")
        active = lambda: any(f["FaultStatus_Active"] == 0 for f in seen.get("HIL_FaultStatus", []))  # noqa: E731
        _until(active, 5.0, "the fault cleared", poll)
        seen.clear()
        shell("clear-dtc", "--position", "60")
        _until(any_status("Status_DtcConfirmed", 0), 5.0, "DTCs cleared", poll)
        # the find runs only outside the safe state, which a stall of this host can bring back (FEEDBACK_E2E,
        # README "Not done yet"): up to three tries of clear-dtc + autofind
        for attempt in range(3):
            seen.clear()
            shell("clear-dtc", "--position", "60")
            shell("autofind", "--position", "60")
            try:
                _until(any_status("Status_Mode", 2), 3.0, "the auto-find", poll)
                break
            except pytest.fail.Exception:
                if attempt == 2:
                    raise
    finally:
        observer.shutdown()
        bench.terminate()
        try:
            bench.wait(10)
        except subprocess.TimeoutExpired:
            bench.kill()
            bench.wait(5)
        log.close()
