"""The feature scenarios' own figures, read off a run's trace and the unit's truth, with their bounds.

Auto-find (fig. 11): the learned stops' error against the unit's true stop
voltages and the learning time; soft-landing and tightening (fig. 13): the
end-stop impact speed, the PWM band while landing, the seal force; the
pulsation filter (eq. 13): the ripple reduction in dB against a run of the
same unit without the filter; the hold while the filter retunes; a fault
matrix row's checks, as ``wgbench faults`` judges them
(:func:`harness.experiments.faultjudge.judge`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from emulator.electric import ElectricParams
from harness.experiments.spec import Check, Scenario, ScenarioResult

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    from harness.analysis.trace import Trace

AUTOFIND_ACCURACY_PCT = 0.5  # of travel, either way
AUTOFIND_TIME_S = (0.5, 4.0)  # the paper's fig. 11 finds the lower stop after about 6.5 s
SOFT_LANDING_IMPACT_PCT_S = 60.0  # %/s at the seat: the creep (30 %/s) plus what the stop's spread adds
HARD_IMPACT_PCT_S = 300.0  # %/s: without soft-landing the approach drive meets the seat (765-863 measured)
SOFT_LANDING_BAND = (40.0, 60.0)  # the paper's PWM band while soft-landing acts
SEAL_N = ElectricParams().seal_threshold_n  # N: the emulated actuator seals above this
PULSATION_DB = 10.0  # ripple reduction the eq. (13) filter must give
RIPPLE_UNFILTERED_PCT = 1.0  # % PWM rms: the flutter really is there to be filtered (measured 5.5)
RIPPLE_FILTERED_PCT = 2.0  # % PWM rms left with the filter (measured 0.25 at 2400 rpm, 1.03 at 3000 rpm)
HOLD_PCT = 0.5  # % position held while the filter retunes


def _autofind_figures(result: ScenarioResult) -> dict[str, float]:
    """The learned stops' error against the unit's true stop voltages, % of travel; the find's duration."""
    assert result.unit is not None
    v_closed, v_open = result.unit.stop_voltages()
    span = v_open - v_closed
    _, cal_closed = result.trace.signal("Learn_StopVoltageClosed")
    _, cal_open = result.trace.signal("Learn_StopVoltageOpen")
    _, duration = result.trace.signal("Learn_Duration")
    if not duration.size:
        return {}
    return {
        "stop_closed_error_pct": 100.0 * (float(cal_closed[-1]) - v_closed) / span,
        "stop_open_error_pct": 100.0 * (float(cal_open[-1]) - v_open) / span,
        "learning_time_s": float(duration[-1]),
        "steps_start_after_find_s": result.t0 - float(duration[-1]),
    }


def _closed_stop_contact(result: ScenarioResult, t_demand: float) -> float:
    """Bench time of the first contact with the closed stop after ``t_demand`` (nan: none)."""
    t, at_stop = result.trace.signal("Truth_AtStop")
    hit = t[(at_stop == 2) & (t > t_demand)]
    return float(hit[0]) if hit.size else math.nan


def _landing_figures(result: ScenarioResult) -> dict[str, float]:
    """Fig. 13: impact speed at the seat, the PWM while landing, the seal force once seated.

    Landing: from the end of the approach (the full closing drive, the PWM's lowest after the closed
    demand) until the valve is truly within 0.5 % of its seat (tightening starts about there).
    """
    t_demand = result.t0 + result.scenario.steps[-1].t_s
    out: dict[str, float] = {}
    contact = _closed_stop_contact(result, t_demand)
    if math.isfinite(contact):
        ti, impact = result.trace.signal("TruthAux_ImpactSpeed")
        out["impact_speed_pct_s"] = float(impact[(ti >= contact) & (ti < contact + 0.05)].max())
    tu, duty = result.trace.signal("Command_Duty")
    t, y = result.trace.signal("Truth_Position")
    near = t[(t > t_demand) & (y >= 99.5)]
    after = (tu > t_demand) & (tu < (near[0] if near.size else math.inf))
    tw, uw = tu[after], duty[after]
    if uw.size:
        approach_end = int(np.nonzero(uw == uw.min())[0][-1]) + 1
        landing = uw[approach_end:]
        if landing.size:
            out["landing_pwm_min_pct"] = float(landing.min())
            out["landing_pwm_max_pct"] = float(landing.max())
            out["landing_time_s"] = float(tw[-1] - tw[approach_end])
    _, seal = result.trace.window("TruthAux_SealForce", result.t0 + 2.0, result.t0 + 2.5)
    _, sealed = result.trace.window("TruthAux_Sealed", result.t0 + 2.0, result.t0 + 2.5)
    if seal.size:
        out["seal_force_n"] = float(np.mean(seal))
        out["sealed"] = float(np.min(sealed))
    return out


def _ripple(result: ScenarioResult) -> float:
    from ecu.pulsation import PulsationParams
    from harness.analysis.metrics import ripple_rms

    t, duty = result.trace.window("Command_Duty", result.t0 + 1.5, result.t0 + 3.0)
    return ripple_rms(t, duty, PulsationParams().n_v * result.scenario.engine_rpm / 60.0)


def _pulsation_figures(result: ScenarioResult) -> dict[str, float]:
    """The PWM ripple at the pulsation frequency, % PWM rms, and (filter on) its reduction against the
    same unit with the filter off, in dB."""
    _, flag = result.trace.signal("Status_PulsationFilter")
    out = {"ripple_pct": _ripple(result), "filter_flag": float(np.mean(flag)) if flag.size else math.nan}
    if result.reference is not None:
        out["ripple_off_pct"] = off = _ripple(result.reference)
        out["ripple_reduction_db"] = 20.0 * math.log10(off / out["ripple_pct"])
    return out


