"""Masquerade, intrusion and authenticated frames in simulated time.

A third node on the bench's bus forges WG_Command the way an attacker who
reads the bus would: a valid CRC and the alive counter after the ECU's
latest, PWM 0 % (the electric valve's closing direction: overboost), once a
millisecond, half a millisecond after the ECU's frame.  Forged WG_Feedback
and HIL_Truth, SecOC on and off and the re-synchronisation of event frames
from a new sender are tested the same way.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

import can
import pytest

from dbc.codec import EVENT_RESYNC_S, Codec, Receiver, default_codec
from dbc.e2e import E2EStatus
from dbc.errors import ConfigError
from dbc.secoc import FUTURE_MS, PAST_MS, TRIES_PER_POLL, SecOc, load_key
from ecu.app import Mode, Request
from ecu.diagnostics import DtcId
from emulator.faults import FaultId
from emulator.step import STREAM_QUIET_S
from harness.sim import SimBench

CODEC = default_codec()
KEY = bytes(range(16))
OTHER_KEY = bytes(range(1, 17))
CMD_ID = CODEC.frame_id("WG_Command")


@dataclass
class Forger:
    """A node that reads the bus and sends ``name`` with the counter after the genuine sender's latest."""

    bus: can.BusABC
    name: str
    values: dict[str, float]
    key: bytes | None = None  # a key of its own (the wrong one) to put a MAC on its frames
    sent: int = 0
    first_t: float = -1.0  # when it sent its first frame

    async def run(self, start: float, stop: float, phase: float = 0.0005) -> None:
        loop = asyncio.get_running_loop()
        fid = CODEC.frame_id(self.name)
        secoc = SecOc(self.key, CODEC.secured()) if self.key is not None else None
        await asyncio.sleep(max(start + phase - loop.time(), 0.0))
        last: int | None = None
        while loop.time() < stop:
            while (msg := self.bus.recv(0.0)) is not None:
                if msg.arbitration_id == fid:
                    last = msg.data[1] & 0x0F
            if last is not None:
                _, data = CODEC.encode(self.name, self.values, (last + 1) & 0x0F)
                if secoc is not None:
                    data = bytes(secoc.protect(fid, data, int(loop.time() * 1000.0 + 1e-6)))
                self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
                if not self.sent:
                    self.first_t = loop.time()
                self.sent += 1
            await asyncio.sleep(0.001)


FORGED_CLOSE = {"Command_Mode": 1, "Command_Duty": 0.0}  # electric: below 50 % closes


async def _attack(bench: SimBench, t_attack: float, t_stop: float, key: bytes | None = None) -> Forger:
    forger = Forger(bench.open_bus(), "WG_Command", FORGED_CLOSE, key)
    task = asyncio.ensure_future(forger.run(t_attack, t_stop))
    await bench.run_for(t_stop - bench.now + 0.002)
    await task
    return forger


@pytest.mark.asyncio
async def test_forged_command_is_detected_and_the_valve_opens_not_closes() -> None:
    async with SimBench(seed=1, start_pct=60.0) as bench:
        bench.engine(2400, 25)
        bench.demand(60.0)
        await bench.run_for(0.5)
        t_attack = bench.now
        forger = await _attack(bench, t_attack, t_attack + 1.5)
        assert forger.sent > 1400
        app = bench.ecu.app
        intrusion = app.security.dtcs[DtcId.COMMAND_INTRUSION]
        # the ECU: the DTC at its next sample after the first forged frame (within 1 ms), de-energised,
        # reported in ECU_Status
        assert intrusion.confirmed and intrusion.confirmed_t is not None
        assert 0.0 < intrusion.confirmed_t - forger.first_t <= 0.001 + 1e-9
        assert app.mode is Mode.SAFE_STATE and not app.energised
        _, status = bench.trace.message("ECU_Status")
        assert status["Status_Intrusion"][-1] == 1 and status["Status_Mode"][-1] == int(Mode.SAFE_STATE)
        t_dtc, dtc = bench.trace.message("ECU_Dtc")
        sent = (dtc["Dtc_Index"] == int(DtcId.COMMAND_INTRUSION)) & (dtc["Dtc_Confirmed"] == 1)
        assert sent.any() and t_dtc[sent][0] - forger.first_t <= 0.001 + 1e-9
        # the emulator: two streams on WG_Command within 5 ms of the first forged frame, obeys neither
        stream = bench.emulator.command_stream
        assert stream.first_t is not None and stream.first_t - forger.first_t <= 0.005
        assert stream.untrusted
        # the valve went the forger's way (closing) by less than 1 % of travel (the forged duty acted for
        # the 2-3 ms before the emulator saw two streams), then the spring and the exhaust open it
        tt, pos = bench.trace.signal("Truth_Position")
        during = tt >= t_attack
        assert pos[during].max() <= pos[~during][-1] + 1.0
        assert pos[-1] < 5.0
        _, fs = bench.trace.message("HIL_FaultStatus")
        assert fs["FaultStatus_CommandUntrusted"].max() == 1


