"""UDS over ISO-TP on the ECU, driven by udsoncan's Client in simulated time (SimBench + SimTester)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from udsoncan.client import Client
from udsoncan.exceptions import NegativeResponseException

from ecu.app import Mode
from ecu.autofind import LearnState
from ecu.diagnostics import CONFIRMED, DTC_CODES, TEST_FAILED, DtcId
from emulator.faults import FaultId
from harness.nodes.params import ecu_default
from harness.nodes.tester import RESPONSE, SimConnection, SimTester
from harness.sim import SimBench, run_in_sim_time

SENSOR_LOW = DTC_CODES[DtcId.SENSOR_RANGE_LOW]


def nrc(call: Callable[[], Any]) -> int | None:
    """The negative response code ``call`` got, None if it succeeded."""
    try:
        call()
    except NegativeResponseException as err:
        return int(err.response.code)
    return None


def conn(client: Client) -> SimConnection:
    assert isinstance(client.conn, SimConnection)
    return client.conn


def response_frames(bench: SimBench) -> list[bytes]:
    """The ISO-TP frames the ECU sent on 0x7E8 (as the recorder saw them)."""
    return [data for _, fid, data in bench.recorder.frames if fid == RESPONSE]


@pytest.mark.asyncio
async def test_sensor_open_reads_back_as_dtc_status_and_freeze_frame_then_clears() -> None:
    """The fault matrix's sensor-open case over UDS: DTC, status byte, snapshot, extended data, clear."""
    async with SimBench(seed=1, start_pct=60.0, fault_injection=True) as bench:
        bench.demand(60.0)
        await bench.run_for(0.3)
        bench.vehicle.inject(int(FaultId.SENSOR_OPEN))
        await bench.run_for(0.2)
        confirmed_t = bench.ecu.app.monitors.dtcs[DtcId.SENSOR_RANGE_LOW].confirmed_t
        assert confirmed_t is not None
        bench.vehicle.inject(int(FaultId.ENGINE_SPEED_LOST))  # a second DTC: the list needs more than one frame
        await bench.run_for(0.2)
        tester = SimTester(bench.open_bus(), bench.run_for)

        def script(client: Client) -> dict[str, Any]:
            count = client.get_number_of_dtc_by_status_mask(CONFIRMED).service_data.dtc_count
            dtcs = client.get_dtc_by_status_mask(0xFF).service_data.dtcs
            snap = client.get_dtc_snapshot_by_dtc_number(SENSOR_LOW, record_number=1).service_data.dtcs[0]
            ext = client.get_dtc_extended_data_by_dtc_number(SENSOR_LOW, 0xFF).service_data.dtcs[0]
            return {
                "count": count,
                "dtcs": {d.id: d.status.get_byte_as_int() for d in dtcs},
                "snapshot": {s.did: s.data for s in snap.snapshots},
                "ext": {e.record_number: e.raw_data for e in ext.extended_data},
            }

        got = await tester.run(script)
        bench.vehicle.inject(0, action=2)  # every fault cleared; the DTCs stay confirmed until the tester clears
        await bench.run_for(0.3)

        def clear(client: Client) -> tuple[list[int], list[int]]:
            before = client.get_dtc_by_status_mask(CONFIRMED).service_data.dtcs
            client.clear_dtc(0xFFFFFF)
            after = client.get_dtc_by_status_mask(CONFIRMED).service_data.dtcs
            return [d.id for d in before], [d.id for d in after]

        got["before"], got["after"] = await tester.run(clear)
    assert got["count"] == 2
    status = got["dtcs"][SENSOR_LOW]
    assert status & TEST_FAILED and status & CONFIRMED and status & 0x80  # failed, confirmed, MIL
    assert DTC_CODES[DtcId.ENGINE_SPEED_LOST] in got["dtcs"]  # 3 + 2 * 4 bytes: longer than a single frame
    snap = got["snapshot"]
    assert 0.0 <= snap[0x0113] < 0.1  # sensor voltage: open circuit (below the 0.2 V range limit)
    assert snap[0x0114] == pytest.approx(2400, abs=1)  # engine speed
    assert snap[0x0111] == pytest.approx(60.0, abs=0.01)  # demand
    assert snap[0x0110] > 100.0  # 0 V reads beyond the closed stop
    assert snap[0x0115] == pytest.approx(confirmed_t, abs=0.0015)
    assert got["ext"] == {1: b"\x01", 2: b"\x00"}  # one occurrence, aged 0 cycles
    assert sorted(got["before"]) == sorted([SENSOR_LOW, DTC_CODES[DtcId.ENGINE_SPEED_LOST]])
    assert got["after"] == []
    frames = response_frames(bench)
    assert any(f[0] >> 4 == 1 for f in frames) and any(f[0] >> 4 == 2 for f in frames)  # first + consecutive
    assert all(len(f) == 8 and f[0] >> 4 in (0, 1, 2) for f in frames)  # padded SF/FF/CF only


