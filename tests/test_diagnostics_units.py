"""DTC debouncing and status bits, the E2E state machine, the monitors and the fault injector, on their own."""

from __future__ import annotations

import inspect
import itertools
import random

import pytest

from dbc import E2EStatus, Receiver, default_codec
from ecu.diagnostics import (
    CONFIRMED,
    FAILED_SINCE_CLEAR,
    PENDING,
    STATUS_AFTER_CLEAR,
    TEST_FAILED,
    WARNING_INDICATOR,
    Dtc,
    DtcId,
    E2EState,
    E2EStateMachine,
)
from ecu.monitors import Inputs, Monitors, Reaction
from emulator.faults import FaultAction, FaultId, FaultInjector, FaultMode

CODEC = default_codec()


def test_dtc_debounce_confirmation_healing_and_clear() -> None:
    dtc = Dtc(DtcId.SENSOR_RANGE_LOW, fail_after=10, heal_after=5)
    assert dtc.status == STATUS_AFTER_CLEAR
    for k in range(9):
        dtc.report(k * 1e-3, True)
    assert not dtc.failed  # 9 failing samples: still debouncing
    dtc.report(9e-3, True)
    assert dtc.failed and dtc.confirmed and dtc.status & PENDING and dtc.status & WARNING_INDICATOR
    assert dtc.confirmed_t == pytest.approx(9e-3) and dtc.occurrences == 1
    for k in range(4):
        dtc.report(0.02 + k * 1e-3, False)
    assert dtc.failed  # 4 passes: not healed yet
    dtc.report(0.03, False)
    assert not dtc.failed and not dtc.status & WARNING_INDICATOR
    assert dtc.status & CONFIRMED and dtc.status & FAILED_SINCE_CLEAR  # history stays until cleared
    dtc.report(0.04, None)  # not run: nothing changes
    assert not dtc.failed
    dtc.clear()
    assert dtc.status == STATUS_AFTER_CLEAR and dtc.occurrences == 0


def test_intermittent_failure_below_the_debounce_never_qualifies() -> None:
    dtc = Dtc(DtcId.SENSOR_RANGE_HIGH, fail_after=10, heal_after=5)
    for k, failed in enumerate(itertools.islice(itertools.cycle([True] * 9 + [False]), 1000)):
        dtc.report(k * 1e-3, failed)
    assert dtc.status & TEST_FAILED == 0 and not dtc.confirmed


def test_e2e_state_machine_walks_nodata_init_valid_invalid() -> None:
    sm = E2EStateMachine(window=10, min_ok_init=3, max_error_init=1, min_ok_valid=5, max_error_valid=2)
    assert sm.check(False) is E2EState.NODATA  # nothing received yet
    assert sm.check(True) is E2EState.INIT
    sm.check(True)
    assert sm.check(True) is E2EState.VALID
    for _ in range(7):
        sm.check(True)
    sm.check(False)
    assert sm.check(False) is E2EState.VALID  # two errors in the window are tolerated
    assert sm.check(False) is E2EState.INVALID
    for _ in range(7):
        state = sm.check(True)
    assert state is E2EState.INVALID  # three errors still in the window of ten
    assert sm.check(True) is E2EState.VALID  # recovered once the window is clean enough


def test_e2e_state_machine_never_leaves_valid_on_a_clean_stream() -> None:
    sm = E2EStateMachine()
    states = [sm.check(True) for _ in range(100)]
    assert states[:2] == [E2EState.INIT, E2EState.INIT]
    assert set(states[2:]) == {E2EState.VALID}


def _e2e_reference(
    checks: list[bool], window: int, min_ok_init: int, max_error_init: int, min_ok_valid: int, max_error_valid: int
) -> list[E2EState]:
    """The state machine's definition, counting the whole window at every check."""
    hist: list[bool] = []
    state = E2EState.NODATA
    out = []
    for ok in checks:
        if state is not E2EState.NODATA or ok:
            hist = [*hist, ok][-window:]
            oks, errors = sum(hist), len(hist) - sum(hist)
            if state in (E2EState.NODATA, E2EState.INIT):
                state = (
                    E2EState.INVALID
                    if errors > max_error_init
                    else E2EState.VALID
                    if oks >= min_ok_init
                    else E2EState.INIT
                )
            elif errors <= max_error_valid and (oks >= min_ok_valid or len(hist) < window):
                state = E2EState.VALID
            else:
                state = E2EState.INVALID
        out.append(state)
    return out


