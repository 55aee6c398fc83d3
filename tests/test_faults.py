"""Fault injection end to end in simulated time: the fault matrix, refusal, DTC frames, no false DTCs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ecu.diagnostics import CONFIRMED, DtcId
from ecu.monitors import Reaction
from emulator.faults import FaultId
from harness.experiments.faultmatrix import CASES, FaultCase, run_case
from harness.sim import SimBench


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_fault_matrix(case: FaultCase) -> None:
    r = run_case(case, seed=1)
    assert r.passed, r.checks
    if case.expected is not None:
        assert math.isfinite(r.detected_s) and r.detected_s >= r.injected_s
    if case.reaction in (Reaction.DRIVE_OPEN, Reaction.DEENERGISE) and case.can_open:
        assert math.isfinite(r.open_s)  # the valve did reach >= 95 % open


@pytest.mark.asyncio
async def test_injection_is_refused_unless_the_emulator_allows_it() -> None:
    async with SimBench(seed=1, start_pct=50.0, fault_injection=False) as bench:
        bench.demand(50.0)
        await bench.run_for(0.2)
        bench.vehicle.inject(int(FaultId.SENSOR_SHORT_GND))
        await bench.run_for(0.3)
        assert bench.emulator.faults.refused == 1 and not bench.emulator.faults.active
        _, refused = bench.trace.signal("FaultStatus_Refused")
        _, enabled = bench.trace.signal("FaultStatus_Enabled")
        assert refused[-1] == 1 and enabled[-1] == 0  # reported on the bus
        assert not bench.ecu.app.monitors.any_active  # nothing happened to the valve or the ECU
        _, y = bench.trace.window("Truth_Position", 0.3, 0.5)
        assert abs(y.mean() - 50.0) < 1.0


@pytest.mark.asyncio
async def test_dtc_frames_carry_the_iso_status_and_clear_on_request() -> None:
    async with SimBench(seed=2, start_pct=50.0, fault_injection=True) as bench:
        bench.demand(50.0)
        await bench.run_for(0.3)
        bench.vehicle.inject(int(FaultId.SENSOR_SHORT_SUPPLY), duration_s=0.2)
        await bench.run_for(0.6)
        _, v = bench.trace.message("ECU_Dtc")
        rows = v["Dtc_Index"] == int(DtcId.SENSOR_RANGE_HIGH)
        assert v["Dtc_Confirmed"][rows].max() == 1 and v["Dtc_WarningIndicator"][rows].max() == 1
        assert v["Dtc_Code"][rows][0] == 0x246317
        # healed after the 0.2 s fault: testFailed off, confirmed kept (history), control resumed
        dtc = bench.ecu.app.monitors.dtcs[DtcId.SENSOR_RANGE_HIGH]
        assert not dtc.failed and dtc.status & CONFIRMED
        _, mode = bench.trace.window("Status_Mode", 0.85, 0.9)
        assert set(mode) == {3.0}  # POSITION_CONTROL again
        bench.vehicle.send_request(2)  # CLEAR_DTC
        await bench.run_for(0.05)
        assert not bench.ecu.app.monitors.any_confirmed
        _, confirmed = bench.trace.window("Status_DtcConfirmed", bench.now - 0.02, bench.now)
        assert confirmed.size and not confirmed.any()


@pytest.mark.slow
@pytest.mark.asyncio
@pytest.mark.parametrize(("rpm", "throttle"), [(1500.0, 15.0), (2400.0, 25.0), (3000.0, 25.0), (4500.0, 60.0)])
async def test_no_false_dtc_in_15_minutes_of_nominal_running(rpm: float, throttle: float) -> None:
    """4 x 15 min = 1 h of simulated running: sensor noise, pulsations, steps every 2 s, no DTC at all."""
    rng = np.random.default_rng(int(rpm))
    async with SimBench(seed=3, start_pct=50.0, engine_rpm=rpm, throttle_pct=throttle, keep_frames=False) as bench:
        monitors = bench.ecu.app.monitors
        for _ in range(450):
            bench.demand(float(rng.uniform(5.0, 95.0)))
            await bench.run_for(2.0)
            assert not any(d.status & CONFIRMED for d in monitors.dtcs.values()), [
                d.id.name for d in monitors.dtcs.values() if d.status & CONFIRMED
            ]
        assert bench.now == pytest.approx(900.0, abs=0.01)
        assert bench.nodes["ecu"].port.stats.counters("WG_Feedback").errors == 0


@pytest.mark.asyncio
async def test_babbling_node_at_full_bus_rate_is_counted_and_control_goes_on() -> None:
    """ID 0x001 flooded at about 500 kbit/s for 8-byte frames (4 per ms): counted, queues stay short, memory flat."""
    import tracemalloc

    async with SimBench(seed=1, start_pct=50.0, fault_injection=True, keep_frames=False) as bench:
        bench.demand(50.0)
        await bench.run_for(0.5)
        bench.vehicle.inject(int(FaultId.BABBLING_NODE), param=4.0)
        await bench.run_for(0.5)
        tracemalloc.start()
        try:
            before = tracemalloc.get_traced_memory()[0]
            for k in range(4):
                bench.demand(30.0 if k % 2 else 70.0)
                await bench.run_for(0.5)
            grown = tracemalloc.get_traced_memory()[0] - before
        finally:
            tracemalloc.stop()
        stats = bench.nodes["ecu"].port.stats
        assert stats.unknown_id == pytest.approx(4 * 2500, rel=0.01)  # every flood frame seen and counted
        assert stats.dropped_overflow == 0
        # what waits for a node is at most what one of its periods brings (the harness polls every 10 ms)
        assert all(len(b._queue) < 120 for b in bench._buses)  # type: ignore[attr-defined]
        assert grown < 200_000  # bytes over 2 s and 8000 flood frames: nothing piles up
        assert not bench.ecu.app.monitors.any_active
        # still controlling: the last step (to 30 %) was followed
        assert abs(bench.ecu.app.position_pct - 30.0) < 1.0


@pytest.mark.asyncio
async def test_the_actuator_de_energises_itself_when_commands_stop() -> None:
    """No WG_Command for 50 ms: the emulator's output stage goes off, it says so, the spring opens the valve."""
    async with SimBench(seed=1, start_pct=60.0) as bench:
        bench.demand(60.0)
        await bench.run_for(0.5)

        class Silent:  # the ECU falls silent: it still reads the bus, it sends nothing
            name, period_s, rx, tx = "ecu", 0.001, bench.ecu.rx, bench.ecu.tx

            def step(self, *args: object) -> list[tuple[int, bytes]]:
                return []

        bench.nodes["ecu"].step = Silent()
        t_stop = bench.now
        await bench.run_for(1.5)
        t, timeout = bench.trace.signal("Feedback_CommandTimeout")
        t_flag = float(t[np.argmax(timeout == 1)])
        assert timeout.max() == 1 and 0.05 <= t_flag - t_stop <= 0.053  # 50 ms, to a period
        _, applied = bench.trace.window("Truth_AppliedDuty", t_flag + 0.03, bench.now)
        assert set(applied) == {50.0}  # de-energised: no drive
        _, y = bench.trace.window("Truth_Position", bench.now - 0.1, bench.now)
        assert y.max() < 5.0  # the return spring and the exhaust force opened it
