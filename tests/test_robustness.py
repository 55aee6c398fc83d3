"""A node never dies on a bad frame: it counts it and carries on."""

from __future__ import annotations

import can
import pytest

from dbc import default_codec
from dbc.e2e import e2e_crc
from ecu.diagnostics import DtcId
from harness.sim import SimBench

CODEC = default_codec()


def _feedback(counter: int, voltage: float = 2.5) -> bytes:
    values = dict.fromkeys(
        ["Feedback_OverTemp", "Feedback_MotorFault", "Feedback_CommandTimeout", "Feedback_SupplyLow"], 0
    ) | {"Feedback_SensorVoltage": voltage, "Feedback_MotorCurrent": 0.0, "Feedback_Temperature": 60}
    return CODEC.encode("WG_Feedback", values, counter)[1]


@pytest.mark.asyncio
async def test_bad_frames_are_counted_and_the_loop_keeps_running() -> None:
    async with SimBench(seed=1, start_pct=50.0) as bench:
        bench.demand(50.0)
        await bench.run_for(0.2)
        intruder = can.Bus(interface="wgsim", channel=bench.channel, preserve_timestamps=True)
        try:
            fb_id = CODEC.spec("WG_Feedback").frame_id
            good = bytearray(_feedback(3))
            bad_crc = bytearray(good)
            bad_crc[3] ^= 0x10
            frames = [
                can.Message(arbitration_id=fb_id, data=bad_crc, is_extended_id=False),
                can.Message(arbitration_id=fb_id, data=good[:4], is_extended_id=False),  # wrong length
                can.Message(arbitration_id=0x7EE, data=b"\x01\x02", is_extended_id=False),  # unknown ID
                can.Message(arbitration_id=fb_id, data=good, is_extended_id=True),  # extended ID
                can.Message(arbitration_id=fb_id, is_remote_frame=True, dlc=6, is_extended_id=False),
                can.Message(is_error_frame=True, arbitration_id=0, is_extended_id=False),
            ]
            for msg in frames:
                intruder.send(msg)
            await bench.run_for(0.2)
        finally:
            intruder.shutdown()
        stats = bench.nodes["ecu"].port.stats
        fb = stats.counters("WG_Feedback")
        assert fb.crc_errors == 1
        assert fb.length_errors == 1
        assert stats.unknown_id >= 1
        assert stats.malformed == 3
        # still controlling: feedback keeps arriving and the position holds
        assert fb.ok >= 390
        _, y = bench.trace.window("Truth_Position", 0.3, 0.4)
        assert y.size and abs(y.mean() - 50.0) < 1.0  # still holding (the integral is still settling)
        # the ECU reports what it rejected on the bus (ECU_RxStats, round robin every 100 ms)
        await bench.run_for(0.5)
        _, values = bench.trace.message("ECU_RxStats")
        rows = values["RxStats_Message"] == 0  # WG_Feedback
        assert values["RxStats_CrcErrors"][rows].max() == 1


@pytest.mark.asyncio
async def test_a_forged_frame_with_a_wrong_data_id_is_rejected() -> None:
    """Same bytes layout, CRC computed with another message's Data ID: WRONG_CRC, not accepted."""
    async with SimBench(seed=1, start_pct=50.0) as bench:
        bench.demand(50.0)
        await bench.run_for(0.1)
        intruder = can.Bus(interface="wgsim", channel=bench.channel, preserve_timestamps=True)
        try:
            data = bytearray(_feedback(9, voltage=0.3))  # would read as "fully closed"
            data[0] = e2e_crc(CODEC.spec("WG_Command").data_id, data)
            for _ in range(20):
                intruder.send(
                    can.Message(arbitration_id=CODEC.spec("WG_Feedback").frame_id, data=data, is_extended_id=False)
                )
            await bench.run_for(0.1)
        finally:
            intruder.shutdown()
        assert bench.nodes["ecu"].port.stats.counters("WG_Feedback").crc_errors == 20
        # the forged "fully closed" reading was never used: the valve never moved towards closed ...
        _, y = bench.trace.window("Truth_Position", 0.1, 0.2)
        assert y.max() < 50.5
        # ... and a burst of 20 bad frames is more than the E2E window tolerates: safe state, open
        assert bench.ecu.app.e2e_state.name == "INVALID" or bench.ecu.app.monitors.any_confirmed
        assert bench.ecu.app.monitors.dtcs[DtcId.FEEDBACK_E2E].confirmed


@pytest.mark.asyncio
async def test_a_node_that_raises_stops_the_run_with_a_clear_error() -> None:
    from harness.sim import NodeFailedError

    bench = SimBench(seed=1)
    async with bench:
        await bench.run_for(0.01)

        class Broken:
            name, period_s, rx, tx = "ecu", 0.001, bench.ecu.rx, bench.ecu.tx

            def step(self, *args: object) -> list[tuple[int, bytes]]:
                raise RuntimeError("controller bug")

        bench.nodes["ecu"].step = Broken()  # the ECU's step replaced by one that raises
        with pytest.raises(NodeFailedError, match="controller bug"):
            await bench.run_for(0.01)
