"""A fault matrix row: the fault (or the node stalled), the DTC and reaction expected, the bounds that judge it.

The rows are scenario files (``scenarios/fault-*.toml``, whose ``[fault_case]``
table :mod:`harness.experiments.faultfile` reads into a :class:`FaultCase`):
every fault of the catalogue the ECU must catch, and the host stalls it must
not take for one.  The bounds follow from the ECU's limits
(:class:`ecu.diagnostics.DiagnosticLimits`); a file names them
(:data:`WITHIN_S`, :data:`NOT_BEFORE_S`) or gives seconds.  What they count
from and why they are what they are is in :mod:`harness.experiments.faultmatrix`,
which runs the rows; :mod:`harness.experiments.faultjudge` judges a run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ecu.diagnostics import DiagnosticLimits, DtcId
from ecu.monitors import Reaction
from emulator.faults import FaultId, FaultMode

T_INJECT_S = 0.5
START_PCT = 60.0  # the demand held until the injection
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
# a vacuum loss counts from the valve failing to follow, which the judge reads off ECU_Status (10 ms): it
# takes the earliest moment that status period allows, so what it measures is up to one status period
# longer than what the ECU took, and the upper bound allows that period (without it, 8 of 20 units
# missed it by 1-3 ms while the ECU took the same 2000 samples on all of them)
STATUS_PERIOD_S = 0.010
VACUUM_PLAUSIBILITY_S = LIMITS.plausibility_samples_vacuum * PERIOD_S + TEN_PERIODS_S + STATUS_PERIOD_S
# lower bounds: a monitor confirms on its n-th sample, not before; the first may fall up to a period
# after the injection, so n - 1 periods (a debounce of 10 samples: at least 9 ms)
ELECTRICAL_MIN_S = (LIMITS.sensor_debounce - 1) * PERIOD_S
FEEDBACK_MIN_S = 2 * PERIOD_S  # a missing or broken WG_Feedback is seen at the earliest when the next is due
FEEDBACK_LOST_MIN_S = LIMITS.feedback_timeout_s - PERIOD_S  # lost: confirmed at the timeout, not before
HOST_STALL_S = 0.015  # the longest scheduling gap the bench must tolerate
ECU_STALL_S = 0.2  # a stall the ECU's watchdog must confirm (as SIGSTOP for 200 ms)
ENGINE_MIN_S = LIMITS.engine_timeout_s - 0.010  # the timeout, less one ENG_Status period
ACTUATOR_FLAG_MIN_S = 9 * PERIOD_S  # driver flags are debounced 10 samples
PLAUSIBILITY_MIN_S = (LIMITS.plausibility_samples - 1) * PERIOD_S
VACUUM_PLAUSIBILITY_MIN_S = (LIMITS.plausibility_samples_vacuum - 1) * PERIOD_S  # measured >= taken (see above)

# the bounds a file names ([fault_case] within = "electrical", not_before = "feedback_lost"), in seconds
WITHIN_S: dict[str, float] = {
    "electrical": ELECTRICAL_S,
    "feedback": FEEDBACK_S,
    "engine": ENGINE_S,
    "actuator_flag": ACTUATOR_FLAG_S,
    "plausibility": PLAUSIBILITY_S,
    "vacuum_plausibility": VACUUM_PLAUSIBILITY_S,
}
NOT_BEFORE_S: dict[str, float] = {
    "electrical": ELECTRICAL_MIN_S,
    "feedback": FEEDBACK_MIN_S,
    "feedback_lost": FEEDBACK_LOST_MIN_S,
    "engine": ENGINE_MIN_S,
    "actuator_flag": ACTUATOR_FLAG_MIN_S,
    "plausibility": PLAUSIBILITY_MIN_S,
    "vacuum_plausibility": VACUUM_PLAUSIBILITY_MIN_S,
}
# and "stall", from the row's own stall: the ECU's watchdog confirms at its first step after the stall,
# so not before the stall's length and within two control periods of its end
STALL_BOUND = "stall"
FAMILIES = ("electrical", "mechanical", "comms", "host")
BOUND_FROM = ("inject", "out_of_range", "tracking")


def stall_bounds(stall_s: float) -> tuple[float, float]:
    """(not before, within) of the ``"stall"`` bound for a stall of ``stall_s`` seconds."""
    return stall_s, stall_s + 2 * PERIOD_S


@dataclass(frozen=True)
class FaultCase:
    """One row of the matrix."""

    name: str
    fault: FaultId
    family: str  # electrical | mechanical | comms | host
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
    duration_s: float = 0.0  # of the injected fault; 0: until the end of the run
    stall: str | None = None  # instead of a fault: this node is stalled for ``param`` seconds (family host)
    row: int = field(default=0, compare=False)  # its place in the matrix (the file's [fault_case] row)


def check_names(case: FaultCase) -> tuple[str, ...]:
    """The checks a run of ``case`` is judged by (:func:`harness.experiments.faultjudge.judge`), in order."""
    names = ["detected"]
    if case.family == "host":
        names += ["no other confirmed DTC" if case.expected is not None else "no confirmed DTC", "no safe state"]
    if case.expected is not None:
        names += ["within bound", "not before debounce"]
    if case.reaction in (Reaction.DRIVE_OPEN, Reaction.DEENERGISE):
        names.append("safe state")
        if case.can_open:
            names.append("valve open")
    return tuple(names)


def figure_name(check: str) -> str:
    """A check as a scenario file's figure names it: ``within bound`` -> ``within_bound``."""
    return check.lower().replace(" ", "_")


SAFE_STATE_MODE = 4  # ECU_Status.Status_Mode SAFE_STATE
