"""``wgsim`` and the udp_multicast bus keep python-can's contract: the same messages in as into ``virtual``,
every attribute out compared, each receiver with a message object and a data of its own."""

from __future__ import annotations

import itertools
import time
from typing import Any

import can
import pytest

from harness.buses import factory as buses
from harness.buses.frames import SLOTS
from harness.buses.udp import LoopbackUdpMulticastBus

_channels = itertools.count()


def _messages() -> list[can.Message]:
    return [
        can.Message(timestamp=1.5, arbitration_id=0x110, data=bytes(range(8)), is_extended_id=False),
        can.Message(timestamp=2.0, arbitration_id=0x1ABCDE, data=b"\x01\x02", is_extended_id=True),
        can.Message(timestamp=2.5, arbitration_id=0x123, is_remote_frame=True, dlc=3, is_extended_id=False),
        can.Message(timestamp=3.0, is_error_frame=True, arbitration_id=0, is_extended_id=False),
        can.Message(
            timestamp=3.5,
            arbitration_id=0x321,
            data=bytes(range(12)),
            is_fd=True,
            bitrate_switch=True,
            error_state_indicator=True,
            is_extended_id=False,
        ),
        can.Message(timestamp=4.0, arbitration_id=0x7FF, data=bytes(64), is_fd=True, is_extended_id=False),
        can.Message(timestamp=4.5, arbitration_id=0x000, data=b"", is_extended_id=False, channel="vcan9"),
    ]


def _through(interface: str, channel: str = "", **kwargs: Any) -> list[dict[str, list[can.Message]]]:
    """Each message sent by bus a (which receives its own); what a, b and c receive of it."""
    channel = channel or f"contract-{next(_channels)}"
    a = can.Bus(interface=interface, channel=channel, receive_own_messages=True, **kwargs)
    b = can.Bus(interface=interface, channel=channel, **kwargs)
    c = can.Bus(interface=interface, channel=channel, **kwargs)
    out = []
    try:
        for msg in _messages():
            a.send(msg)
            got: dict[str, list[can.Message]] = {}
            for name, bus in (("a", a), ("b", b), ("c", c)):
                got[name] = []
                while (m := bus.recv(0.0)) is not None:
                    got[name].append(m)
            out.append(got)
    finally:
        for bus in (a, b, c):
            bus.shutdown()
    return out


def _slots(msg: can.Message, *, timestamp: bool = True) -> dict[str, object]:
    return {n: getattr(msg, n) for n in sorted(SLOTS) if timestamp or n != "timestamp"}


@pytest.mark.parametrize("preserve", [True, False])
def test_wgsim_gives_what_virtual_gives_for_every_attribute(preserve: bool) -> None:
    t0 = time.time()
    channel = f"contract-{next(_channels)}"  # the same name on both: it is in every copy
    ours = _through("wgsim", channel, preserve_timestamps=preserve)
    ref = _through("virtual", channel, preserve_timestamps=preserve)
    t1 = time.time()
    for sent, mine, theirs in zip(_messages(), ours, ref, strict=True):
        for name in "abc":
            assert len(mine[name]) == len(theirs[name]) == 1, (name, sent)
            m, r = mine[name][0], theirs[name][0]
            assert _slots(m, timestamp=preserve) == _slots(r, timestamp=preserve), (name, sent)
            assert type(m.data) is type(r.data)
            if preserve:
                assert m.timestamp == sent.timestamp
            else:  # as virtual: stamped at send with the wall clock
                assert t0 <= m.timestamp <= t1 and t0 <= r.timestamp <= t1
        assert mine["a"][0].is_rx is False and mine["b"][0].is_rx is True


def test_each_wgsim_receiver_has_its_own_message_and_data() -> None:
    (got,) = _through_one("wgsim")
    a, b, c = got["a"][0], got["b"][0], got["c"][0]
    assert len({id(a), id(b), id(c)}) == 3 and len({id(a.data), id(b.data), id(c.data)}) == 3
    b.data[0] ^= 0xFF
    b.arbitration_id = 0x7FF
    assert c.data[0] == a.data[0] == 0 and c.arbitration_id == 0x110


def _through_one(interface: str) -> list[dict[str, list[can.Message]]]:
    return _through(interface, preserve_timestamps=True)[:1]


def test_wgsim_keeps_the_senders_message_apart_from_the_copies() -> None:
    channel = f"contract-{next(_channels)}"
    a = can.Bus(interface="wgsim", channel=channel)
    b = can.Bus(interface="wgsim", channel=channel)
    try:
        msg = can.Message(arbitration_id=0x110, data=bytearray(8), is_extended_id=False)
        a.send(msg)
        msg.data[0] = 9  # the sender reuses its buffer
        got = b.recv(0.0)
        assert got is not None and got is not msg and got.data[0] == 0
    finally:
        a.shutdown()
        b.shutdown()


def test_the_udp_bus_gives_what_virtual_gives(loopback_multicast: None) -> None:
    """Over the wire: every attribute but the channel (the datagram carries the sender's) and the timestamp
    (the kernel's receive time: after the send, as virtual's is the time of the send)."""
    buses.check_multicast(buses.TEST_GROUP)  # via lo only
    a = LoopbackUdpMulticastBus(channel=buses.TEST_GROUP, port=43800, fd=True, hop_limit=0)
    b = LoopbackUdpMulticastBus(channel=buses.TEST_GROUP, port=43800, fd=True, hop_limit=0)
    ref = _through("virtual", preserve_timestamps=True)
    try:
        for sent, theirs in zip(_messages(), ref, strict=True):
            t0 = time.time()
            a.send(sent)
            got = b.recv(1.0)
            assert got is not None, sent
            r = theirs["b"][0]
            mine, their = _slots(got, timestamp=False), _slots(r, timestamp=False)
            assert mine.pop("channel") == sent.channel
            their.pop("channel")
            assert mine == their, sent
            assert t0 <= got.timestamp <= time.time()
            assert type(got.data) is bytearray
    finally:
        a.shutdown()
        b.shutdown()


def test_wgsim_passes_an_ill_typed_message_on_as_virtual_does() -> None:
    """A broken sender's message reaches the receivers as it was (deepcopy's result), and sending never raises;
    the receivers count it (tests/test_total.py)."""
    got = {}
    for interface in ("wgsim", "virtual"):
        channel = f"contract-{next(_channels)}"
        a = can.Bus(interface=interface, channel=channel, preserve_timestamps=True)
        b = can.Bus(interface=interface, channel=channel, preserve_timestamps=True)
        try:
            msg = can.Message(arbitration_id=0x110, data=bytes(8), is_extended_id=False)
            msg.arbitration_id = 272.0  # type: ignore[assignment]
            msg.is_extended_id = 0  # type: ignore[assignment]
            msg.data = b"\x01\x02"  # type: ignore[assignment]
            a.send(msg)
            received = b.recv(0.0)
            assert received is not None
            got[interface] = _slots(received)
        finally:
            a.shutdown()
            b.shutdown()
    assert got["wgsim"].pop("channel") != got["virtual"].pop("channel")  # each its own channel name
    assert got["wgsim"] == got["virtual"]
    assert type(got["wgsim"]["arbitration_id"]) is float and type(got["wgsim"]["data"]) is bytes