@pytest.mark.parametrize("seed", range(20))
def test_e2e_state_machine_agrees_with_counting_the_window(seed: int) -> None:
    rng = random.Random(seed)
    window = rng.choice([1, 2, 5, 10, 16])
    limits = (
        min(rng.randrange(1, 6), window),
        rng.randrange(0, 3),
        rng.randrange(1, window + 1),
        rng.randrange(0, window),
    )
    error_rate = rng.choice([0.0, 0.05, 0.2, 0.5, 0.9])
    checks = [rng.random() >= error_rate for _ in range(2000)]
    sm = E2EStateMachine(window, *limits)
    assert [sm.check(ok) for ok in checks] == _e2e_reference(checks, window, *limits)


def _inputs(**kw: object) -> Inputs:
    base = dict(
        voltage_v=2.5,
        feedback_fresh=True,
        e2e_state=E2EState.VALID,
        engine_fresh=True,
        engine_expected=True,
        controlling=True,
        demand_pct=50.0,
        position_pct=50.0,
        duty_pct=50.0,
        motor_fault=False,
        overtemp=False,
        learn_failed=False,
    )
    base.update(kw)
    return Inputs(**base)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("actuator", "inputs", "dtc", "reaction"),
    [
        ("electric", dict(voltage_v=0.05), DtcId.SENSOR_RANGE_LOW, Reaction.DRIVE_OPEN),
        ("electric", dict(voltage_v=4.95), DtcId.SENSOR_RANGE_HIGH, Reaction.DRIVE_OPEN),
        ("electric", dict(feedback_fresh=False), DtcId.FEEDBACK_TIMEOUT, Reaction.DRIVE_OPEN),
        ("electric", dict(e2e_state=E2EState.INVALID), DtcId.FEEDBACK_E2E, Reaction.DRIVE_OPEN),
        ("electric", dict(position_pct=80.0), DtcId.POSITION_PLAUSIBILITY, Reaction.DEENERGISE),
        ("electric", dict(motor_fault=True), DtcId.ACTUATOR_FAULT, Reaction.DEENERGISE),
        ("electric", dict(overtemp=True), DtcId.ACTUATOR_OVERTEMP, Reaction.DEENERGISE),
        ("electric", dict(engine_fresh=False), DtcId.ENGINE_SPEED_LOST, Reaction.NONE),
        ("electric", dict(learn_failed=True), DtcId.ENDSTOP_LEARN_FAILED, Reaction.BOOST_LIMIT),
        ("vacuum", dict(position_pct=80.0, demand_pct=20.0, duty_pct=0.0), DtcId.VACUUM_LOW, Reaction.BOOST_LIMIT),
        ("vacuum", dict(motor_fault=True), DtcId.ACTUATOR_FAULT, Reaction.DRIVE_OPEN),
    ],
)
def test_each_monitor_sets_its_dtc_and_reaction(
    actuator: str, inputs: dict[str, object], dtc: DtcId, reaction: Reaction
) -> None:
    mon = Monitors(actuator)
    for k in range(400):
        mon.sample(k * 1e-3, _inputs())
    assert not mon.any_active and mon.reaction is Reaction.NONE
    samples = 2500 if actuator == "vacuum" else 400  # the vacuum plausibility debounce is 2 s
    for k in range(400, 400 + samples):
        got = mon.sample(k * 1e-3, _inputs(**inputs))
    failed = {i for i, d in mon.dtcs.items() if d.failed}
    assert failed == {dtc}
    assert got is reaction
    mon.clear()
    assert not mon.any_confirmed


