"""The per-frame Message builders give what python-can's constructor gives, slot for slot."""

from __future__ import annotations

import can
import pytest

from harness.buses.frames import SLOTS, data_frame, received_copy, tx_frame


def _slots(msg: can.Message) -> dict[str, object]:
    return {name: getattr(msg, name) for name in SLOTS}


def test_the_builders_set_every_slot_of_can_message() -> None:
    assert set(can.Message.__slots__) - {"__weakref__"} == SLOTS


@pytest.mark.parametrize("data", [b"", b"\x01", bytes(range(8)), bytearray(b"\x05\x06")])
def test_tx_frame_equals_the_constructor(data: bytes) -> None:
    ref = can.Message(timestamp=0.125, arbitration_id=0x120, is_extended_id=False, data=data, check=False)
    got = tx_frame(0.125, 0x120, data)
    assert _slots(got) == _slots(ref)
    assert type(got.data) is bytearray
    # a bytearray is taken as it is, as the constructor does
    if isinstance(data, bytearray):
        assert got.data is data


@pytest.mark.parametrize(("fid", "ext"), [(0x120, False), (0x1ABCDEF, True)])
def test_data_frame_equals_the_constructor(fid: int, ext: bool) -> None:
    data = bytearray(b"\x01\x02\x03")
    ref = can.Message(timestamp=2.5, arbitration_id=fid, is_extended_id=ext, data=data, is_rx=True, check=True)
    got = data_frame(2.5, fid, ext, data)
    assert _slots(got) == _slots(ref)
    assert got.data is data


SENT = [
    can.Message(timestamp=1.5, arbitration_id=0x7FF, is_extended_id=False, data=bytes(range(8))),
    can.Message(timestamp=2.0, arbitration_id=0x1ABCDEF, is_extended_id=True, data=b"\x01\x02", is_rx=False),
    can.Message(timestamp=3.0, arbitration_id=0x10, is_extended_id=False, is_remote_frame=True, dlc=4),
    can.Message(timestamp=4.0, arbitration_id=0x11, is_error_frame=True, data=b"\xff"),
    can.Message(timestamp=5.0, arbitration_id=0x12, is_fd=True, bitrate_switch=True, data=bytes(12)),
]


@pytest.mark.parametrize("msg", SENT, ids=["std", "ext", "remote", "error", "fd"])
def test_received_copy_equals_the_constructor(msg: can.Message) -> None:
    ref = can.Message(
        timestamp=msg.timestamp,
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame,
        dlc=msg.dlc,
        data=bytes(msg.data),
        is_fd=msg.is_fd,
        bitrate_switch=msg.bitrate_switch,
        error_state_indicator=msg.error_state_indicator,
        channel="wgsim-x",
        is_rx=True,
        check=False,
    )
    got = received_copy(msg, "wgsim-x")
    assert _slots(got) == _slots(ref)
    assert got.data is not msg.data  # a copy: the sender may reuse its buffer
