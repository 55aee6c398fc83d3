"""Every receive path survives arbitrary frames, and rejected frames change no application state."""

from __future__ import annotations

import can
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbc import default_codec
from dbc.e2e import e2e_crc
from harness.experiments.fuzz import _Bench, fuzz

CODEC = default_codec()
KNOWN_IDS = sorted(CODEC.by_id)

frame = st.builds(
    lambda fid, data, ext, err, rtr, fix_crc: (fid, data, ext, err, rtr, fix_crc),
    st.one_of(st.sampled_from(KNOWN_IDS), st.integers(0, 0x7FF)),
    st.binary(min_size=0, max_size=8),
    st.booleans(),
    st.sampled_from([False] * 9 + [True]),
    st.sampled_from([False] * 9 + [True]),
    st.booleans(),
)


def _message(fid: int, data: bytes, ext: bool, err: bool, rtr: bool, fix_crc: bool) -> can.Message:
    spec = CODEC.by_id.get(fid)
    if fix_crc and spec is not None and len(data) == spec.length:
        buf = bytearray(data)
        buf[0] = e2e_crc(spec.data_id, buf)  # passes the CRC: the values themselves are random
        data = bytes(buf)
    if err:
        return can.Message(is_error_frame=True, arbitration_id=0, is_extended_id=False)
    if rtr:
        return can.Message(arbitration_id=fid, is_remote_frame=True, dlc=len(data), is_extended_id=ext)
    return can.Message(arbitration_id=fid, data=data, is_extended_id=ext)


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(frame, min_size=40, max_size=60))
def test_no_receive_path_raises(frames: list[tuple[int, bytes, bool, bool, bool, bool]]) -> None:
    """~12 500 hypothesis frames into the emulator, the ECU and the harness node while they run."""
    bench = _Bench(CODEC, seed=1)
    try:
        for i, f in enumerate(frames):
            bench.injector.send(_message(*f))
            if i % 8 == 7:
                bench.tick()
        bench.tick()
        bench.tick()
    finally:
        bench.close()


def test_fuzz_robustness_mixture() -> None:
    report = fuzz(20_000, seed=3, integrity=False)
    assert report.exceptions == []
    assert report.frames == 20_000 and report.kinds["valid-crc"] > 3000
    assert report.rejected > 15_000


def test_fuzz_rejected_frames_leave_the_state_alone() -> None:
    report = fuzz(20_000, seed=4, integrity=True)
    assert report.exceptions == []
    assert report.foreign == []
    assert report.accepted > 5000  # the nodes' own traffic went on
    assert set(report.kinds) == {"garbage", "bad-crc", "bad-length", "bus-junk", "out-of-range"}


def test_the_integrity_check_sees_a_frame_nobody_sent() -> None:
    """The provenance check has teeth: one valid WG_Demand from outside the nodes is found."""
    bench = _Bench(CODEC, seed=5)
    try:
        for _ in range(20):
            bench.tick()
        assert bench.foreign == []
        fid, data = CODEC.encode(
            "WG_Demand", {"Demand_Mode": 1, "Demand_Position": 77.0, "Demand_Request": 0, "Demand_Duty": 50.0}, 3
        )
        bench.injector.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        bench.tick()
        assert [(name, f) for name, f, _ in bench.foreign] == [("ecu", fid)]
        assert bench.ecu.app.demand_pct == 77.0
    finally:
        bench.close()
