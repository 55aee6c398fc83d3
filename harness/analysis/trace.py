"""Decoded signal traces from recorded frames, with the frames' timestamps."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from dbc.codec import Codec
from dbc.e2e import E2EStatus
from dbc.errors import UnknownMessageError

Array = NDArray[np.float64]


class Trace:
    """Every frame of a run; signals are decoded on first request and cached."""

    def __init__(self, codec: Codec, frames: Sequence[tuple[float, int, bytes]]) -> None:
        self.codec = codec
        self.frames = frames
        self._signal_message = {sig.name: msg.name for msg in codec.database.messages for sig in msg.signals}
        self._cache: dict[str, tuple[Array, dict[str, Array]]] = {}

    def message(self, name: str) -> tuple[Array, dict[str, Array]]:
        """(timestamps, {signal: values}) of every valid frame of message ``name``."""
        cached = self._cache.get(name)
        if cached is not None:
            return cached
        spec = self.codec.spec(name)
        ts: list[float] = []
        rows: list[dict[str, float]] = []
        for t, fid, data in self.frames:
            if fid != spec.frame_id:
                continue
            decoded = self.codec.decode(fid, data, secured=True)  # a recording of a bench with a key too
            if decoded.status is E2EStatus.OK:
                ts.append(t)
                rows.append(dict(decoded.signals))
        names = [s.name for s in spec.message.signals]
        values = {n: np.array([r[n] for r in rows], dtype=float) for n in names}
        out = (np.array(ts, dtype=float), values)
        self._cache[name] = out
        return out

    def signal(self, name: str) -> tuple[Array, Array]:
        """(timestamps, values) of signal ``name``."""
        try:
            msg = self._signal_message[name]
        except KeyError:
            raise UnknownMessageError(f"no signal {name!r} in the DBC") from None
        t, values = self.message(msg)
        return t, values[name]

    def window(self, name: str, t0: float, t1: float) -> tuple[Array, Array]:
        """Signal ``name`` restricted to t0 <= t < t1."""
        t, v = self.signal(name)
        m = (t >= t0) & (t < t1)
        return t[m], v[m]
