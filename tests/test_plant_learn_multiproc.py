"""The plant learning across processes: the ECU learns its motor in real time, the fit beside its loop.

Emulator and ECU as subprocesses on udp_multicast, the request sent by ``wgbench plant-learn`` (a
WG_Demand burst), the result read by udsoncan's Client (DID 0x0130).  Runs only inside a
loopback-only network namespace (see tests/test_realtime_multiproc.py), with make test-soak;
timing bounds are gross.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest
from udsoncan.client import Client

from emulator.unit import draw_unit
from harness.buses import factory as buses
from harness.nodes.tester import bus_connection, client_config
from harness.realtime.procs import wgbench_argv
from tests.test_realtime_multiproc import SEED, Procs
from tests.test_uds_multiproc import wait_for_ecu

# with the soaks (make test-soak, CI): its processes' start and the learning take 9-27 s on the bus worker,
# the critical path of make test
pytestmark = [pytest.mark.multiproc, pytest.mark.realtime, pytest.mark.soak]

LEARNED = 2  # DID 0x0130 state


@pytest.fixture
def bus_spec(loopback_multicast: None) -> str:
    return f"udp_multicast:{buses.TEST_GROUP},port={43900 + int(time.time() * 1000) % 90}"


@pytest.fixture
def ecu(tmp_path: Path, bus_spec: str) -> Iterator[Procs]:
    procs = Procs(tmp_path)
    procs.start("emulator", "emulator", "--bus", bus_spec, "--seed", str(SEED))
    procs.start("ecu", "ecu", "--bus", bus_spec, "--seed", str(SEED))
    yield procs
    procs.stop_all()


def test_the_ecu_learns_its_motor_in_real_time(ecu: Procs, bus_spec: str) -> None:
    """The engine is stopped first (HIL_EngineCmd), as at the end of the line; with it running (the
    emulator's 2400 rpm, 25 % throttle) the ECU
    learned K from 9 % low to 18 % high on this unit in ten runs with the engine running (simulated: +7.5 %).  A
    host's scheduling gap can end a learning in a safe state: retried within a bound."""
    bus = buses.open_bus(bus_spec)
    notifier = can.Notifier(bus, [], timeout=0.05)
    try:
        with Client(bus_connection(bus, notifier), config=client_config(p2_timeout=0.5)) as client:
            wait_for_ecu(client, ecu)
            assert client.read_data_by_identifier(0x0130).service_data.values[0x0130]["state"] == 0
            time.sleep(1.1)  # the ECU's recent window (1000 ticks) before the learning
            before = client.read_data_by_identifier(0x0103).service_data.values[0x0103]
            attempts, plant, deadline = 0, {}, time.monotonic() + 60.0
            while time.monotonic() < deadline:
                attempts += 1
                client.clear_dtc(0xFFFFFF)
                # as at the end of the line: the engine stopped (its exhaust force and pulsation bias the fit)
                stop = ("send", "HIL_EngineCmd", "EngineCmd_Speed=0", "EngineCmd_Throttle=0", "--repeat", "3")
                stopped = subprocess.run(wgbench_argv(*stop, "--bus", bus_spec), capture_output=True, text=True)
                assert stopped.returncode == 0, stopped.stdout + stopped.stderr
                time.sleep(0.5)
                sent = subprocess.run(wgbench_argv("plant-learn", "--bus", bus_spec), capture_output=True, text=True)
                assert sent.returncode == 0, sent.stdout + sent.stderr
                t0 = time.monotonic()
                while time.monotonic() - t0 < 15.0:
                    time.sleep(0.5)
                    plant = client.read_data_by_identifier(0x0130).service_data.values[0x0130]
                    if plant["state"] not in (1,) and time.monotonic() - t0 > 1.0:
                        break
                if plant.get("state") == LEARNED:
                    break
            loop = client.read_data_by_identifier(0x0103).service_data.values[0x0103]
    finally:
        notifier.stop()
        bus.shutdown()
    assert plant.get("state") == LEARNED, (attempts, plant, ecu.output("ecu"))
    unit = draw_unit(SEED)
    K = unit.electric.K_motor * 100.0 / (unit.theta_closed - unit.theta_open)
    print(
        f"\nplant learned across processes after {attempts} attempt(s): |K| {plant['K_motor_abs']:.2f} "
        f"(truth {K:.2f}), T {plant['T_motor_ms']:.1f} ms, dead time {plant['L_motor_ms']:.1f} ms, "
        f"fit {plant['fit_pct']:.1f} %; ECU loop lateness over the last second p99 {loop['p99_s'] * 1e3:.2f} ms "
        f"(before the learning {before['p99_s'] * 1e3:.2f} ms), max since start {loop['max_s'] * 1e3:.2f} ms "
        f"(before {before['max_s'] * 1e3:.2f} ms), late ticks {loop['late']} (before {before['late']})"
    )
    assert abs(plant["K_motor_abs"] / K - 1.0) < 0.2
    assert 10.0 < plant["T_motor_ms"] < 60.0 and 12.0 < plant["L_motor_ms"] < 30.0
    assert plant["fit_pct"] > 80.0
