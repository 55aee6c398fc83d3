"""``wgbench monitor`` and ``record`` with ``--key``: the MACs checked as a node checks them, failures counted.

In simulated time a listener on a keyed bench's bus (the monitor's table,
fed every 10 ms as the monitor drains) sees the genuine nodes, a forger of
WG_Command with the wrong key and a bare forged HIL_FaultInject, and counts
exactly the forged frames.  On python-can's virtual bus, in real time, the
recorder with the key writes every frame as it was sent and reports in one
line how many failed; the monitor shows the count per message.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from pathlib import Path

import can
import can.interfaces.virtual
import pytest

from dbc.codec import default_codec
from dbc.e2e import E2EStatus
from dbc.secauth import secoc_for
from dbc.secoc import SecOc
from emulator.faults import FaultId
from harness import cli
from harness.nodes.vehicle import AUTH_SLOT
from harness.realtime.capture import record
from harness.realtime.monitor import SignalTable
from harness.sim import SimBench

CODEC = default_codec()
KEY = bytes(range(16))
OTHER_KEY = bytes(range(1, 17))  # the forger's
THIRD_KEY = bytes(range(2, 18))
CMD_ID = CODEC.frame_id("WG_Command")
INJECT_ID = CODEC.frame_id("HIL_FaultInject")
AUTH_ID = CODEC.frame_id("HIL_FaultAuth")
FORGED = {"Command_Mode": 1, "Command_Duty": 0.0}
OFFSET = {"Fault_Action": 1, "Fault_Id": int(FaultId.SENSOR_OFFSET), "Fault_Mode": 0, "Fault_Param": 0.5,
          "Fault_Duration": 0}  # fmt: skip


def _msg(fid: int, data: bytes | bytearray, t: float = 0.0) -> can.Message:
    return can.Message(arbitration_id=fid, data=bytes(data), is_extended_id=False, timestamp=t)


async def _drain_every_10_ms(bus: can.BusABC, tables: list[SignalTable], done: Callable[[], bool]) -> None:
    while True:
        while (msg := bus.recv(0.0)) is not None:
            for table in tables:
                table.on_message(msg)
        if done():
            return
        await asyncio.sleep(0.01)


@pytest.mark.asyncio
async def test_a_listener_with_the_key_counts_exactly_the_forged_frames() -> None:
    async with SimBench(seed=1, start_pct=60.0, fault_injection=True, key=KEY) as bench:
        listener = bench.open_bus()
        table = SignalTable(CODEC, key=KEY, clock=None)  # simulated time: the frames' stamps are bench time
        wrong = SignalTable(CODEC, key=THIRD_KEY, clock=None)
        plain = SignalTable(CODEC)
        stop = [False]
        task = asyncio.ensure_future(_drain_every_10_ms(listener, [table, wrong, plain], lambda: stop[0]))
        bench.engine(2400, 25)
        bench.demand(60.0)
        await bench.run_for(0.3)
        bench.vehicle.inject(FaultId.SENSOR_OFFSET, param=0.2)  # genuine, with its authenticator
        await bench.run_for(0.15)  # a new request's counter is free after EVENT_RESYNC_S
        # the attacker: WG_Command with the wrong key 0.5 ms after each ms, and one bare fault request
        loop = asyncio.get_running_loop()
        forger, bad = bench.open_bus(), secoc_for(CODEC, OTHER_KEY)
        forger.send(_msg(INJECT_ID, CODEC.encode("HIL_FaultInject", {**OFFSET, "Fault_Action": 2}, 5)[1], loop.time()))
        sent = 0
        await asyncio.sleep(0.0005)
        for k in range(50):
            _, pdu = CODEC.encode("WG_Command", FORGED, k & 0x0F)
            t = loop.time()
            forger.send(_msg(CMD_ID, bad.protect(CMD_ID, pdu, int(t * 1000.0 + 1e-6)), t))
            sent += 1
            await asyncio.sleep(0.001)
        await bench.run_for(0.3)  # and on: the bare request is given up a poll more than 100 ms on
        stop[0] = True
        await asyncio.wait_for(task, 1.0)
        assert FaultId.SENSOR_OFFSET in bench.emulator.faults.active  # the bare CLEAR_ALL was not obeyed
        mac = table.mac
        assert mac is not None
        assert mac.failed("WG_Command") == sent == 50
        assert mac.failed("HIL_FaultInject") == 1 and mac.failed("HIL_FaultAuth") == 0
        assert mac.failed("WG_Feedback") == mac.failed("WG_Demand") == 0
        assert mac.checked["HIL_FaultInject"] == 2 and mac.checked["HIL_FaultAuth"] == 1
        assert mac.checked["WG_Feedback"] > 600 and mac.total_failed == 51
        # what the emulator counted is what the listener counted
        emu = bench.nodes["emulator"].port.stats
        assert emu.counters("WG_Command").auth_failed == 50 and emu.counters("HIL_FaultInject").auth_failed == 1
        assert table.views[CMD_ID].status is E2EStatus.OK  # the last frame, the ECU's own
        text = table.render()
        assert "WG_Command (0x110)" in text and "mac failed 50" in text
        assert text.splitlines()[-1] == (
            f"MAC check (--key): {mac.total_checked} authenticated frames, 51 failed verification "
            "(HIL_FaultInject 1, WG_Command 50)"
        )
        # the test can fail: with a wrong key every authenticated frame fails; without one, none is checked
        # (a 16-bit MAC tried against a window of ~250 freshness values passes by chance about once in 260
        # frames until one does: dbc.secoc; the 32 and 40-bit MACs do not)
        other = wrong.mac
        assert other is not None and other.total_checked == mac.total_checked
        for name in ("WG_Command", "HIL_FaultInject", "HIL_FaultAuth"):
            assert other.failed(name) == other.checked[name], name
        assert other.total_checked - 10 <= other.total_failed < other.total_checked
        assert plain.mac is None and "mac failed" not in plain.render() and "MAC check" not in plain.render()
        listener.shutdown()
        forger.shutdown()


# --- record and monitor on the virtual bus, in real time ------------------------------------------------


def _peers(channel: str) -> int:
    return len(can.interfaces.virtual.channels.get(channel, []))


def _send_mixed(channel: str, log: list[can.Message]) -> None:
    """Wait for the listener on ``channel``, then send genuine secured frames (this host's clock), 5 forged
    WG_Command, a genuine fault request with its authenticator and one bare request before it."""
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        deadline = time.monotonic() + 10.0
        while _peers(channel) < 2 and time.monotonic() < deadline:
            time.sleep(0.005)
        good, bad = secoc_for(CODEC, KEY), SecOc(OTHER_KEY, CODEC.secured())

        def send(fid: int, data: bytes | bytearray) -> None:
            msg = _msg(fid, data)
            bus.send(msg)
            log.append(msg)

        def ms() -> int:
            return int(time.monotonic() * 1000.0 + 1e-6)

        for k in range(20):
            _, pdu = CODEC.encode("WG_Command", {"Command_Mode": 1, "Command_Duty": 55.0}, k & 0x0F)
            send(CMD_ID, good.protect(CMD_ID, pdu, ms()))
            if k % 4 == 3:
                send(CMD_ID, bad.protect(CMD_ID, pdu, ms()))
            time.sleep(0.001)
        _, bare = CODEC.encode("HIL_FaultInject", OFFSET, 0)
        send(INJECT_ID, bare)
        _, inject = CODEC.encode("HIL_FaultInject", OFFSET, 1)
        _, slot = CODEC.encode("HIL_FaultAuth", AUTH_SLOT, 0)
        send(INJECT_ID, good.protect(INJECT_ID, inject, ms()))
        send(AUTH_ID, good.protect(AUTH_ID, slot, ms()))
    finally:
        bus.shutdown()


def _sender(channel: str) -> tuple[threading.Thread, list[can.Message]]:
    log: list[can.Message] = []
    thread = threading.Thread(target=_send_mixed, args=(channel, log), daemon=True)
    thread.start()
    return thread, log


def test_record_with_the_key_keeps_every_frame_and_counts_those_that_fail(tmp_path: Path) -> None:
    path = tmp_path / "keyed.log"
    thread, sent = _sender("maccheck-record")
    stats = record(path, "virtual:maccheck-record", duration_s=1.0, key=KEY)
    thread.join(5.0)
    assert not thread.is_alive()
    got = [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(path))]
    assert got == [(m.arbitration_id, bytes(m.data)) for m in sent] and len(got) == 28  # as they were on the bus
    assert stats.frames == 28 and stats.mac is not None
    assert stats.mac.failed("WG_Command") == 5 and stats.mac.failed("HIL_FaultInject") == 1
    assert stats.mac.total_failed == 6 and stats.mac.total_checked == 28
    assert stats.mac.failed("HIL_FaultAuth") == 0  # the genuine request's authenticator verified


def test_the_record_command_prints_the_count_in_one_line_and_nothing_more_without_a_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    keyfile = tmp_path / "bench.key"
    keyfile.write_text(KEY.hex() + "\n")
    for key_args, channel in ((["--key", str(keyfile)], "maccheck-cli-key"), ([], "maccheck-cli")):
        thread, _ = _sender(channel)
        log = tmp_path / f"{channel}.log"
        assert cli.main(["record", str(log), "--bus", f"virtual:{channel}", "--duration", "1.0", *key_args]) == 0
        thread.join(5.0)
        lines = capsys.readouterr().out.splitlines()
        assert lines[0] == f"record: 28 frames to {log}"
        if key_args:
            assert lines[1:] == [
                "record: MAC check (--key): 28 authenticated frames, 6 failed verification "
                "(HIL_FaultInject 1, WG_Command 5)"
            ]
        else:
            assert lines[1:] == []


def test_the_monitor_command_shows_the_mac_failures_per_message(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    keyfile = tmp_path / "bench.key"
    keyfile.write_text(KEY.hex() + "\n")
    thread, _ = _sender("maccheck-monitor")
    assert cli.main(["monitor", "--bus", "virtual:maccheck-monitor", "--duration", "1.0", "--key", str(keyfile)]) == 0
    thread.join(5.0)
    lines = capsys.readouterr().out.splitlines()
    command = next(line for line in lines if line.startswith("WG_Command (0x110)"))
    assert command.endswith("mac failed 5"), command
    inject = next(line for line in lines if line.startswith("HIL_FaultInject (0x600)"))
    assert inject.endswith("mac failed 1"), inject
    assert lines[-1].startswith("MAC check (--key): 28 authenticated frames, 6 failed verification")


def test_a_bad_key_file_is_one_line_for_the_listeners(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.key"
    bad.write_text("0011\n")
    for argv in (["monitor", "--once"], ["record", str(tmp_path / "x.log")]):
        assert cli.main([*argv, "--bus", "virtual:maccheck-bad", "--key", str(bad)]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "hex digits" in err[0], err
    assert not (tmp_path / "x.log").exists()
