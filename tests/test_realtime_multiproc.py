"""The real-time bench across processes: emulator and ECU as subprocesses on udp_multicast.

These run only inside a loopback-only network namespace (the udp_multicast
group must route via ``lo``; see docs/realtime.md and .ci/run) and skip with
the reason otherwise.  Every subprocess is stopped and waited for in a
fixture finaliser; every await is bounded; timing bounds are gross.
"""

from __future__ import annotations

import asyncio
import itertools
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from dbc.codec import DBC_PATH, default_codec
from dbc.e2e import E2EStatus
from ecu.diagnostics import DtcId
from emulator.faults import FaultId
from emulator.unit import draw_unit
from harness.buses import factory as buses
from harness.nodes import wiring
from harness.realtime.procs import wgbench_argv
from harness.runtime.rtclock import RealtimeClock

pytestmark = [pytest.mark.multiproc, pytest.mark.realtime]

_ports = itertools.count(43300)
SEED = 3


class Procs:
    """Subprocesses of one test, all stopped and reaped by the fixture."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, *args: str) -> subprocess.Popen[bytes]:
        out = open(self.tmp / f"{name}.out", "wb")  # noqa: SIM115  (closed with the process)
        proc = subprocess.Popen(wgbench_argv(*args), stdout=out, stderr=subprocess.STDOUT)
        out.close()
        self.procs[name] = proc
        return proc

    def output(self, name: str) -> str:
        return (self.tmp / f"{name}.out").read_text()

    def stop_all(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.procs.values():
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


@pytest.fixture
def bus_spec(loopback_multicast: None) -> str:
    return f"udp_multicast:{buses.TEST_GROUP},port={next(_ports)}"


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Procs]:
    p = Procs(tmp_path)
    yield p
    p.stop_all()


@pytest.fixture
def nodes(procs: Procs, bus_spec: str) -> Procs:
    """Emulator and ECU of unit SEED running on ``bus_spec``."""
    procs.start("emulator", "emulator", "--bus", bus_spec, "--seed", str(SEED))
    procs.start("ecu", "ecu", "--bus", bus_spec, "--seed", str(SEED))
    return procs


class Feedback:
    """WG_Feedback as this test decodes it: (rx time, position %) via the unit's EOL stop voltages."""

    def __init__(self, seed: int) -> None:
        self.codec = default_codec()
        self.fid = self.codec.spec("WG_Feedback").frame_id
        self.v_closed, self.v_open = draw_unit(seed).stop_voltages()
        self.samples: list[tuple[float, float]] = []
        self.seen: set[str] = set()

    def on_message(self, msg: can.Message) -> None:
        spec = self.codec.by_id.get(msg.arbitration_id)
        if spec is not None:
            self.seen.add(spec.name)
        if msg.arbitration_id != self.fid:
            return
        decoded = self.codec.decode(msg.arbitration_id, msg.data)
        if decoded.status is E2EStatus.OK:
            v = decoded.signals["Feedback_SensorVoltage"]
            self.samples.append((msg.timestamp, 100.0 * (self.v_open - v) / (self.v_open - self.v_closed)))

    def settled_after(self, t0: float, demand: float, window: int = 20, tol: float = 2.0) -> float | None:
        """Seconds from ``t0`` until ``window`` successive samples lie within ``tol`` of ``demand``."""
        run = 0
        for t, y in self.samples:
            if t < t0:
                continue
            run = run + 1 if abs(y - demand) <= tol else 0
            if run >= window:
                return t - t0
        return None


async def _until(predicate: object, timeout_s: float, what: str) -> None:
    try:
        async with asyncio.timeout(timeout_s):
            while not predicate():  # type: ignore[operator]
                await asyncio.sleep(0.02)
    except TimeoutError:
        pytest.fail(f"no {what} within {timeout_s} s")


@pytest.mark.asyncio
async def test_step_80_then_25_across_processes(nodes: Procs, bus_spec: str) -> None:
    feedback = Feedback(SEED)
    bus = buses.open_bus(bus_spec)
    clock = RealtimeClock()
    codec = default_codec()
    vehicle = wiring.vehicle_step(codec)
    try:
        async with wiring.node_for(vehicle, clock, bus, codec, realtime=True, tap=feedback.on_message):
            await _until(lambda: {"WG_Feedback", "ECU_Status"} <= feedback.seen, 30.0, "emulator and ECU frames")
            for demand in (80.0, 25.0):
                t0 = time.time()  # udp_multicast stamps frames with the wall clock
                vehicle.set_demand(demand)
                await _until(lambda d=demand, t=t0: feedback.settled_after(t, d) is not None, 5.0, f"{demand} %")
                took = feedback.settled_after(t0, demand)
                assert took is not None and took < 1.0, f"{demand} %: settled within 2 % after {took} s"
    finally:
        bus.shutdown()
    assert nodes.procs["emulator"].poll() is None and nodes.procs["ecu"].poll() is None


