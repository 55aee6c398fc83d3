"""The per-frame Message builders give what python-can's constructor gives, slot for slot."""

from __future__ import annotations

import gc
import importlib
import os
import subprocess
import sys

import can
import pytest

from harness import native
from harness.buses import frames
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


def test_the_c_helper_is_used_exactly_when_the_hot_path_is_compiled() -> None:
    assert set(frames.MESSAGE_SLOTS) == SLOTS and len(frames.MESSAGE_SLOTS) == len(SLOTS)
    assert (frames.MAKE is not None) == native.status().startswith("compiled")


@pytest.mark.skipif(frames.MAKE is None, reason="the C helper runs only with the compiled hot path (make setup)")
def test_the_c_helper_stores_new_references_and_refuses_what_it_cannot_build() -> None:
    helper = importlib.import_module("harness.buses._msgslots")
    marker = object()  # no interning: its count moves only by what the messages hold
    before = sys.getrefcount(marker)
    make = frames.MAKE
    made = [make(marker, 1, False, False, False, marker, False, True, False, False, bytearray(), 0)]
    made += [make(marker, 2, False, False, False, None, False, True, False, False, bytearray(), 0) for _ in range(99)]
    assert sys.getrefcount(marker) - before == 2 + 99
    assert made[0].timestamp is marker and made[0].channel is marker and made[1].arbitration_id == 2
    del made
    gc.collect()
    assert sys.getrefcount(marker) == before
    with pytest.raises(TypeError, match="12 bound slots"):
        frames.MAKE(1.0, 2)

    class Plain:
        x = 1  # a class attribute, no slot

    with pytest.raises(TypeError, match="not a slot"):
        helper.bind(Plain, ("x",))
    with pytest.raises(AttributeError):
        helper.bind(can.Message, ("no_such_slot",))
    # a refused bind leaves the binding as it was
    assert _slots(data_frame(2.5, 0x120, False, bytearray(b"\x01"))) == _slots(
        can.Message(timestamp=2.5, arbitration_id=0x120, is_extended_id=False, data=b"\x01")
    )


def test_the_slot_indices_follow_the_slot_order() -> None:
    names = {getattr(frames, f"F_{name.upper()}"): name for name in frames.MESSAGE_SLOTS}
    assert [names[i] for i in range(len(frames.MESSAGE_SLOTS))] == list(frames.MESSAGE_SLOTS)


class _SubMessage(can.Message):
    __slots__ = ()


def _unset() -> can.Message:
    msg: can.Message = object.__new__(can.Message)  # no slot set
    return msg


READ_CASES = [
    *SENT,
    data_frame(2.5, 0x120, False, bytearray(b"\x01")),
    _unset(),
    _SubMessage(arbitration_id=1),
    object(),
]


@pytest.mark.parametrize("msg", READ_CASES, ids=["std", "ext", "remote", "error", "fd", "built", "unset", "sub", "obj"])
def test_reading_the_slots_gives_each_attribute_of_a_plain_message_and_nothing_else(msg: object) -> None:
    got = frames.read_slots(msg)
    if type(msg) is can.Message and all(hasattr(msg, name) for name in frames.MESSAGE_SLOTS):
        assert got == tuple(getattr(msg, name) for name in frames.MESSAGE_SLOTS)
        assert all(a is getattr(msg, n) for a, n in zip(got, frames.MESSAGE_SLOTS, strict=True))
    else:
        assert got is None  # a subclass, another object, an unset slot: each reader reads attributes itself
    if frames.READ is not None:  # the C helper gives the same
        fast = frames.READ(msg)
        assert fast == got and (fast is None or all(a is b for a, b in zip(fast, got or (), strict=True)))


@pytest.mark.skipif(frames.READ is None, reason="the C helper runs only with the compiled hot path (make setup)")
def test_the_c_read_holds_new_references_and_lets_them_go() -> None:
    marker = object()
    msg = frames.MAKE(marker, 1, False, False, False, marker, False, True, False, False, bytearray(), 0)
    before = sys.getrefcount(marker)
    reads = [frames.READ(msg) for _ in range(50)]
    assert sys.getrefcount(marker) - before == 2 * 50
    assert reads[0][frames.F_TIMESTAMP] is marker and reads[0][frames.F_CHANNEL] is marker
    del reads
    gc.collect()
    assert sys.getrefcount(marker) == before


class _Buffer(bytearray):
    pass


@pytest.mark.parametrize(
    "data", [b"", b"\x01\x02", bytearray(b"\x03" * 64), _Buffer(b"\x04"), memoryview(b"\x05\x06"), [7, 8], 3]
)
def test_the_copies_of_data_are_the_types_own(data: object) -> None:
    """TO_BYTES and TO_BYTEARRAY give what bytes() and bytearray() give, as new buffers (the C helper's
    copies when compiled); anything but bytes and bytearray goes to the type itself, as the call does."""
    assert type(frames.TO_BYTES(data)) is bytes and frames.TO_BYTES(data) == bytes(data)  # type: ignore[call-overload]
    copy = frames.TO_BYTEARRAY(data)
    assert type(copy) is bytearray and copy == bytearray(data)  # type: ignore[call-overload]
    assert copy is not data
    if type(data) is bytearray:
        data.append(0)  # the copy is a buffer of its own
        assert len(copy) == len(data) - 1
    with pytest.raises(TypeError):
        frames.TO_BYTES(1.5)
    with pytest.raises(TypeError):
        frames.TO_BYTEARRAY(None)


def test_the_interpreted_builders_equal_the_constructor_too() -> None:
    """This module's tests once more with ``WGBENCH_PURE=1``: the slot sets the C helper replaces."""
    env = {**os.environ, "WGBENCH_PURE": "1"}
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:randomly", "-p", "no:cacheprovider", __file__,
         "-k", "not interpreted"],
        capture_output=True, text=True, env=env, timeout=300, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-2000:]
    assert " passed" in done.stdout and "failed" not in done.stdout