def _random_inputs(rng: random.Random) -> Inputs:
    # mostly a healthy sample, each monitor's failing side now and then, in runs
    # long enough to debounce and to heal
    def rare(p: float = 0.02) -> bool:
        return rng.random() < p

    return Inputs(
        voltage_v=None if rare(0.005) else rng.choice([2.5, 2.5, 2.5, 0.1, 4.9, 0.2, 4.8, float("nan")]),
        feedback_fresh=not rare(),
        e2e_state=rng.choice([E2EState.VALID] * 20 + list(E2EState)),
        engine_fresh=not rare(),
        engine_expected=not rare(0.01),
        controlling=not rare(0.05),
        demand_pct=50.0,
        position_pct=rng.choice([50.0, 50.0, 50.0, 50.0, 45.0, 65.0, 60.0, 40.0]),
        duty_pct=rng.choice([50.0, 50.0, 3.0, 5.0]),
        motor_fault=rare(),
        overtemp=rare(),
        learn_failed=rare(),
        feedback_overdue=rare(),
        loop_gap_s=rng.choice([0.001] * 40 + [0.0, 0.0049, 0.006, 0.03, 0.06]),
    )


# Inputs' fields, in the order Monitors.sample_values takes them as arguments
INPUT_FIELDS = tuple(inspect.signature(Inputs).parameters)


@pytest.mark.parametrize(("actuator", "seed"), [("electric", 1), ("electric", 2), ("vacuum", 3)])
def test_sample_values_matches_sample(actuator: str, seed: int) -> None:
    """The 1 kHz entry point (with its shortcut while all is well) against the full evaluation."""
    rng = random.Random(seed)
    ref, fast = Monitors(actuator), Monitors(actuator)
    k = 0
    for _ in range(300):  # runs of one input, so debounce counts and heal counts are reached
        x = _random_inputs(rng) if rng.random() < 0.5 else _inputs()
        if rng.random() < 0.01:
            ref.clear()
            fast.clear()
        for _ in range(rng.choice([1, 5, 20, 60, 400])):
            t = k * 1e-3
            k += 1
            assert fast.sample_values(t, *[getattr(x, name) for name in INPUT_FIELDS]) is ref.sample(t, x)
            assert [d.id for d in fast.changed] == [d.id for d in ref.changed]
            fast.changed.clear()
            ref.changed.clear()
            for i, d in ref.dtcs.items():
                f = fast.dtcs[i]
                assert (f.status, f.occurrences, f.confirmed_t) == (d.status, d.occurrences, d.confirmed_t)


def test_injection_is_refused_unless_enabled() -> None:
    off = FaultInjector(enabled=False, rng=random.Random(0))
    assert not off.request(0.0, FaultAction.INJECT, FaultId.SENSOR_OPEN, FaultMode.VALUE, 0.0, 0.0)
    assert off.refused == 1 and not off.active
    assert off.sensor_voltage(0.0, 2.5) == 2.5
    on = FaultInjector(enabled=True, rng=random.Random(0))
    assert not on.request(0.0, FaultAction.INJECT, 99, FaultMode.VALUE, 0.0, 0.0)  # unknown id
    assert on.rejected == 1
    assert on.request(0.0, FaultAction.INJECT, FaultId.SENSOR_SHORT_SUPPLY, FaultMode.VALUE, 0.0, 0.05)
    assert on.sensor_voltage(0.01, 2.5) == 5.0
    on.expire(0.06)
    assert on.sensor_voltage(0.06, 2.5) == 2.5  # the duration ran out


@pytest.mark.parametrize(
    ("fault", "mode", "param", "expected"),
    [
        (FaultId.SENSOR_OPEN, FaultMode.VALUE, 0.0, 0.05),
        (FaultId.SENSOR_SHORT_GND, FaultMode.VALUE, 0.0, 0.0),
        (FaultId.SENSOR_OFFSET, FaultMode.OFFSET, 0.3, 2.8),
        (FaultId.SENSOR_DRIFT, FaultMode.VALUE, 0.5, 2.5 + 0.5 * 2.0),
        (FaultId.SENSOR_STUCK, FaultMode.VALUE, 1.7, 1.7),
    ],
)
def test_electrical_faults(fault: FaultId, mode: FaultMode, param: float, expected: float) -> None:
    inj = FaultInjector(enabled=True, rng=random.Random(0))
    inj.request(1.0, FaultAction.INJECT, fault, mode, param, 0.0)
    assert inj.sensor_voltage(3.0, 2.5) == pytest.approx(expected)


