"""The fault matrix: every fault injected once in simulated time, detection and safe state judged.

Each case: the bench holds 60 %, the fault is requested over the bus
(HIL_FaultInject) at 0.5 s, for stuck/jammed faults the demand then steps so
the fault can show, and the trace is read for

* injected at: the HIL_FaultInject frame;
* detected at: the first ECU_Dtc frame of the expected DTC with
  confirmedDTC set (ECU_Dtc goes out at once when a status byte changes);
* safe at: the first WG_Command (1 ms) that carries the reaction: output off
  for DEENERGISE, the safe duty for DRIVE_OPEN, or the first ECU_Status with
  the boost-limit request for BOOST_LIMIT;
* open at: the first HIL_Truth with the valve >= 95 % open.

Bounds, per case (:attr:`FaultCase.bound_s`): electrical faults confirmed
within their debounce plus 10 control periods (a drift: counted from the
moment the voltage leaves the valid range); communication faults in the
safe state within their timeout plus 3 frame periods; mechanical faults
confirmed within their debounce plus 10 control periods; and a valve that
can still move at least 95 % open within the travel time after the safe
state (driven open; de-energised, the return spring's travel time).

Lower bounds as well (:attr:`FaultCase.min_s`): a monitor confirms on its
n-th sample, so a DTC before n - 1 periods is a debounce cut short (sensor
range: 10 samples, at least 9 ms; plausibility 300 samples; a lost engine
speed its timeout less one ENG_Status period; a broken WG_Feedback at the
earliest when the next one is due, 2 ms).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ecu.app import EcuConfig
from ecu.diagnostics import DiagnosticLimits, DtcId
from ecu.monitors import Reaction
from emulator.faults import FaultId, FaultMode
from harness.analysis.trace import Trace
from harness.sim import SimBench, run_in_sim_time

T_INJECT_S = 0.5
RUN_AFTER_S = 2.0
PERIOD_S = 0.001
LIMITS = DiagnosticLimits()
ELECTRIC_TRAVEL_S = 0.5  # full stroke at the safe duty, dead time included (measured: ~0.3 s)
SPRING_RETURN_S = 1.5  # de-energised: the return spring and the exhaust open it
TEN_PERIODS_S = 10 * PERIOD_S
ELECTRICAL_S = LIMITS.sensor_debounce * PERIOD_S + TEN_PERIODS_S
FEEDBACK_S = LIMITS.feedback_timeout_s + 3 * PERIOD_S  # WG_Feedback: 1 ms frames
ENGINE_S = LIMITS.engine_timeout_s + 3 * 0.010  # ENG_Status: 10 ms frames
ACTUATOR_FLAG_S = 10 * PERIOD_S + TEN_PERIODS_S  # driver flags are debounced 10 samples
PLAUSIBILITY_S = LIMITS.plausibility_samples * PERIOD_S + TEN_PERIODS_S
VACUUM_PLAUSIBILITY_S = LIMITS.plausibility_samples_vacuum * PERIOD_S + TEN_PERIODS_S
# lower bounds: a monitor confirms on its n-th sample, not before; the first may fall up to a period
# after the injection, so n - 1 periods (a debounce of 10 samples: at least 9 ms)
ELECTRICAL_MIN_S = (LIMITS.sensor_debounce - 1) * PERIOD_S
FEEDBACK_MIN_S = 2 * PERIOD_S  # a missing or broken WG_Feedback is seen at the earliest when the next is due
ENGINE_MIN_S = LIMITS.engine_timeout_s - 0.010  # the timeout, less one ENG_Status period
ACTUATOR_FLAG_MIN_S = 9 * PERIOD_S  # driver flags are debounced 10 samples
PLAUSIBILITY_MIN_S = (LIMITS.plausibility_samples - 1) * PERIOD_S
VACUUM_PLAUSIBILITY_MIN_S = (LIMITS.plausibility_samples_vacuum - 1) * PERIOD_S - 0.010  # start: one status period


@dataclass(frozen=True)
class FaultCase:
    """One row of the matrix."""

    name: str
    fault: FaultId
    family: str  # electrical | mechanical | comms
    expected: DtcId | None
    reaction: Reaction
    mode: FaultMode = FaultMode.VALUE
    param: float = 0.0
    bound_s: float = ELECTRICAL_S
    step_to_pct: float | None = None  # demand after the injection, so that a stuck valve shows
    can_open: bool = True  # whether the valve can physically still open
    actuator: str = "electric"
    # the bound counts from: the injection; the voltage leaving 0.2..4.8 V (a drift); the ECU's tracking
    # error first exceeding its plausibility limit (a fault that develops, like a leaking vacuum tank)
    bound_from: str = "inject"
    run_s: float = RUN_AFTER_S  # how long the bench runs after the injection
    min_s: float = ELECTRICAL_MIN_S  # and not before this: a debounce that is cut short fails too


CASES: tuple[FaultCase, ...] = (
    FaultCase("sensor open circuit", FaultId.SENSOR_OPEN, "electrical", DtcId.SENSOR_RANGE_LOW, Reaction.DRIVE_OPEN),
    FaultCase(
        "sensor short to ground", FaultId.SENSOR_SHORT_GND, "electrical", DtcId.SENSOR_RANGE_LOW, Reaction.DRIVE_OPEN
    ),
    FaultCase(
        "sensor short to supply",
        FaultId.SENSOR_SHORT_SUPPLY,
        "electrical",
        DtcId.SENSOR_RANGE_HIGH,
        Reaction.DRIVE_OPEN,
    ),
    FaultCase(
        "sensor drift 8 V/s",
        FaultId.SENSOR_DRIFT,
        "electrical",
        DtcId.SENSOR_RANGE_HIGH,
        Reaction.DRIVE_OPEN,
        param=8.0,
        bound_from="out_of_range",
    ),
    FaultCase(
        "sensor stuck in range",
        FaultId.SENSOR_STUCK,
        "mechanical",
        DtcId.POSITION_PLAUSIBILITY,
        Reaction.DEENERGISE,
        mode=FaultMode.FREEZE,
        step_to_pct=25.0,
        bound_s=PLAUSIBILITY_S,
        min_s=PLAUSIBILITY_MIN_S,
    ),
    FaultCase(
        "valve jammed",
        FaultId.VALVE_JAMMED,
        "mechanical",
        DtcId.POSITION_PLAUSIBILITY,
        Reaction.DEENERGISE,
        step_to_pct=25.0,
        can_open=False,
        bound_s=PLAUSIBILITY_S,
        min_s=PLAUSIBILITY_MIN_S,
    ),
    FaultCase(
        "motor open circuit",
        FaultId.MOTOR_OPEN,
        "mechanical",
        DtcId.ACTUATOR_FAULT,
        Reaction.DEENERGISE,
        bound_s=ACTUATOR_FLAG_S,
        min_s=ACTUATOR_FLAG_MIN_S,
    ),
    FaultCase(
        "over-temperature",
        FaultId.OVER_TEMPERATURE,
        "mechanical",
        DtcId.ACTUATOR_OVERTEMP,
        Reaction.DEENERGISE,
        bound_s=ACTUATOR_FLAG_S,
        min_s=ACTUATOR_FLAG_MIN_S,
    ),
    FaultCase(
        "feedback lost",
        FaultId.FEEDBACK_DROP,
        "comms",
        DtcId.FEEDBACK_TIMEOUT,
        Reaction.DRIVE_OPEN,
        param=1.0,
        bound_s=FEEDBACK_S,
        min_s=FEEDBACK_MIN_S,
    ),
    FaultCase(
        "feedback replayed",
        FaultId.FEEDBACK_REPEAT,
        "comms",
        DtcId.FEEDBACK_E2E,
        Reaction.DRIVE_OPEN,
        bound_s=FEEDBACK_S,
        min_s=FEEDBACK_MIN_S,
    ),
    FaultCase(
        "counter frozen",
        FaultId.COUNTER_FROZEN,
        "comms",
        DtcId.FEEDBACK_E2E,
        Reaction.DRIVE_OPEN,
        mode=FaultMode.FREEZE,
        bound_s=FEEDBACK_S,
        min_s=FEEDBACK_MIN_S,
    ),
    FaultCase(
        "CRC corrupted",
        FaultId.CRC_CORRUPT,
        "comms",
        DtcId.FEEDBACK_E2E,
        Reaction.DRIVE_OPEN,
        mode=FaultMode.RANDOM,
        bound_s=FEEDBACK_S,
        min_s=FEEDBACK_MIN_S,
    ),
    FaultCase(
        "wrong length",
        FaultId.WRONG_LENGTH,
        "comms",
        DtcId.FEEDBACK_E2E,
        Reaction.DRIVE_OPEN,
        param=4.0,
        bound_s=FEEDBACK_S,
        min_s=FEEDBACK_MIN_S,
    ),
    FaultCase(
        "engine speed lost",
        FaultId.ENGINE_SPEED_LOST,
        "comms",
        DtcId.ENGINE_SPEED_LOST,
        Reaction.NONE,
        bound_s=ENGINE_S,
        min_s=ENGINE_MIN_S,
    ),
    # vacuum wastegate: the valve closes by its spring when vacuum is missing, so a lost vacuum can only be
    # answered by the engine (boost-limit request); an EPC stuck venting holds the valve closed likewise
    FaultCase(
        "vacuum leak",
        FaultId.VACUUM_LEAK,
        "mechanical",
        DtcId.VACUUM_LOW,
        Reaction.BOOST_LIMIT,
        param=300.0,
        step_to_pct=20.0,
        can_open=False,
        actuator="vacuum",
        bound_s=VACUUM_PLAUSIBILITY_S,
        min_s=VACUUM_PLAUSIBILITY_MIN_S,
        bound_from="tracking",
        run_s=5.0,
    ),
    # without a pressure sensor an EPC stuck venting looks exactly like a lost vacuum
    FaultCase(
        "EPC stuck venting",
        FaultId.EPC_STUCK,
        "mechanical",
        DtcId.VACUUM_LOW,
        Reaction.BOOST_LIMIT,
        param=100.0,
        step_to_pct=20.0,
        can_open=False,
        actuator="vacuum",
        bound_s=VACUUM_PLAUSIBILITY_S,
        min_s=VACUUM_PLAUSIBILITY_MIN_S,
        bound_from="tracking",
        run_s=5.0,
    ),
    FaultCase(
        "vacuum sensor open circuit",
        FaultId.SENSOR_OPEN,
        "electrical",
        DtcId.SENSOR_RANGE_LOW,
        Reaction.DRIVE_OPEN,
        actuator="vacuum",
    ),
)


@dataclass
class FaultResult:
    """What the trace showed for one case."""

    case: FaultCase
    injected_s: float
    detected_s: float
    safe_s: float
    open_s: float
    checks: dict[str, bool]
    latency_s: float = math.nan  # what the bound judges: from its start to the DTC (or the safe state)

    @property
    def passed(self) -> bool:
        return all(self.checks.values())


def _first(t: np.ndarray, mask: np.ndarray, after: float) -> float:
    idx = np.nonzero(mask & (t >= after))[0]
    return float(t[idx[0]]) if idx.size else math.inf


def judge(case: FaultCase, trace: Trace, safe_duty_pct: float) -> FaultResult:
    """Read detection, safe state and valve position off a finished run."""
    t_inj, _ = trace.signal("Fault_Id")
    injected = float(t_inj[0]) if t_inj.size else math.inf
    detected = math.inf
    t_dtc, dtcs = trace.message("ECU_Dtc")
    if case.expected is not None:
        mask = (dtcs["Dtc_Index"] == int(case.expected)) & (dtcs["Dtc_Confirmed"] == 1)
        detected = _first(t_dtc, mask, injected)
    # the reaction follows a confirmed DTC (whichever confirms first): a command that merely looks like
    # the safe state before that (a vacuum PI saturating at 0 % on an opening step) is control, not safety
    reacted = _first(t_dtc, dtcs["Dtc_Confirmed"] == 1, injected)
    safe = math.inf
    if case.reaction is Reaction.DEENERGISE:
        t, v = trace.signal("Command_Mode")
        safe = _first(t, v == 0, reacted)
    elif case.reaction is Reaction.DRIVE_OPEN:
        t, values = trace.message("WG_Command")
        safe = _first(
            t, (values["Command_Mode"] == 1) & (np.abs(values["Command_Duty"] - safe_duty_pct) < 0.01), reacted
        )
    elif case.reaction is Reaction.BOOST_LIMIT:
        t, v = trace.signal("Status_BoostLimitRequest")
        safe = _first(t, v == 1, reacted)
    t, pos = trace.signal("Truth_Position")
    opened = _first(t, pos <= 5.0, injected)
    start = injected
    if case.bound_from == "out_of_range":
        t_v, volts = trace.signal("Feedback_SensorVoltage")
        start = _first(t_v, (volts < LIMITS.sensor_low_v) | (volts > LIMITS.sensor_high_v), injected)
    elif case.bound_from == "tracking":
        # the vacuum monitor counts while the tracking error exceeds its limit at full vacuum (duty <= 5 %);
        # read off ECU_Status (10 ms), so the start is known to one status period, which the bound allows
        t_s, status = trace.message("ECU_Status")
        t_d, dem = trace.signal("Demand_Position")
        demand = dem[np.clip(np.searchsorted(t_d, t_s, side="right") - 1, 0, dem.size - 1)]
        failing = (np.abs(demand - status["Status_Position"]) > LIMITS.plausibility_error_pct) & (
            status["Status_Duty"] <= 5.0
        )
        start = _first(t_s, failing, injected) - 0.010
    checks: dict[str, bool] = {"detected": case.expected is None or math.isfinite(detected)}
    latency = math.nan
    if case.expected is not None:
        # comms faults are judged on the safe state (when there is one), the others on the confirmed DTC;
        # one frame period of slack: the request reaches the emulator half a period after the HIL sent it
        ref = safe if case.family == "comms" and case.reaction is not Reaction.NONE else detected
        latency = ref - start
        checks["within bound"] = latency <= case.bound_s + PERIOD_S
        checks["not before debounce"] = latency >= case.min_s - 1e-6  # 1 us: the times are sums of periods
    if case.reaction in (Reaction.DRIVE_OPEN, Reaction.DEENERGISE):
        checks["safe state"] = math.isfinite(safe)
        if case.can_open:
            limit = ELECTRIC_TRAVEL_S if case.reaction is Reaction.DRIVE_OPEN else SPRING_RETURN_S
            checks["valve open"] = opened - safe <= limit
    return FaultResult(case, injected, detected, safe, opened, checks, latency)


async def run_case_async(
    case: FaultCase, seed: int = 1, record: Path | str | None = None, ecu_config: EcuConfig | None = None
) -> FaultResult:
    """Run one case on a new bench in the running simulated-time loop (``record``: log every frame there;
    ``ecu_config``: the ECU's configuration, its own by default)."""
    if ecu_config is not None and ecu_config.actuator != case.actuator:
        ecu_config = replace(ecu_config, actuator=case.actuator)
    async with SimBench(
        seed=seed, actuator=case.actuator, start_pct=60.0, fault_injection=True, record=record, ecu_config=ecu_config
    ) as bench:
        bench.demand(60.0)
        await bench.run_for(T_INJECT_S)
        bench.vehicle.inject(int(case.fault), mode=int(case.mode), param=case.param)
        if case.step_to_pct is not None:
            bench.demand(case.step_to_pct)
        await bench.run_for(case.run_s)
        return judge(case, bench.trace, bench.ecu.app.safe_open_duty_pct)


def run_case(
    case: FaultCase, seed: int = 1, record: Path | str | None = None, ecu_config: EcuConfig | None = None
) -> FaultResult:
    """Run one case to completion in simulated time."""
    return run_in_sim_time(lambda: run_case_async(case, seed, record, ecu_config))


def _ms(t: float, ref: float) -> str:
    return "-" if not math.isfinite(t) else f"{(t - ref) * 1e3:7.1f}"


def print_matrix(results: list[FaultResult]) -> None:
    """The fault table: times in ms after the injection."""
    head = (
        f"{'fault':<26} {'family':<10} {'inject s':>8} {'detect ms':>9} {'DTC':<22} {'safe ms':>8} "
        f"{'open ms':>8} {'bound ms':>13}  result"
    )
    print(head)
    print("-" * len(head))
    for r in results:
        c = r.case
        dtc = c.expected.name if c.expected is not None else "-"
        failed = [k for k, ok in r.checks.items() if not ok]
        verdict = "PASS" if r.passed else "FAIL (" + ", ".join(failed) + ")"
        print(
            f"{c.name:<26} {c.family:<10} {r.injected_s:8.3f} {_ms(r.detected_s, r.injected_s):>9} {dtc:<22} "
            f"{_ms(r.safe_s, r.injected_s):>8} {_ms(r.open_s, r.injected_s):>8} "
            f"{f'{c.min_s * 1e3:.0f}..{c.bound_s * 1e3:.0f}':>13}  {verdict}"
        )
    print(
        "bound: electrical and mechanical faults to the confirmed DTC (debounce + 10 control periods; a drift"
        " counted from leaving 0.2..4.8 V, a vacuum loss from the valve failing to follow at full vacuum),"
        " comms faults to the safe state (timeout + 3 frame periods); and not before the monitor's n-th sample"
        " (n - 1 periods: sensor range 9 ms)"
    )
    print(
        f"valve >= 95 % open within {ELECTRIC_TRAVEL_S * 1e3:.0f} ms of a driven safe state, "
        f"{SPRING_RETURN_S * 1e3:.0f} ms of a de-energised one (return spring), unless it is jammed"
    )