@pytest.mark.asyncio
async def test_after_the_forger_stops_the_emulator_obeys_the_ecu_again() -> None:
    async with SimBench(seed=1, start_pct=60.0) as bench:
        bench.engine(2400, 25)
        bench.demand(60.0)
        await bench.run_for(0.5)
        await _attack(bench, bench.now, bench.now + 0.2)
        await bench.run_for(STREAM_QUIET_S + 0.01)
        assert not bench.emulator.command_stream.untrusted  # not locked out
        # the ECU keeps its safe state until the DTC is cleared, then controls again
        assert bench.ecu.app.mode is Mode.SAFE_STATE
        await bench.run_for(0.2)
        assert bench.ecu.app.mode is Mode.SAFE_STATE
        bench.vehicle.send_request(Request.CLEAR_DTC)
        await bench.run_for(1.5)
        assert bench.ecu.app.mode is Mode.POSITION_CONTROL
        assert not bench.ecu.app.security.intrusion
        assert abs(bench.trace.signal("Truth_Position")[1][-1] - 60.0) < 1.0
        rx = bench.nodes["emulator"].port.stats.counters("WG_Command")
        assert rx.repeated + rx.sequence_errors > 0


@pytest.mark.asyncio
async def test_without_the_reaction_the_forger_would_close_the_valve() -> None:
    # the test above can fail: the same attack on an emulator that trusts any stream closes the valve
    async with SimBench(seed=1, start_pct=60.0) as bench:
        bench.engine(2400, 25)
        bench.demand(60.0)
        await bench.run_for(0.5)
        bench.emulator.command_stream.errors = 10**9  # never two streams
        bench.ecu.app.security.authenticated = True  # the ECU believes the actuator drops forged frames
        await _attack(bench, bench.now, bench.now + 0.3)
        assert bench.trace.signal("Truth_Position")[1][-1] > 90.0


@pytest.mark.asyncio
async def test_forged_feedback_is_a_hil_side_intrusion_report() -> None:
    async with SimBench(seed=1, start_pct=60.0) as bench:
        bench.engine(2400, 25)
        bench.demand(60.0)
        await bench.run_for(0.5)
        t0 = bench.now
        volts = {
            "Feedback_OverTemp": 0,
            "Feedback_MotorFault": 0,
            "Feedback_CommandTimeout": 0,
            "Feedback_SupplyLow": 0,
            "Feedback_SensorVoltage": 2.5,
            "Feedback_MotorCurrent": 0.0,
            "Feedback_Temperature": 40.0,
        }
        forger = Forger(bench.open_bus(), "WG_Feedback", volts)
        task = asyncio.ensure_future(forger.run(t0, t0 + 0.3, phase=0.0002))
        await bench.run_for(0.31)
        await task
        port = bench.nodes["emulator"].port
        fid = CODEC.frame_id("WG_Feedback")
        assert port.stats.foreign_ids[fid] == forger.sent
        _, fs = bench.trace.message("HIL_FaultStatus")
        t_fs, _ = bench.trace.message("HIL_FaultStatus")
        assert fs["FaultStatus_Intrusion"][t_fs < t0].max() == 0
        assert fs["FaultStatus_Intrusion"][-1] == 1
        # the ECU sees two streams on its feedback: an E2E fault, the safe state (valve open)
        assert bench.ecu.app.monitors.dtcs[DtcId.FEEDBACK_E2E].confirmed
        assert bench.ecu.app.mode is Mode.SAFE_STATE


