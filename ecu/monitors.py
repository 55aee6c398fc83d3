"""The ECU's monitors and its reaction to confirmed faults (safe states).

One :meth:`Monitors.sample` per 1 ms ECU sample feeds every test result into
its :class:`~ecu.diagnostics.Dtc` and decides the reaction.  The table of
reactions is the safety concept:

* the wastegate **open** is the safe state: it limits boost;
* electric actuator: without a trustworthy position (sensor out of range,
  feedback lost or failing E2E) drive towards open in open loop and hold;
  if the motor path itself is the fault (actuator-reported fault,
  over-temperature, a valve that does not follow: jammed or no torque)
  de-energise — driving it would not help and can damage it, and the
  exhaust force pushes a released valve open;
* vacuum actuator: the EPC's duty is its solenoid's on-time, 100 % vents
  the diaphragm (the spring closes the valve) and 0 % applies full vacuum
  (open), so "drive open" and "de-energise" are the same command (0 %).
  What the ECU cannot fix is a loss of vacuum itself (leak, pump): the
  spring then **closes** the valve whatever the EPC does, the overboost
  case, and only the engine can answer it: boost-limit request;
* every safe state raises Status_BoostLimitRequest;
* a failure that is pending but not confirmed (a monitor debouncing in time:
  the feedback timeout, the ECU's watchdog) gets at most BOOST_LIMIT: it is
  recoverable, control goes on and the request drops when the DTC heals.
  A scheduling gap of the host up to 15 ms leaves at most such a pending
  DTC; what lasts is confirmed and gets the reaction of the table.
"""

from __future__ import annotations

import enum
from typing import Final, final

from ecu.diagnostics import CONFIRMED, DiagnosticLimits, Dtc, DtcId, E2EState, Snapshot

# the IDs and states each sample reads, as constants: compiled, each is a C static (an enum member
# otherwise costs a lookup of its class in the module and of itself in the class)
_SENSOR_RANGE_LOW: Final = DtcId.SENSOR_RANGE_LOW
_SENSOR_RANGE_HIGH: Final = DtcId.SENSOR_RANGE_HIGH
_FEEDBACK_TIMEOUT: Final = DtcId.FEEDBACK_TIMEOUT
_FEEDBACK_E2E: Final = DtcId.FEEDBACK_E2E
_ENGINE_SPEED_LOST: Final = DtcId.ENGINE_SPEED_LOST
_ACTUATOR_FAULT: Final = DtcId.ACTUATOR_FAULT
_ACTUATOR_OVERTEMP: Final = DtcId.ACTUATOR_OVERTEMP
_ENDSTOP_LEARN_FAILED: Final = DtcId.ENDSTOP_LEARN_FAILED
_ECU_WATCHDOG: Final = DtcId.ECU_WATCHDOG
_POSITION_PLAUSIBILITY: Final = DtcId.POSITION_PLAUSIBILITY
_VACUUM_LOW: Final = DtcId.VACUUM_LOW
_E2E_NODATA: Final = E2EState.NODATA
_E2E_INVALID: Final = E2EState.INVALID


class Reaction(enum.IntEnum):
    """What the ECU does about the confirmed faults, in increasing severity."""

    NONE = 0
    BOOST_LIMIT = 1  # keep controlling, ask the engine to limit boost
    DRIVE_OPEN = 2  # open loop towards open, hold
    DEENERGISE = 3  # output stage off


