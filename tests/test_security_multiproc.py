"""Masquerade across processes: a forging process on udp_multicast next to emulator, ECU and a demand.

Runs only inside a loopback-only network namespace (as tests/test_realtime_multiproc.py) and skips
otherwise.  The forger answers every WG_Command of the ECU at once with a forged one: valid CRC, the
next alive counter, PWM 0 % (the electric valve's closing direction).  Bounds are gross (wall clock).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from dbc.codec import default_codec
from ecu.app import Mode
from ecu.diagnostics import DtcId
from harness.buses import factory as buses
from tests.test_realtime_multiproc import Procs

pytestmark = [pytest.mark.multiproc, pytest.mark.realtime]

SEED = 3
_port = iter(range(43900, 44000))

FORGER = r"""
import json, sys, time
import can
from dbc.codec import default_codec
from harness.buses.factory import open_bus
spec, seconds = sys.argv[1], float(sys.argv[2])
codec = default_codec()
fid = codec.frame_id("WG_Command")
bus = open_bus(spec)
sent, first, end = 0, None, time.monotonic() + seconds
while time.monotonic() < end:
    try:
        msg = bus.recv(0.01)
    except can.CanError:
        continue
    if msg is None or msg.arbitration_id != fid:
        continue
    counter = (msg.data[1] + 1) & 0x0F
    _, data = codec.encode("WG_Command", {"Command_Mode": 1, "Command_Duty": 0.0}, counter)
    bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    first = first if first is not None else time.monotonic()
    sent += 1
