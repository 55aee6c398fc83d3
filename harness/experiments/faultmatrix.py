"""The fault matrix: every fault injected once in simulated time, detection and safe state judged.

The rows are scenario files (``scenarios/fault-*.toml``) with a ``[fault_case]``
table (:class:`~harness.experiments.faultcases.FaultCase`: the DTC and reaction
expected, the bounds by name or in seconds, what they count from);
:data:`CASES` lists them in their ``row`` order.  ``wgbench faults`` runs
them all (:func:`run_case`), ``wgbench run fault-...`` one alone as a
scenario; both judge the trace with :func:`~harness.experiments.faultjudge.judge`.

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
from dataclasses import replace
from pathlib import Path

from dbc.errors import ConfigError
from ecu.app import EcuConfig
from emulator.unit import Unit
from harness.experiments.catalogue import CATALOGUE
from harness.experiments.faultcases import (
    ECU_STALL_S,
    ELECTRIC_TRAVEL_S,
    HOST_STALL_S,
    SPRING_RETURN_S,
    START_PCT,
    T_INJECT_S,
    FaultCase,
)
from harness.experiments.faultjudge import FaultResult, judge
from harness.sim import SimBench, run_in_sim_time

__all__ = ["CASES", "FaultCase", "FaultResult", "judge", "print_matrix", "run_case", "run_case_async"]


def _rows() -> tuple[FaultCase, ...]:
    """The shipped files' rows in their ``[fault_case] row`` order (1, 2, ... each once)."""
    rows = sorted(((s.fault_case, s.source) for s in CATALOGUE if s.fault_case is not None), key=lambda r: r[0].row)
    for k, (case, source) in enumerate(rows, start=1):
        if case.row != k:
            raise ConfigError(f"{source}: fault_case.row: {case.row} where row {k} is due (each row once, from 1)")
    return tuple(case for case, _ in rows)


# the rows: the shipped scenario files that carry a [fault_case] (`wgbench run fault-...` runs one alone)
CASES: tuple[FaultCase, ...] = _rows()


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
        start_pct=START_PCT,
        fault_injection=True,
        record=record,
        ecu_config=ecu_config,
        unit=unit,
    ) as bench:
        bench.demand(START_PCT)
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
