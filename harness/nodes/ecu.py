"""The ECU node: the ECU application behind the DBC.

Per 1 ms tick: take feedback, demand and engine frames, run one controller
sample, send WG_Command; every 10 ms ECU_Status and one ECU_Dtc (round
robin), and at once the ECU_Dtc of every DTC whose status byte changed;
every 100 ms ECU_Learn, one ECU_RxStats row and ECU_LoopStats.
"""

from __future__ import annotations

import can

from dbc import values
from dbc.codec import Codec
from ecu.app import EcuApp, EcuConfig
from ecu.diagnostics import Dtc
from harness.runtime.clock import Clock
from harness.runtime.drive import BusPort, Node, publish_loop_stats

RX = ("WG_Feedback", "WG_Demand", "ENG_Status")
TX = ("WG_Command", "ECU_Status", "ECU_Learn", "ECU_Dtc", "ECU_RxStats", "ECU_LoopStats")
RXSTATS_INDEX = {m.name: int(m) for m in values.RxStatsMessage if m is not values.RxStatsMessage.UNKNOWN_ID}


class EcuNode(Node):
    """Controller side of the bench on one bus connection."""

    name = "ecu"
    period_s = 0.001

    def __init__(self, clock: Clock, bus_port: BusPort, config: EcuConfig | None = None) -> None:
        super().__init__(clock, bus_port)
        self.app = EcuApp(config)
        self._rx_row = 0
        self._dtc_row = 0

    @staticmethod
    def make_port(bus: can.BusABC, codec: Codec) -> BusPort:
        """The bus port with this node's receive and transmit sets."""
        return BusPort(bus, codec, RX, TX)

    def tick(self, now: float) -> None:
        app = self.app
        fb = self.port.stats.per_message["WG_Feedback"]
        fb_ok, fb_bad = fb.ok, fb.errors
        for frame in self.port.poll():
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
        app.on_feedback_e2e(now, fb.ok - fb_ok, fb.errors - fb_bad)
        energised, duty = app.step(now)
        port = self.port
        port.send(
            "WG_Command", {"Command_Mode": 1 if energised else 0, "Command_Duty": min(max(duty, 0.0), 100.0)}, now
        )
        k = self.k
        changed = app.monitors.changed
        if changed:
            for dtc in dict.fromkeys(changed):  # each changed DTC once, in order
                self._send_dtc(dtc, now)
            changed.clear()
        if k % 10 == 0:
            self._send_status(now)
            dtcs = list(app.monitors.dtcs.values())
            self._send_dtc(dtcs[self._dtc_row % len(dtcs)], now)
            self._dtc_row += 1
        if k % 100 == 0:
            self._send_slow(now)

    def _send_status(self, now: float) -> None:
        app = self.app
        self.port.send(
            "ECU_Status",
            {
                "Status_Mode": int(app.mode),
                "Status_Position": min(max(app.position_pct, -50.0), 150.0),
                "Status_Speed": min(max(app.speed_pct_s, -3000.0), 3000.0),
                "Status_Duty": round(min(max(app.duty_pct, 0.0), 100.0) * 2) / 2,
                "Status_DtcActive": 1 if app.monitors.any_active else 0,
                "Status_DtcConfirmed": 1 if app.monitors.any_confirmed else 0,
                "Status_BoostLimitRequest": 1 if app.boost_limit else 0,
                "Status_StopsLearned": 1 if app.calibration.source != "nominal" else 0,
                "Status_PulsationFilter": 1 if app.pulsation_active else 0,
                "Status_FeedbackE2E": int(app.e2e_state),
            },
            now,
        )

    def _send_dtc(self, dtc: Dtc, now: float) -> None:
        st = dtc.status
        self.port.send(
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
            now,
        )

    def _send_slow(self, now: float) -> None:
        app = self.app
        port = self.port
        cal = app.calibration
        port.send(
            "ECU_Learn",
            {
                "Learn_State": int(app.learn_state),
                "Learn_StopVoltageClosed": cal.v_closed,
                "Learn_StopVoltageOpen": cal.v_open,
                "Learn_Duration": min(app.autofind.duration_s if app.autofind else app.learn_duration_s, 65.535),
            },
            now,
        )
        names = [*list(RXSTATS_INDEX), "UNKNOWN_ID"]
        name = names[self._rx_row % len(names)]
        self._rx_row += 1
        stats = port.stats
        if name == "UNKNOWN_ID":
            row = {
                "RxStats_Message": int(values.RxStatsMessage.UNKNOWN_ID),
                "RxStats_Lost": 0,
                "RxStats_CrcErrors": 0,
                "RxStats_Repeated": 0,
                "RxStats_SequenceErrors": 0,
                "RxStats_Malformed": min(stats.unknown_id + stats.malformed, 255),
            }
        else:
            c = stats.counters(name)
            row = {
                "RxStats_Message": RXSTATS_INDEX[name],
                "RxStats_Lost": min(c.lost, 255),
                "RxStats_CrcErrors": min(c.crc_errors, 255),
                "RxStats_Repeated": min(c.repeated, 255),
                "RxStats_SequenceErrors": min(c.sequence_errors, 255),
                "RxStats_Malformed": min(c.length_errors + c.out_of_range, 255),
            }
        port.send("ECU_RxStats", row, now)
        publish_loop_stats(port, "ECU_LoopStats", "EcuLoop", self.loop_stats, now)
