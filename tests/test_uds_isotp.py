"""The ECU's sans-IO ISO-TP (ecu.isotp) against can-isotp's own TransportLayer, and the DTC aging over resets."""

from __future__ import annotations

import itertools
import time

import can
import isotp
import pytest

from ecu.diagnostics import CONFIRMED, PENDING, TEST_FAILED_THIS_CYCLE, Dtc, DtcId
from ecu.isotp import IsoTp, st_min_s

REQ, RESP = 0x7E0, 0x7E8


def _echo(tp_params: dict[str, int], stack_params: dict[str, int], payloads: list[bytes]) -> list[tuple[bytes, list]]:
    """Each payload sent by can-isotp's threaded stack to an IsoTp echo server on a python-can virtual bus."""
    channel = f"isotp-{time.monotonic_ns()}"
    ecu_bus = can.Bus(interface="virtual", channel=channel)
    tester_bus = can.Bus(interface="virtual", channel=channel)
    stack = isotp.CanStack(
        tester_bus,
        address=isotp.Address(isotp.AddressingMode.Normal_11bits, txid=REQ, rxid=RESP),
        params={"blocking_send": False, **stack_params},
    )
    server = IsoTp(**tp_params)
    stack.start()
    out = []
    try:
        for payload in payloads:
            stack.send(payload)
            stamps: list[float] = []
            echoed = None
            deadline = time.monotonic() + 10.0
            while echoed is None and time.monotonic() < deadline:
                now = time.monotonic()
                while (msg := ecu_bus.recv(0.0)) is not None:
                    if msg.arbitration_id == REQ:
                        server.on_frame(now, msg.data)
                request = server.take()
                if request is not None:
                    assert server.send(now, request[0])
                for data in server.poll(now):
                    ecu_bus.send(can.Message(arbitration_id=RESP, data=data, is_extended_id=False))
                    if data[0] >> 4 != 3:  # the echo's frames, not the flow control of the request
                        stamps.append(now)
                echoed = stack.recv(block=True, timeout=0.001)
            assert echoed is not None, f"{len(payload)} bytes: no echo"
            out.append((bytes(echoed), stamps))
    finally:
        stack.stop()
        ecu_bus.shutdown()
        tester_bus.shutdown()
    return out


SIZES = [1, 7, 8, 13, 62, 63, 200, 4095]


def test_round_trips_with_can_isotp_at_every_size() -> None:
    payloads = [bytes((i * 7 + n) & 0xFF for i in range(n)) for n in SIZES]
    echoes = _echo({}, {"tx_padding": 0x55, "blocksize": 8, "stmin": 0}, payloads)
    for payload, (echoed, stamps) in zip(payloads, echoes, strict=True):
        assert echoed == payload
        assert len(stamps) == (1 if len(payload) <= 7 else 1 + -(-(len(payload) - 6) // 7))


def test_honours_the_testers_stmin_and_block_size_and_asks_for_its_own() -> None:
    payload = bytes(range(100))  # 1 FF + 14 CF
    ((echoed, stamps),) = _echo({"block_size": 3, "st_min_ms": 2}, {"stmin": 5, "blocksize": 4}, [payload])
    assert echoed == payload
    gaps = [b - a for a, b in itertools.pairwise(stamps[1:])]  # between consecutive frames
    assert len(stamps) == 15
    assert min(gaps) >= 0.005 - 1e-4  # STmin 5 ms asked by the tester


def test_segmentation_rules_in_fake_time() -> None:
    a, b = IsoTp(block_size=2), IsoTp(st_min_ms=3)
    payload = bytes(range(40))
    assert a.send(0.0, payload) and not a.send(0.0, b"x")  # one message at a time
    t, sent_by_a = 0.0, []
    for _ in range(100):
        for f in a.poll(t):
            sent_by_a.append((t, f))
            b.on_frame(t, f)
        for f in b.poll(t):
            a.on_frame(t, f)
        t = round(t + 0.001, 6)
    assert b.take() == (payload, False)
    assert all(len(f) == 8 for _, f in sent_by_a)
    cf_times = [t for t, f in sent_by_a if f[0] >> 4 == 2]
    assert len(cf_times) == 5 and min(y - x for x, y in itertools.pairwise(cf_times)) >= 0.003 - 1e-9
    # a wrong sequence number drops the message; a functional first frame is ignored; too long: overflow
    c = IsoTp()
    c.on_frame(0.0, bytes((0x10, 20, *range(6))))
    c.poll(0.0)
    c.on_frame(0.001, bytes((0x22, *range(7))))
    assert not c.receiving and c.take() is None and c.errors == 1
    c.on_frame(0.0, bytes((0x10, 20, *range(6))), functional=True)
    assert not c.receiving
    d = IsoTp(max_size=100)
    d.on_frame(0.0, bytes((0x10, 200, *range(6))))
    assert d.poll(0.0) == [bytes((0x32, 0, 0)) + b"\xcc" * 5]
    # no flow control within N_Bs: the send is given up
    e = IsoTp()
    e.send(0.0, bytes(20))
    e.poll(0.0)
    e.poll(1.5)
    assert not e.sending and e.errors == 1


@pytest.mark.parametrize(("raw", "seconds"), [(0, 0.0), (0x7F, 0.127), (0xF1, 0.0001), (0xF9, 0.0009), (0x80, 0.127)])
def test_st_min_table(raw: int, seconds: float) -> None:
    assert st_min_s(raw) == pytest.approx(seconds)


def test_aging_counts_cycles_without_a_failure_and_a_failure_restarts_it() -> None:
    dtc = Dtc(DtcId.SENSOR_RANGE_LOW, fail_after=1, heal_after=1)
    dtc.report(0.0, True)
    assert dtc.status & CONFIRMED and dtc.occurrences == 1 and dtc.aging == 0
    dtc.report(0.1, False)
    dtc.new_cycle()  # the cycle it failed in ends: no aging
    assert dtc.aging == 0 and not dtc.status & TEST_FAILED_THIS_CYCLE and dtc.status & PENDING
    dtc.report(0.2, False)
    dtc.new_cycle()
    dtc.new_cycle()
    assert dtc.aging == 2 and dtc.status & CONFIRMED and not dtc.status & PENDING
    dtc.report(0.3, True)
    assert dtc.aging == 0 and dtc.occurrences == 2
    dtc.clear()
    assert dtc.aging == 0 and dtc.snapshot is None and not dtc.status & CONFIRMED