@pytest.mark.asyncio
async def test_with_a_key_forged_commands_are_dropped_and_control_holds() -> None:
    async with SimBench(seed=1, start_pct=60.0, key=KEY) as bench:
        bench.engine(2400, 25)
        bench.demand(60.0)
        await bench.run_for(0.5)
        t_attack = bench.now
        forger = await _attack(bench, t_attack, t_attack + 0.5, key=OTHER_KEY)
        emu = bench.nodes["emulator"].port.stats.counters("WG_Command")
        assert emu.auth_failed == forger.sent  # every forged frame counted and dropped
        assert emu.repeated == 0 and emu.sequence_errors == 0  # they never reached the counter check
        assert not bench.emulator.command_stream.untrusted
        app = bench.ecu.app
        assert app.security.dtcs[DtcId.COMMAND_INTRUSION].confirmed  # still detected
        assert app.mode is Mode.POSITION_CONTROL  # control holds
        _, pos = bench.trace.signal("Truth_Position")
        assert abs(pos[-1] - 60.0) < 1.0
        _, fs = bench.trace.message("HIL_FaultStatus")
        assert fs["FaultStatus_AuthFailed"][-1] == 1


@pytest.mark.asyncio
async def test_with_a_key_forged_feedback_is_dropped_and_raises_auth_failed() -> None:
    async with SimBench(seed=1, start_pct=60.0, key=KEY) as bench:
        bench.engine(2400, 25)
        bench.demand(60.0)
        await bench.run_for(0.5)
        volts = {
            "Feedback_OverTemp": 0,
            "Feedback_MotorFault": 0,
            "Feedback_CommandTimeout": 0,
            "Feedback_SupplyLow": 0,
            "Feedback_SensorVoltage": 2.5,
            "Feedback_MotorCurrent": 0.0,
            "Feedback_Temperature": 40.0,
        }
        forger = Forger(bench.open_bus(), "WG_Feedback", volts, key=OTHER_KEY)
        task = asyncio.ensure_future(forger.run(bench.now, bench.now + 0.3, phase=0.0002))
        await bench.run_for(0.31)
        await task
        fb = bench.nodes["ecu"].port.stats.counters("WG_Feedback")
        # a 16-bit MAC: a forged frame passes by chance about once in 16 000 (dbc.secoc); of these 300 one
        # does, and the genuine frames of the next FUTURE_MS ms then fail as older than the one accepted
        assert forger.sent - 1 <= fb.auth_failed <= forger.sent + FUTURE_MS + 1 and fb.repeated == 0
        app = bench.ecu.app
        assert app.security.dtcs[DtcId.AUTH_FAILED].confirmed
        assert not app.monitors.dtcs[DtcId.FEEDBACK_E2E].failed
        assert app.mode is Mode.POSITION_CONTROL


@pytest.mark.asyncio
async def test_a_bench_with_a_key_meets_the_step_spec_and_counts_nothing() -> None:
    async with SimBench(seed=2, start_pct=20.0, key=KEY) as bench:
        bench.engine(2400, 25)
        bench.demand(20.0)
        await bench.run_for(0.5)
        bench.demand(75.0)
        await bench.run_for(1.0)
        assert abs(bench.trace.signal("Truth_Position")[1][-1] - 75.0) < 0.5
        for name in ("emulator", "ecu"):
            for c in bench.nodes[name].port.stats.per_message.values():
                assert c.errors == 0 and c.auth_failed == 0
        assert not bench.ecu.app.security.any_confirmed
        # the secured frames went out with their MAC: DLC 8
        lengths = {len(d) for _, fid, d in bench.recorder.frames if fid == CMD_ID}
        assert lengths == {8}


