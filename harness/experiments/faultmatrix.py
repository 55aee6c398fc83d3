"""The fault matrix: every fault injected once in simulated time, detection and safe state judged.

The rows are scenario files (``scenarios/fault-*.toml``) with a ``[fault_case]`` table: the DTC
expected, the reaction, the name of the bounds that judge it (:data:`BOUNDS`, computed in
:mod:`harness.experiments.faultcase` from the ECU's diagnostic limits) and what they count from;
:data:`CASES` lists them in their ``row`` order.
``wgbench faults`` runs them all, ``wgbench run fault-...`` one alone (judged the same way).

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
from dataclasses import replace
from pathlib import Path

from ecu.app import EcuConfig
from harness.experiments.catalogue import CATALOGUE
from harness.experiments.faultcase import (
    ACTUATOR_FLAG_MIN_S,
    ACTUATOR_FLAG_S,
    BOUNDS,
    ELECTRIC_TRAVEL_S,
    ELECTRICAL_MIN_S,
    ELECTRICAL_S,
    ENGINE_MIN_S,
    ENGINE_S,
    FEEDBACK_MIN_S,
    FEEDBACK_S,
    LIMITS,
    PERIOD_S,
    PLAUSIBILITY_MIN_S,
    PLAUSIBILITY_S,
    RUN_AFTER_S,
    SPRING_RETURN_S,
    T_INJECT_S,
    VACUUM_PLAUSIBILITY_MIN_S,
    VACUUM_PLAUSIBILITY_S,
    FaultCase,
    FaultResult,
    case_of,
    judge,
)
from harness.sim import SimBench, run_in_sim_time

__all__ = [
    "ACTUATOR_FLAG_MIN_S",
    "ACTUATOR_FLAG_S",
    "BOUNDS",
    "CASES",
    "ELECTRICAL_MIN_S",
    "ELECTRICAL_S",
    "ELECTRIC_TRAVEL_S",
    "ENGINE_MIN_S",
    "ENGINE_S",
    "FEEDBACK_MIN_S",
    "FEEDBACK_S",
    "LIMITS",
    "PERIOD_S",
    "PLAUSIBILITY_MIN_S",
    "PLAUSIBILITY_S",
    "RUN_AFTER_S",
    "SPRING_RETURN_S",
    "T_INJECT_S",
    "VACUUM_PLAUSIBILITY_MIN_S",
    "VACUUM_PLAUSIBILITY_S",
    "FaultCase",
    "FaultResult",
    "case_of",
    "judge",
    "print_matrix",
    "run_case",
    "run_case_async",
]

# the rows, from the shipped scenario files that carry a [fault_case] (`wgbench run fault-...` runs one alone)
CASES: tuple[FaultCase, ...] = tuple(
    case_of(s) for s in sorted((s for s in CATALOGUE if s.fault_case), key=lambda s: s.fault_case["row"])
)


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
