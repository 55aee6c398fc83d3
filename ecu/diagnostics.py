"""ECU diagnostics: debounced DTCs with the ISO 14229-1 status byte, and the E2E state machine.

Pure and clock-free: every monitor reports, once per ECU sample, whether its
test passed or failed (or was not run); the DTC debounces that into the
status bits the tester reads (published in ECU_Dtc, one DTC per frame).

Status bits (ISO 14229-1 DTCStatusMask):

====  ==========================================  ========================================
bit   name                                        here
====  ==========================================  ========================================
0     testFailed                                  debounced failure present now
1     testFailedThisOperationCycle                failed since start/clear
2     pendingDTC                                  failed in this operation cycle
3     confirmedDTC                                failed and qualified; cleared only by
                                                  ClearDiagnosticInformation
4     testNotCompletedSinceLastClear              no completed test since clear
5     testFailedSinceLastClear                    failed since clear
6     testNotCompletedThisOperationCycle          no completed test this cycle
7     warningIndicatorRequested                   while testFailed (the MIL request)
====  ==========================================  ========================================

Debounce is counter based (as AUTOSAR Dem's counter debouncing):
``fail_after`` failing samples in a row qualify the failure, ``heal_after``
passing samples in a row clear testFailed.  The bench is one operation
cycle, so most monitors confirm a qualified failure at once (confirmation
threshold 1).  A monitor that debounces in time reports ``confirm=False``
while the failure is young: the DTC is then testFailed and pending, not
confirmed, and the reaction is at most recoverable (``ecu.monitors``); it
confirms when the monitor says the failure has lasted (the feedback
timeout: pending after 5 ms without a WG_Feedback, confirmed after 20 ms;
the ECU's watchdog: pending for a step more than 5 ms after the last one,
confirmed beyond 50 ms).  warningIndicatorRequested is set while a
confirmed failure is present, so "testFailed without the warning bit" is a
pending failure that has not (yet) confirmed this time.

Freeze frame and aging (read over UDS, ReadDTCInformation 0x04 / 0x06): the
moment a DTC is confirmed its :class:`Snapshot` is taken (position, demand,
duty, sensor voltage, engine speed and time, as the monitors saw them in that
sample); it stays until the DTC is cleared.  ``aging`` counts the operation
cycles that ended without a failure since the last one.  An **operation
cycle** on the bench is one run of the ECU application: it starts when the
ECU starts and ends with an ECUReset (UDS 0x11), which starts the next one
(:meth:`Dtc.new_cycle`); the DTC memory survives the reset, as a real ECU's
non-volatile memory does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from dbc import values
from dbc.errors import ConfigError

TEST_FAILED: Final = 0x01
TEST_FAILED_THIS_CYCLE: Final = 0x02
PENDING: Final = 0x04
CONFIRMED: Final = 0x08
NOT_COMPLETED_SINCE_CLEAR: Final = 0x10
FAILED_SINCE_CLEAR: Final = 0x20
NOT_COMPLETED_THIS_CYCLE: Final = 0x40
WARNING_INDICATOR: Final = 0x80
STATUS_AFTER_CLEAR = NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE


DtcId = values.DtcIndex  # ECU_Dtc.Dtc_Index, from the DBC (dbc/values.py)


# SAE J2012 style 3-byte codes (2 bytes DTC + failure type byte), wastegate range P0243..P0248 / P2563
DTC_CODES: dict[DtcId, int] = {
    DtcId.SENSOR_RANGE_LOW: 0x246316,  # P2463-16 circuit voltage below threshold
    DtcId.SENSOR_RANGE_HIGH: 0x246317,  # P2463-17 circuit voltage above threshold
    DtcId.POSITION_PLAUSIBILITY: 0x256364,  # P2563-64 signal plausibility failure
    DtcId.FEEDBACK_TIMEOUT: 0xC10087,  # U0100-87 missing message
    DtcId.FEEDBACK_E2E: 0xC10082,  # U0100-82 alive / sequence counter incorrect
    DtcId.ENGINE_SPEED_LOST: 0xC10187,  # U0101-87 missing message
    DtcId.ENDSTOP_LEARN_FAILED: 0x024554,  # P0245-54 missing calibration
    DtcId.ACTUATOR_FAULT: 0x024313,  # P0243-13 circuit open
    DtcId.ACTUATOR_OVERTEMP: 0x02434B,  # P0243-4B over temperature
    DtcId.VACUUM_LOW: 0x024362,  # P0243-62 signal compare failure
    DtcId.COMMAND_INTRUSION: 0xF00096,  # U3000-96 component internal failure: a second sender on own IDs
    DtcId.AUTH_FAILED: 0xF00092,  # U3000-92 incorrect operation: frames failing their MAC (ecu.security)
    DtcId.ECU_WATCHDOG: 0x060647,  # P0606-47 control module processor: watchdog / safety uC failure
}


@dataclass(frozen=True)
class Snapshot:
    """A DTC's freeze frame: what the ECU saw in the sample it was confirmed."""

    t: float  # bench time, s
    position_pct: float  # measured position (from the raw sensor voltage)
    demand_pct: float
    duty_pct: float  # the command of the sample before
    voltage_v: float  # sensor voltage; 0.0 if none was received yet
    engine_rpm: float


