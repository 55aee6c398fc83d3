"""Separate authenticators on the receive side: an authenticated frame held until the next frame on its authenticator.

HIL_FaultInject has no spare byte for a MAC, so with a key its MAC travels
in a message of its own, HIL_FaultAuth, sent right after it (the layout and
the MAC are :mod:`dbc.secoc`'s).  :class:`PairedReceiver` wraps a
:class:`~dbc.codec.Receiver` and applies the pairing rule:

* a HIL_FaultInject that passes E2E is delivered as usual, and remembered
  (its bytes, and the time of the poll that read it) as *waiting*;
* the next frame on HIL_FaultAuth is its authenticator: it verifies if it
  links to the waiting frame's alive counter and carries a fresh freshness
  value and the right MAC over that frame's bytes (one MAC); then it is
  delivered (and its own E2E checked), else it is ``WRONG_MAC`` (counted,
  dropped).  Either way the waiting frame is used up;
* a waiting frame is *unauthenticated* if its authenticator does not
  verify, if another HIL_FaultInject comes first, or if a whole poll more
  than :data:`~dbc.secoc.PAIR_S` (100 ms) after it went by without a frame
  on HIL_FaultAuth (a receiver held up reads both frames from its queue in
  one poll, so a stall of the receiver is not a missing authenticator).
  Each is counted in ``stats.counters("HIL_FaultInject").auth_failed`` when
  ``stats`` is given, and in :attr:`PairedReceiver.unauthenticated`.

The node acts on the authenticated frame only when the authenticator is
delivered (:class:`emulator.step.EmulatorStep` with ``authenticated``): it
holds the request it was given until then.  Both keep "the last
HIL_FaultInject that passed E2E", so the authenticator delivered is always
the one for the request the node holds.  The time is the receiver's
:attr:`now`, which the bus port sets before each poll (and with it the
expiry runs); the freshness is :mod:`dbc.secoc`'s clock.

Pure: no bus, no clock of its own.
"""

from __future__ import annotations

from collections.abc import Callable

from dbc.codec import Codec, Decoded, Receiver
from dbc.e2e import E2EStatus
from dbc.errors import CodecError
from dbc.rxstats import RxStats
from dbc.secoc import AUTHENTICATOR_LENGTH, PAIR_S, Authenticator, SecOc

ATTRIBUTE = "SecOC_AuthenticPduId"  # on an authenticator message: the ID of the message it authenticates


def authenticators(codec: Codec) -> tuple[Authenticator, ...]:
    """The DBC's separate authenticators (messages with ``SecOC_AuthenticPduId``), in frame-ID order."""
    out = []
    for spec in sorted(codec.specs.values(), key=lambda s: s.frame_id):
        attrs = spec.message.dbc.attributes if spec.message.dbc else {}
        attr = attrs.get(ATTRIBUTE)
        if attr is None or not int(attr.value):
            continue
        authentic = codec.by_id.get(int(attr.value))
        if authentic is None or spec.length != AUTHENTICATOR_LENGTH:
            raise CodecError(f"{spec.name}: {ATTRIBUTE} names no message, or it is not {AUTHENTICATOR_LENGTH} bytes")
        out.append(
            Authenticator(
                spec.name,
                spec.frame_id,
                spec.data_id,
                authentic.name,
                authentic.frame_id,
                authentic.data_id,
                authentic.length,
            )
        )
    return tuple(out)


def secoc_for(codec: Codec, key: bytes) -> SecOc:
    """One node's SecOC state for the DBC of ``codec``: spare-byte MACs and separate authenticators."""
    return SecOc(key, codec.secured(), authenticators(codec))


class PairedReceiver:
    """A :class:`~dbc.codec.Receiver` that holds authenticated frames for their separate authenticator (see above).

    A :class:`harness.runtime.rx.FrameDecoder` for the bus port, which sets :attr:`now`, :attr:`now_ms` and
    :attr:`clock` on it as on the receiver it wraps.
    """

    def __init__(self, inner: Receiver, secoc: SecOc, stats: RxStats | None = None) -> None:
        self.inner = inner
        self.secoc = secoc
        self.stats = stats  # where unauthenticated frames are counted (the bus port's); None: only here
        self.frame_ids = inner.frame_ids
        self.unauthenticated = 0  # authenticated frames whose authenticator did not come or did not verify
        self._waiting: dict[int, tuple[bytes, float]] = {}  # authenticated ID -> (frame, time of its poll)

    # the bus port's settings, passed to the wrapped receiver
    @property
    def now(self) -> float:
        return self.inner.now

    @now.setter
    def now(self, value: float) -> None:
        """A new poll at ``value``: a frame that had waited more than PAIR_S by the last poll is given up."""
        if self._waiting:
            late = self.inner.now - PAIR_S  # still the last poll's time
            for fid, (_, t) in list(self._waiting.items()):
                if t < late:
                    del self._waiting[fid]
                    self._unauthenticated(fid)
        self.inner.now = value

    @property
    def now_ms(self) -> int:
        return self.inner.now_ms

    @now_ms.setter
    def now_ms(self, value: int) -> None:
        self.inner.now_ms = value

    @property
    def clock(self) -> Callable[[], float] | None:
        return self.inner.clock

    @clock.setter
    def clock(self, value: Callable[[], float] | None) -> None:
        self.inner.clock = value

    def accepts(self, frame_id: int) -> bool:
        """Whether this receiver listens to ``frame_id``."""
        return self.inner.accepts(frame_id)

    def decode(self, frame_id: int, data: bytes | bytearray) -> Decoded:
        """Decode as the wrapped receiver does; an authenticator is verified against the frame waiting for it."""
        secoc = self.secoc
        auth = secoc.authenticators.get(frame_id)
        if auth is not None:
            waiting = self._waiting.pop(auth.authentic_id, None)  # the next frame on the ID is its authenticator
            if len(data) != AUTHENTICATOR_LENGTH:
                if waiting is not None:
                    self._unauthenticated(auth.authentic_id)
                return self.inner.decode(frame_id, data)  # WRONG_LENGTH, as without a key
            clock = self.inner.clock
            now_ms = self.inner.now_ms if clock is None else int(clock() * 1000.0 + 1e-6)
            if waiting is None or not secoc.check_authenticator(frame_id, data, waiting[0], now_ms):
                if waiting is not None:
                    self._unauthenticated(auth.authentic_id)
                return Decoded(auth.name, {}, E2EStatus.WRONG_MAC)
            decoded = self.inner.decode(frame_id, data)
            if decoded.status is not E2EStatus.OK:  # verified, but not delivered: the request is not honoured
                self._unauthenticated(auth.authentic_id)
            return decoded
        decoded = self.inner.decode(frame_id, data)
        if decoded.status is E2EStatus.OK and frame_id in secoc.authentic:
            if frame_id in self._waiting:  # a second one before the first one's authenticator
                self._unauthenticated(frame_id)
            self._waiting[frame_id] = (bytes(data), self.inner.now)
        return decoded

    def _unauthenticated(self, frame_id: int) -> None:
        self.unauthenticated += 1
        if self.stats is not None:
            self.stats.counters(self.secoc.authentic[frame_id].authentic_name).auth_failed += 1
