"""The ECU's intrusion monitors: a second sender on its own IDs, frames that fail their MAC.

Pure and clock-free, beside :class:`~ecu.monitors.Monitors` (whose DTCs
judge the plant): the node hands in, once per sample, how many frames
arrived on the ECU's own transmit IDs from somebody else (the bus port tells
its own echoes from those) and how many authenticated frames failed their
MAC.

* **COMMAND_INTRUSION** (U3000-96, ``ecu.diagnostics.DTC_CODES``): a frame on one of the ECU's transmit IDs that
  the ECU did not send means a second sender on the bus, a masquerade.
  One frame confirms it (the bus port has already told own echoes apart;
  nothing else puts a frame on that ID).  On WG_Command, without
  authentication, the actuator may be obeying the other sender; the ECU
  then goes to the safe state by **de-energising** (the electric actuator's
  spring and the exhaust open the valve, and the ECU no longer competes for
  the output; the vacuum EPC: full vacuum, open, with the boost-limit
  request), and keeps it until the DTC is cleared: an intrusion is not a
  fault that heals.  With authentication on, the actuator drops the forged
  frames itself: the DTC is raised and control goes on.
* **AUTH_FAILED** (U3000-92): secured frames received with a wrong or
  missing MAC or an old freshness; they are dropped before use (so they do
  not count against the feedback's E2E window either).  Reported, healed
  after a second without.

These DTCs are reported when they fail and while they heal, not every
sample: until their first failure their status byte stays "not completed",
so a bench without an attacker publishes what it did before.
"""

from __future__ import annotations

from typing import Final

from dbc import values
from ecu.diagnostics import FAILED_SINCE_CLEAR, Dtc

DtcId = values.DtcIndex

# the IDs each sample reads, as constants (compiled: C statics, no enum lookups)
_COMMAND_INTRUSION: Final = DtcId.COMMAND_INTRUSION
_AUTH_FAILED: Final = DtcId.AUTH_FAILED

HEAL_SAMPLES = 1000  # AUTH_FAILED heals after 1 s without a failure; COMMAND_INTRUSION only by a clear


class Security:
    """The intrusion DTCs and whether they ask for the safe state."""

    def __init__(self, authenticated: bool = False) -> None:
        self.authenticated = authenticated  # the actuator verifies WG_Command's MAC (a key is in use)
        self.dtcs: dict[DtcId, Dtc] = {
            DtcId.COMMAND_INTRUSION: Dtc(DtcId.COMMAND_INTRUSION, 1, 1),
            DtcId.AUTH_FAILED: Dtc(DtcId.AUTH_FAILED, 1, HEAL_SAMPLES),
        }
        self.changed: list[Dtc] = []
        self.command_masquerade = False  # a foreign WG_Command since the last clear
        self.first_t: float | None = None  # when the first foreign frame was seen
        self.foreign_frames = 0
        self.auth_failures = 0

    def sample(self, t: float, foreign_command: int, foreign_other: int, auth_failed: int) -> None:
        """This sample's foreign frames (on WG_Command, on the other own IDs) and MAC failures."""
        intrusion = self.dtcs[_COMMAND_INTRUSION]
        if foreign_command or foreign_other:
            self.foreign_frames += foreign_command + foreign_other
            if self.first_t is None:
                self.first_t = t
            if foreign_command:
                self.command_masquerade = True
            self._report(intrusion, t, True)
        auth = self.dtcs[_AUTH_FAILED]
        if auth_failed:
            self.auth_failures += auth_failed
            self._report(auth, t, True)
        elif auth.failed:
            self._report(auth, t, False)

    def _report(self, dtc: Dtc, t: float, failed: bool) -> None:
        if dtc.report(t, failed):
            self.changed.append(dtc)

    @property
    def safe_state(self) -> bool:
        """The ECU must leave the output to the safe state: a masquerade it cannot rule out."""
        return self.command_masquerade and not self.authenticated

    @property
    def intrusion(self) -> bool:
        """ECU_Status.Status_Intrusion: a foreign frame on an own ID since the last clear."""
        return bool(self.dtcs[_COMMAND_INTRUSION].status & FAILED_SINCE_CLEAR)

    def reported(self) -> list[Dtc]:
        """The DTCs that join ECU_Dtc's round robin: those failed since the last clear."""
        return [d for d in self.dtcs.values() if d.status & FAILED_SINCE_CLEAR]

    @property
    def any_active(self) -> bool:
        return any(d.failed for d in self.dtcs.values())

    @property
    def any_confirmed(self) -> bool:
        return any(d.confirmed for d in self.dtcs.values())

    def clear(self) -> None:
        """ClearDiagnosticInformation: the DTCs back to 'not completed', the safe state released."""
        for dtc in self.dtcs.values():
            before = dtc.status
            dtc.clear()
            if dtc.status != before:  # a DTC that never failed is not published again
                self.changed.append(dtc)
        self.command_masquerade = False

    def new_cycle(self, previous: Security) -> None:
        """Take over the DTC memory of ``previous`` (ECUReset); a masquerade stays until cleared."""
        for dtc_id, dtc in previous.dtcs.items():
            dtc.new_cycle()
            self.dtcs[dtc_id] = dtc
        self.command_masquerade = previous.command_masquerade
        self.first_t = previous.first_t
