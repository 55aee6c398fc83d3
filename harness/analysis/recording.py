"""Recording every frame: in memory for traces, and to a file via python-can's writers.

The file format follows the extension (python-can's ``can.Logger``):
``.log`` candump, ``.asc`` Vector ASC, ``.blf`` Vector BLF, ``.csv``...
Frames are written with their bus timestamps (simulated time in simulated
runs) on a fixed channel name, so that the same seed writes the same bytes.
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType

import can

from dbc.errors import ConfigError
from harness.buses.frames import received_copy, well_typed


class Recorder:
    """Keeps ``(timestamp, id, data)`` of every frame and optionally writes a log file."""

    def __init__(self, path: Path | str | None = None, channel: str = "vcan0", keep: bool = True) -> None:
        self.frames: list[tuple[float, int, bytes]] = []
        self.ill_typed = 0  # messages not recorded: a field not of python-can's type (frames.well_typed)
        self.keep = keep
        self.channel = channel
        self.path = Path(path) if path is not None else None
        self._writer: can.Listener | None = None
        if self.path is not None:
            try:
                self._writer = can.Logger(str(self.path), channel=channel)
            except ValueError as err:
                raise ConfigError(f"cannot record to {self.path}: {err}") from err
            except OSError as err:
                raise ConfigError(f"cannot record to {self.path}: {err.strerror}") from err

    def on_message(self, msg: can.Message) -> None:
        """Record one frame (received or sent); an ill-typed message is counted, not recorded."""
        if not well_typed(msg):
            self.ill_typed += 1
            return
        if self.keep:
            self.frames.append((msg.timestamp, msg.arbitration_id, bytes(msg.data)))
        if self._writer is not None:
            # a copy on the log's fixed channel name, so the same seed writes the same bytes
            out = received_copy(msg, self.channel)
            self._writer.on_message_received(out)

    def close(self) -> None:
        """Flush and close the file; safe to call twice."""
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.stop()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
