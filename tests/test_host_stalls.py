"""Host stalls against real faults, in simulated time: what a busy host does is no fault, a lost feedback is.

A stall is the host not running a node (:meth:`harness.sim.SimBench.stall`: its ticks do not happen,
what is sent to it queues, it resumes with the deadlines in between skipped, as a stalled process
does), or WG_Feedback held back and then released in one burst with consecutive counters (the
emulator's feedback delay with a duration).  Up to 15 ms: at most a pending DTC, never a confirmed
one, never the safe state.  A feedback that stops is confirmed at the 20 ms timeout; an ECU that
stalls 200 ms files its own DTC (ECU_WATCHDOG) and keeps controlling.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ecu.app import EcuConfig, Mode
from ecu.diagnostics import DiagnosticLimits, DtcId
from emulator.faults import FaultId
from harness.sim import SimBench

SAFE_STATE = int(Mode.SAFE_STATE)
T_STALL = 0.5


async def _stalled(kind: str, seconds: float, after_s: float = 0.5) -> SimBench:
    """A bench holding 60 %, stalled at 0.5 s in the way ``kind`` says, run ``after_s`` more."""
    bench = SimBench(seed=1, start_pct=60.0, fault_injection=True)
    async with bench:
        bench.demand(60.0)
        await bench.run_for(T_STALL)
        if kind == "hold":
            # held far longer than the fault lasts: what was held goes out together when it ends
            bench.vehicle.inject(int(FaultId.FEEDBACK_DELAY), param=1.0, duration_s=seconds)
        else:
            bench.stall(kind, seconds)
        await bench.run_for(after_s)
    return bench


def _confirmed(bench: SimBench) -> set[str]:
    return {d.id.name for d in bench.ecu.app.monitors.dtcs.values() if d.confirmed}


def _safe_state_seen(bench: SimBench) -> bool:
    t, mode = bench.trace.signal("Status_Mode")
    return bool((mode[t >= T_STALL] == SAFE_STATE).any())


@pytest.mark.asyncio
@pytest.mark.parametrize("ms", [5, 10, 15])
@pytest.mark.parametrize("kind", ["emulator", "ecu", "hold"])
async def test_a_host_stall_up_to_15_ms_confirms_nothing_and_keeps_control(kind: str, ms: int) -> None:
    bench = await _stalled(kind, ms / 1000)
    assert _confirmed(bench) == set()
    assert not _safe_state_seen(bench)
    _, y = bench.trace.window("Truth_Position", T_STALL, bench.now)
    assert np.abs(y - 60.0).max() < 2.0  # the valve held its position throughout
    e2e = bench.nodes["ecu"].port.stats.counters("WG_Feedback")
    assert e2e.errors == 0  # a burst with consecutive counters is nothing wrong


@pytest.mark.asyncio
async def test_a_15_ms_emulator_stall_leaves_a_pending_feedback_timeout() -> None:
    """The gap is seen (pending, the boost-limit request while it lasts) and heals; it never confirms."""
    bench = await _stalled("emulator", 0.015)
    d = bench.ecu.app.monitors.dtcs[DtcId.FEEDBACK_TIMEOUT]
    assert d.occurrences == 1 and not d.confirmed and not d.failed  # pending once, healed
    t, boost = bench.trace.signal("Status_BoostLimitRequest")
    requested = t[boost == 1]
    assert requested.size and requested.min() > T_STALL and requested.max() < T_STALL + 0.015 + 0.06


@pytest.mark.asyncio
async def test_a_25_ms_emulator_stall_is_a_lost_feedback() -> None:
    """The stall tests can fail: past the 20 ms timeout the same stall is confirmed and the valve is driven open."""
    bench = await _stalled("emulator", 0.025)
    assert _confirmed(bench) == {"FEEDBACK_TIMEOUT"}
    assert _safe_state_seen(bench)


@pytest.mark.asyncio
async def test_a_feedback_that_stops_is_pending_at_5_ms_and_confirmed_at_the_20_ms_timeout() -> None:
    async with SimBench(seed=1, start_pct=60.0, fault_injection=True) as bench:
        bench.demand(60.0)
        await bench.run_for(T_STALL)
        bench.vehicle.inject(int(FaultId.FEEDBACK_DROP), param=1.0)
        await bench.run_for(0.1)
        t_fb, _ = bench.trace.signal("Feedback_SensorVoltage")
        last = float(t_fb[-1])  # the last feedback the ECU got
        t, v = bench.trace.message("ECU_Dtc")
        rows = v["Dtc_Index"] == int(DtcId.FEEDBACK_TIMEOUT)
        pending = float(t[rows & (v["Dtc_Pending"] == 1)][0]) - last
        confirmed = float(t[rows & (v["Dtc_Confirmed"] == 1)][0]) - last
        assert 0.005 < pending <= 0.0065  # the first sample more than 5 ms after it
        assert 0.020 < confirmed <= 0.0215  # and the first more than 20 ms after it: within the 23 ms bound
        t_c, c = bench.trace.message("WG_Command")
        safe = float(t_c[(t_c > last) & (np.abs(c["Command_Duty"] - bench.ecu.app.safe_open_duty_pct) < 0.01)][0])
        assert safe - last == pytest.approx(confirmed, abs=1e-6)  # the safe state with the confirmation


@pytest.mark.asyncio
async def test_an_ecu_stalled_200_ms_files_its_watchdog_dtc_and_keeps_controlling() -> None:
    bench = await _stalled("ecu", 0.2, after_s=1.0)
    d = bench.ecu.app.monitors.dtcs[DtcId.ECU_WATCHDOG]
    assert _confirmed(bench) == {"ECU_WATCHDOG"}
    assert d.confirmed_t == pytest.approx(T_STALL + 0.2, abs=0.0011)  # at the first step after the stall
    assert not _safe_state_seen(bench)
    _, v = bench.trace.message("ECU_Dtc")
    rows = (v["Dtc_Index"] == int(DtcId.ECU_WATCHDOG)) & (v["Dtc_Confirmed"] == 1)
    assert v["Dtc_Code"][rows][0] == 0x060647  # P0606-47
    _, boost = bench.trace.window("Status_BoostLimitRequest", T_STALL + 0.2, T_STALL + 0.25)
    assert boost.max() == 1  # the reaction: boost limited while it heals
    assert bench.nodes["ecu"].loop_stats.max_s == pytest.approx(0.2, abs=0.0011)  # the resumed tick's lateness
    _, y = bench.trace.window("Truth_Position", bench.now - 0.2, bench.now)
    assert np.abs(y - 60.0).max() < 1.0  # back in control


@pytest.mark.asyncio
async def test_a_stall_is_refused_for_a_node_the_bench_does_not_have() -> None:
    from dbc.errors import ConfigError

    async with SimBench(seed=1) as bench:
        with pytest.raises(ConfigError, match="no node 'engine'"):
            bench.stall("engine", 0.01)
        with pytest.raises(ConfigError, match=">= 0"):
            bench.stall("ecu", float("nan"))


def test_a_periodic_message_is_due_once_per_multiple_crossed() -> None:
    from dbc.step import due

    assert [k for k in range(-1, 35) if due(k - 1, k, 10)] == [0, 10, 20, 30]  # on time: k % 10 == 0
    assert due(499, 515, 10) and not due(515, 516, 10)  # a late tick past 510 sends it, once
    assert not due(501, 509, 10) and due(-1, 0, 100)


@pytest.mark.asyncio
async def test_a_node_resuming_from_a_stall_sends_its_10_ms_messages_at_once() -> None:
    """A 35 ms ECU stall from 0.5 s: ECU_Status comes again at 0.535 s, not at the next multiple (0.540 s)."""
    bench = await _stalled("ecu", 0.035, after_s=0.1)
    t, _ = bench.trace.signal("Status_Mode")
    assert float(np.diff(t).max()) == pytest.approx(0.035, abs=1e-6)


@pytest.mark.asyncio
@pytest.mark.parametrize("credit", [True, False], ids=["credited", "without-credit"])
async def test_a_stall_of_the_whole_host_is_the_watchdogs_not_a_lost_feedback(credit: bool) -> None:
    """Emulator and ECU stalled 30 ms at once, the emulator resuming a tick after the ECU: the ECU's
    own stall is not held against its feedback timeout, so nothing confirms; only the watchdog is pending.
    An ECU that does not notice its stall (watchdog off) takes the same stall for a lost feedback."""
    cfg = None if credit else EcuConfig(limits=replace(DiagnosticLimits(), watchdog_pending_s=1.0, watchdog_s=2.0))
    async with SimBench(seed=1, start_pct=60.0, ecu_config=cfg) as bench:
        bench.demand(60.0)
        await bench.run_for(T_STALL)
        bench.stall("ecu", 0.030)
        bench.stall("emulator", 0.031)
        await bench.run_for(0.5)
        monitors = bench.ecu.app.monitors
        if not credit:
            assert _confirmed(bench) == {"FEEDBACK_TIMEOUT"} and _safe_state_seen(bench)
            return
        assert _confirmed(bench) == set() and not _safe_state_seen(bench)
        assert monitors.dtcs[DtcId.ECU_WATCHDOG].occurrences == 1
        assert monitors.dtcs[DtcId.FEEDBACK_TIMEOUT].occurrences == 0


@pytest.mark.asyncio
async def test_after_its_own_stall_the_ecu_still_confirms_a_feedback_that_stays_away() -> None:
    """The credit covers the ECU's own stall, no more: a feedback lost meanwhile is confirmed 20 ms of the
    ECU's running time after the last frame."""
    async with SimBench(seed=1, start_pct=60.0, fault_injection=True) as bench:
        bench.demand(60.0)
        await bench.run_for(T_STALL)
        bench.vehicle.inject(int(FaultId.FEEDBACK_DROP), param=1.0)
        await bench.run_for(0.002)
        bench.stall("ecu", 0.030)
        await bench.run_for(0.2)
        d = bench.ecu.app.monitors.dtcs[DtcId.FEEDBACK_TIMEOUT]
        assert d.confirmed and d.confirmed_t is not None
        t_fb, _ = bench.trace.signal("Feedback_SensorVoltage")
        running = d.confirmed_t - float(t_fb[-1]) - 0.029  # less the 30 ms stall but its own period
        assert 0.020 < running <= 0.0215
        assert _safe_state_seen(bench)
