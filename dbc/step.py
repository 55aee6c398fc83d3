"""The sans-IO face of a bench node: what its step takes from the bus and gives back.

A node's step is pure, in the manner of h11's ``receive_data`` / ``send``:
the decoded frames that arrived and ``now`` go in, the frames to send come
out, and no bus, clock or event loop is anywhere in it.  The driver that
owns the bus (``harness.runtime``) reads and decodes the frames, calls the
step, and writes what it returned; the simulated-time bench, the real-time
process, the fuzzer and the benchmarks all run the same step that way.

:class:`Transmitter` is the send half: it encodes a node's messages with
their alive counters and the E2E CRC and collects the frames of one step, in
order.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, Protocol

from dbc.codec import Codec, Decoded
from dbc.rxstats import RxStats

# one frame to send: (11-bit identifier, payload)
Frame = tuple[int, bytes | bytearray]


class LoopView(Protocol):
    """What a step may read of its driver's loop timing (``harness.runtime.stats.LoopStats``)."""

    @property
    def max_s(self) -> float: ...

    @property
    def late(self) -> int: ...

    def recent_percentiles(self) -> tuple[float, float]: ...

    def reset(self) -> None: ...


class Step(Protocol):
    """A node's pure step; its driver calls :meth:`step` once per period."""

    @property
    def name(self) -> str:
        """The node's name (``harness.nodes.wiring.NODES``)."""
        ...

    @property
    def period_s(self) -> float:
        """How often :meth:`step` runs."""
        ...

    @property
    def rx(self) -> tuple[str, ...]:
        """The messages it receives."""
        ...

    @property
    def tx(self) -> tuple[str, ...]:
        """The messages it sends."""
        ...

    def step(self, now: float, k: int, frames: Sequence[Decoded], rx: RxStats, loop: LoopView) -> list[Frame]:
        """One period at bench time ``now`` (deadline index ``k``): the frames received since the last one in,
        the frames to send out, in order.  ``rx`` is the receive side's counters (the step may count a refusal
        in them), ``loop`` the driver's timing."""
        ...


class Transmitter:
    """Encodes one node's messages with their alive counters and collects the frames of a step."""

    def __init__(self, codec: Codec, names: Iterable[str]) -> None:
        self.codec = codec
        self.names = tuple(names)
        self._counters = dict.fromkeys(self.names, 0)
        self.frames: list[Frame] = []
        # interpreted: the messages' straight-line E2E encoders, called without the codec's lookups (what
        # its encode_payload calls, unless a subclass has an encode_payload of its own)
        own = type(codec).encode_payload is Codec.encode_payload
        self._straight: dict[str, tuple[int, Callable[[Mapping[str, Any], int], bytearray]]] | None = {
            n: e for n in self.names if own and n in codec.specs and (e := codec.e2e_encoder(n)) is not None
        } or None

    def send(self, name: str, values: Mapping[str, float]) -> None:
        """Encode ``name`` with the next alive counter and queue it."""
        counter = self._counters[name]
        self._counters[name] = (counter + 1) & 0x0F
        # the payload goes into the frame as it is: the encoder made it for this frame alone
        straight = self._straight
        if straight is not None:
            enc = straight.get(name)
            if enc is not None:
                self.frames.append((enc[0], enc[1](values, counter)))
                return
        self.frames.append(self.codec.encode_payload(name, values, counter))

    def encode_next(self, name: str, values: Mapping[str, float]) -> tuple[int, bytes]:
        """Encode ``name`` with the next alive counter without queueing it (a fault may alter it first)."""
        counter = self._counters[name]
        self._counters[name] = (counter + 1) & 0x0F
        return self.codec.encode(name, values, counter)

    def raw(self, frame_id: int, data: bytes | bytearray) -> None:
        """Queue a frame as it is."""
        self.frames.append((frame_id, data))

    def take(self) -> list[Frame]:
        """The frames queued since the last call, in order."""
        frames = self.frames
        self.frames = []
        return frames


def due(k_prev: int, k: int, every: int) -> bool:
    """Whether a message sent every ``every`` periods is due at deadline ``k``, the previous step at ``k_prev``.

    True when ``k`` reached a multiple of ``every`` that ``k_prev`` had not:
    on time that is ``k % every == 0``; after a late tick that skipped
    deadlines (a stalled host) the message goes out with that tick, instead
    of being lost with the skipped deadline that was its turn.  ``k_prev``
    is -1 before the first step.
    """
    return k // every != k_prev // every


def loop_stats_values(prefix: str, loop: LoopView) -> dict[str, float]:
    """The signals of a loop-statistics message (ECU_LoopStats, ACT_LoopStats): recent p50/p99, max, late ticks."""
    p50, p99 = loop.recent_percentiles()
    # a tick may start a rounding error before its deadline (a loop runs a timer up to its clock
    # resolution early, and a simulated clock sums float steps): the unsigned field reads that as 0
    return {
        f"{prefix}_LatenessP50": min(max(p50 * 1e3, 0.0), 40.95),
        f"{prefix}_LatenessP99": min(max(p99 * 1e3, 0.0), 40.95),
        f"{prefix}_LatenessMax": min(max(loop.max_s * 1e3, 0.0), 40.95),
        f"{prefix}_LateTicks": min(loop.late, 4095),
    }
