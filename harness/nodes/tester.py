"""The diagnostic tester: udsoncan's ``Client`` on the bench, over a real bus or in simulated time.

* :func:`client_config` is the udsoncan configuration of the bench's ECU:
  the codecs of its DIDs (:data:`ecu.udsdata.DIDS`, scaled to physical
  values), its SecurityAccess key function, the sizes of its DTC records.
* :func:`bus_connection` is udsoncan's ``PythonIsoTpConnection`` over
  can-isotp's threaded ``NotifierBasedCanStack`` on any python-can bus (the
  ``wgbench uds`` commands, the multi-process tests).
* :class:`SimTester` runs the same udsoncan ``Client`` against a
  :class:`~harness.sim.SimBench` in simulated time, deterministically.  The
  client is synchronous and blocks on its connection, so it runs in a
  thread of its own, and the two take turns: while the client thread works,
  the event loop's thread waits for it in a blocking ``queue.get`` --
  simulated time stands still, the client's work takes no bench time; when
  the client sends or waits for a response (:class:`SimConnection`), the
  loop thread does that in simulated time (can-isotp's non-threaded
  ``TransportLayerLogic`` ticked once per simulated millisecond) and hands
  the result back.  Only one of the two threads runs at any moment, so the
  run is the same every time.  The connection reads udsoncan's timeouts as
  simulated seconds.
"""

from __future__ import annotations

import asyncio
import queue
import struct
import threading
from collections.abc import Awaitable, Callable, Sequence
from typing import Any, TypeVar, cast

import can
import isotp
import udsoncan
from udsoncan.client import Client
from udsoncan.common.DidCodec import AsciiCodec, DidCodec
from udsoncan.connections import BaseConnection, PythonIsoTpConnection
from udsoncan.exceptions import TimeoutException

from ecu.diagnostics import DTC_CODES
from ecu.udsdata import DIDS, key_for
from harness.buses.frames import tx_frame

T = TypeVar("T")
PHYSICAL_REQUEST, FUNCTIONAL_REQUEST, RESPONSE = 0x7E0, 0x7DF, 0x7E8
WALL_TIMEOUT_S = 60.0  # a client thread that neither asks nor ends within this (real time) is stuck


class ScaledCodec(DidCodec):
    """A DID of fixed-size big-endian numbers: decodes to a dict of physical values (or one value)."""

    def __init__(self, fmt: str, fields: Sequence[tuple[str, float]]) -> None:
        self.fmt = fmt
        self.fields = tuple(fields)
        self.size = struct.calcsize(fmt)

    def encode(self, *did_value: Any) -> bytes:
        values = (
            did_value[0]
            if len(did_value) == 1 and isinstance(did_value[0], dict)
            else dict(zip((n for n, _ in self.fields), did_value, strict=True))
        )
        return struct.pack(self.fmt, *(round(float(values[n]) / scale) for n, scale in self.fields))

    def decode(self, did_payload: bytes) -> Any:
        raw = struct.unpack(self.fmt, did_payload)
        values = {n: v * scale for (n, scale), v in zip(self.fields, raw, strict=True)}
        return values if len(values) > 1 else next(iter(values.values()))

    def __len__(self) -> int:
        return self.size


# DID -> codec; the physical layout of ecu.udsdata.DIDS
CODECS: dict[int, DidCodec] = {
    0xF188: AsciiCodec(8),
    0xF189: AsciiCodec(8),
    0xF1A0: AsciiCodec(8),
    0x0100: ScaledCodec(">HHBB", (("v_closed", 1e-4), ("v_open", 1e-4), ("source", 1), ("learn_state", 1))),
    0x0101: ScaledCodec(">hHB", (("position_pct", 0.01), ("demand_pct", 0.01), ("mode", 1))),
    0x0102: ScaledCodec(
        ">BIHHHHH",
        (
            ("e2e_state", 1),
            ("ok", 1),
            ("lost", 1),
            ("crc_errors", 1),
            ("sequence_errors", 1),
            ("repeated", 1),
            ("malformed", 1),
        ),
    ),
    0x0103: ScaledCodec(">HHHI", (("p50_s", 1e-6), ("p99_s", 1e-6), ("max_s", 1e-6), ("late", 1))),
    0x0110: ScaledCodec(">h", (("position_pct", 0.01),)),
    0x0111: ScaledCodec(">H", (("demand_pct", 0.01),)),
    0x0112: ScaledCodec(">H", (("duty_pct", 0.01),)),
    0x0113: ScaledCodec(">H", (("voltage_v", 1e-4),)),
    0x0114: ScaledCodec(">H", (("engine_rpm", 1),)),
    0x0115: ScaledCodec(">I", (("time_s", 1e-3),)),
    0x0120: ScaledCodec(">H", (("friction_ff_pct", 0.01),)),
    0x0121: ScaledCodec(">H", (("landing_band_pct", 0.01),)),
    0x0130: ScaledCodec(
        ">BHHHHHH",
        (
            ("state", 1),  # 0 not learned, 1 learning, 2 learned, 3 refused
            ("K_motor_abs", 0.01),
            ("T_motor_ms", 0.01),
            ("L_motor_ms", 0.01),
            ("friction_coulomb_pct", 0.01),
            ("friction_static_pct", 0.01),
            ("fit_pct", 0.01),
        ),
    ),
}
assert set(CODECS) == set(DIDS) and all(len(CODECS[d]) == DIDS[d][1] for d in DIDS)