def _frames_by_name(path: Path) -> dict[str, list[can.Message]]:
    codec = default_codec()
    out: dict[str, list[can.Message]] = {}
    with can.LogReader(str(path)) as reader:
        for msg in reader:
            spec = codec.by_id.get(msg.arbitration_id)
            out.setdefault(spec.name if spec else "?", []).append(msg)
    return out


def test_sigterm_stops_bench_children_and_the_recording_is_complete(procs: Procs, bus_spec: str, tmp_path: Path):
    log = tmp_path / "bench.log"
    bench = procs.start("bench", "bench", "--bus", bus_spec, "--seed", "2")
    rec = procs.start("record", "record", str(log), "--bus", bus_spec)
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 200_000):
        time.sleep(0.1)  # both nodes up for ~1.5 s: ~2.6 frames/ms, ~50 bytes a line
    assert log.stat().st_size >= 200_000, procs.output("bench")
    t_stop = time.time()
    bench.send_signal(signal.SIGTERM)
    rec.send_signal(signal.SIGTERM)
    start = time.monotonic()
    assert bench.wait(5) == 0, procs.output("bench")
    assert time.monotonic() - start < 2.0
    assert rec.wait(5) == 0, procs.output("record")
    out = procs.output("bench")
    pids = {m[0]: int(m[1]) for m in re.findall(r"started (\w+) \(pid (\d+)\)", out)}
    assert set(pids) == {"emulator", "ecu"}
    for name, pid in pids.items():
        assert f"{name} (pid {pid}) exited with code 0" in out
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)  # gone, and reaped by the supervisor
    frames = _frames_by_name(log)
    last = max(m.timestamp for msgs in frames.values() for m in msgs)
    assert abs(last - t_stop) < 0.05
    # complete: the 1 kHz feedback's alive counters run without a gap
    counters = [m.data[1] & 0x0F for m in frames["WG_Feedback"]]
    assert len(counters) > 1000
    assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters))
    assert "?" not in frames

    # cantools' own decoder names every signal of every recorded message
    with log.open("rb") as stdin:
        decoded = subprocess.run(
            [sys.executable, "-m", "cantools", "decode", str(DBC_PATH)],
            stdin=stdin,
            capture_output=True,
            timeout=120,
            check=True,
        ).stdout.decode()
    codec = default_codec()
    for name in frames:
        assert f"{name}(" in decoded, name
        for sig in codec.spec(name).message.signals:
            assert f"{sig.name}:" in decoded, sig.name


def test_a_child_that_dies_is_reported_and_the_others_stopped(procs: Procs, bus_spec: str) -> None:
    bench = procs.start("bench", "bench", "--bus", bus_spec, "--actuator", "no-such-actuator")
    assert bench.wait(30) == 1
    out = procs.output("bench")
    assert re.search(r"(emulator|ecu) exited on its own with code 1", out), out
    assert "unknown actuator 'no-such-actuator'" in out
    assert "Traceback" not in out


def test_monitor_record_and_status_on_running_nodes(nodes: Procs, bus_spec: str, tmp_path: Path) -> None:
    feedback = Feedback(SEED)
    bus = buses.open_bus(bus_spec)
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not {"WG_Feedback", "ECU_LoopStats"} <= feedback.seen:
            msg = bus.recv(0.05)
            if msg is not None:
                feedback.on_message(msg)
    finally:
        bus.shutdown()
    logs = [tmp_path / f"short{suffix}" for suffix in (".log", ".asc", ".blf")]
    profile = tmp_path / "profile.csv"
    profile.write_text("# time_s, demand_pct, rpm\n0.0, 60, 2400\n0.3, 40\n")
    # seven processes start at once on two cores: give the status listener time for a 100 ms frame
    listeners = [("monitor", "--duration", "1.0"), ("status", "--duration", "2.0")]
    listeners += [("record", str(log), "--duration", "1.0") for log in logs]
    listeners += [("demand", "--profile", str(profile), "--hold", "0.7")]
    run = {
        f"{cmd}{i}": nodes.start(f"{cmd}{i}", cmd, *rest, "--bus", bus_spec) for i, (cmd, *rest) in enumerate(listeners)
    }
    codes = {name: proc.wait(60) for name, proc in run.items()}
    assert set(codes.values()) == {0}, {name: nodes.output(name) for name in run}
    table = nodes.output("monitor0")
    codec = default_codec()
    for name in ("WG_Command", "WG_Feedback", "ENG_Status", "ECU_Status", "ECU_LoopStats", "ACT_LoopStats"):
        assert f"{name} (0x{codec.spec(name).frame_id:03X})" in table
        for sig in codec.spec(name).message.signals:
            assert sig.name in table
    # enums by their value-table names; the latest state itself may be caught just after a host stall
    assert re.search(r"Status_FeedbackE2E\s+(NODATA \(0\)|INIT \(1\)|VALID \(2\)|INVALID \(3\))", table), table
    status = nodes.output("status1")
    assert re.search(r"ecu: lateness p50 [\d.]+ ms", status) and re.search(r"emulator: lateness p50", status), status
    # the profile was played to its last step, with the ECU in position control
    assert re.search(r"last ECU_Status: mode 3, .*\(demand 40 %\)", nodes.output("demand5")), nodes.output("demand5")
    for log in logs:  # ~1 s of the 1 kHz feedback in each format, read back by python-can
        frames = _frames_by_name(log)
        assert 500 < len(frames["WG_Feedback"]) < 1500, log
        # the ECU's feedback supervision is VALID in most status frames of the second (a stall of the
        # VM makes it INVALID for the next 10 ms window; a broken E2E would make it never VALID)
        states = [codec.decode(m.arbitration_id, m.data).signals["Status_FeedbackE2E"] for m in frames["ECU_Status"]]
        assert len(states) > 50 and states.count(2) > 0.5 * len(states), (log, states)