def test_secoc_verifies_its_own_frames_and_rejects_a_wrong_key_old_freshness_and_missing_mac() -> None:
    tx = SecOc(KEY, CODEC.secured())
    rx = SecOc(KEY, CODEC.secured())
    wrong = SecOc(OTHER_KEY, CODEC.secured())
    _, pdu = CODEC.encode("WG_Command", FORGED_CLOSE, 3)
    frame = tx.protect(CMD_ID, pdu, 1000)
    assert len(frame) == 8 and frame[:4] == pdu
    assert rx.verify(CMD_ID, frame, 1001) == pdu
    assert rx.verify(CMD_ID, frame, 1001) is None  # the same freshness twice: a replay
    assert rx.verify(CMD_ID, wrong.protect(CMD_ID, pdu, 1002), 1002) is None
    assert rx.verify(CMD_ID, pdu, 1002) is None  # no MAC
    assert rx.verify(CMD_ID, pdu[:3], 1002) == pdu[:3]  # another length: judged as without a key
    late = tx.protect(CMD_ID, pdu, 1003)
    assert rx.verify(CMD_ID, late, 1003 + PAST_MS + 1) is None  # held back too long
    # the receiver's state moved on only with the verified frame; a fresh frame still verifies
    assert rx.verify(CMD_ID, tx.protect(CMD_ID, pdu, 1010), 1010) == pdu


def test_receiver_with_secoc_counts_a_wrong_mac_before_the_sequence() -> None:
    codec = Codec()
    rx = Receiver(codec, ("WG_Command",), secoc=SecOc(KEY, codec.secured()))
    tx = SecOc(KEY, codec.secured())
    rx.now_ms = 100
    _, pdu = codec.encode("WG_Command", FORGED_CLOSE, 0)
    assert rx.decode(CMD_ID, tx.protect(CMD_ID, pdu, 100)).status is E2EStatus.OK
    _, forged = codec.encode("WG_Command", FORGED_CLOSE, 1)
    assert rx.decode(CMD_ID, forged + b"\0\0\0\0").status is E2EStatus.WRONG_MAC
    _, pdu = codec.encode("WG_Command", FORGED_CLOSE, 1)
    rx.now_ms = 101
    assert rx.decode(CMD_ID, tx.protect(CMD_ID, pdu, 101)).status is E2EStatus.OK  # the sequence went on


@pytest.mark.parametrize(
    ("text", "ok"),
    [("00112233445566778899aabbccddeeff\n", True), ("0011", False), ("zz" * 16, False), ("", False)],
)
def test_load_key(tmp_path, text: str, ok: bool) -> None:
    path = tmp_path / "bench.key"
    path.write_text(text)
    if ok:
        assert load_key(path) == bytes.fromhex(text.strip())
    else:
        with pytest.raises(ConfigError, match="hex digits"):
            load_key(path)
    with pytest.raises(ConfigError, match="cannot read"):
        load_key(tmp_path / "missing.key")


def test_event_frames_resynchronise_after_a_gap() -> None:
    codec = Codec()
    rx = Receiver(codec, ("HIL_FaultInject",))
    fid = codec.frame_id("HIL_FaultInject")
    values = {"Fault_Action": 1, "Fault_Id": 1, "Fault_Mode": 0, "Fault_Param": 0.0, "Fault_Duration": 0}

    def send(counter: int, now: float) -> E2EStatus:
        rx.now = now
        return rx.decode(fid, codec.encode("HIL_FaultInject", values, counter)[1]).status

    assert send(0, 1.0) is E2EStatus.OK
    assert send(1, 1.01) is E2EStatus.OK
    assert send(1, 1.02) is E2EStatus.REPEATED  # within the window: checked as ever
    assert send(9, 1.03) is E2EStatus.WRONG_SEQUENCE
    # a new sender starts at 0 again: accepted after the gap, whatever its counter
    assert send(0, 1.03 + EVENT_RESYNC_S) is E2EStatus.OK
    assert send(1, 1.04 + EVENT_RESYNC_S) is E2EStatus.OK


