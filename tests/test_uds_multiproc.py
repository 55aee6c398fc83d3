"""UDS across processes: emulator and ECU as subprocesses on udp_multicast, udsoncan's Client (threaded can-isotp).

Runs only inside a loopback-only network namespace (see
tests/test_realtime_multiproc.py); timing bounds are gross.
"""

from __future__ import annotations

import statistics
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest
from udsoncan.client import Client
from udsoncan.exceptions import NegativeResponseException, TimeoutException

from dbc.codec import default_codec
from ecu.autofind import LearnState
from ecu.diagnostics import DTC_CODES, DtcId
from emulator.faults import FaultId
from emulator.unit import draw_unit
from harness.buses import factory as buses
from harness.nodes.tester import bus_connection, client_config
from harness.realtime.procs import wgbench_argv
from tests.test_realtime_multiproc import SEED, Procs

pytestmark = [pytest.mark.multiproc, pytest.mark.realtime]


@pytest.fixture
def bus_spec(loopback_multicast: None) -> str:
    return f"udp_multicast:{buses.TEST_GROUP},port={43400 + int(time.time() * 1000) % 500}"


@pytest.fixture
def ecu(tmp_path: Path, bus_spec: str) -> Iterator[Procs]:
    procs = Procs(tmp_path)
    procs.start("emulator", "emulator", "--bus", bus_spec, "--seed", str(SEED), "--fault-injection")
    procs.start("ecu", "ecu", "--bus", bus_spec, "--seed", str(SEED))
    yield procs
    procs.stop_all()


def nrc(call: Callable[[], Any]) -> int | None:
    try:
        call()
    except NegativeResponseException as err:
        return int(err.response.code)
    return None


