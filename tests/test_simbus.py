"""The in-process ``wgsim`` interface delivers what python-can's ``virtual`` does."""

from __future__ import annotations

import can
import pytest

from harness.experiments.scenarios import run_scenario


def _exchange(interface: str) -> list[tuple[str, int, bytes, float]]:
    kwargs = {"preserve_timestamps": True}
    a = can.Bus(interface=interface, channel=f"eq-{interface}", **kwargs)
    b = can.Bus(interface=interface, channel=f"eq-{interface}", **kwargs)
    c = can.Bus(interface=interface, channel=f"eq-{interface}", receive_own_messages=True, **kwargs)
    got = []
    try:
        for i in range(50):
            sender = (a, b, c)[i % 3]
            sender.send(
                can.Message(
                    arbitration_id=0x100 + i, data=bytes([i] * (i % 9)), is_extended_id=False, timestamp=i * 0.001
                )
            )
        for name, bus in (("a", a), ("b", b), ("c", c)):
            while (msg := bus.recv(0.0)) is not None:
                got.append((name, msg.arbitration_id, bytes(msg.data), msg.timestamp))
    finally:
        for bus in (a, b, c):
            bus.shutdown()
    return got


def test_wgsim_delivers_the_same_frames_as_virtual() -> None:
    assert _exchange("wgsim") == _exchange("virtual")


def test_wgsim_is_found_by_python_can() -> None:
    bus = can.Bus(interface="wgsim", channel="lookup")
    try:
        assert "wgsim" in bus.channel_info
    finally:
        bus.shutdown()


def test_wgsim_refuses_to_send_after_shutdown() -> None:
    bus = can.Bus(interface="wgsim", channel="closed")
    bus.shutdown()
    with pytest.raises(can.CanOperationError):
        bus.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))


def test_scenario_on_virtual_and_wgsim_gives_the_same_frames() -> None:
    fast = run_scenario("fig14", seed=3).trace.frames
    ref = run_scenario("fig14", seed=3, interface="virtual").trace.frames
    assert len(fast) > 3000
    assert fast == ref


def _drain_both(limit: int, filters: list[dict[str, int]] | None) -> list[tuple[object, ...]]:
    """The same frames drained from a wgsim bus through its batch read and through recv."""
    from dbc import Receiver, default_codec
    from dbc.rxstats import RxStats
    from harness.analysis.recording import Recorder
    from harness.buses.frames import KeepFrames
    from harness.runtime.rx import drain

    codec = default_codec()
    feedback = codec.frame_id("WG_Feedback")
    values = {
        "Feedback_OverTemp": 0,
        "Feedback_MotorFault": 0,
        "Feedback_CommandTimeout": 0,
        "Feedback_SupplyLow": 0,
        "Feedback_SensorVoltage": 2.5,
        "Feedback_MotorCurrent": 1.0,
        "Feedback_Temperature": 40.0,
    }
    results = []
    for batch in (True, False):
        channel = f"take-{batch}-{limit}-{filters is not None}"
        tx = can.Bus(interface="wgsim", channel=channel, preserve_timestamps=True)
        rx = can.Bus(interface="wgsim", channel=channel, preserve_timestamps=True, can_filters=filters)
        try:
            for i in range(40):
                fid, data = codec.encode("WG_Feedback", values, (i * 5) % 16)  # jumps: counted sequence errors
                tx.send(
                    can.Message(arbitration_id=fid if i % 4 else 0x7E5, data=data, is_extended_id=False, timestamp=i)
                )
                if i % 7 == 0:
                    tx.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False, timestamp=i))
            stats, kept, plain = RxStats(), KeepFrames([]), Recorder(keep=True)
            stats.counters("WG_Feedback")  # as a port sets up its receive set
            take = rx.take_received if batch else None
            rounds = []
            for tap in (kept, plain.on_frame):  # the compiled keeper on the first poll, the recorder's own after
                got = drain(
                    rx,
                    Receiver(codec, ("WG_Feedback",)),
                    frozenset(),
                    codec.known_ids,
                    stats,
                    {},
                    tap,
                    limit,
                    None,
                    take,
                )
                rounds.append([(d.name, d.counter, d.lost, dict(d.signals)) for d in got])
            counts = stats.summary() | {"overflow": {"dropped": stats.dropped_overflow}}
            results.append((rounds, counts, kept.frames, plain.frames))
            assert kept.frames and (limit < 10 or feedback in {f[1] for f in kept.frames})
        finally:
            tx.shutdown()
            rx.shutdown()
    return results


@pytest.mark.parametrize("limit", [1, 7, 13, 256])
@pytest.mark.parametrize("filtered", [False, True])
def test_a_ports_batch_read_of_wgsim_gives_what_its_recv_gives(limit: int, filtered: bool) -> None:
    filters = [{"can_id": 0x100, "can_mask": 0x700}] if filtered else None  # 0x1xx only: not 0x7E5
    through_take, through_recv = _drain_both(limit, filters)
    assert through_take == through_recv