bus.shutdown()
print(json.dumps({"sent": sent, "first": first}))
"""


class Listener:
    """The test's own view of the bus: the latest value of a few signals."""

    def __init__(self, spec: str) -> None:
        self.bus = buses.open_bus(spec)
        self.codec = default_codec()
        self.latest: dict[str, float] = {}
        self.intrusion_dtc_t: float | None = None

    def run(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                msg = self.bus.recv(0.02)
            except can.CanError:
                continue
            if msg is None:
                continue
            decoded = self.codec.decode(msg.arbitration_id, msg.data, secured=True)
            if decoded.name in ("HIL_Truth", "ECU_Status", "HIL_FaultStatus") and decoded.status.usable:
                self.latest.update(decoded.signals)
            elif decoded.name == "ECU_Dtc" and decoded.status.usable:
                sig = decoded.signals
                if sig["Dtc_Index"] == DtcId.COMMAND_INTRUSION and sig["Dtc_Confirmed"] and not self.intrusion_dtc_t:
                    self.intrusion_dtc_t = time.monotonic()

    def close(self) -> None:
        self.bus.shutdown()


def _bench(tmp_path: Path, spec: str, key: Path | None) -> tuple[Procs, dict[str, Path]]:
    procs = Procs(tmp_path)
    keyed = ["--key", str(key)] if key is not None else []
    stats = {name: tmp_path / f"{name}.json" for name in ("emulator", "ecu")}
    for name in ("emulator", "ecu"):
        procs.start(name, name, "--bus", spec, "--seed", str(SEED), *keyed, "--stats-out", str(stats[name]))
    procs.start("demand", "demand", "60", "--bus", spec, "--rpm", "2400", "--duration", "30", *keyed)
    return procs, stats


def _wait_controlling(listener: Listener, procs: Procs) -> None:
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        listener.run(0.2)
        if (
            listener.latest.get("Status_Mode") == Mode.POSITION_CONTROL
            and abs(listener.latest.get("Truth_Position", 0.0) - 60.0) < 2.0
        ):
            return
    pytest.fail(f"no position control: {listener.latest} {procs.output('ecu')} {procs.output('emulator')}")


def _forge(spec: str, seconds: float) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-c", FORGER, spec, str(seconds)], stdout=subprocess.PIPE, text=True)


def test_a_forging_process_is_detected_and_the_valve_opens(loopback_multicast: None, tmp_path: Path) -> None:
    spec = f"udp_multicast:{buses.TEST_GROUP},port={next(_port)}"
    procs, stats = _bench(tmp_path, spec, None)
    listener = Listener(spec)
    try:
        _wait_controlling(listener, procs)
        forger = _forge(spec, 2.0)
        while forger.poll() is None:
            listener.run(0.1)
        forged = json.loads(forger.communicate(10)[0])
        listener.run(2.0)
        assert forged["sent"] > 500, forged
        latest = listener.latest
        assert latest["Status_Intrusion"] == 1 and latest["Status_Mode"] == Mode.SAFE_STATE, latest
        assert latest["FaultStatus_Intrusion"] == 0  # nobody forged the emulator's frames
        assert listener.intrusion_dtc_t is not None and listener.intrusion_dtc_t - forged["first"] < 0.5
        assert latest["Truth_Position"] < 5.0, latest  # open, not closed
        for proc in procs.procs.values():
            assert proc.poll() is None
    finally:
        listener.close()
        procs.stop_all()
    ecu = json.loads(stats["ecu"].read_text())["rx"]["_other"]
    assert ecu["foreign"] >= forged["sent"] - 5, ecu  # each forged frame counted as foreign, not as an echo
    for name in ("emulator", "ecu"):
        assert "Traceback" not in procs.output(name)


def test_with_a_key_a_forging_process_is_rejected_and_control_holds(loopback_multicast: None, tmp_path: Path) -> None:
    spec = f"udp_multicast:{buses.TEST_GROUP},port={next(_port)}"
    key = tmp_path / "bench.key"
    key.write_text("000102030405060708090a0b0c0d0e0f\n")
    procs, stats = _bench(tmp_path, spec, key)
    listener = Listener(spec)
    try:
        _wait_controlling(listener, procs)
        forger = _forge(spec, 2.0)
        while forger.poll() is None:
            listener.run(0.1)
        forged = json.loads(forger.communicate(10)[0])
        listener.run(2.0)
        assert forged["sent"] > 500, forged
        latest = listener.latest
        assert latest["Status_Mode"] == Mode.POSITION_CONTROL, latest
        assert latest["Status_Intrusion"] == 1  # still detected
        assert latest["FaultStatus_AuthFailed"] == 1 and latest["FaultStatus_CommandUntrusted"] == 0
        # control holds (a host stall of the emulator may dip it: the actuator's own 50 ms command timeout)
        deadline = time.monotonic() + 3.0
        while abs(listener.latest["Truth_Position"] - 60.0) >= 2.0 and time.monotonic() < deadline:
            listener.run(0.1)
        assert abs(listener.latest["Truth_Position"] - 60.0) < 2.0, listener.latest
    finally:
        listener.close()
        procs.stop_all()
    emulator = json.loads(stats["emulator"].read_text())["rx"]["WG_Command"]
    assert emulator["auth_failed"] == forged["sent"], emulator  # every forged frame counted and dropped
    assert emulator["repeated"] == 0 and emulator["sequence_errors"] == 0, emulator
    ecu = json.loads(stats["ecu"].read_text())["rx"]
    assert ecu["_other"]["foreign"] == forged["sent"] and ecu["WG_Feedback"]["auth_failed"] == 0, ecu


def test_with_a_key_fault_requests_across_processes_need_their_authenticator(
    loopback_multicast: None, tmp_path: Path
) -> None:
    """Keyed emulator (with fault injection), ECU, demand and ``record --key`` as processes; this process
    sends a bare forged HIL_FaultInject, then a genuine one with its HIL_FaultAuth (this host's clock)."""
    from dbc.secauth import secoc_for
    from dbc.secoc import load_key
    from dbc.values import FaultAction, FaultId
    from harness.nodes.vehicle import AUTH_SLOT

    spec = f"udp_multicast:{buses.TEST_GROUP},port={next(_port)}"
    key = tmp_path / "bench.key"
    key.write_text("000102030405060708090a0b0c0d0e0f\n")
    procs = Procs(tmp_path)
    stats = tmp_path / "emulator.json"
    keyed = ["--bus", spec, "--seed", str(SEED), "--key", str(key)]
    procs.start("emulator", "emulator", *keyed, "--fault-injection", "--stats-out", str(stats))
    procs.start("ecu", "ecu", *keyed)
    procs.start("demand", "demand", "60", "--bus", spec, "--rpm", "2400", "--duration", "60", "--key", str(key))
    procs.start("record", "record", str(tmp_path / "keyed.log"), "--bus", spec, "--key", str(key))
    listener = Listener(spec)
    codec = default_codec()
    inject_id, auth_id = codec.frame_id("HIL_FaultInject"), codec.frame_id("HIL_FaultAuth")
    sender = buses.open_bus(spec)

    def send(fid: int, data: bytes | bytearray) -> None:
        sender.send(can.Message(arbitration_id=fid, data=bytes(data), is_extended_id=False))

    try:
        _wait_controlling(listener, procs)
        offset = {"Fault_Action": int(FaultAction.INJECT), "Fault_Id": int(FaultId.SENSOR_OFFSET), "Fault_Mode": 0,
                  "Fault_Param": 0.05, "Fault_Duration": 0}  # fmt: skip
        send(inject_id, codec.encode("HIL_FaultInject", offset, 0)[1])  # valid CRC, no authenticator
        listener.run(1.0)
        assert listener.latest["FaultStatus_ActiveCount"] == 0, listener.latest
        assert listener.latest["FaultStatus_Refused"] == 1 and listener.latest["FaultStatus_AuthFailed"] == 1
        listener.run(0.2)  # a new sequence after EVENT_RESYNC_S
        secoc = secoc_for(codec, load_key(key))
        _, inject = codec.encode("HIL_FaultInject", offset, 0)
        _, slot = codec.encode("HIL_FaultAuth", AUTH_SLOT, 0)
        now_ms = int(time.monotonic() * 1000.0 + 1e-6)
        send(inject_id, secoc.protect(inject_id, inject, now_ms))
        send(auth_id, secoc.protect(auth_id, slot, now_ms))
        deadline = time.monotonic() + 5.0
        while listener.latest.get("FaultStatus_Active") != FaultId.SENSOR_OFFSET and time.monotonic() < deadline:
            listener.run(0.1)
        assert listener.latest["FaultStatus_Active"] == FaultId.SENSOR_OFFSET, listener.latest
        assert listener.latest["FaultStatus_Accepted"] == 1 and listener.latest["FaultStatus_Refused"] == 1
    finally:
        sender.shutdown()
        listener.close()
        procs.stop_all()
    emulator = json.loads(stats.read_text())["rx"]
    assert emulator["HIL_FaultInject"]["ok"] == 2 and emulator["HIL_FaultInject"]["auth_failed"] == 1, emulator
    assert emulator["HIL_FaultAuth"]["ok"] == 1 and emulator["HIL_FaultAuth"]["auth_failed"] == 0, emulator
    record = procs.output("record").strip().splitlines()
    assert record[-1].startswith("record: MAC check (--key): ") and "HIL_FaultInject 1" in record[-1], record