# DIDs by name, for the command line
DID_NAMES: dict[str, int] = {
    "software-number": 0xF188,
    "software-version": 0xF189,
    "calibration-id": 0xF1A0,
    "end-stops": 0x0100,
    "live": 0x0101,
    "e2e": 0x0102,
    "loop": 0x0103,
    "position": 0x0110,
    "demand": 0x0111,
    "duty": 0x0112,
    "voltage": 0x0113,
    "rpm": 0x0114,
    "time": 0x0115,
    "friction-ff": 0x0120,
    "landing-band": 0x0121,
    "plant": 0x0130,
}


DTC_NAMES: dict[int, str] = {code: dtc.name for dtc, code in DTC_CODES.items()}


def security_key(level: int, seed: bytes, params: Any = None) -> bytes:
    """udsoncan's ``security_algo``: the ECU's documented key function (:func:`ecu.udsdata.key_for`)."""
    return key_for(seed)


def client_config(**overrides: Any) -> udsoncan.configs.ClientConfig:
    """The udsoncan client configuration of the bench's ECU (``overrides`` replace entries)."""
    config = dict(udsoncan.configs.default_client_config)
    config.update(
        data_identifiers=dict(CODECS),
        security_algo=security_key,
        extended_data_size=1,  # occurrence and aging counters: one byte each
        dtc_snapshot_did_size=2,
        request_timeout=30.0,  # the auto-find answers 0x78 for a few seconds
    )
    config.update(overrides)
    return cast(udsoncan.configs.ClientConfig, config)


def isotp_params(**overrides: Any) -> dict[str, Any]:
    """can-isotp parameters of the tester: 8-byte frames padded 0x55, block size 8, STmin 0."""
    params: dict[str, Any] = {"tx_padding": 0x55, "blocksize": 8, "stmin": 0, "tx_data_min_length": 8}
    params.update(overrides)
    return params


def address() -> isotp.Address:
    """Normal 11-bit addressing: requests on 0x7E0, responses on 0x7E8."""
    return isotp.Address(isotp.AddressingMode.Normal_11bits, txid=PHYSICAL_REQUEST, rxid=RESPONSE)


def bus_connection(bus: can.BusABC, notifier: can.Notifier) -> PythonIsoTpConnection:
    """udsoncan's connection over can-isotp's threaded stack on ``bus`` (read through ``notifier``)."""
    stack = isotp.NotifierBasedCanStack(bus, notifier, address=address(), params=isotp_params())
    return PythonIsoTpConnection(stack)


