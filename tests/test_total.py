"""Every receive path is total: whatever arrives is a valid frame, or counted and dropped; nothing raises.

The udp_multicast wire edge (:func:`harness.buses.udpwire.unpack` and the
bus's reader, fed without a socket), the compiled drain, the recorder with
every log format, the monitor, and ECU_RxStats' wrapping counters.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import can
import msgpack
import pytest
from can.interfaces.udp_multicast.utils import pack_message

from dbc.codec import Receiver, default_codec
from dbc.rxstats import RxStats
from ecu.step import RXSTATS_WRAP
from harness.analysis.recording import Recorder
from harness.buses import udpwire
from harness.buses.frames import well_typed
from harness.experiments.wirefuzz import LOG_FORMATS, FeedBus, fuzz_wire
from harness.nodes import wiring
from harness.realtime.monitor import SignalTable
from harness.runtime.rx import drain
from harness.runtime.stats import LoopStats

CODEC = default_codec()
COMMAND = CODEC.spec("WG_Command").frame_id


def _fields(**changes: Any) -> dict[str, Any]:
    msg = can.Message(arbitration_id=COMMAND, data=bytes(8), is_extended_id=False, timestamp=5.0)
    fields: dict[str, Any] = msgpack.unpackb(pack_message(msg), raw=False)
    fields.update(changes)
    return fields


ILL_TYPED = [
    {"arbitration_id": 272.0},
    {"arbitration_id": True},
    {"arbitration_id": "272"},
    {"is_extended_id": 0},
    {"is_remote_frame": 1},
    {"is_fd": None},
    {"bitrate_switch": 0.0},
    {"data": "abcdefgh"},
    {"data": [1, 2, 3]},
    {"data": 8},
    {"data": bytes(65)},
    {"dlc": 8.0},
    {"timestamp": math.nan},
    {"timestamp": "now"},
    {"channel": [1]},
    {"extra": 1},
]


@pytest.mark.parametrize("changes", ILL_TYPED, ids=[next(iter(c.items())).__repr__() for c in ILL_TYPED])
def test_an_ill_typed_datagram_is_refused_at_the_wire_edge(changes: dict[str, Any]) -> None:
    datagram = msgpack.packb(_fields(**changes), use_bin_type=True)
    with pytest.raises(can.CanOperationError):
        udpwire.unpack(datagram, 1.0)


@pytest.mark.parametrize("datagram", [b"", b"\xc1", b"\x93\x01\x02", pack_message(can.Message())[:20], b"\x00" * 5000])
def test_garbage_and_truncated_datagrams_are_refused(datagram: bytes) -> None:
    with pytest.raises(can.CanOperationError):
        udpwire.unpack(datagram, 1.0)


def test_a_well_typed_datagram_is_the_librarys_message() -> None:
    msg = udpwire.unpack(msgpack.packb(_fields(), use_bin_type=True), 7.5)
    assert well_typed(msg) and msg.arbitration_id == COMMAND and msg.timestamp == 7.5


def test_the_reader_counts_refuses_and_goes_on() -> None:
    bus = FeedBus()
    try:
        bus.feed(msgpack.packb(_fields(arbitration_id=272.0), use_bin_type=True))
        fd = can.Message(arbitration_id=COMMAND, data=bytes(12), is_fd=True, bitrate_switch=True, is_extended_id=False)
        bus.feed(pack_message(fd))
        bus.feed(pack_message(can.Message(arbitration_id=COMMAND, data=bytes(8), is_extended_id=False)))
        with pytest.raises(can.CanOperationError):
            bus.recv(0.0)
        msg = bus.recv(0.0)  # the FD frame is skipped on a classic bus, counted
        assert msg is not None and msg.arbitration_id == COMMAND and not msg.is_fd
        assert bus.reader.fd_dropped == 1
        assert bus.recv(0.0) is None
    finally:
        bus.shutdown()


def test_a_port_counts_ill_typed_fd_and_foreign_frames() -> None:
    bus = FeedBus()
    try:
        ecu = wiring.ecu_step(CODEC)
        port = wiring.port_for(ecu, bus, CODEC)
        bus.feed(msgpack.packb(_fields(arbitration_id=272.0), use_bin_type=True))
        bus.feed(msgpack.packb(_fields(is_extended_id=0), use_bin_type=True))
        bus.feed(b"\xc1 no msgpack")
        fd = can.Message(arbitration_id=COMMAND, data=bytes(12), is_fd=True, is_extended_id=False)
        bus.feed(pack_message(fd))
        # somebody else sending on the ECU's own transmit ID
        bus.feed(pack_message(can.Message(arbitration_id=COMMAND, data=bytes(8), is_extended_id=False)))
        assert port.poll() == []
        port.poll()  # the FD count of the reader is folded in on the next poll
        s = port.stats
        assert (s.malformed, s.fd_frames, s.foreign, s.own_echo) == (3, 1, 1, 0)
    finally:
        bus.shutdown()


class _Handing(can.BusABC):
    """A bus that hands over the Message objects it is given, as they are."""

    def __init__(self, msgs: list[can.Message]) -> None:
        self.left = list(msgs)
        super().__init__(channel="hand")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self.left.pop(0) if self.left else None), False


def _ill_typed_messages() -> list[can.Message]:
    out = []
    for name, value in (
        ("arbitration_id", 272.0),
        ("arbitration_id", None),
        ("is_extended_id", 0),
        ("is_fd", 1),
        ("is_error_frame", None),
        ("is_remote_frame", "no"),
        ("data", None),
        ("data", "text"),
        ("data", [1, 2]),
    ):
        msg = can.Message(arbitration_id=COMMAND + 0x10, data=bytes(8), is_extended_id=False)
        setattr(msg, name, value)
        out.append(msg)
    return out


def test_the_drain_counts_ill_typed_messages_and_never_raises() -> None:
    msgs = _ill_typed_messages()
    bus = _Handing(msgs)
    try:
        stats = RxStats()
        tapped: list[can.Message] = []
        out = drain(bus, Receiver(CODEC, ("WG_Feedback",)), frozenset(), CODEC.known_ids, stats, {}, tapped.append, 64)
        assert out == [] and tapped == []
        assert stats.malformed == len(msgs)
    finally:
        bus.shutdown()


@pytest.mark.parametrize("ext", LOG_FORMATS)
def test_the_recorder_leaves_ill_typed_messages_out_and_writes_the_rest(tmp_path: Path, ext: str) -> None:
    path = tmp_path / f"x{ext}"
    good = can.Message(timestamp=1.0, arbitration_id=COMMAND, data=bytes(8), is_extended_id=False)
    good_bytes = can.Message(timestamp=1.5, arbitration_id=COMMAND, data=bytes(8), is_extended_id=False)
    good_bytes.data = b"\x01" * 8  # type: ignore[assignment]  # bytes, not bytearray: still a frame
    bad = _ill_typed_messages()
    odd = can.Message(timestamp=1.0, arbitration_id=COMMAND, data=bytes(8), is_extended_id=False)
    odd.dlc = -1  # a value python-can's check refuses, set afterwards
    with Recorder(path, channel="can0", keep=True) as rec:
        for msg in [*bad, odd, good, good_bytes]:
            rec.on_message(msg)
    assert rec.ill_typed == len(bad) + 1 and len(rec.frames) == 2
    with can.LogReader(str(path)) as reader:
        read = list(reader)
    assert [m.arbitration_id for m in read] == [COMMAND, COMMAND]
    assert bytes(read[1].data) == b"\x01" * 8


def test_the_monitor_counts_ill_typed_messages() -> None:
    table = SignalTable(CODEC)
    for msg in _ill_typed_messages():
        table.on_message(msg)
    assert table.malformed == len(_ill_typed_messages()) and table.views == {}
    assert "ill-typed" in table.render()


def test_the_wire_fuzzer_finds_nothing() -> None:
    report = fuzz_wire(1500, seed=2)
    assert report.exceptions == []
    assert report.ill_typed_frames == 0
    assert report.frames > 100 and report.refused > 800 and report.fd_dropped > 0
    assert report.frames + report.refused + report.fd_dropped == report.datagrams  # every one accounted
    assert report.not_recorded > 0


def test_rxstats_counters_wrap_modulo_512() -> None:
    ecu = wiring.ecu_step(CODEC)
    stats = RxStats()
    for name in ecu.rx:
        stats.counters(name)
    c = stats.counters("WG_Feedback")
    c.lost, c.crc_errors, c.repeated, c.sequence_errors, c.length_errors = 513, 1000, 511, 512, 7
    stats.unknown_id, stats.malformed, stats.fd_frames, stats.foreign, stats.dropped_overflow = 600, 1030, 5, 3, 2
    loop = LoopStats(ecu.period_s)
    rows = {}
    for k in range(500):
        for fid, data in ecu.step(k * 0.001, k, [], stats, loop):
            if fid == CODEC.spec("ECU_RxStats").frame_id:
                d = CODEC.decode(fid, data)
                rows[int(d.signals["RxStats_Message"])] = d.signals
    assert RXSTATS_WRAP == 512
    fb = rows[0]
    assert (fb["RxStats_Lost"], fb["RxStats_CrcErrors"], fb["RxStats_Repeated"]) == (1, 1000 % 512, 511)
    assert (fb["RxStats_SequenceErrors"], fb["RxStats_Malformed"]) == (0, 7)
    other = rows[15]
    assert (other["RxStats_Lost"], other["RxStats_CrcErrors"], other["RxStats_Repeated"]) == (3, 5, 600 - 512)
    assert (other["RxStats_SequenceErrors"], other["RxStats_Malformed"]) == (2, 1030 - 1024)


def test_a_datagram_timestamp_that_is_no_number_is_refused_on_the_fast_path_too() -> None:
    datagram = pack_message(can.Message(arbitration_id=COMMAND, data=bytes(8), is_extended_id=False, timestamp=1.0))
    assert udpwire.decode(datagram, 2.0) is not None  # the common frame takes the fast path
    nan = msgpack.packb(_fields(timestamp=math.nan), use_bin_type=True)
    assert udpwire.decode(nan, 2.0) is None
    with pytest.raises(can.CanOperationError):
        udpwire.unpack(nan, 2.0)


@pytest.mark.parametrize("ext", [".asc", ".blf"])
def test_the_recorder_keeps_the_fd_flags(tmp_path: Path, ext: str) -> None:
    path = tmp_path / f"fd{ext}"
    fd = can.Message(
        timestamp=1.0,
        arbitration_id=0x321,
        data=bytes(range(12)),
        is_fd=True,
        bitrate_switch=True,
        error_state_indicator=True,
        is_extended_id=False,
    )
    with Recorder(path, channel="can0", keep=False) as rec:
        rec.on_message(fd)
    with can.LogReader(str(path)) as reader:
        (got,) = list(reader)
    assert got.is_fd and got.bitrate_switch and got.error_state_indicator and bytes(got.data) == bytes(range(12))


def test_a_frame_a_log_format_cannot_hold_is_counted_and_the_rest_written(tmp_path: Path) -> None:
    path = tmp_path / "order.blf"
    later = can.Message(timestamp=100.0, arbitration_id=COMMAND, data=bytes(8), is_extended_id=False)
    earlier = can.Message(timestamp=1.0, arbitration_id=COMMAND, data=bytes(8), is_extended_id=False)
    huge = can.Message(timestamp=1.0, arbitration_id=COMMAND, data=bytes(8), is_extended_id=False)
    huge.timestamp = 2**64 - 1  # type: ignore[assignment]
    with Recorder(path, channel="can0", keep=False) as rec:
        for msg in (later, earlier, huge, later):
            rec.on_message(msg)
    assert rec.ill_typed == 1  # the timestamp no log can hold
    with can.LogReader(str(path)) as reader:
        n = len(list(reader))
    assert n + rec.unwritable == 3
