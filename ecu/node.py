"""The ECU node: the ECU application behind the DBC.

Per 1 ms tick: take feedback, demand and engine frames, run one controller
sample, send WG_Command; every 10 ms ECU_Status and one ECU_Dtc (round
robin); every 100 ms ECU_Learn, one ECU_RxStats row and ECU_LoopStats.
"""

from __future__ import annotations

import can

from dbc.codec import Codec
from ecu.app import EcuApp, EcuConfig
from harness.clock import Clock
from harness.node import BusPort, Node, publish_loop_stats

RX = ("WG_Feedback", "WG_Demand", "ENG_Status")
TX = ("WG_Command", "ECU_Status", "ECU_Learn", "ECU_Dtc", "ECU_RxStats", "ECU_LoopStats")
RXSTATS_INDEX = {"WG_Feedback": 0, "ENG_Status": 1, "WG_Demand": 2}
E2E_STATE = {"NODATA": 0, "INIT": 1, "VALID": 2, "INVALID": 3}


class EcuNode(Node):
    """Controller side of the bench on one bus connection."""

    name = "ecu"
    period_s = 0.001

    def __init__(self, clock: Clock, bus_port: BusPort, config: EcuConfig | None = None) -> None:
        super().__init__(clock, bus_port)
        self.app = EcuApp(config)
        self._rx_row = 0

    @staticmethod
    def make_port(bus: can.BusABC, codec: Codec) -> BusPort:
        """The bus port with this node's receive and transmit sets."""
        return BusPort(bus, codec, RX, TX)

    def tick(self, now: float) -> None:
        app = self.app
        for frame in self.port.poll():
            sig = frame.signals
            if frame.name == "WG_Feedback":
                app.on_feedback(now, sig["Feedback_SensorVoltage"])
            elif frame.name == "WG_Demand":
                app.on_demand(
                    now, int(sig["Demand_Mode"]), sig["Demand_Position"], int(sig["Demand_Request"]), sig["Demand_Duty"]
                )
            elif frame.name == "ENG_Status":
                app.on_engine(now, sig["Engine_Speed"], sig["Engine_Load"])
        energised, duty = app.step(now)
        port = self.port
        port.send(
            "WG_Command", {"Command_Mode": 1 if energised else 0, "Command_Duty": min(max(duty, 0.0), 100.0)}, now
        )
        k = self.k
        if k % 10 == 0:
            self._send_status(now)
        if k % 100 == 0:
            self._send_slow(now)

    def _send_status(self, now: float) -> None:
        app = self.app
        fb = self.port.stats.counters("WG_Feedback")
        e2e = "NODATA" if fb.ok == 0 else ("VALID" if app.mode.name != "SAFE_STATE" else "INVALID")
        self.port.send(
            "ECU_Status",
            {
                "Status_Mode": int(app.mode),
                "Status_Position": min(max(app.position_pct, -50.0), 150.0),
                "Status_Speed": min(max(app.speed_pct_s, -3000.0), 3000.0),
                "Status_Duty": round(min(max(app.duty_pct, 0.0), 100.0) * 2) / 2,
                "Status_DtcActive": 0,
                "Status_DtcConfirmed": 0,
                "Status_BoostLimitRequest": 0,
                "Status_StopsLearned": 1 if app.calibration.source != "nominal" else 0,
                "Status_PulsationFilter": 1 if app.pulsation_active else 0,
                "Status_FeedbackE2E": E2E_STATE[e2e],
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
                "RxStats_Message": 255,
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