@pytest.mark.asyncio
async def test_write_needs_extended_session_and_security_access_and_survives_a_reset() -> None:
    async with SimBench(seed=1) as bench:
        bench.demand(50.0)
        await bench.run_for(0.3)
        tester = SimTester(bench.open_bus(), bench.run_for)
        default_ff = bench.ecu.app.controller.p.friction_ff_pct  # type: ignore[attr-defined]

        def script(client: Client) -> dict[str, Any]:
            out: dict[str, Any] = {}
            out["default"] = nrc(lambda: client.write_data_by_identifier(0x0120, 2.0))
            out["sa_default"] = nrc(lambda: client.request_seed(1))
            client.change_session(3)
            out["locked"] = nrc(lambda: client.write_data_by_identifier(0x0120, 2.0))
            seed = client.request_seed(1).service_data.seed
            out["wrong_key"] = nrc(lambda: client.send_key(2, bytes(b ^ 0xFF for b in seed)))
            client.unlock_security_access(1)
            out["out_of_range"] = nrc(lambda: client.write_data_by_identifier(0x0121, 60.0))
            client.write_data_by_identifier(0x0120, 2.25)
            out["read"] = client.read_data_by_identifier(0x0120).service_data.values[0x0120]
            client.ecu_reset(1)
            conn(client).sleep(0.05)
            out["after_reset"] = client.read_data_by_identifier(0x0120).service_data.values[0x0120]
            out["relocked"] = nrc(lambda: client.write_data_by_identifier(0x0120, 2.0))  # default session again
            return out

        got = await tester.run(script)
        app = bench.ecu.app
        assert bench.ecu.restarts == 1
        assert app.controller.p.friction_ff_pct == pytest.approx(2.25)  # type: ignore[attr-defined]
        assert app.calibration.source == "eol" and app.mode is Mode.POSITION_CONTROL
    assert default_ff == pytest.approx(ecu_default().controller_params.friction_ff_pct)  # the shipped calibration's
    assert default_ff != pytest.approx(2.25)  # so the write is seen
    assert got == {
        "default": 0x7F,
        "sa_default": 0x7F,
        "locked": 0x33,
        "wrong_key": 0x35,
        "out_of_range": 0x31,
        "read": pytest.approx(2.25),
        "after_reset": pytest.approx(2.25),
        "relocked": 0x7F,
    }


@pytest.mark.asyncio
async def test_negative_responses_suppression_functional_addressing_and_s3() -> None:
    async with SimBench(seed=1) as bench:
        bench.demand(50.0)
        await bench.run_for(0.2)
        tester = SimTester(bench.open_bus(), bench.run_for)

        def script(client: Client) -> dict[str, Any]:
            c = conn(client)
            raw = c.request
            out: dict[str, Any] = {
                "0x11": raw(b"\x23\x00\x00"),  # ReadMemoryByAddress: not here
                "0x12": nrc(lambda: client.change_session(2)),  # programming session
                "0x13": raw(b"\x22\x01"),
                "0x31": raw(b"\x22\x12\x34"),  # no such DID (udsoncan would refuse to ask)
                "0x7F": raw(b"\x31\x03\xff\x00"),  # routines: extended session only
                "0x7E": nrc(lambda: client.ecu_reset(3)),  # soft reset: extended session only
                "functional 0x11": raw(b"\x23\x00\x00", functional=True),
                "functional 0x31": raw(b"\x22\x12\x34", functional=True),
                "functional ok": raw(b"\x22\xf1\x88", functional=True),
                "suppressed": raw(b"\x3e\x80"),
                "suppressed functional": raw(b"\x3e\x80", functional=True),
            }
            client.change_session(3)
            out["0x24 results"] = raw(b"\x31\x03\xff\x00")
            out["0x24 key"] = raw(b"\x27\x02\x00\x00\x00\x00")
            for attempt in range(3):
                seed = client.request_seed(1).service_data.seed
                out[f"key {attempt}"] = nrc(lambda seed=seed: client.send_key(2, bytes(b ^ 1 for b in seed)))
            out["0x37"] = nrc(lambda: client.request_seed(1))
            out["0x31 routine"] = nrc(lambda: client.start_routine(0x1234))
            c.sleep(4.0)
            client.tester_present()  # keeps the extended session
            c.sleep(4.0)
            out["kept"] = raw(b"\x31\x03\xff\x00")
            c.sleep(5.2)  # S3 runs out
            out["s3"] = raw(b"\x31\x03\xff\x00")
            return out

        got = await tester.run(script)
    assert got == {
        "0x11": b"\x7f\x23\x11",
        "0x12": 0x12,
        "0x13": b"\x7f\x22\x13",
        "0x31": b"\x7f\x22\x31",
        "0x7F": b"\x7f\x31\x7f",
        "0x24 results": b"\x7f\x31\x24",
        "0x7E": 0x7E,
        "functional 0x11": None,
        "functional 0x31": None,
        "functional ok": b"\x62\xf1\x88WGBECU01",
        "suppressed": None,
        "suppressed functional": None,
        "0x24 key": b"\x7f\x27\x24",
        "key 0": 0x35,
        "key 1": 0x35,
        "key 2": 0x36,
        "0x37": 0x37,
        "0x31 routine": 0x31,
        "kept": b"\x7f\x31\x24",
        "s3": b"\x7f\x31\x7f",
    }


