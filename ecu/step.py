"""The ECU's step: the ECU application behind the DBC, sans-IO.

Per 1 ms step: take feedback, demand and engine frames, run one controller
sample, send WG_Command; every 10 ms ECU_Status and one ECU_Dtc (round
robin), and at once the ECU_Dtc of every DTC whose status byte changed;
every 100 ms ECU_Learn, one ECU_RxStats row and ECU_LoopStats.  A step that
comes late past such a turn (its driver skipped deadlines) sends what was
due (:func:`dbc.step.due`).

Diagnostics: ISO-TP frames on UDS_PhysReq / UDS_FuncReq go to the ECU's
ISO-TP endpoint (:mod:`ecu.isotp`), a complete request to the UDS server
(:mod:`ecu.uds`), its response back out on UDS_Resp.  Until the first
diagnostic frame arrives none of that runs, so a bench without a tester
sends exactly what it sent before.  Per step at most one request is served
and at most two ISO-TP frames are sent (a flow control and a data frame):
the diagnostic work of a step is bounded whatever the tester does.

:data:`INPUTS` and :data:`OUTPUTS` say, as data, which DBC signals feed the
application and which of its outputs each sent message carries (checked
against the DBC by the tests).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import ClassVar, Final

from dbc import values
from dbc.codec import Codec, Decoded
from dbc.rxstats import RxStats
from dbc.step import Frame, LoopView, Transmitter, due, loop_stats_values
from ecu.app import EcuApp, EcuConfig
from ecu.diagnostics import Dtc
from ecu.isotp import IsoTp
from ecu.plantlearn import FitRunner
from ecu.uds import Context, UdsServer

RX = ("WG_Feedback", "WG_Demand", "ENG_Status", "UDS_PhysReq", "UDS_FuncReq")
TX = ("WG_Command", "ECU_Status", "ECU_Learn", "ECU_Dtc", "ECU_RxStats", "ECU_LoopStats", "UDS_Resp")
DIAG_RX: Final = {"UDS_PhysReq": False, "UDS_FuncReq": True}  # diagnostic request -> functionally addressed
RXSTATS_INDEX = {m.name: int(m) for m in values.RxStatsMessage if m is not values.RxStatsMessage.OTHER}
RXSTATS_WRAP = 512  # ECU_RxStats counters are the counts modulo 512 (the DBC's comment of ECU_RxStats)

# DBC signal -> EcuApp input, per received message (the arguments of on_feedback / on_demand / on_engine)
INPUTS: dict[str, tuple[str, ...]] = {
    "WG_Feedback": ("Feedback_SensorVoltage", "Feedback_MotorFault", "Feedback_OverTemp"),
    "WG_Demand": ("Demand_Mode", "Demand_Position", "Demand_Request", "Demand_Duty"),
    "ENG_Status": ("Engine_Speed", "Engine_Load"),
}
# EcuApp output -> DBC signal of WG_Command and ECU_Status
OUTPUTS: dict[str, dict[str, str]] = {
    "WG_Command": {"energised": "Command_Mode", "duty_pct": "Command_Duty"},
    "ECU_Status": {
        "mode": "Status_Mode",
        "position_pct": "Status_Position",
        "speed_pct_s": "Status_Speed",
        "duty_pct": "Status_Duty",
        "monitors.any_active": "Status_DtcActive",
        "monitors.any_confirmed": "Status_DtcConfirmed",
        "boost_limit": "Status_BoostLimitRequest",
        "calibration.source": "Status_StopsLearned",
        "pulsation_active": "Status_PulsationFilter",
        "e2e_state": "Status_FeedbackE2E",
        "security.intrusion": "Status_Intrusion",
    },
}


class EcuStep:
    """Controller side of the bench: decoded frames in, frames out."""

    name: ClassVar[str] = "ecu"
    period_s: ClassVar[float] = 0.001
    rx: ClassVar[tuple[str, ...]] = RX
    tx: ClassVar[tuple[str, ...]] = TX

    def __init__(self, codec: Codec, config: EcuConfig | None = None, fit_runner: FitRunner | None = None) -> None:
        self.app = EcuApp(config)
        self.fit_runner = fit_runner  # real time: the plant learning's fit beside the loop (ecu.plantlearn)
        self.app.fit_runner = fit_runner
        self.command_id = codec.frame_id("WG_Command")
        self._foreign = 0  # the port's foreign-frame counts at the last step: all own IDs, WG_Command
        self._foreign_cmd = 0
        self._auth_failed = 0
        self.out = Transmitter(codec, TX)
        self.isotp = IsoTp()
        self.uds = UdsServer()
        self.resp_id = codec.frame_id("UDS_Resp")
        self.diag_active = False  # a diagnostic frame has arrived: the UDS server runs from now on
        self.restarts = 0
        self._rx_row = 0
        self._dtc_row = 0
        self._fb_ok = 0  # the feedback's receive counters at the last step
        self._fb_bad = 0
        self._k_prev = -1  # the deadline index of the previous step (dbc.step.due)

    def step(self, now: float, k: int, frames: Sequence[Decoded], rx: RxStats, loop: LoopView) -> list[Frame]:
        app = self.app
        k_prev, self._k_prev = self._k_prev, k
        fb = rx.per_message["WG_Feedback"]
        # the E2E state machine sees this step's verdicts on the feedback; the port counted them on receipt
        fb_ok, fb_bad = fb.ok - self._fb_ok, fb.errors - self._fb_bad
        self._fb_ok, self._fb_bad = fb.ok, fb.errors
        for frame in frames:
            sig = frame.signals
            if frame.name == "WG_Feedback":
                app.on_feedback(
                    now, sig["Feedback_SensorVoltage"], sig["Feedback_MotorFault"] == 1, sig["Feedback_OverTemp"] == 1
                )
            elif frame.name == "WG_Demand":
                app.on_demand(
                    now, int(sig["Demand_Mode"]), sig["Demand_Position"], int(sig["Demand_Request"]), sig["Demand_Duty"]
                )
            elif frame.name == "ENG_Status":
                app.on_engine(now, sig["Engine_Speed"], sig["Engine_Load"])
            elif frame.name in DIAG_RX:
                self.isotp.on_frame(now, frame.data, DIAG_RX[frame.name])
                self.diag_active = True
        app.on_feedback_e2e(now, fb_ok, fb_bad)
        if rx.foreign != self._foreign or (self.app.cfg.authenticated and _auth_failed(rx) != self._auth_failed):
            self._intrusion(now, rx)
        if app.reset_stats:  # RESET_STATS: the receive and loop counters the ECU publishes start again
            app.reset_stats = False
            rx.reset()
            loop.reset()
            self._fb_ok = self._fb_bad = 0
            self._foreign = self._foreign_cmd = self._auth_failed = 0
        energised, duty = app.step(now)
        out = self.out
        out.send("WG_Command", {"Command_Mode": 1 if energised else 0, "Command_Duty": min(max(duty, 0.0), 100.0)})
        changed = app.monitors.changed
        if changed or app.security.changed:
            changed += app.security.changed
            app.security.changed.clear()
            for dtc in dict.fromkeys(changed):  # each changed DTC once, in order
                self._send_dtc(dtc)
            changed.clear()
        if due(k_prev, k, 10):
            self._send_status()
            dtcs = list(app.monitors.dtcs.values())
            dtcs += app.security.reported()  # the security DTCs join once they have failed since a clear
            self._send_dtc(dtcs[self._dtc_row % len(dtcs)])
            self._dtc_row += 1
        if due(k_prev, k, 100):
            self._send_slow(rx, loop)
        if self.diag_active:
            self._diagnostics(now, rx, loop)
        return out.take()

    def _intrusion(self, now: float, rx: RxStats) -> None:
        """Frames on the ECU's own IDs from another sender, or failing their MAC, since the last step."""
        cmd = rx.foreign_ids.get(self.command_id, 0)
        foreign_cmd = cmd - self._foreign_cmd
        foreign_other = rx.foreign - self._foreign - foreign_cmd
        auth = _auth_failed(rx)
        self.app.security.sample(now, foreign_cmd, foreign_other, auth - self._auth_failed)
        self._foreign, self._foreign_cmd, self._auth_failed = rx.foreign, cmd, auth

    def _diagnostics(self, now: float, rx: RxStats, loop: LoopView) -> None:
        """One step of the UDS server: at most one request served, at most two ISO-TP frames sent."""
        tp, uds = self.isotp, self.uds
        if uds.reset_requested and not tp.sending:
            self.restart()
        if not tp.sending:
            response = None
            request = tp.take()
            if request is not None:
                response = uds.handle(now, request[0], request[1], self.app, Context(rx, loop))
            else:
                response = uds.poll(now, self.app)
            if response is not None:
                tp.send(now, response)
        for data in tp.poll(now):
            self.out.raw(self.resp_id, data)

    def restart(self) -> None:
        """ECUReset: the application starts again (de-energised, INIT) with the calibration it had.

        The learned (or written) calibration, the learned motor model and the DTC
        memory are kept, as a real ECU keeps them in non-volatile memory; a new
        operation cycle begins.
        """
        old = self.app
        params = getattr(old.controller, "p", old.cfg.controller_params)
        cfg = replace(
            old.cfg,
            calibration=old.calibration,
            controller_params=params,
            autofind_at_start=old.cfg.autofind_at_start and old.calibration.source == "nominal",
            plant=old.plant,
        )
        self.app = EcuApp(cfg)
        self.app.fit_runner = self.fit_runner
        self.app.monitors.new_cycle(old.monitors)
        self.app.security.new_cycle(old.security)
        self.uds.restart()
        self.restarts += 1

    def _send_status(self) -> None:
        app = self.app
        self.out.send(
            "ECU_Status",
            {
                "Status_Mode": int(app.mode),
                "Status_Position": min(max(app.position_pct, -50.0), 150.0),
                "Status_Speed": min(max(app.speed_pct_s, -3000.0), 3000.0),
                "Status_Duty": round(min(max(app.duty_pct, 0.0), 100.0) * 2) / 2,
                "Status_DtcActive": 1 if app.monitors.any_active or app.security.any_active else 0,
                "Status_DtcConfirmed": 1 if app.monitors.any_confirmed or app.security.any_confirmed else 0,
                "Status_BoostLimitRequest": 1 if app.boost_limit else 0,
                "Status_StopsLearned": 1 if app.calibration.source != "nominal" else 0,
                "Status_PulsationFilter": 1 if app.pulsation_active else 0,
                "Status_FeedbackE2E": int(app.e2e_state),
                "Status_Intrusion": 1 if app.security.intrusion else 0,
            },
        )

    def _send_dtc(self, dtc: Dtc) -> None:
        st = dtc.status
        self.out.send(
            "ECU_Dtc",
            {
                "Dtc_Index": int(dtc.id),
                "Dtc_Code": dtc.code,
                "Dtc_TestFailed": st & 1,
                "Dtc_TestFailedThisCycle": (st >> 1) & 1,
                "Dtc_Pending": (st >> 2) & 1,
                "Dtc_Confirmed": (st >> 3) & 1,
                "Dtc_NotCompletedSinceClear": (st >> 4) & 1,
                "Dtc_FailedSinceClear": (st >> 5) & 1,
                "Dtc_NotCompletedThisCycle": (st >> 6) & 1,
                "Dtc_WarningIndicator": (st >> 7) & 1,
                "Dtc_Occurrences": dtc.occurrences,
            },
        )

    def _send_slow(self, stats: RxStats, loop: LoopView) -> None:
        app = self.app
        out = self.out
        cal = app.calibration
        out.send(
            "ECU_Learn",
            {
                "Learn_State": int(app.learn_state),
                "Learn_StopVoltageClosed": cal.v_closed,
                "Learn_StopVoltageOpen": cal.v_open,
                "Learn_Duration": min(app.autofind.duration_s if app.autofind else app.learn_duration_s, 65.535),
            },
        )
        names = [*list(RXSTATS_INDEX), "OTHER"]
        name = names[self._rx_row % len(names)]
        self._rx_row += 1
        w = RXSTATS_WRAP
        if name == "OTHER":
            row = {
                "RxStats_Message": int(values.RxStatsMessage.OTHER),
                "RxStats_Lost": stats.foreign % w,
                "RxStats_CrcErrors": stats.fd_frames % w,
                "RxStats_Repeated": stats.unknown_id % w,
                "RxStats_SequenceErrors": stats.dropped_overflow % w,
                "RxStats_Malformed": stats.malformed % w,
            }
        else:
            c = stats.counters(name)
            row = {
                "RxStats_Message": RXSTATS_INDEX[name],
                "RxStats_Lost": c.lost % w,
                "RxStats_CrcErrors": c.crc_errors % w,
                "RxStats_Repeated": c.repeated % w,
                "RxStats_SequenceErrors": c.sequence_errors % w,
                "RxStats_Malformed": (c.length_errors + c.out_of_range) % w,
            }
        out.send("ECU_RxStats", row)
        out.send("ECU_LoopStats", loop_stats_values("EcuLoop", loop))


def _auth_failed(rx: RxStats) -> int:
    """Secured frames received with a MAC that did not verify, over every message."""
    n = 0
    for c in rx.per_message.values():
        n += c.auth_failed
    return n
