"""A fault matrix row and how a run of it is judged: detection, DTC, safe state and their bounds.

:class:`FaultCase` is one row (:mod:`harness.experiments.faultmatrix` reads the rows from the scenario
files that carry a ``[fault_case]``, :func:`case_of`); :func:`judge` reads a finished run's trace.  The
bounds and what they count from are described in :mod:`harness.experiments.faultmatrix`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dbc.errors import ConfigError
from dbc.values import FaultAction
from ecu.diagnostics import DiagnosticLimits, DtcId
from ecu.monitors import Reaction
from emulator.faults import FaultId, FaultMode
from harness.analysis.trace import Trace
from harness.experiments.spec import FAULT_BOUNDS, Scenario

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


# the bounds a row names (its file's [fault_case] bounds = "..."): (not before, within), in seconds
BOUNDS: dict[str, tuple[float, float]] = {
    "electrical": (ELECTRICAL_MIN_S, ELECTRICAL_S),
    "feedback": (FEEDBACK_MIN_S, FEEDBACK_S),
    "engine": (ENGINE_MIN_S, ENGINE_S),
    "actuator_flag": (ACTUATOR_FLAG_MIN_S, ACTUATOR_FLAG_S),
    "plausibility": (PLAUSIBILITY_MIN_S, PLAUSIBILITY_S),
    "vacuum_plausibility": (VACUUM_PLAUSIBILITY_MIN_S, VACUUM_PLAUSIBILITY_S),
}
assert tuple(BOUNDS) == FAULT_BOUNDS


def case_of(scenario: Scenario) -> FaultCase:
    """The matrix row a scenario file describes: its [fault_case], its one fault request at
    :data:`T_INJECT_S`, its demand (60 %, and the step after the injection) and its duration."""
    fc = scenario.fault_case
    where = scenario.source or scenario.name
    faults, steps = scenario.faults, scenario.steps
    if not fc:
        raise ConfigError(f"{where}: no [fault_case]: not a fault matrix row")
    if len(faults) != 1 or faults[0].t_s != T_INJECT_S or faults[0].action != FaultAction.INJECT:
        raise ConfigError(f"{where}: a fault matrix row injects one fault at {T_INJECT_S:g} s")
    if steps[0].demand_pct != 60.0 or len(steps) > 2 or (len(steps) == 2 and steps[1].t_s != T_INJECT_S):
        raise ConfigError(f"{where}: a fault matrix row holds 60 % (and may step at {T_INJECT_S:g} s)")
    min_s, bound_s = BOUNDS[fc["bounds"]]
    return FaultCase(
        name=fc["name"],
        fault=FaultId(faults[0].fault),
        family=fc["family"],
        expected=DtcId(fc["dtc"]) if fc["dtc"] is not None else None,
        reaction=Reaction(fc["reaction"]),
        mode=FaultMode(faults[0].mode),
        param=faults[0].param,
        bound_s=bound_s,
        step_to_pct=steps[1].demand_pct if len(steps) == 2 else None,
        can_open=fc["can_open"],
        actuator=scenario.actuator,
        bound_from=fc["bound_from"],
        run_s=scenario.duration_s - T_INJECT_S,
        min_s=min_s,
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