@pytest.mark.asyncio
async def test_autofind_routine_answers_pending_then_the_result() -> None:
    async with SimBench(seed=1, calibration="nominal") as bench:
        bench.demand(50.0)
        await bench.run_for(0.3)
        tester = SimTester(bench.open_bus(), bench.run_for)
        unit_stops = bench.unit.stop_voltages()

        def script(client: Client) -> dict[str, Any]:
            out: dict[str, Any] = {"default": nrc(lambda: client.start_routine(0xFF00))}
            client.change_session(3)
            out["start"] = client.start_routine(0xFF00).service_data.routine_status_record
            out["results"] = client.get_routine_result(0xFF00).service_data.routine_status_record
            out["stops"] = client.read_data_by_identifier(0x0100).service_data.values[0x0100]
            conn(client).sleep(0.05)  # the recorder (the vehicle side's port) reads every 10 ms
            return out

        got = await tester.run(script)
        app = bench.ecu.app
        assert app.calibration.source == "autofind" and app.learn_state is LearnState.DONE
    assert got["default"] == 0x7F
    record = got["start"]
    assert record[0] == int(LearnState.DONE) and got["results"] == record
    v_closed, v_open = int.from_bytes(record[1:3], "big") * 1e-4, int.from_bytes(record[3:5], "big") * 1e-4
    assert v_closed == pytest.approx(unit_stops[0], abs=0.02) and v_open == pytest.approx(unit_stops[1], abs=0.02)
    assert got["stops"]["source"] == 2 and got["stops"]["learn_state"] == int(LearnState.DONE)
    frames = response_frames(bench)
    pending = [f for f in frames if f[:4] == b"\x03\x7f\x31\x78"]
    assert len(pending) >= 2  # at the start, and again every 2 s while the find runs
    final = next(i for i, f in enumerate(frames) if f[0] >> 4 == 1 and f[2:4] == b"\x71\x01")  # a first frame
    assert frames.index(pending[0]) < final


async def _step_run(tester_hz: float | None) -> tuple[list[float], tuple[float, ...], list[dict[str, float]]]:
    async with SimBench(seed=3, start_pct=20.0) as bench:
        bench.demand(20.0)
        await bench.run_for(0.3)
        bench.demand(80.0)
        polled: list[dict[str, float]] = []
        if tester_hz is None:
            await bench.run_for(1.5)
        else:
            tester = SimTester(bench.open_bus(), bench.run_for)

            def script(client: Client) -> None:
                for _ in range(12):
                    polled.append(client.read_data_by_identifier([0x0101, 0x0103]).service_data.values)
                    conn(client).sleep(1.0 / tester_hz - 0.001 * 3)

            await tester.run(script)
            assert bench.now < 1.8
            await bench.run_for(1.8 - bench.now)
        _, pos = bench.trace.signal("Truth_Position")
        stats = bench.nodes["ecu"].loop_stats
        loop = (stats.max_s, float(stats.late), *stats.recent_percentiles())
        return list(pos[pos.size // 6 :]), loop, polled


def test_a_10_hz_tester_leaves_the_loop_and_the_control_unchanged() -> None:
    # each run on a fresh simulated-time loop: both start at t = 0
    quiet_pos, quiet_loop, _ = run_in_sim_time(lambda: _step_run(None))
    busy_pos, busy_loop, polled = run_in_sim_time(lambda: _step_run(10.0))
    assert len(polled) == 12 and all(0x0101 in p and 0x0103 in p for p in polled)
    assert polled[-1][0x0101]["mode"] == int(Mode.POSITION_CONTROL)
    assert polled[-1][0x0101]["position_pct"] == pytest.approx(80.0, abs=1.0)
    assert busy_loop == pytest.approx(quiet_loop, abs=1e-9)  # on time; the tester's timers add rounding only
    assert busy_pos == quiet_pos  # the valve moved exactly as without the tester


@pytest.mark.asyncio
async def test_reset_stats_request_zeroes_the_ecus_published_counters() -> None:
    """Demand_Request RESET_STATS: the ECU's receive and loop counters start again (ECU_RxStats shows it)."""
    import can

    from dbc.values import DemandRequest
    from harness.sim import SimBench

    async with SimBench(seed=1, start_pct=50.0) as bench:
        bench.demand(50.0)
        bus = bench.open_bus()
        try:
            for _ in range(5):  # WG_Demand with a CRC that cannot be right: counted as CRC errors
                bus.send(can.Message(arbitration_id=0x210, data=bytes([0x5A, 0, 0, 0, 0, 0]), is_extended_id=False))
                await bench.run_for(0.01)
        finally:
            bus.shutdown()
        await bench.run_for(0.9)  # every RxStats row published at least twice
        t_reset = bench.now
        bench.vehicle.send_request(int(DemandRequest.RESET_STATS))
        await bench.run_for(1.0)
        t, crc = bench.trace.signal("RxStats_CrcErrors")
        assert crc[t < t_reset].max() >= 5
        assert crc[t > t_reset + 0.1].max() == 0