class Dtc:
    """One diagnostic trouble code with counter debouncing and its status byte."""

    def __init__(self, dtc: DtcId, fail_after: int, heal_after: int) -> None:
        if fail_after < 1 or heal_after < 1:
            raise ConfigError("DTC debounce counts must be >= 1")
        self.id = dtc
        self.code = DTC_CODES[dtc]
        self.fail_after = fail_after
        self.heal_after = heal_after
        self.status = STATUS_AFTER_CLEAR
        self.occurrences = 0
        self._fails = 0
        self._passes = 0
        self.first_failed_t: float | None = None
        self.confirmed_t: float | None = None
        self.snapshot: Snapshot | None = None  # freeze frame taken at confirmation (Monitors)
        self.aging = 0  # operation cycles ended without a failure since the last one

    @property
    def failed(self) -> bool:
        """testFailed: the debounced failure is present."""
        return bool(self.status & TEST_FAILED)

    @property
    def confirmed(self) -> bool:
        return bool(self.status & CONFIRMED)

    @property
    def settled(self) -> bool:
        """A passing result would change nothing but the pass count.

        No failure present or being debounced, and the test has completed
        since the clear; the pass count only matters while a failure heals.
        """
        return not self._fails and not self.status & (TEST_FAILED | STATUS_AFTER_CLEAR)

    @property
    def failed_confirmed(self) -> bool:
        """testFailed with the failure confirmed this time (warningIndicatorRequested): not merely pending."""
        return self.status & (TEST_FAILED | WARNING_INDICATOR) == TEST_FAILED | WARNING_INDICATOR

    def report(self, t: float, failed: bool | None, confirm: bool = True) -> bool:
        """One test result at time ``t``: True failed, False passed, None not run.

        ``confirm`` False: a qualified failure sets testFailed and pendingDTC
        but is not confirmed (yet): a monitor that debounces in time says so
        while the failure is younger than its confirmation time.  Returns
        whether the status byte changed.
        """
        if failed is None:
            return False
        before = self.status
        st = before & ~(NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE)
        if failed:
            self._passes = 0
            self._fails += 1
            if self._fails >= self.fail_after:
                if not st & TEST_FAILED:
                    st |= TEST_FAILED | TEST_FAILED_THIS_CYCLE | PENDING | FAILED_SINCE_CLEAR
                    self.occurrences = min(self.occurrences + 1, 255)
                    self.aging = 0
                if confirm and not st & WARNING_INDICATOR:
                    st |= CONFIRMED | WARNING_INDICATOR  # confirmation threshold 1: the bench is one cycle
                    if self.confirmed_t is None:
                        self.confirmed_t = t
        else:
            self._fails = 0
            self._passes += 1
            if self._passes >= self.heal_after and st & TEST_FAILED:
                st &= ~(TEST_FAILED | WARNING_INDICATOR)
        self.status = st
        return st != before

    def clear(self) -> None:
        """ClearDiagnosticInformation: back to 'not completed since clear'."""
        self.status = STATUS_AFTER_CLEAR
        self.occurrences = 0
        self._fails = self._passes = 0
        self.confirmed_t = None
        self.snapshot = None
        self.aging = 0

    def new_cycle(self) -> None:
        """The operation cycle ended (ECUReset) and the next begins.

        A confirmed DTC that did not fail in the ended cycle ages by one;
        testFailedThisOperationCycle clears, testNotCompletedThisOperationCycle
        sets, pendingDTC clears unless the test failed in the ended cycle;
        the debounce starts over.  testFailed keeps the last result.
        """
        st = self.status
        if st & CONFIRMED and not st & TEST_FAILED_THIS_CYCLE:
            self.aging = min(self.aging + 1, 255)
        if not st & TEST_FAILED_THIS_CYCLE:
            st &= ~PENDING
        self.status = (st & ~TEST_FAILED_THIS_CYCLE) | NOT_COMPLETED_THIS_CYCLE
        self._fails = self._passes = 0