@pytest.mark.asyncio
async def test_sensor_open_fault_across_processes(procs: Procs, bus_spec: str) -> None:
    """A sensor-open fault requested from this process: confirmed DTC in ECU_Status, and the valve goes open."""
    procs.start("emulator", "emulator", "--bus", bus_spec, "--seed", str(SEED), "--fault-injection")
    procs.start("ecu", "ecu", "--bus", bus_spec, "--seed", str(SEED))
    codec = default_codec()
    seen: dict[str, list[dict[str, float]]] = {}

    def collect(msg: can.Message) -> None:
        decoded = codec.decode(msg.arbitration_id, msg.data)
        if decoded.status is E2EStatus.OK and decoded.name in ("ECU_Status", "ECU_Dtc", "HIL_Truth"):
            seen.setdefault(decoded.name, []).append(dict(decoded.signals))

    bus = buses.open_bus(bus_spec)
    vehicle = wiring.vehicle_step(codec)
    try:
        async with wiring.node_for(vehicle, RealtimeClock(), bus, codec, realtime=True, tap=collect):
            await _until(lambda: len(seen.get("HIL_Truth", [])) > 5 and "ECU_Status" in seen, 30.0, "the nodes")
            vehicle.set_demand(60.0)
            await _until(lambda: abs(seen["HIL_Truth"][-1]["Truth_Position"] - 60.0) < 2.0, 5.0, "60 %")
            # a start-up stall of a loaded machine can legitimately time the feedback out: start clean
            vehicle.send_request(2)  # CLEAR_DTC
            await _until(lambda: seen["ECU_Status"][-1]["Status_DtcConfirmed"] == 0, 5.0, "cleared DTCs")
            seen["ECU_Dtc"] = []
            vehicle.inject(int(FaultId.SENSOR_OPEN))
            low = int(DtcId.SENSOR_RANGE_LOW)
            await _until(
                lambda: any(d["Dtc_Index"] == low and d["Dtc_Confirmed"] for d in seen["ECU_Dtc"]),
                5.0,
                "SENSOR_RANGE_LOW confirmed",
            )
            await _until(lambda: seen["ECU_Status"][-1]["Status_DtcConfirmed"] == 1, 1.0, "it in ECU_Status")
            status = seen["ECU_Status"][-1]
            assert status["Status_Mode"] == 4 and status["Status_BoostLimitRequest"] == 1  # SAFE_STATE
            await _until(lambda: seen["HIL_Truth"][-1]["Truth_Position"] <= 5.0, 5.0, "the valve open")
    finally:
        bus.shutdown()
    assert procs.procs["emulator"].poll() is None and procs.procs["ecu"].poll() is None


def test_perf_realtime_repeats_and_summarises(bus_spec: str) -> None:
    """The benchmark command end to end (figures not judged: wall-clock timing is the host's)."""
    out = subprocess.run(
        wgbench_argv("perf", "--realtime", "--bus", bus_spec, "--seconds", "1", "--repeat", "2"),
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert text.count("--- run ") == 2 and text.count("real-time bench: emulator + ECU processes") == 2
    summary = text[text.index("over 2 runs of") :]
    rows = re.findall(r"^  (.+?)\s+([\d.]+) \[([\d.]+), ([\d.]+)\]\s+(\d)/2$", summary, re.M)
    keys = [r[0] for r in rows]
    assert keys == [f"{n} {f}" for n in ("emulator", "ecu") for f in ("p99 ms", "late %", "cpu %")] + ["frames lost"]
    for _key, median, low, high, meets in rows:
        assert float(low) <= float(median) <= float(high)
        assert 0 <= int(meets) <= 2
