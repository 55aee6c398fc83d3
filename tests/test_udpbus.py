"""The udp_multicast bus the bench opens, against python-can's own as the reference.

Sockets on a multicast group: these run only inside the loopback-only
network namespace (as the cross-process tests do) and skip otherwise.
"""

from __future__ import annotations

import itertools
import random
import socket
import sys
import threading
import time
from collections.abc import Iterator

import can
import pytest
from can.interfaces.udp_multicast import UdpMulticastBus

from dbc.codec import default_codec
from harness.buses import factory as buses
from harness.buses.udp import SENT_MEMORY, LoopbackUdpMulticastBus
from harness.perf.floor import STAGES, measure_floor
from harness.runtime.port import BusPort

_ports = itertools.count(43500)


@pytest.fixture
def port(loopback_multicast: None) -> int:
    return next(_ports)


def _send_raw(data: bytes, port: int) -> None:
    """One datagram on the group that no python-can bus packed."""
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
        raw.sendto(data, (buses.TEST_GROUP, port))
    finally:
        raw.close()


@pytest.fixture
def opened() -> Iterator[list[can.BusABC]]:
    out: list[can.BusABC] = []
    yield out
    for bus in out:
        bus.shutdown()


def _open(opened: list[can.BusABC], cls: type[UdpMulticastBus], port: int) -> UdpMulticastBus:
    bus = cls(buses.TEST_GROUP, port=port, hop_limit=0, fd=False)
    opened.append(bus)
    return bus


@pytest.fixture(params=[True, False], ids=["kernel-filter", "by-bytes"])
def fast_bus(request: pytest.FixtureRequest, port: int, opened: list[can.BusABC]) -> LoopbackUdpMulticastBus:
    """The bench's bus, dropping its own echoes in the kernel (Linux) or by their bytes."""
    bus = LoopbackUdpMulticastBus(buses.TEST_GROUP, port=port, hop_limit=0, fd=False, kernel_filter=request.param)
    opened.append(bus)
    if request.param and sys.platform.startswith("linux"):
        assert bus.kernel_filter
    assert bus.kernel_filter <= request.param
    return bus


def _frames(n: int, seed: int) -> list[can.Message]:
    rng = random.Random(seed)
    return [
        can.Message(
            timestamp=rng.uniform(0, 1e4),
            arbitration_id=rng.randrange(0x800),
            data=bytes(rng.randrange(256) for _ in range(rng.randrange(9))),
            is_extended_id=False,
        )
        for _ in range(n)
    ]


def _drain(bus: can.BusABC, settle_s: float = 0.05) -> list[can.Message]:
    time.sleep(settle_s)  # loopback delivery is immediate; this is a gross margin
    out = []
    while (msg := bus.recv(0.0)) is not None:
        out.append(msg)
    return out


def test_receives_what_python_cans_bus_receives(
    port: int, opened: list[can.BusABC], fast_bus: LoopbackUdpMulticastBus
) -> None:
    sender = _open(opened, UdpMulticastBus, port)
    reference = _open(opened, UdpMulticastBus, port)
    fast = fast_bus
    frames = _frames(200, seed=1)
    t0 = time.time()
    for msg in frames:
        sender.send(msg)
    got_ref, got_fast = _drain(reference), _drain(fast)
    t1 = time.time()
    assert len(got_ref) == len(got_fast) == len(frames)
    assert all(a.equals(b, timestamp_delta=None) for a, b in zip(got_ref, got_fast, strict=True))
    assert all(m.equals(f, timestamp_delta=None) for m, f in zip(got_fast, frames, strict=True))
    # the kernel's wall-clock receive time, as python-can gives (stamped on arrival, or on read
    # while the kernel's timestamping is still being switched on)
    for msg in got_ref + got_fast:
        assert t0 - 0.01 <= msg.timestamp <= t1 + 0.01


