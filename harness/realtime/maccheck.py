"""Listeners with the bench key: the MACs of authenticated frames verified as a node verifies them, failures counted.

``wgbench monitor --key FILE`` and ``wgbench record --key FILE`` (and any
listener) hand every frame to :meth:`MacCheck.decode`: a secured PDU
(WG_Command, WG_Feedback, WG_Demand) is checked against its MAC and
freshness as the receiving node checks it, HIL_FaultInject against the
next HIL_FaultAuth (:class:`dbc.secauth.PairedReceiver`).  A frame that
fails is ``WRONG_MAC`` and counted per message (:attr:`MacCheck.stats`,
``auth_failed``); a HIL_FaultInject left without a verified authenticator
counts as one too.  The listener keeps every frame (the recorder writes it
as it was on the bus); the count is what it adds.

The freshness is the bench's time base: ``clock`` (default
CLOCK_MONOTONIC, which the real-time nodes on the host use), read as each
frame is checked; ``clock=None`` takes the frame's own timestamp instead (a
simulated-time bus or a recording of one, whose timestamps are bench time).
A listener drains in batches, so a frame is checked up to a batch after it
came: well within the 250 ms the freshness window reaches back.  As in a
node, one millisecond of checking computes at most
:data:`~dbc.secoc.TRIES_PER_POLL` MACs; a frame past that counts as failed
(only a flood of forged frames gets there).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from dbc.codec import Codec, Decoded, Receiver
from dbc.e2e import E2EStatus
from dbc.rxstats import RxStats
from dbc.secauth import PairedReceiver, secoc_for
from dbc.secoc import TRIES_PER_POLL


class MacCheck:
    """Verifies what a listener sees with the bench key and counts the frames that fail, per message."""

    def __init__(self, codec: Codec, key: bytes, clock: Callable[[], float] | None = time.monotonic) -> None:
        self.codec = codec
        self.secoc = secoc_for(codec, key)
        self.stats = RxStats()  # per message: WRONG_MAC (and unauthenticated requests) in auth_failed
        self.receiver = PairedReceiver(Receiver(codec, secoc=self.secoc), self.secoc, self.stats)
        self.receiver.clock = clock
        self._clock = clock
        # the IDs whose frames are authenticated: secured PDUs, separate authenticators and what they authenticate
        secoc = self.secoc
        self.ids = frozenset(secoc.secured) | frozenset(secoc.authenticators) | frozenset(secoc.authentic)
        self.checked: dict[str, int] = {}  # frames on those IDs, per message
        self._budget_ms = -1

    def decode(self, t: float, frame_id: int, data: bytes | bytearray) -> Decoded:
        """Decode one frame received at ``t`` (its timestamp), verifying it if it is authenticated."""
        receiver = self.receiver
        receiver.now = t  # the pairing of a request with its authenticator goes by the frames' times
        now_ms = int((self._clock() if self._clock is not None else t) * 1000.0 + 1e-6)
        if self._clock is None:
            receiver.now_ms = now_ms
        if now_ms != self._budget_ms:  # a node's budget per poll: here per millisecond
            self._budget_ms = now_ms
            self.secoc.budget = TRIES_PER_POLL
        decoded = receiver.decode(frame_id, data)
        if frame_id in self.ids and decoded.name is not None:
            self.checked[decoded.name] = self.checked.get(decoded.name, 0) + 1
            if decoded.status is E2EStatus.WRONG_MAC:
                self.stats.counters(decoded.name).auth_failed += 1
        return decoded

    def failed(self, name: str) -> int:
        """Frames of message ``name`` that failed verification (a request: left without a verified authenticator)."""
        c = self.stats.per_message.get(name)
        return c.auth_failed if c is not None else 0

    @property
    def total_checked(self) -> int:
        return sum(self.checked.values())

    @property
    def total_failed(self) -> int:
        return sum(c.auth_failed for c in self.stats.per_message.values())

    def summary(self) -> str:
        """One line: frames checked, frames that failed and which."""
        line = f"MAC check (--key): {self.total_checked} authenticated frames, {self.total_failed} failed verification"
        failed = [(n, c.auth_failed) for n, c in sorted(self.stats.per_message.items()) if c.auth_failed]
        if failed:
            line += " (" + ", ".join(f"{n} {k}" for n, k in failed) + ")"
        return line
