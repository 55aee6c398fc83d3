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
