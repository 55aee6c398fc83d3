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
earliest when the next one is due, 2 ms; a lost one not before its
timeout less a period, 19 ms).

Host stalls (family ``host``): what a busy host does to the bench, which
must not be taken for a fault.  The emulator or the ECU not scheduled for
15 ms (:meth:`harness.sim.SimBench.stall`), and WG_Feedback held back for
15 ms and then sent in one burst with consecutive counters (the feedback
delay with a duration), must leave no confirmed DTC and no safe state (a
pending DTC is allowed).  An ECU stalled for 200 ms is its own DTC
(ECU_WATCHDOG, confirmed at the first step after the stall) without a safe
state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ecu.app import EcuConfig
from ecu.monitors import Reaction
from emulator.unit import Unit
from harness.analysis.trace import Trace
from harness.experiments.faultcases import (
    CASES,
    ECU_STALL_S,
    ELECTRIC_TRAVEL_S,
    HOST_STALL_S,
    LIMITS,
    PERIOD_S,
    SAFE_STATE_MODE,
    SPRING_RETURN_S,
    T_INJECT_S,
    FaultCase,
)
from harness.sim import SimBench, run_in_sim_time

__all__ = ["CASES", "FaultCase", "FaultResult", "judge", "print_matrix", "run_case", "run_case_async"]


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
    if case.stall is not None:
        injected = T_INJECT_S  # no frame says so: the stall begins when the case's run does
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
    if case.family == "host":
        # a host stall: nothing confirmed but the expected DTC (if any), and never the safe state
        others = dtcs["Dtc_Confirmed"] == 1
        if case.expected is not None:
            others &= dtcs["Dtc_Index"] != int(case.expected)
        checks["no other confirmed DTC" if case.expected is not None else "no confirmed DTC"] = not math.isfinite(
            _first(t_dtc, others, injected)
        )
        t_m, modes = trace.signal("Status_Mode")
        checks["no safe state"] = not bool(((modes == SAFE_STATE_MODE) & (t_m >= injected)).any())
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
    case: FaultCase,
    seed: int = 1,
    record: Path | str | None = None,
    ecu_config: EcuConfig | None = None,
    unit: Unit | None = None,
) -> FaultResult:
    """Run one case on a new bench in the running simulated-time loop (``record``: log every frame there;
    ``ecu_config``: the ECU's configuration, its own by default; ``unit``: the actuator, else ``seed``'s)."""
    if ecu_config is not None and ecu_config.actuator != case.actuator:
        ecu_config = replace(ecu_config, actuator=case.actuator)
    async with SimBench(
        seed=seed,
        actuator=case.actuator,
        start_pct=60.0,
        fault_injection=True,
        record=record,
        ecu_config=ecu_config,
        unit=unit,
    ) as bench:
        bench.demand(60.0)
        await bench.run_for(T_INJECT_S)
        if case.stall is not None:
            bench.stall(case.stall, case.param)
        else:
            bench.vehicle.inject(int(case.fault), mode=int(case.mode), param=case.param, duration_s=case.duration_s)
        if case.step_to_pct is not None:
            bench.demand(case.step_to_pct)
        await bench.run_for(case.run_s)
        return judge(case, bench.trace, bench.ecu.app.safe_open_duty_pct)


def run_case(
    case: FaultCase,
    seed: int = 1,
    record: Path | str | None = None,
    ecu_config: EcuConfig | None = None,
    unit: Unit | None = None,
) -> FaultResult:
    """Run one case to completion in simulated time."""
    return run_in_sim_time(lambda: run_case_async(case, seed, record, ecu_config, unit))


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
        bound = f"{c.min_s * 1e3:.0f}..{c.bound_s * 1e3:.0f}" if c.expected is not None else "-"
        failed = [k for k, ok in r.checks.items() if not ok]
        verdict = "PASS" if r.passed else "FAIL (" + ", ".join(failed) + ")"
        print(
            f"{c.name:<26} {c.family:<10} {r.injected_s:8.3f} {_ms(r.detected_s, r.injected_s):>9} {dtc:<22} "
            f"{_ms(r.safe_s, r.injected_s):>8} {_ms(r.open_s, r.injected_s):>8} "
            f"{bound:>13}  {verdict}"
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
    print(
        f"host stalls up to {HOST_STALL_S * 1e3:.0f} ms: no confirmed DTC, no safe state (a pending DTC is allowed);"
        f" an ECU stalled {ECU_STALL_S * 1e3:.0f} ms confirms ECU_WATCHDOG at its first step after the stall"
    )
