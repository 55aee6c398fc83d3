"""Fault injection end to end in simulated time: the fault matrix, refusal, DTC frames, no false DTCs."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ecu.app import EcuConfig
from ecu.diagnostics import CONFIRMED, DiagnosticLimits, DtcId
from ecu.monitors import Reaction
from emulator.faults import FaultId
from emulator.sensor import g
from harness.experiments.faultcases import check_names
from harness.experiments.faultmatrix import CASES, FaultCase, run_case
from harness.sim import SimBench

SENSOR_RANGE = (DtcId.SENSOR_RANGE_LOW, DtcId.SENSOR_RANGE_HIGH)


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_fault_matrix(case: FaultCase) -> None:
    r = run_case(case, seed=1)
    assert r.passed, r.checks
    assert tuple(r.checks) == check_names(case)  # what the row's scenario file bounds, in its order
    if case.expected is not None:
        assert math.isfinite(r.detected_s) and r.detected_s >= r.injected_s
        assert case.min_s - 1e-6 <= r.latency_s <= case.bound_s + 0.001
    if case.expected in SENSOR_RANGE:
        # confirmed on the 10th out-of-range sample, not before: 9 ms at least, 20 ms at most
        assert 0.009 - 1e-6 <= r.latency_s <= 0.020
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
@pytest.mark.soak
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
        # still controlling: the last step (to 30 %) was followed by the valve itself (the emulator's truth,
        # what HIL_Truth carries; this bench keeps no frames), held for 0.2 s more of flooding
        truth = []
        for _ in range(20):
            await bench.run_for(0.01)
            truth.append(bench.emulator.actuator.position_pct)
        assert max(abs(p - 30.0) for p in truth) < 1.0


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


@pytest.mark.parametrize(("debounce", "failed"), [(3, "not before debounce"), (30, "within bound")])
def test_the_fault_bounds_fail_a_debounce_too_short_or_too_long(debounce: int, failed: str) -> None:
    """A sensor short confirmed after 3 samples is too early, after 30 too late: both fail the matrix."""
    case = next(c for c in CASES if c.fault is FaultId.SENSOR_SHORT_GND)
    cfg = EcuConfig(limits=replace(DiagnosticLimits(), sensor_debounce=debounce))
    r = run_case(case, seed=1, ecu_config=cfg)
    assert not r.passed and [k for k, ok in r.checks.items() if not ok] == [failed]


@pytest.mark.asyncio
async def test_a_fractional_fault_parameter_reaches_the_emulator_exactly() -> None:
    """HIL_FaultInject's Fault_Param (0.01 per bit): a 0.37 V sensor offset is applied as 0.37 V, so a
    x10 scale error in the DBC (3.7 V or 0.037 V) cannot pass."""
    async with SimBench(seed=1, start_pct=50.0, fault_injection=True) as bench:
        bench.demand(50.0)
        await bench.run_for(0.3)
        bench.vehicle.inject(int(FaultId.SENSOR_OFFSET), param=0.37)
        await bench.run_for(0.2)
        active = bench.emulator.faults.active[FaultId.SENSOR_OFFSET]
        assert active.param == pytest.approx(0.37, abs=1e-9)
        _, sent = bench.trace.signal("Fault_Param")
        assert sent.tolist() == pytest.approx([0.37], abs=1e-9)
        # and the voltage on WG_Feedback is the truth's plus exactly that (noise 1.5 mV, ADC step 1.2 mV)
        t_v, volts = bench.trace.window("Feedback_SensorVoltage", bench.now - 0.1, bench.now)
        t_y, y = bench.trace.signal("Truth_Position")
        truth_v = np.array([g(float(p), bench.unit.sensor) for p in np.interp(t_v, t_y, y)])
        assert float(np.mean(volts - truth_v)) == pytest.approx(0.37, abs=0.005)


def test_the_host_stall_rows_and_the_lost_feedback_fail_a_timeout_too_short() -> None:
    """A 10 ms feedback timeout: the 15 ms emulator stall is then confirmed and driven open, and a lost
    feedback is confirmed before the 19 ms the matrix allows; an ECU whose watchdog waits 0.5 s misses
    the 200 ms stall."""
    by_name = {c.name: c for c in CASES}
    short = EcuConfig(feedback_timeout_s=0.01)
    r = run_case(by_name["emulator stalled 15 ms"], seed=1, ecu_config=short)
    assert [k for k, ok in r.checks.items() if not ok] == ["no confirmed DTC", "no safe state"]
    r = run_case(by_name["feedback lost"], seed=1, ecu_config=short)
    assert [k for k, ok in r.checks.items() if not ok] == ["not before debounce"]
    lax = EcuConfig(limits=replace(DiagnosticLimits(), watchdog_s=0.5))
    r = run_case(by_name["ECU stalled 200 ms"], seed=1, ecu_config=lax)
    assert not r.checks["detected"]


@pytest.mark.parametrize("seed", [2, 6])
def test_a_drifting_sensor_drives_the_valve_open_even_where_the_loop_ran_away_with_it(seed: int) -> None:
    """On these units the drift's false reading ran the loop away from the demand for long enough that
    the plausibility counter would confirm a few samples before the range DTC (debounced over 10): then
    the ECU de-energised (POSITION_PLAUSIBILITY) instead of driving open.  The plausibility test now
    pauses from the range test's first failing sample."""
    case = next(c for c in CASES if c.name.startswith("sensor drift"))
    result = run_case(case, seed=seed)
    assert result.checks["safe state"] and result.passed, result.checks
    assert result.safe_s == pytest.approx(result.detected_s)  # DRIVE_OPEN at SENSOR_RANGE_HIGH's confirmation


@pytest.mark.parametrize(("samples", "failed"), [(1985, "not before debounce"), (2030, "within bound")])
def test_the_vacuum_loss_bound_fails_a_monitor_15_samples_short_or_30_long(samples: int, failed: str) -> None:
    """The vacuum rows' bound allows the status period the judge reads the start from, no more: a
    monitor 30 samples slower than its 2000 fails it, one 15 samples quicker fails the lower bound."""
    case = next(c for c in CASES if c.name == "vacuum leak")
    cfg = EcuConfig(actuator="vacuum", limits=replace(DiagnosticLimits(), plausibility_samples_vacuum=samples))
    r = run_case(case, seed=1, ecu_config=cfg)
    assert not r.passed and [k for k, ok in r.checks.items() if not ok] == [failed], (r.checks, r.latency_s)
