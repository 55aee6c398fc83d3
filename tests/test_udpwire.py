"""The udp_multicast wire fast path against python-can's pack_message/unpack_message, the reference."""

from __future__ import annotations

import math
import random

import can
import pytest
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

from harness.buses import udpwire
from harness.buses.frames import SLOTS, tx_frame


def _slots(msg: can.Message) -> dict[str, object]:
    return {name: getattr(msg, name) for name in SLOTS}


def _library(datagram: bytes, ts: float) -> can.Message | None:
    """What python-can's receive makes of ``datagram``; None where it refuses it."""
    try:
        return unpack_message(datagram, replace={"timestamp": ts}, check=True)
    except Exception:
        return None


def _random_message(rng: random.Random) -> can.Message:
    """Messages of every shape python-can can send, the bench's common one most often."""
    ext = rng.random() < 0.3
    fid = rng.choice([0, 0x7F, 0x80, 0xFF, 0x100, 0x7FF, 0x800, 0xFFFF, 0x10000, 0x1FFFFFFF, rng.randrange(0x800)])
    if not ext:
        fid &= 0x7FF
    kind = rng.random()
    kw: dict[str, object] = {
        "timestamp": rng.choice([0.0, rng.uniform(0, 1e9), 1.5]),
        "arbitration_id": fid,
        "is_extended_id": ext,
        "data": bytes(rng.randrange(256) for _ in range(rng.randrange(9))),
    }
    if kind < 0.05:
        kw.update(is_remote_frame=True, data=None, dlc=rng.randrange(9))
    elif kind < 0.1:
        kw.update(is_error_frame=True)
    elif kind < 0.15:
        kw.update(is_fd=True, bitrate_switch=rng.random() < 0.5, data=bytes(rng.choice([12, 16, 64])))
    elif kind < 0.2:
        kw.update(channel=rng.choice(["vcan0", 1]))
    msg = can.Message(**kw)  # type: ignore[arg-type]
    if kind >= 0.9:  # fields set after construction, as some callers do
        tweak = rng.randrange(5)
        if tweak == 4:
            setattr(msg, rng.choice(["is_remote_frame", "is_error_frame", "is_fd", "bitrate_switch"]), 0)
        elif tweak == 0:
            msg.timestamp = int(msg.timestamp)  # an int timestamp packs as a msgpack int
        elif tweak == 1:
            msg.is_extended_id = int(msg.is_extended_id)  # type: ignore[assignment]  # 0/1 pack as ints
        elif tweak == 2:
            msg.dlc = (msg.dlc + 1) % 9  # a DLC that disagrees with the data
        else:
            msg.data = bytes(msg.data)  # type: ignore[assignment]
    return msg


def test_the_fast_path_is_on_with_this_python_can() -> None:
    # off, the bench would silently run python-can's path: the figures in the docs assume it is on
    assert udpwire.ENABLED


def test_encode_writes_what_pack_message_writes_or_declines() -> None:
    rng = random.Random(11)
    taken = 0
    for _ in range(5000):
        msg = _random_message(rng)
        got = udpwire.encode(msg)
        if got is not None:
            taken += 1
            assert got == pack_message(msg), msg
    assert taken > 3000  # the common frame takes the fast path


@pytest.mark.parametrize("fid", [0x000, 0x07F, 0x080, 0x0FF, 0x100, 0x7FF])
@pytest.mark.parametrize("length", [0, 1, 8])
def test_every_bench_frame_takes_the_fast_path(fid: int, length: int) -> None:
    msg = tx_frame(12.5, fid, bytes(range(length)))
    data = udpwire.encode(msg)
    assert data == pack_message(msg)
    got = udpwire.decode(data, 7.25)
    assert got is not None
    assert _slots(got) == _slots(unpack_message(data, replace={"timestamp": 7.25}, check=True))


def test_decode_gives_what_the_library_gives_or_declines() -> None:
    rng = random.Random(12)
    taken = 0
    for _ in range(5000):
        datagram = pack_message(_random_message(rng))
        ts = rng.uniform(0, 2e9)
        got = udpwire.decode(datagram, ts)
        ref = _library(datagram, ts)
        if got is not None:
            taken += 1
            assert ref is not None
            assert _slots(got) == _slots(ref)
            assert type(got.data) is bytearray
    assert taken > 3000


def test_corrupted_datagrams_are_declined_or_read_as_the_library_reads_them() -> None:
    rng = random.Random(13)
    good = [udpwire.encode(tx_frame(1.0, rng.randrange(0x800), bytes(rng.randrange(9)))) for _ in range(50)]
    taken = 0
    for _ in range(20000):
        datagram = bytearray(rng.choice(good) or b"")
        how = rng.randrange(4)
        if how == 0:  # flip a byte
            datagram[rng.randrange(len(datagram))] = rng.randrange(256)
        elif how == 1:  # cut
            del datagram[rng.randrange(len(datagram)) :]
        elif how == 2:  # extend
            datagram += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 4)))
        else:  # noise
            datagram = bytearray(rng.randrange(256) for _ in range(rng.randrange(200)))
        got = udpwire.decode(bytes(datagram), 3.0)  # never raises
        if got is not None:
            taken += 1
            ref = _library(bytes(datagram), 3.0)
            assert ref is not None and _slots(got) == _slots(ref), datagram.hex()
    assert taken > 0  # some flips land in the data bytes: still a valid frame


@pytest.mark.parametrize("ts", [-1.0, math.nan, math.inf])
def test_a_timestamp_the_library_refuses_is_left_to_it(ts: float) -> None:
    datagram = udpwire.encode(tx_frame(1.0, 0x100, b"\x01"))
    assert udpwire.decode(datagram, ts) is None
    assert _library(datagram, ts) is None