def _hold_figures(result: ScenarioResult) -> dict[str, float]:
    """The largest deviation from the held 50 % while the engine ramps (from the ramp's start to the step)."""
    _, y = result.trace.window("Truth_Position", result.t0 + 0.5, result.t0 + 2.5)
    return {"hold_deviation_pct": float(np.max(np.abs(y - 50.0))) if y.size else math.nan}


def _fault_matrix_figures(result: ScenarioResult) -> dict[str, float]:
    """A fault matrix row's checks (1: met, 0: not), as ``wgbench faults`` judges them, and the latency
    its bounds judge (s)."""
    from ecu.app import SAFE_OPEN_DUTY_PCT
    from harness.experiments.faultcases import figure_name
    from harness.experiments.faultjudge import judge

    case = result.scenario.fault_case
    if case is None:
        return {}
    safe_duty = result.scenario.ecu.get("safe_open_duty_pct") or SAFE_OPEN_DUTY_PCT[case.actuator]
    found = judge(case, result.trace, safe_duty, result.t0)
    out = {figure_name(name): float(ok) for name, ok in found.checks.items()}
    out["latency_s"] = found.latency_s
    return out


# --- the judges a scenario file names (``judge = "autofind"``) ------------------------------
JUDGES: dict[str, Callable[[ScenarioResult], Mapping[str, float]]] = {
    "autofind": _autofind_figures,  # stop_closed_error_pct, stop_open_error_pct, learning_time_s, ...
    "landing": _landing_figures,  # impact_speed_pct_s, landing_pwm_min/max_pct, landing_time_s, seal_force_n, sealed
    "pulsation": _pulsation_figures,  # ripple_pct, filter_flag; with a reference: ripple_off_pct, ripple_reduction_db
    "hold": _hold_figures,  # hold_deviation_pct
    "fault_matrix": _fault_matrix_figures,  # a [fault_case] row's checks: detected, within_bound, ..., latency_s
}
JUDGE_FIGURES: dict[str, tuple[str, ...]] = {
    "autofind": ("stop_closed_error_pct", "stop_open_error_pct", "learning_time_s", "steps_start_after_find_s"),
    "landing": (
        "impact_speed_pct_s",
        "landing_pwm_min_pct",
        "landing_pwm_max_pct",
        "landing_time_s",
        "seal_force_n",
        "sealed",
    ),
    "pulsation": ("ripple_pct", "filter_flag", "ripple_off_pct", "ripple_reduction_db"),
    "hold": ("hold_deviation_pct",),
    "fault_matrix": (
        "detected",
        "no_confirmed_dtc",
        "no_other_confirmed_dtc",
        "no_safe_state",
        "within_bound",
        "not_before_debounce",
        "safe_state",
        "valve_open",
        "latency_s",
    ),
}


# --- DTC and safe-state bounds, read off the frames on the bus ---------------------------------
OPEN_PCT = 5.0  # the valve counts as open at or below this position (95 % open)


def _first(t: np.ndarray, mask: np.ndarray, after: float) -> float:
    idx = np.nonzero(mask & (t >= after))[0]
    return float(t[idx[0]]) if idx.size else math.inf


def _fault_instant(trace: Trace, after: float) -> float:
    """The first HIL_FaultInject at or after ``after`` (``after`` itself where the trace has none)."""
    t, _ = trace.signal("Fault_Id")
    later = t[t >= after - 1e-9]
    return float(later[0]) if later.size else after


def fault_bounds(scenario: Scenario, trace: Trace, t0: float) -> list[Check]:
    """The rows of the scenario's DTC and safe-state bounds on a finished run (``t0``: its t = 0)."""
    from ecu.app import SAFE_OPEN_DUTY_PCT
    from ecu.monitors import Reaction

    rows: list[Check] = []
    if not scenario.dtc_bounds and not scenario.safe_bounds:
        return rows
    t_dtc, dtcs = trace.message("ECU_Dtc")
    confirmed = dtcs["Dtc_Confirmed"] == 1 if t_dtc.size else np.zeros(0, dtype=bool)
    for b in scenario.dtc_bounds:
        start = _fault_instant(trace, t0 + b.after_s)
        mask = (dtcs["Dtc_Index"] == b.dtc) & confirmed if t_dtc.size else confirmed
        rows.append(Check(b.name, _first(t_dtc, mask, start) - start, b.lo, b.hi, "s"))
    safe_duty = scenario.ecu.get("safe_open_duty_pct") or SAFE_OPEN_DUTY_PCT[scenario.actuator]
    for sb in scenario.safe_bounds:
        start = _fault_instant(trace, t0 + sb.after_s)
        # the reaction follows a confirmed DTC: a command that merely looks like it before is control
        reacted = _first(t_dtc, confirmed, start) if t_dtc.size else math.inf
        safe = math.inf
        if sb.reaction == Reaction.DEENERGISE:
            t, v = trace.signal("Command_Mode")
            safe = _first(t, v == 0, reacted)
        elif sb.reaction == Reaction.DRIVE_OPEN:
            t, values = trace.message("WG_Command")
            if t.size:
                on = (values["Command_Mode"] == 1) & (np.abs(values["Command_Duty"] - safe_duty) < 0.01)
                safe = _first(t, on, reacted)
        elif sb.reaction == Reaction.BOOST_LIMIT:
            t, v = trace.signal("Status_BoostLimitRequest")
            safe = _first(t, v == 1, reacted)
        rows.append(Check("safe_state_s", safe - start, 0.0, sb.hi, "s"))
        if math.isfinite(sb.open_hi):
            t, pos = trace.signal("Truth_Position")
            rows.append(Check("valve_open_s", _first(t, pos <= OPEN_PCT, start) - start, 0.0, sb.open_hi, "s"))
    return rows