def test_the_receive_loops_recording_keeps_what_the_recorder_keeps() -> None:
    """Drained with the in-memory keeper as its tap (compiled, the loop hands it the fields it read), a
    wgsim bus's frames are kept as the recorder's own tap and the keeper called with each message keep
    them: timestamp, ID and the data's bytes, in order."""
    from dbc import Receiver, default_codec
    from dbc.rxstats import RxStats
    from harness.analysis.recording import Recorder
    from harness.buses.frames import KeepFrames
    from harness.runtime.rx import drain

    codec = default_codec()
    sent = [
        can.Message(
            arbitration_id=0x100 + i % 3, data=bytes([i, 255 - i, i % 7]), is_extended_id=False, timestamp=i / 8
        )
        for i in range(25)
    ]
    tx = can.Bus(interface="wgsim", channel="keep-same", preserve_timestamps=True)
    rx = can.Bus(interface="wgsim", channel="keep-same", preserve_timestamps=True)
    try:
        copies = []
        for msg in sent:
            tx.send(msg)
            copies.append(rx._queue[-1])  # the receiver's own copy, as the drain will see it
        kept, called, recorder = KeepFrames([]), KeepFrames([]), Recorder(keep=True)
        drain(rx, Receiver(codec, ()), frozenset(), codec.known_ids, RxStats(), {}, kept, 100, None, rx.take_received)
        for copy in copies:
            called(copy)
            recorder.on_frame(copy)
    finally:
        tx.shutdown()
        rx.shutdown()
    assert (
        kept.frames
        == called.frames
        == recorder.frames
        == [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in sent]
    )
    assert all(type(data) is bytes for _, _, data in kept.frames)


@pytest.mark.parametrize("own", [False, True])
@pytest.mark.parametrize("preserve", [False, True])
def test_a_ports_put_delivers_what_its_send_frame_delivers(own: bool, preserve: bool) -> None:
    """put() (a node's tick) builds wgsim's copies from the fields; send_frame() sends a message: the
    receivers (and the sender itself with receive_own_messages) get the same slots, counted alike, and
    after the bus's shutdown both count a transmit error."""
    import time

    from dbc import default_codec
    from harness.buses.frames import MESSAGE_SLOTS
    from harness.runtime.port import BusPort

    codec = default_codec()
    got: list[list[dict[str, object]]] = []
    counts = []
    for way in ("put", "send_frame"):
        channel = f"put-{way}-{own}-{preserve}"
        tx = can.Bus(interface="wgsim", channel=channel, preserve_timestamps=preserve, receive_own_messages=own)
        rx = can.Bus(interface="wgsim", channel=channel, preserve_timestamps=preserve)
        port = BusPort(tx, codec, (), ("WG_Command",))
        try:
            t0 = time.time()
            payloads = [b"\x01\x02", bytearray(b"\x03" * 8), b""]
            for i, data in enumerate(payloads):
                getattr(port, way)(0x120 + i, data, 0.25 * i)
            t1 = time.time()
            frames = [*rx._queue, *tx._queue]
            for msg in frames:
                assert type(msg.data) is bytearray and all(msg.data is not p for p in payloads)  # its own
                stamp = msg.timestamp
                assert stamp in (0.0, 0.25, 0.5) if preserve else t0 <= stamp <= t1
                assert msg.channel == channel
            skip = {"channel"} | (set() if preserve else {"timestamp"})
            got.append([{n: getattr(m, n) for n in MESSAGE_SLOTS if n not in skip} for m in frames])
        finally:
            rx.shutdown()
            tx.shutdown()
        getattr(port, way)(0x120, b"\x01", 1.0)  # the bus is shut down: an error, counted
        counts.append((port.tx_count, port.tx_errors))
    assert got[0] == got[1] and len(got[0]) == 3 * (2 if own else 1)
    assert counts[0] == counts[1] == (3, 1)


@pytest.mark.parametrize("interface", ["wgsim", "virtual"])
def test_a_port_with_filters_counts_an_ill_typed_id_and_loses_no_frame_around_it(interface: str) -> None:
    """python-can's filter check raises TypeError for an ID that is no int (``can_id ^ "x"``): on a bus
    with filters, such a message from an in-process sender is counted malformed, and the frames before
    and after it in the same poll still arrive (wgsim's batch read and python-can's recv alike)."""
    from dbc import default_codec
    from harness.runtime.port import BusPort

    codec = default_codec()
    channel = f"filtered-ill-typed-{interface}"
    tx = can.Bus(interface=interface, channel=channel)
    rx = can.Bus(interface=interface, channel=channel, can_filters=[{"can_id": 0x100, "can_mask": 0x700}])
    port = BusPort(rx, codec, rx=("WG_Command",), tx=())
    ill_typed = ["x", 272.0, None, b"\x01\x10"]
    try:
        sent = 0
        for i, bad in enumerate(ill_typed):
            fid, data = codec.encode("WG_Command", {"Command_Duty": 40.0 + i, "Command_Mode": 1}, sent)
            tx.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            sent += 1
            tx.send(can.Message(arbitration_id=bad, data=b"\x00" * 4, is_extended_id=False, check=False))
        fid, data = codec.encode("WG_Command", {"Command_Duty": 60.0, "Command_Mode": 1}, sent)
        tx.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        got = port.poll(0.0)
        assert [d.signals["Command_Duty"] for d in got] == pytest.approx([40.0, 41.0, 42.0, 43.0, 60.0])
        assert port.stats.malformed == len(ill_typed)
        tx.send(can.Message(arbitration_id=0x7E5, data=b"\x00", is_extended_id=False))  # filtered out, as asked
        assert port.poll(0.0) == [] and port.stats.malformed == len(ill_typed)
        if interface == "wgsim":  # its recv too hands it over, for the reader to judge
            tx.send(can.Message(arbitration_id="x", data=b"", is_extended_id=False, check=False))
            assert rx.recv(0.0).arbitration_id == "x"
    finally:
        tx.shutdown()
        rx.shutdown()
