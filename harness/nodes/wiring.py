"""The bench's one wiring: which nodes it has, their message sets, bus ports and phases.

Every runtime builds its nodes here: the simulated-time bench
(:mod:`harness.sim`), the real-time node processes
(:mod:`harness.realtime.process`), the fuzzer and the benchmarks.  A node is
a pure step (:class:`dbc.step.Step`: the ECU's :class:`~ecu.step.EcuStep`,
the emulator's :class:`~emulator.step.EmulatorStep`, the vehicle side's
:class:`~harness.nodes.vehicle.VehicleStep`) behind a
:class:`~harness.runtime.port.BusPort` that receives the step's ``rx`` and
sends its ``tx`` messages.

Phases within the shared period.  In real time each node is its own
process on the shared grid of CLOCK_MONOTONIC: the emulator samples at 0,
the ECU computes at +0.5 ms (the fresh feedback is there, and its command
reaches the emulator before the next sample), the vehicle side at +0.7 ms
(clear of the ECU's wake-up).  In simulated time emulator and ECU tick in
that order from one 1 ms timer (:data:`SIM_LOCKSTEP`: sensor sample, then
controller, one loop iteration per period) and the vehicle side half-way
through the period.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import can

from dbc.codec import Codec, Receiver
from dbc.errors import ConfigError
from dbc.secauth import PairedReceiver, secoc_for
from dbc.step import Step
from ecu.step import EcuStep
from emulator.step import EmulatorStep
from harness.nodes.vehicle import VehicleStep
from harness.runtime.clock import Clock
from harness.runtime.drive import Node
from harness.runtime.port import BusPort
from harness.runtime.rx import FrameDecoder

NODES = ("emulator", "ecu", "vehicle")

# frames one poll takes at most (the vehicle side listens to every status message)
MAX_RX_PER_POLL = {"emulator": 256, "ecu": 256, "vehicle": 4096}

# real time: each node's phase on the shared grid (one process a node)
REALTIME_PHASE_S = {"emulator": 0.0, "ecu": 0.0005, "vehicle": 0.0007}

# simulated time: these nodes tick in this order from one timer at phase 0; the vehicle side at its phase
SIM_LOCKSTEP = ("emulator", "ecu")
SIM_PHASE_S = {"emulator": 0.0, "ecu": 0.0, "vehicle": 0.0005}

Tap = Callable[[can.Message], None]


# the steps' constructors, by node name
emulator_step = EmulatorStep
ecu_step = EcuStep
vehicle_step = VehicleStep


def port_for(
    step: Step,
    bus: can.BusABC,
    codec: Codec,
    tap: Tap | None = None,
    receiver: FrameDecoder | None = None,
    key: bytes | None = None,
    realtime: bool = False,
) -> BusPort:
    """The bus port of ``step``: its receive and transmit sets, ``tap`` on every frame, an optional receiver;
    with ``key`` its secured messages are authenticated (:mod:`dbc.secoc`, a SecOC state of its own), and
    the separate authenticators it receives verified by a :class:`~dbc.secauth.PairedReceiver`.

    A step that sends or acts on separate authenticators says so (``authenticated``, the emulator's and
    the vehicle side's); it must agree with ``key``, or a keyed emulator would act on requests unverified.
    """
    authenticated = getattr(step, "authenticated", None)
    if authenticated is not None and authenticated != (key is not None):
        raise ConfigError(f"{step.name}: authenticated={authenticated} but {'no ' if key is None else ''}key given")
    secoc = secoc_for(codec, key) if key is not None else None
    paired: PairedReceiver | None = None
    if secoc is not None and receiver is None and any(codec.frame_id(n) in secoc.authenticators for n in step.rx):
        receiver = paired = PairedReceiver(Receiver(codec, step.rx, secoc=secoc), secoc)
    port = BusPort(
        bus,
        codec,
        step.rx,
        step.tx,
        max_rx_per_poll=MAX_RX_PER_POLL[step.name],
        tap=tap,
        receiver=receiver,
        secoc=secoc,
        freshness_clock=time.monotonic if realtime else None,  # one host's processes share CLOCK_MONOTONIC
    )
    if paired is not None:
        paired.stats = port.stats  # requests left unauthenticated count with the port's receive counters
    return port


def node_for(
    step: Step,
    clock: Clock,
    bus: can.BusABC,
    codec: Codec,
    *,
    realtime: bool,
    tap: Tap | None = None,
    key: bytes | None = None,
) -> Node:
    """``step`` on ``bus`` at its phase for the runtime (real time, or simulated time); ``key``: SecOC on."""
    phase = (REALTIME_PHASE_S if realtime else SIM_PHASE_S)[step.name]
    return Node(step, clock, port_for(step, bus, codec, tap, key=key, realtime=realtime), phase)