def _feedback(counter: int) -> bytes:
    values = dict.fromkeys(
        ["Feedback_OverTemp", "Feedback_MotorFault", "Feedback_CommandTimeout", "Feedback_SupplyLow"], 0
    ) | {"Feedback_SensorVoltage": 2.5, "Feedback_MotorCurrent": 0.0, "Feedback_Temperature": 60}
    return CODEC.encode("WG_Feedback", values, counter)[1]


@pytest.mark.parametrize(
    ("fault", "mode", "param", "statuses"),
    [
        (FaultId.FEEDBACK_REPEAT, FaultMode.VALUE, 0.0, {E2EStatus.OK, E2EStatus.REPEATED}),  # first one passes
        (FaultId.COUNTER_FROZEN, FaultMode.FREEZE, 0.0, {E2EStatus.OK, E2EStatus.REPEATED}),
        (FaultId.COUNTER_FROZEN, FaultMode.RANDOM, 0.0, {E2EStatus.OK, E2EStatus.REPEATED, E2EStatus.WRONG_SEQUENCE}),
        (FaultId.CRC_CORRUPT, FaultMode.OFFSET, 1.0, {E2EStatus.WRONG_CRC}),
        (FaultId.CRC_CORRUPT, FaultMode.RANDOM, 0.0, {E2EStatus.WRONG_CRC}),
        (FaultId.WRONG_LENGTH, FaultMode.VALUE, 4.0, {E2EStatus.WRONG_LENGTH}),
    ],
)
def test_bus_faults_are_what_the_receiver_sees(
    fault: FaultId, mode: FaultMode, param: float, statuses: set[E2EStatus]
) -> None:
    spec = CODEC.spec("WG_Feedback")
    inj = FaultInjector(enabled=True, rng=random.Random(3))
    rx = Receiver(CODEC, ("WG_Feedback",))
    rx.decode(spec.frame_id, _feedback(0))
    inj.request(0.0, FaultAction.INJECT, fault, mode, param, 0.0)
    seen = set()
    for k in range(1, 200):
        for fid, data in inj.transmit(k * 1e-3, "WG_Feedback", spec.frame_id, _feedback(k % 16), spec.data_id):
            seen.add(rx.decode(fid, data).status)
    assert seen <= statuses and seen & (statuses - {E2EStatus.OK})


def test_drop_delay_and_engine_speed_loss() -> None:
    spec = CODEC.spec("WG_Feedback")
    inj = FaultInjector(enabled=True, rng=random.Random(1))
    inj.request(0.0, FaultAction.INJECT, FaultId.FEEDBACK_DROP, FaultMode.RANDOM, 0.25, 0.0)
    sent = sum(
        len(list(inj.transmit(k * 1e-3, "WG_Feedback", spec.frame_id, _feedback(k % 16), spec.data_id)))
        for k in range(4000)
    )
    assert sent == pytest.approx(3000, abs=100)  # a quarter dropped (seeded)
    inj.request(0.0, FaultAction.CLEAR_ALL, 0, 0, 0.0, 0.0)
    inj.request(0.0, FaultAction.INJECT, FaultId.FEEDBACK_DELAY, FaultMode.VALUE, 0.005, 0.0)
    times = []
    for k in range(20):
        for _ in inj.transmit(k * 1e-3, "WG_Feedback", spec.frame_id, _feedback(k % 16), spec.data_id):
            times.append(k)
    assert times[0] == 5 and len(times) == 15  # everything 5 ms late
    assert not inj.suppress("ENG_Status")
    inj.request(0.0, FaultAction.INJECT, FaultId.ENGINE_SPEED_LOST, FaultMode.VALUE, 0.0, 0.0)
    assert inj.suppress("ENG_Status") and not inj.suppress("WG_Feedback")


