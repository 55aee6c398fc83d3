"""The fault matrix's cases: every fault of the catalogue the ECU must catch, and the host stalls it must not.

Each :class:`FaultCase` names the fault (or the node stalled), the DTC and
reaction expected and the bounds the detection is judged by; the bounds
follow from the ECU's limits (:class:`ecu.diagnostics.DiagnosticLimits`) and
are explained in :mod:`harness.experiments.faultmatrix`, which runs and judges
them.
"""

from __future__ import annotations

from dataclasses import dataclass

from ecu.diagnostics import DiagnosticLimits, DtcId
from ecu.monitors import Reaction
from emulator.faults import FaultId, FaultMode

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
FEEDBACK_LOST_MIN_S = LIMITS.feedback_timeout_s - PERIOD_S  # lost: confirmed at the timeout, not before
HOST_STALL_S = 0.015  # the longest scheduling gap the bench must tolerate
ECU_STALL_S = 0.2  # a stall the ECU's watchdog must confirm (as SIGSTOP for 200 ms)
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
    duration_s: float = 0.0  # of the injected fault; 0: until the end of the run
    stall: str | None = None  # instead of a fault: this node is stalled for ``param`` seconds (family host)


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
        min_s=FEEDBACK_LOST_MIN_S,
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
    # host stalls: tolerated up to 15 ms; an ECU stalled for 200 ms is the ECU's own DTC, not a safe state
    FaultCase(
        "emulator stalled 15 ms", FaultId.NONE, "host", None, Reaction.NONE, param=HOST_STALL_S, stall="emulator"
    ),
    FaultCase("ECU stalled 15 ms", FaultId.NONE, "host", None, Reaction.NONE, param=HOST_STALL_S, stall="ecu"),
    FaultCase(
        "feedback held 15 ms, burst",
        FaultId.FEEDBACK_DELAY,
        "host",
        None,
        Reaction.NONE,
        param=1.0,  # held far longer than the fault lasts: released together when it ends
        duration_s=HOST_STALL_S,
    ),
    FaultCase(
        "ECU stalled 200 ms",
        FaultId.NONE,
        "host",
        DtcId.ECU_WATCHDOG,
        Reaction.BOOST_LIMIT,
        param=ECU_STALL_S,
        stall="ecu",
        bound_s=ECU_STALL_S + 2 * PERIOD_S,
        min_s=ECU_STALL_S,
    ),
)
SAFE_STATE_MODE = 4  # ECU_Status.Status_Mode SAFE_STATE