def test_own_frames_are_dropped_at_the_socket_and_others_see_them_unchanged(
    port: int, opened: list[can.BusABC], fast_bus: LoopbackUdpMulticastBus
) -> None:
    fast = fast_bus
    other = _open(opened, UdpMulticastBus, port)
    listener = _open(opened, UdpMulticastBus, port)
    mine, theirs = _frames(50, seed=2), _frames(30, seed=3)
    sent: list[can.Message] = []
    for i, msg in enumerate(mine):
        fast.send(msg)
        sent.append(msg)
        if i < len(theirs):
            other.send(theirs[i])
            sent.append(theirs[i])
    got = _drain(fast)
    assert len(got) == len(theirs)
    assert all(g.equals(t, timestamp_delta=None) for g, t in zip(got, theirs, strict=True))
    # in the kernel nothing reaches the socket; by bytes each echo is read and dropped
    assert fast.own_dropped == (0 if fast.kernel_filter else len(mine))
    heard = _drain(listener)  # python-can's bus hears the fast bus's frames as its own bus would send them
    assert len(heard) == len(sent)
    assert all(h.equals(m, timestamp_delta=None) for h, m in zip(heard, sent, strict=True))


def test_memory_of_sent_datagrams_is_bounded(port: int, opened: list[can.BusABC]) -> None:
    fast = LoopbackUdpMulticastBus(buses.TEST_GROUP, port=port, hop_limit=0, fd=False, kernel_filter=False)
    opened.append(fast)
    for msg in _frames(SENT_MEMORY + 100, seed=4):
        fast.send(msg)
        if fast.own_dropped == 0 and len(fast._sent) > 8:
            break  # echoes are queued; drain below
    assert len(fast._sent) <= SENT_MEMORY
    assert _drain(fast) == []
    assert len(fast._sent) <= 1


def test_a_malformed_datagram_is_an_error_and_the_next_frame_still_arrives(
    port: int, opened: list[can.BusABC], fast_bus: LoopbackUdpMulticastBus
) -> None:
    fast = fast_bus
    sender = _open(opened, UdpMulticastBus, port)
    _send_raw(b"\xc1 not msgpack", port)
    (good,) = _frames(1, seed=5)
    sender.send(good)
    time.sleep(0.05)
    with pytest.raises(can.CanOperationError):
        fast.recv(0.0)
    msg = fast.recv(0.0)
    assert msg is not None and msg.equals(good, timestamp_delta=None)


def test_a_port_counts_the_malformed_datagram(port: int, opened: list[can.BusABC]) -> None:
    fast = _open(opened, LoopbackUdpMulticastBus, port)
    bus_port = BusPort(fast, default_codec(), ("WG_Command",), ("WG_Feedback",))
    _send_raw(b"\x93\x01\x02", port)
    time.sleep(0.05)
    assert bus_port.poll() == []
    assert bus_port.stats.malformed == 1


def test_recv_with_a_timeout_waits_for_a_frame(
    port: int, opened: list[can.BusABC], fast_bus: LoopbackUdpMulticastBus
) -> None:
    fast = fast_bus
    sender = _open(opened, UdpMulticastBus, port)
    t0 = time.monotonic()
    assert fast.recv(0.1) is None
    assert 0.09 <= time.monotonic() - t0 < 2.0  # gross: a busy machine may wake it late
    (msg,) = _frames(1, seed=6)
    timer = threading.Timer(0.05, sender.send, args=(msg,))
    timer.start()
    try:
        got = fast.recv(5.0)
    finally:
        timer.join()
    assert got is not None and got.equals(msg, timestamp_delta=None)


def test_open_bus_builds_it_for_udp_multicast(port: int, opened: list[can.BusABC]) -> None:
    bus = buses.open_bus(f"udp_multicast:{buses.TEST_GROUP},port={port}")
    opened.append(bus)
    assert isinstance(bus, LoopbackUdpMulticastBus)
    assert buses.rcvbuf_bytes(bus) >= buses.RCVBUF_BYTES


@pytest.mark.realtime
@pytest.mark.asyncio
async def test_the_floor_benchmark_runs_each_stage(port: int) -> None:
    stages = await measure_floor(0.3, f"udp_multicast:{buses.TEST_GROUP},port={port}")
    assert list(stages) == list(STAGES)
    wake, send, poll = (stages[s] for s in STAGES)
    for st in stages.values():
        assert 150 <= st.ticks <= 310  # gross: 0.3 s of 1 ms ticks on a busy machine
        assert 0.0 < st.cpu_pct <= 100.0
    assert wake.sent == 0 and wake.polled_own_echoes == 0
    assert abs(send.sent - send.ticks) <= 1 and send.polled_own_echoes == 0
    assert abs(poll.sent - poll.ticks) <= 1
    bus_filters = sys.platform.startswith("linux")  # own echoes dropped in the kernel: none is polled
    assert poll.polled_own_echoes == 0 if bus_filters else abs(poll.polled_own_echoes - poll.sent) <= 2