@dataclass(frozen=True)
class DiagnosticLimits:
    """Thresholds and debounce of the ECU monitors (1 ms samples)."""

    sensor_low_v: float = 0.2  # OEM position sensors: outside 0.2..4.8 V is a wiring fault
    sensor_high_v: float = 4.8
    sensor_debounce: int = 10  # samples: 10 ms
    plausibility_error_pct: float = 10.0
    plausibility_samples: int = 300  # 0.3 s of a large tracking error while controlled
    plausibility_samples_vacuum: int = 2000  # the vacuum valve closes slowly by design (fig. 17: ~0.75 s)
    feedback_timeout_s: float = 0.02  # 20 feedback periods
    engine_timeout_s: float = 0.1  # 10 ENG_Status periods
    heal_samples: int = 50
    e2e_window: int = 10
    # no WG_Feedback for this long (5 periods): FEEDBACK_TIMEOUT pending, confirmed at the feedback timeout
    feedback_pending_s: float = 0.005
    sample_period_s: float = 0.001  # the ECU's step
    # the ECU's own loop: a step this long after the previous one is a stall (pending; 5 periods) ...
    watchdog_pending_s: float = 0.005
    # ... and beyond this one it is confirmed: as long as the actuator waits for a command before it
    # de-energises itself (emulator.step.EmulatorStep.command_timeout_s)
    watchdog_s: float = 0.05


E2EState = values.StatusFeedbackE2E  # ECU_Status.Status_FeedbackE2E, from the DBC (dbc/values.py)
# the states as C statics when compiled (a frame's check reads them without a lookup of the class and its member)
_NODATA: Final = E2EState.NODATA
_INIT: Final = E2EState.INIT
_VALID: Final = E2EState.VALID
_INVALID: Final = E2EState.INVALID


class E2EStateMachine:
    """E2E_SM of AUTOSAR E2E: OK/error counts over a sliding window of received frames.

    One :meth:`check` per received frame with ``ok`` True (it passed its CRC
    and counter checks) or False (a wrong CRC or length, a REPEATED or
    WRONG_SEQUENCE counter).  NODATA until the first valid frame; INIT until
    ``min_ok_init`` OK checks; then VALID while the window holds at most
    ``max_error_valid`` errors and at least ``min_ok_valid`` OKs, INVALID
    otherwise.

    No new data is counted apart (:meth:`no_new_data`), not in the window: a
    frame that did not come is a matter of time, which the feedback timeout
    supervises (pending after 5 ms, confirmed after 20 ms), not of frame
    integrity.  AUTOSAR's E2E_SM puts NONEWDATA into the window, where it
    crowds out the OKs; with a window of 10 at 1 ms a 6 ms scheduling gap of
    the sending host would then be as INVALID as a broken CRC.  A stall
    followed by a catch-up burst with consecutive counters is all OK here; a
    counter jump beyond the sequence check's tolerance is one error; a
    frozen counter (REPEATED) and a wrong CRC are errors frame by frame, so
    they still turn INVALID within three frames.
    """

    def __init__(
        self,
        window: int = 10,
        min_ok_init: int = 3,
        max_error_init: int = 1,
        min_ok_valid: int = 5,
        max_error_valid: int = 2,
    ) -> None:
        if not 1 <= min_ok_valid <= window or max_error_valid >= window:
            raise ConfigError("E2E state machine: inconsistent window limits")
        self.window = window
        self.min_ok_init, self.max_error_init = min_ok_init, max_error_init
        self.min_ok_valid, self.max_error_valid = min_ok_valid, max_error_valid
        self._hist: list[bool] = []
        self._oks = 0  # True entries in _hist, kept as it changes
        self.state = E2EState.NODATA
        self.no_new_data_checks = 0  # checks with no frame, counted apart from the window
        self.no_new_data_run = 0  # of them in a row, up to now

    def no_new_data(self) -> E2EState:
        """A check with no frame received (NONEWDATA): counted, the window and the state unchanged."""
        self.no_new_data_checks += 1
        self.no_new_data_run += 1
        return self.state

    def check(self, ok: bool) -> E2EState:
        """Account one received frame and return the new state."""
        self.no_new_data_run = 0
        if self.state is _NODATA and not ok:
            return self.state
        hist = self._hist
        hist.append(ok)
        if ok:
            self._oks += 1
        if len(hist) > self.window and hist.pop(0):
            self._oks -= 1
        oks = self._oks
        errors = len(hist) - oks
        state = self.state
        if state is _NODATA or state is _INIT:
            if errors > self.max_error_init:
                self.state = _INVALID
            elif oks >= self.min_ok_init:
                self.state = _VALID
            else:
                self.state = _INIT
        elif errors <= self.max_error_valid and (oks >= self.min_ok_valid or len(hist) < self.window):
            self.state = _VALID  # the OK quota applies once the window has filled
        else:
            self.state = _INVALID
        return self.state