# reaction per DTC and actuator
REACTIONS: dict[str, dict[DtcId, Reaction]] = {
    "electric": {
        DtcId.SENSOR_RANGE_LOW: Reaction.DRIVE_OPEN,
        DtcId.SENSOR_RANGE_HIGH: Reaction.DRIVE_OPEN,
        DtcId.FEEDBACK_TIMEOUT: Reaction.DRIVE_OPEN,
        DtcId.FEEDBACK_E2E: Reaction.DRIVE_OPEN,
        DtcId.POSITION_PLAUSIBILITY: Reaction.DEENERGISE,
        DtcId.ACTUATOR_FAULT: Reaction.DEENERGISE,
        DtcId.ACTUATOR_OVERTEMP: Reaction.DEENERGISE,
        DtcId.ENDSTOP_LEARN_FAILED: Reaction.BOOST_LIMIT,
        DtcId.ENGINE_SPEED_LOST: Reaction.NONE,  # the pulsation filter falls back
        DtcId.VACUUM_LOW: Reaction.NONE,
        DtcId.ECU_WATCHDOG: Reaction.BOOST_LIMIT,  # the loop resumed: control goes on, boost limited a while
    },
    "vacuum": {
        DtcId.SENSOR_RANGE_LOW: Reaction.DRIVE_OPEN,
        DtcId.SENSOR_RANGE_HIGH: Reaction.DRIVE_OPEN,
        DtcId.FEEDBACK_TIMEOUT: Reaction.DRIVE_OPEN,
        DtcId.FEEDBACK_E2E: Reaction.DRIVE_OPEN,
        DtcId.POSITION_PLAUSIBILITY: Reaction.DRIVE_OPEN,
        DtcId.ACTUATOR_FAULT: Reaction.DRIVE_OPEN,
        DtcId.ACTUATOR_OVERTEMP: Reaction.DRIVE_OPEN,
        DtcId.ENDSTOP_LEARN_FAILED: Reaction.BOOST_LIMIT,
        DtcId.ENGINE_SPEED_LOST: Reaction.NONE,
        DtcId.VACUUM_LOW: Reaction.BOOST_LIMIT,
        DtcId.ECU_WATCHDOG: Reaction.BOOST_LIMIT,
    },
}


@final
class Inputs:
    """What the monitors look at in one sample.

    A plain class with its own ``__init__`` (a dataclass's generated one is
    interpreted even when this module is compiled, and one is built for
    every sample that is not quiet).
    """

    def __init__(
        self,
        voltage_v: float | None,  # latest valid sensor voltage, None before any
        feedback_fresh: bool,
        e2e_state: E2EState,
        engine_fresh: bool,
        engine_expected: bool,  # ENG_Status has been seen at least once
        controlling: bool,  # closed-loop position control is active
        demand_pct: float,
        position_pct: float,
        duty_pct: float,
        motor_fault: bool,
        overtemp: bool,
        learn_failed: bool,
        engine_rpm: float = 0.0,  # for the freeze frame
        feedback_overdue: bool = False,  # no WG_Feedback for DiagnosticLimits.feedback_pending_s
        loop_gap_s: float = 0.0,  # time since the ECU's previous sample (its own loop's watchdog)
    ) -> None:
        self.voltage_v = voltage_v
        self.feedback_fresh = feedback_fresh
        self.e2e_state = e2e_state
        self.engine_fresh = engine_fresh
        self.engine_expected = engine_expected
        self.controlling = controlling
        self.demand_pct = demand_pct
        self.position_pct = position_pct
        self.duty_pct = duty_pct
        self.motor_fault = motor_fault
        self.overtemp = overtemp
        self.learn_failed = learn_failed
        self.engine_rpm = engine_rpm
        self.feedback_overdue = feedback_overdue
        self.loop_gap_s = loop_gap_s


