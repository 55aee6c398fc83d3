"""Ill-typed datagrams and garbage at running emulator and ECU processes on udp_multicast.

Runs only inside a loopback-only network namespace (the group must route via
``lo``, as in tests/test_realtime_multiproc.py), and skips otherwise.  The
injecting socket checks that route itself before it sends anything, and sends
only to the test group.
"""

from __future__ import annotations

import itertools
import json
import socket
import time
from pathlib import Path
from typing import Any

import can
import msgpack
import pytest
from can.interfaces.udp_multicast.utils import pack_message

from dbc.codec import default_codec
from harness.buses import factory as buses
from tests.test_realtime_multiproc import Procs

pytestmark = [pytest.mark.multiproc, pytest.mark.realtime]

_ports = itertools.count(43700)


class Injector:
    """A plain UDP socket that sends raw datagrams to the test group, refusing unless the group routes via lo."""

    def __init__(self, port: int) -> None:
        buses.check_multicast(buses.TEST_GROUP)  # raises unless the route is via lo (loopback-only namespace)
        self.dest = (buses.TEST_GROUP, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
        self.sent = 0

    def send(self, datagram: bytes) -> None:
        self.sock.sendto(datagram, self.dest)
        self.sent += 1
        if self.sent % 20 == 0:
            time.sleep(0.005)  # stay well within the receivers' socket buffers

    def close(self) -> None:
        self.sock.close()


def _fields(fid: int, **changes: Any) -> bytes:
    msg = can.Message(arbitration_id=fid, data=bytes(8), is_extended_id=False, timestamp=time.time())
    fields: dict[str, Any] = msgpack.unpackb(pack_message(msg), raw=False)
    fields.update(changes)
    return msgpack.packb(fields, use_bin_type=True)


def _rx(path: Path) -> dict[str, dict[str, int]]:
    rx: dict[str, dict[str, int]] = json.loads(path.read_text())["rx"]
    return rx


def _flowing(bus: can.BusABC, seconds: float) -> dict[str, int]:
    codec = default_codec()
    seen: dict[str, int] = {}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            msg = bus.recv(0.05)
        except can.CanOperationError:
            continue  # our own garbage, refused by this listener too
        if msg is not None:
            spec = codec.by_id.get(msg.arbitration_id)
            if spec is not None:
                seen[spec.name] = seen.get(spec.name, 0) + 1
    return seen


def test_ill_typed_datagrams_and_garbage_are_counted_and_the_nodes_keep_running(
    loopback_multicast: None, tmp_path: Path
) -> None:
    port = next(_ports)
    spec = f"udp_multicast:{buses.TEST_GROUP},port={port}"
    codec = default_codec()
    command = codec.spec("WG_Command").frame_id
    feedback = codec.spec("WG_Feedback").frame_id
    procs = Procs(tmp_path)
    stats = {name: tmp_path / f"{name}.json" for name in ("emulator", "ecu")}
    try:
        procs.start("emulator", "emulator", "--bus", spec, "--seed", "3", "--stats-out", str(stats["emulator"]))
        procs.start("ecu", "ecu", "--bus", spec, "--seed", "3", "--stats-out", str(stats["ecu"]))
        bus = buses.open_bus(spec)
        try:
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline:
                seen = _flowing(bus, 0.2)
                if seen.get("WG_Feedback", 0) > 50 and seen.get("WG_Command", 0) > 50:
                    break
            else:
                pytest.fail(f"emulator and ECU not running: {procs.output('emulator')} {procs.output('ecu')}")
            inject = Injector(port)
            try:
                ill_typed = [
                    _fields(272.0),  # type: ignore[arg-type]  # the float ID of issue 13
                    _fields(command, is_extended_id=0),
                    _fields(feedback, data="abcdefgh"),
                    _fields(feedback, data=[1, 2, 3]),
                    _fields(command, dlc=8.5),
                    _fields(feedback, timestamp=float("nan")),
                    _fields(feedback, is_fd=1),
                    _fields(command, extra=True),
                    _fields(command, data=bytes(65)),
                ]
                garbage = [b"", b"\xc1", b"\x93\x01\x02", b"\x00" * 3000, _fields(command)[:17], b"not msgpack at all"]
                fd = pack_message(can.Message(arbitration_id=0x123, data=bytes(12), is_fd=True, is_extended_id=False))
                foreign = pack_message(can.Message(arbitration_id=command, data=bytes(8), is_extended_id=False))
                rounds = 20
                for _ in range(rounds):
                    for datagram in (*ill_typed, *garbage):
                        inject.send(datagram)
                    inject.send(fd)
                    inject.send(foreign)  # somebody else on the ECU's transmit ID
                malformed = rounds * (len(ill_typed) + len(garbage))
            finally:
                inject.close()
            after = _flowing(bus, 1.0)
            assert after.get("WG_Feedback", 0) > 300 and after.get("WG_Command", 0) > 300, after
        finally:
            bus.shutdown()
        for name, proc in procs.procs.items():
            assert proc.poll() is None, (name, procs.output(name))
    finally:
        procs.stop_all()
    for name, proc in procs.procs.items():
        assert proc.returncode == 0, (name, procs.output(name))
        assert "Traceback" not in procs.output(name)
    emulator, ecu = _rx(stats["emulator"]), _rx(stats["ecu"])
    for rx in (emulator, ecu):
        assert rx["_other"]["malformed"] == malformed, rx
        assert rx["_other"]["fd_frames"] == rounds, rx
    assert ecu["_other"]["foreign"] == rounds, ecu
    assert emulator["_other"]["foreign"] == 0, emulator
    # the foreign WG_Command frames (all zeros) reach the emulator, which rejects each
    rejected = {k: v for k, v in emulator["WG_Command"].items() if k not in ("ok", "lost")}
    assert sum(rejected.values()) == rounds, emulator
    assert emulator["WG_Command"]["ok"] > 1000 and ecu["WG_Feedback"]["ok"] > 1000