def wait_for_ecu(client: Client, procs: Procs, timeout_s: float = 30.0) -> None:
    """Until the ECU process answers a TesterPresent (it needs a moment to start)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            client.tester_present()
            break
        except TimeoutException:
            assert time.monotonic() < deadline, procs.output("ecu")
    # the answers to the TesterPresents that timed out while the ECU started may still be on their
    # way: let them arrive and drop them, or the next request would read one as its response
    time.sleep(1.0)
    client.conn.empty_rxqueue()


def test_udsoncan_client_across_processes_with_a_10_hz_tester(ecu: Procs, bus_spec: str) -> None:
    bus = buses.open_bus(bus_spec)
    notifier = can.Notifier(bus, [], timeout=0.05)
    try:
        with Client(bus_connection(bus, notifier), config=client_config(p2_timeout=0.5)) as client:
            wait_for_ecu(client, ecu)
            ids = client.read_data_by_identifier([0xF188, 0xF1A0]).service_data.values
            assert ids[0xF188] == "WGBECU01" and ids[0xF1A0].startswith("EOL-")
            assert nrc(lambda: client.write_data_by_identifier(0x0120, 2.0)) == 0x7F
            client.change_session(3)
            seed = client.request_seed(1).service_data.seed
            assert nrc(lambda: client.send_key(2, bytes(b ^ 0x5A for b in seed))) == 0x35
            client.unlock_security_access(1)
            client.write_data_by_identifier(0x0120, 1.75)
            assert client.read_data_by_identifier(0x0120).service_data.values[0x0120] == pytest.approx(1.75)
            # the end-stop auto-find as a routine: 0x78 pending while it runs, then the learned stops.  A loaded
            # host's scheduling gap can still put the ECU into a safe state (the E2E window of the feedback),
            # where the find is refused (0x22) or ends FAILED: clear the DTCs and try again, within a bound
            attempts, record, deadline = 0, b"", time.monotonic() + 60.0
            while time.monotonic() < deadline:
                attempts += 1
                client.clear_dtc(0xFFFFFF)
                time.sleep(0.1)
                refused = nrc(lambda: client.start_routine(0xFF00))
                if refused is None:
                    record = client.get_routine_result(0xFF00).service_data.routine_status_record
                    if record[0] == int(LearnState.DONE):
                        break
                time.sleep(0.5)
            assert record[:1] == bytes([int(LearnState.DONE)]), f"no successful find in {attempts} attempts"
            print(f"\nauto-find routine across processes: done after {attempts} attempt(s)")
            v_closed, v_open = int.from_bytes(record[1:3], "big") * 1e-4, int.from_bytes(record[3:5], "big") * 1e-4
            unit_closed, unit_open = draw_unit(SEED).stop_voltages()
            assert v_closed == pytest.approx(unit_closed, abs=0.02) and v_open == pytest.approx(unit_open, abs=0.02)
            assert client.get_routine_result(0xFF00).service_data.routine_status_record == record
            client.clear_dtc(0xFFFFFF)
            # the fault matrix's sensor open, injected by a HIL_FaultInject frame (E2E-protected, the only sender)
            codec = default_codec()
            fid, data = codec.encode(
                "HIL_FaultInject",
                {
                    "Fault_Action": 1,
                    "Fault_Id": int(FaultId.SENSOR_OPEN),
                    "Fault_Mode": 0,
                    "Fault_Param": 0.0,
                    "Fault_Duration": 0,
                },
                0,
            )
            bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            low = DTC_CODES[DtcId.SENSOR_RANGE_LOW]
            deadline = time.monotonic() + 10.0
            while True:
                statuses = {
                    d.id: d.status.get_byte_as_int() for d in client.get_dtc_by_status_mask(0xFF).service_data.dtcs
                }
                if statuses.get(low, 0) & 0x08 or time.monotonic() > deadline:
                    break
                time.sleep(0.1)
            assert statuses.get(low, 0) & 0x09 == 0x09, statuses  # test failed and confirmed
            snap = client.get_dtc_snapshot_by_dtc_number(low, record_number=1).service_data.dtcs[0]
            frozen = {s.did: s.data for s in snap.snapshots}
            assert 0.0 <= frozen[0x0113] < 0.1  # the sensor voltage when it was confirmed: open circuit
            client.clear_dtc(0xFFFFFF)
            client.change_session(1)
            dtcs = client.get_dtc_by_status_mask(0xFF).service_data.dtcs  # no demand, no faults: maybe none
            assert all(0 <= d.status.get_byte_as_int() <= 0xFF for d in dtcs)
            time.sleep(1.5)  # the ECU's recent window (1000 ticks) without requests
            quiet = client.read_data_by_identifier(0x0103).service_data.values[0x0103]
            # a tester polling at 10 Hz for 3 s: live values and the ECU's own loop statistics
            p99s, t_next = [], time.monotonic()
            for _ in range(30):
                values = client.read_data_by_identifier([0x0101, 0x0103]).service_data.values
                p99s.append(values[0x0103]["p99_s"])
                t_next += 0.1
                time.sleep(max(0.0, t_next - time.monotonic()))
            loop = values[0x0103]
    finally:
        notifier.stop()
        bus.shutdown()
    print(f"\nECU loop, 1.5 s without requests: p99 {quiet['p99_s'] * 1e3:.3f} ms")
    print(
        f"ECU loop with a 10 Hz UDS tester: p99 {statistics.median(p99s) * 1e3:.3f} ms (median of 30 reads), "
        f"max {loop['max_s'] * 1e3:.3f} ms, late ticks {loop['late']}"
    )
    assert max(p99s) < 0.005  # gross: a shared machine; the ECU ticks at 1 kHz
    out = subprocess.run(
        wgbench_argv("uds", "read", "software-number", "--bus", bus_spec), capture_output=True, timeout=60, text=True
    )
    assert out.returncode == 0 and "WGBECU01" in out.stdout, out.stdout + out.stderr
    out = subprocess.run(wgbench_argv("uds", "dtcs", "--bus", bus_spec), capture_output=True, timeout=60, text=True)
    assert out.returncode == 0 and "DTC(s) with status" in out.stdout, out.stdout + out.stderr
    assert ecu.procs["ecu"].poll() is None