def test_a_failure_reported_unconfirmed_is_pending_until_confirmed() -> None:
    """A monitor debouncing in time: testFailed and pending first, confirmed (and the warning bit) only later."""
    dtc = Dtc(DtcId.FEEDBACK_TIMEOUT, fail_after=1, heal_after=3)
    dtc.report(0.0, True, confirm=False)
    assert dtc.failed and dtc.status & PENDING and not dtc.confirmed and not dtc.failed_confirmed
    assert not dtc.status & WARNING_INDICATOR and dtc.confirmed_t is None and dtc.occurrences == 1
    for k in range(3):
        dtc.report(0.001 * (k + 1), False)
    assert not dtc.failed and dtc.status & PENDING and not dtc.confirmed  # healed: it never confirmed
    dtc.report(0.01, True, confirm=False)
    dtc.report(0.02, True, confirm=True)
    assert dtc.failed_confirmed and dtc.confirmed and dtc.confirmed_t == pytest.approx(0.02)
    assert dtc.occurrences == 2  # one per qualified failure, not per confirmation
    for k in range(3):
        dtc.report(0.03 + 0.001 * k, False)
    dtc.report(0.04, True, confirm=False)  # confirmed once before; this failure is pending again
    assert dtc.failed and dtc.confirmed and not dtc.failed_confirmed


def test_no_new_data_stays_out_of_the_e2e_window() -> None:
    """A stall (no frames), then a catch-up burst with consecutive counters: VALID throughout."""
    sm = E2EStateMachine()
    for _ in range(20):
        sm.check(True)
    for _ in range(15):
        assert sm.no_new_data() is E2EState.VALID
    assert sm.no_new_data_run == 15 and sm.no_new_data_checks == 15
    for _ in range(15):
        assert sm.check(True) is E2EState.VALID
    assert sm.no_new_data_run == 0
    for _ in range(3):  # whereas three broken frames in ten are INVALID at once
        state = sm.check(False)
    assert state is E2EState.INVALID


def test_feedback_overdue_is_pending_with_a_recoverable_reaction_then_confirmed() -> None:
    mon = Monitors("electric")
    for k in range(100):
        mon.sample(k * 1e-3, _inputs())
    got = mon.sample(0.1, _inputs(feedback_overdue=True))  # no feedback for 5 ms: pending, boost limited
    d = mon.dtcs[DtcId.FEEDBACK_TIMEOUT]
    assert d.failed and not d.confirmed and got is Reaction.BOOST_LIMIT
    for k in range(60):  # feedback back: heals, never confirmed
        got = mon.sample(0.101 + k * 1e-3, _inputs())
    assert not d.failed and not d.confirmed and got is Reaction.NONE
    mon.sample(0.2, _inputs(feedback_overdue=True))
    got = mon.sample(0.215, _inputs(feedback_overdue=True, feedback_fresh=False))  # the timeout: confirmed
    assert d.failed_confirmed and got is Reaction.DRIVE_OPEN


@pytest.mark.parametrize(
    ("gap_s", "status"),
    [(0.001, None), (0.005, None), (0.0051, "pending"), (0.05, "pending"), (0.0501, "confirmed"), (0.2, "confirmed")],
)
def test_the_watchdog_tells_a_late_step_from_a_stall(gap_s: float, status: str | None) -> None:
    """Up to 5 ms between samples is nothing; up to 50 ms a pending ECU_WATCHDOG; beyond, confirmed; never more
    than a boost-limit request."""
    mon = Monitors("electric")
    for k in range(100):
        mon.sample(k * 1e-3, _inputs(loop_gap_s=1e-3))
    got = mon.sample(0.1 + gap_s, _inputs(loop_gap_s=gap_s))
    d = mon.dtcs[DtcId.ECU_WATCHDOG]
    assert {None: not d.failed, "pending": d.failed and not d.confirmed, "confirmed": d.failed_confirmed}[status]
    assert got is (Reaction.NONE if status is None else Reaction.BOOST_LIMIT)
