"""How a run of a fault matrix row is judged: injection, detection, safe state and valve read off its trace.

:func:`judge` is what ``wgbench faults`` (:mod:`harness.experiments.faultmatrix`)
and ``wgbench run fault-...`` (the scenario judge ``fault_matrix`` of
:mod:`harness.experiments.figures`) both read a finished run with; the
instants and bounds are described in :mod:`harness.experiments.faultmatrix`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ecu.monitors import Reaction
from harness.analysis.trace import Trace
from harness.experiments.faultcases import (
    ELECTRIC_TRAVEL_S,
    LIMITS,
    PERIOD_S,
    SAFE_STATE_MODE,
    SPRING_RETURN_S,
    T_INJECT_S,
    FaultCase,
)

__all__ = ["FaultResult", "judge"]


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


def judge(case: FaultCase, trace: Trace, safe_duty_pct: float, t0: float = 0.0) -> FaultResult:
    """Read detection, safe state and valve position off a finished run (``t0``: bench time of its t = 0)."""
    t_inj, _ = trace.signal("Fault_Id")
    injected = float(t_inj[0]) if t_inj.size else math.inf
    if case.stall is not None:
        injected = t0 + T_INJECT_S  # no frame says so: the stall begins at the row's injection time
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
        # read off ECU_Status (10 ms): the earliest start that status period allows, so the latency measured
        # is at least the ECU's and at most one status period more, which the row's upper bound allows
        # (harness.experiments.faultcases.VACUUM_PLAUSIBILITY_S)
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