@pytest.mark.asyncio
async def test_a_second_injector_is_accepted_and_dropped_requests_are_refused() -> None:
    async with SimBench(seed=1, start_pct=60.0, fault_injection=True) as bench:
        bench.engine(2400, 25)
        bench.demand(60.0)
        await bench.run_for(0.3)
        bench.vehicle.inject(FaultId.SENSOR_OFFSET, param=0.01)
        await bench.run_for(0.2)
        # a second process: its own counter from 0 (the bench's injector's was 0 too: REPEATED before)
        bus = bench.open_bus()
        fid = CODEC.frame_id("HIL_FaultInject")
        clear = {"Fault_Action": 2, "Fault_Id": 0, "Fault_Mode": 0, "Fault_Param": 0.0, "Fault_Duration": 0}
        _, data = CODEC.encode("HIL_FaultInject", clear, 0)
        bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        await bench.run_for(0.01)
        assert not bench.emulator.faults.active
        # the same frame again at once: REPEATED, dropped and refused
        bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        await bench.run_for(0.2)
        _, fs = bench.trace.message("HIL_FaultStatus")
        assert fs["FaultStatus_Refused"][-1] == 1
        assert bench.nodes["emulator"].port.stats.counters("HIL_FaultInject").repeated == 1


def test_a_flood_of_forged_frames_costs_a_poll_at_most_its_budget() -> None:
    rx = SecOc(KEY, CODEC.secured())
    _, pdu = CODEC.encode("WG_Command", FORGED_CLOSE, 0)
    forged = pdu + b"\0\0\0\0"
    rx.budget = TRIES_PER_POLL
    for _ in range(50):  # the genuine sender silent: every forged frame would try the whole window
        assert rx.verify(CMD_ID, forged, 10_000) is None
    assert rx.tries == TRIES_PER_POLL < 50 * (PAST_MS + FUTURE_MS + 1)


class EchoingBus(can.BusABC):
    """A bus that hands a node's own frames back as received (``is_rx`` true), as python-can's udp_multicast."""

    def __init__(self) -> None:
        super().__init__(channel="echo")
        self.queue: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.queue.append(can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data), is_extended_id=False))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self.queue.pop(0) if self.queue else None), False


def test_own_echoes_with_is_rx_true_are_told_from_forged_frames_by_what_was_sent() -> None:
    from harness.runtime.port import BusPort

    bus = EchoingBus()
    port = BusPort(bus, CODEC, ("WG_Feedback",), ("WG_Command",))
    _, own = CODEC.encode("WG_Command", FORGED_CLOSE, 5)
    port.send_frame(CMD_ID, own, 0.0)
    _, forged = CODEC.encode("WG_Command", FORGED_CLOSE, 6)
    bus.queue.append(can.Message(arbitration_id=CMD_ID, data=forged, is_extended_id=False))
    bus.queue.append(can.Message(arbitration_id=CMD_ID, data=own, is_extended_id=False))  # a replay of it
    port.poll(0.001)
    assert port.stats.own_echo == 1  # the echo, once
    assert port.stats.foreign == 2 and port.stats.foreign_ids == {CMD_ID: 2}  # the forgery and the replay
    bus.shutdown()


@pytest.mark.asyncio
async def test_the_intrusion_dtc_is_read_over_uds_and_cleared_with_the_others() -> None:
    from ecu.uds import UdsServer

    async with SimBench(seed=1, start_pct=60.0) as bench:
        bench.engine(2400, 25)
        bench.demand(60.0)
        await bench.run_for(0.2)
        await _attack(bench, bench.now, bench.now + 0.05)
        app = bench.ecu.app
        uds = UdsServer()
        response = uds.handle(bench.now, b"\x19\x02\x08", False, app, None)  # type: ignore[arg-type]
        assert response is not None and (0xF00096).to_bytes(3, "big") + b"\xaf" in response  # failed, confirmed, MIL
        assert uds.handle(bench.now, b"\x14\xff\xff\xff", False, app, None) == b"\x54"  # type: ignore[arg-type]
        assert not app.security.intrusion and not app.security.safe_state