class Monitors:
    """All DTCs of the ECU, their monitors and the resulting reaction."""

    def __init__(self, actuator: str = "electric", limits: DiagnosticLimits | None = None) -> None:
        self.limits = lim = limits or DiagnosticLimits()
        self.actuator = actuator if actuator in REACTIONS else "electric"
        heal = lim.heal_samples
        plaus = lim.plausibility_samples if self.actuator == "electric" else lim.plausibility_samples_vacuum
        self.dtcs: dict[DtcId, Dtc] = {
            DtcId.SENSOR_RANGE_LOW: Dtc(DtcId.SENSOR_RANGE_LOW, lim.sensor_debounce, heal),
            DtcId.SENSOR_RANGE_HIGH: Dtc(DtcId.SENSOR_RANGE_HIGH, lim.sensor_debounce, heal),
            DtcId.POSITION_PLAUSIBILITY: Dtc(DtcId.POSITION_PLAUSIBILITY, plaus, heal),
            DtcId.FEEDBACK_TIMEOUT: Dtc(DtcId.FEEDBACK_TIMEOUT, 1, heal),  # the timeout is its debounce
            DtcId.FEEDBACK_E2E: Dtc(DtcId.FEEDBACK_E2E, 1, heal),  # the E2E window is its debounce
            DtcId.ENGINE_SPEED_LOST: Dtc(DtcId.ENGINE_SPEED_LOST, 1, 10),
            DtcId.ENDSTOP_LEARN_FAILED: Dtc(DtcId.ENDSTOP_LEARN_FAILED, 1, 1),
            DtcId.ACTUATOR_FAULT: Dtc(DtcId.ACTUATOR_FAULT, 10, heal),
            DtcId.ACTUATOR_OVERTEMP: Dtc(DtcId.ACTUATOR_OVERTEMP, 10, heal),
            DtcId.VACUUM_LOW: Dtc(DtcId.VACUUM_LOW, plaus, heal),
            DtcId.ECU_WATCHDOG: Dtc(DtcId.ECU_WATCHDOG, 1, heal),  # one late step is the event
        }
        self.reaction = Reaction.NONE
        self._table = REACTIONS[self.actuator]
        self.changed: list[Dtc] = []
        # every DTC settled (Dtc.settled): a sample in which every run test
        # passes changes nothing, so sample_values can skip the DTCs
        self._quiet = False

    def sample(self, t: float, x: Inputs) -> Reaction:
        """Run every monitor once; returns the reaction to what is failed now.

        DTCs whose status byte changed are appended to :attr:`changed` (the
        node publishes and drains it).
        """
        reaction = self._sample(t, x)
        self._quiet = all(dtc.settled for dtc in self.dtcs.values())
        return reaction

    def sample_values(
        self,
        t: float,
        voltage_v: float | None,
        feedback_fresh: bool,
        e2e_state: E2EState,
        engine_fresh: bool,
        engine_expected: bool,
        controlling: bool,
        demand_pct: float,
        position_pct: float,
        duty_pct: float,
        motor_fault: bool,
        overtemp: bool,
        learn_failed: bool,
        engine_rpm: float = 0.0,
        feedback_overdue: bool = False,
        loop_gap_s: float = 0.0,
    ) -> Reaction:
        """:meth:`sample` with the :class:`Inputs` fields as arguments, for the 1 kHz ECU sample.

        Same results as :meth:`sample`.  While every DTC is settled and every
        test that runs passes -- the normal state of a healthy bench -- no DTC
        can change, and the sample costs one test of the inputs instead of
        ten debounce updates and an :class:`Inputs`.
        """
        if self._quiet:
            lim = self.limits
            v = voltage_v
            # any monitor that would report a failure, with the conditions of _sample
            if not (
                (
                    v is not None
                    and (
                        (feedback_fresh and (v < lim.sensor_low_v or v > lim.sensor_high_v))
                        or not feedback_fresh
                        or feedback_overdue
                        or motor_fault
                        or overtemp
                    )
                )
                or e2e_state is _E2E_INVALID
                or (engine_expected and not engine_fresh)
                or learn_failed
                or loop_gap_s > lim.watchdog_pending_s
                or (
                    controlling
                    and v is not None
                    and feedback_fresh
                    and abs(demand_pct - position_pct) > lim.plausibility_error_pct
                )
            ):
                return self.reaction
        return self.sample(
            t,
            Inputs(
                voltage_v,
                feedback_fresh,
                e2e_state,
                engine_fresh,
                engine_expected,
                controlling,
                demand_pct,
                position_pct,
                duty_pct,
                motor_fault,
                overtemp,
                learn_failed,
                engine_rpm,
                feedback_overdue,
                loop_gap_s,
            ),
        )

    def _sample(self, t: float, x: Inputs) -> Reaction:
        lim = self.limits
        d = self.dtcs
        v = x.voltage_v
        seen = v is not None
        in_range_known = seen and x.feedback_fresh
        gap = x.loop_gap_s
        # (DTC, test result, confirmed): the feedback timeout and the watchdog debounce in time, the others
        # confirm what their counter qualified
        low = (v < lim.sensor_low_v) if in_range_known and v is not None else None
        high = (v > lim.sensor_high_v) if in_range_known and v is not None else None
        results = (
            (_SENSOR_RANGE_LOW, low, True),
            (_SENSOR_RANGE_HIGH, high, True),
            (
                _FEEDBACK_TIMEOUT,
                (x.feedback_overdue or not x.feedback_fresh) if seen else None,
                not x.feedback_fresh,
            ),
            (
                _FEEDBACK_E2E,
                None if x.e2e_state is _E2E_NODATA else x.e2e_state is _E2E_INVALID,
                True,
            ),
            (_ENGINE_SPEED_LOST, (not x.engine_fresh) if x.engine_expected else None, True),
            (_ACTUATOR_FAULT, x.motor_fault if seen else None, True),
            (_ACTUATOR_OVERTEMP, x.overtemp if seen else None, True),
            (_ENDSTOP_LEARN_FAILED, x.learn_failed, True),
            (_ECU_WATCHDOG, gap > lim.watchdog_pending_s, gap > lim.watchdog_s),
        )
        changed = False
        for dtc_id, failed, confirm in results:
            dtc = d[dtc_id]
            if dtc.report(t, failed, confirm):
                changed = True
                self.changed.append(dtc)
                if dtc.snapshot is None and dtc.status & CONFIRMED:
                    dtc.snapshot = _snapshot(t, x)
        # the plausibility test needs a sensor it can believe: none while the sensor's range test fails,
        # from its first failing sample (not only once that failure is debounced: a sensor drifting out
        # of range reads a valve that runs away from the demand, and the plausibility counter, which had
        # been counting that, would confirm first and de-energise instead of driving open)
        tracking = None
        if x.controlling and low is False and high is False and not self._sensor_suspect():
            tracking = abs(x.demand_pct - x.position_pct) > lim.plausibility_error_pct
        # a vacuum valve that does not open although full vacuum is commanded
        # has lost its vacuum: that is VACUUM_LOW, not a position fault
        no_vacuum = self.actuator == "vacuum" and x.duty_pct <= 5.0 and tracking is True
        for dtc_id, failed in (
            (_POSITION_PLAUSIBILITY, None if no_vacuum else tracking),
            (_VACUUM_LOW, True if no_vacuum else (False if tracking is False else None)),
        ):
            dtc = d[dtc_id]
            if dtc.report(t, failed):
                changed = True
                self.changed.append(dtc)
                if dtc.snapshot is None and dtc.status & CONFIRMED:
                    dtc.snapshot = _snapshot(t, x)
        if changed:  # the reaction can only change with a status byte
            self.reaction = self._reaction()
        return self.reaction

    def _reaction(self) -> Reaction:
        """The reaction to what is failed now: the table's for a confirmed failure, at most BOOST_LIMIT else."""
        table = self._table
        reaction = Reaction.NONE
        for i, dtc in self.dtcs.items():
            if dtc.failed:
                r = table[i] if dtc.failed_confirmed else min(table[i], Reaction.BOOST_LIMIT)
                if r > reaction:
                    reaction = r
        return reaction

    def _sensor_suspect(self) -> bool:
        d = self.dtcs
        return d[_SENSOR_RANGE_LOW].failed or d[_SENSOR_RANGE_HIGH].failed

    @property
    def any_active(self) -> bool:
        """A DTC has testFailed set."""
        return any(dtc.failed for dtc in self.dtcs.values())

    @property
    def any_confirmed(self) -> bool:
        """A DTC is confirmed (until cleared)."""
        return any(dtc.confirmed for dtc in self.dtcs.values())

    def new_cycle(self, previous: Monitors) -> None:
        """Take over the DTC memory of ``previous`` (the ECU restarted) and begin a new operation cycle."""
        for dtc_id, dtc in previous.dtcs.items():
            if dtc_id in self.dtcs:
                dtc.new_cycle()
                self.dtcs[dtc_id] = dtc
                self.changed.append(dtc)
        self.reaction = self._reaction()
        self._quiet = False

    def clear(self) -> None:
        """ClearDiagnosticInformation for every DTC."""
        for dtc in self.dtcs.values():
            dtc.clear()
            self.changed.append(dtc)
        self.reaction = Reaction.NONE
        self._quiet = False


def _snapshot(t: float, x: Inputs) -> Snapshot:
    """The freeze frame of a DTC confirmed in this sample."""
    v = x.voltage_v if x.voltage_v is not None else 0.0
    return Snapshot(t, x.position_pct, x.demand_pct, x.duty_pct, v, x.engine_rpm)