class SimConnection(BaseConnection):
    """The client thread's end of a :class:`SimTester`: each call hands the work to the loop thread and waits."""

    def __init__(self, tester: SimTester) -> None:
        super().__init__("sim")
        self._tester = tester
        self._open = False

    def open(self) -> SimConnection:
        self._open = True
        return self

    def close(self) -> None:
        self._open = False

    def is_open(self) -> bool:
        return self._open

    def __enter__(self) -> SimConnection:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def specific_send(self, payload: bytes, timeout: float | None = None) -> None:
        self._tester.call("send", payload)

    def specific_wait_frame(self, timeout: float | None = None) -> bytes | None:
        frame = self._tester.call("wait", 1.0 if timeout is None else timeout)
        if frame is None:
            raise TimeoutException(f"no response within {timeout} s of simulated time")
        return cast(bytes, frame)

    def empty_rxqueue(self) -> None:
        self._tester.call("flush", None)

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` of simulated time pass (a tester polling at 10 Hz sleeps 0.1 s between requests)."""
        self._tester.call("sleep", seconds)

    def request(self, payload: bytes, functional: bool = False, timeout: float = 1.0) -> bytes | None:
        """Raw exchange: send ``payload`` (on 0x7DF if ``functional``), the response or None after ``timeout``."""
        return cast("bytes | None", self._tester.call("raw", (payload, functional, timeout)))


class SimTester:
    """udsoncan's Client against the simulated bench; see the module docstring for how the threads take turns.

    ``bus`` is a bus on the bench's in-process channel (``SimBench.open_bus``),
    ``run_for`` the bench's ``run_for``.
    """

    def __init__(self, bus: can.BusABC, run_for: Callable[[float], Awaitable[None]]) -> None:
        self.bus = bus
        self.run_for = run_for
        bus.set_filters([{"can_id": RESPONSE, "can_mask": 0x7FF, "extended": False}])
        self.stack = isotp.TransportLayerLogic(rxfn=self._rx, txfn=self._tx, address=address(), params=isotp_params())
        self._calls: queue.Queue[tuple[str, Any]] = queue.Queue()
        self._replies: queue.Queue[Any] = queue.Queue()
        self.frames_sent = 0

    # --- the loop thread ----------------------------------------------------------
    def _rx(self, timeout: float) -> isotp.CanMessage | None:  # never blocks: simulated time
        msg = self.bus.recv(0.0)
        if msg is None:
            return None
        return isotp.CanMessage(arbitration_id=msg.arbitration_id, data=bytes(msg.data), dlc=msg.dlc)

    @property
    def now(self) -> float:
        """Bench time (the running loop's clock)."""
        return asyncio.get_running_loop().time()

    def _tx(self, msg: isotp.CanMessage) -> None:
        self.bus.send(tx_frame(self.now, msg.arbitration_id, bytes(msg.data)))
        self.frames_sent += 1

    async def _tick(self) -> None:
        await self.run_for(0.001)
        self.stack.process()

    async def _wait(self, timeout: float) -> bytes | None:
        ticks = max(1, round(timeout / 0.001))
        for _ in range(ticks):
            if self.stack.available():
                break
            await self._tick()
        frame = self.stack.recv()
        return None if frame is None else bytes(frame)

    async def _raw(self, payload: bytes, functional: bool, timeout: float) -> bytes | None:
        if functional:  # single frame on the functional ID (can-isotp's address has no functional ID here)
            data = bytes((len(payload),)) + payload
            self.bus.send(tx_frame(self.now, FUNCTIONAL_REQUEST, data.ljust(8, b"\x55")))
        else:
            self.stack.send(payload)
        return await self._wait(timeout)

    async def _serve(self, op: str, arg: Any) -> Any:
        if op == "send":
            self.stack.send(arg)
            self.stack.process()
            return None
        if op == "wait":
            return await self._wait(float(arg))
        if op == "flush":
            while self.stack.recv() is not None:
                pass
            return None
        if op == "sleep":
            for _ in range(round(float(arg) / 0.001)):
                await self._tick()
            return None
        if op == "raw":
            return await self._raw(*arg)
        raise ValueError(f"unknown tester call {op!r}")

    async def run(self, script: Callable[[Client], T], config: udsoncan.configs.ClientConfig | None = None) -> T:
        """Run ``script(client)`` with a udsoncan Client on this bench; returns what it returns (or raises)."""
        conn = SimConnection(self)
        outcome: list[Any] = []

        def worker() -> None:
            try:
                with Client(conn, config=config or client_config()) as client:
                    outcome.append((True, script(client)))
            except BaseException as err:  # handed to the loop thread, raised there
                outcome.append((False, err))
            finally:
                self._calls.put(("done", None))

        thread = threading.Thread(target=worker, name="uds-client", daemon=True)
        thread.start()
        while True:
            op, arg = self._calls.get(timeout=WALL_TIMEOUT_S)  # the loop waits: simulated time stands still
            if op == "done":
                break
            try:
                self._replies.put(await self._serve(op, arg))
            except BaseException:
                self._replies.put(None)
                raise
        thread.join(WALL_TIMEOUT_S)
        ok, value = outcome[0]
        if not ok:
            raise value
        return cast(T, value)

    def call(self, op: str, arg: Any) -> Any:
        """From the client thread: have the loop thread do ``op`` and wait for its result."""
        self._calls.put((op, arg))
        return self._replies.get(timeout=WALL_TIMEOUT_S)
