"""Recording every frame: in memory for traces, and to a file via python-can's writers.

The file format follows the extension (python-can's ``can.Logger``):
``.log`` candump, ``.asc`` Vector ASC, ``.blf`` Vector BLF, ``.csv``, ``.db``
SQLite (every frame: see :class:`CompleteSqliteWriter`), ``.mf4`` ASAM MDF
(with the optional extra ``mf4``: ``pip install 'wastegate-bench[mf4]'``).
Frames are written with their bus timestamps (simulated time in simulated
runs) on a fixed channel name, so that the same seed writes the same bytes.

A write that fails (a full disk, a file that went away) does not stop the
nodes: the recorder stops writing, counts the frames it could not write and
raises :class:`~dbc.errors.ConfigError` with the reason at :meth:`close`
(:meth:`check` raises it at once, for loops that want to stop early).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType

import can
from can.io.sqlite import SqliteWriter

from dbc.errors import ConfigError
from harness.buses.frames import KeepFrames, received_copy, well_typed
from harness.buses.logformats import mf4_ready


class CompleteSqliteWriter(SqliteWriter):
    """python-can's SQLite writer, without the loss at stop.

    Its writer thread takes at most 500 frames per batch and ends after the
    batch in which it sees the stop request, so whatever was still queued then
    is never written (3006 of 3982 frames in one run).  :meth:`stop` here waits
    until the thread has taken every queued frame before asking it to stop.
    """

    def stop(self) -> None:
        while not self.buffer.empty() and self._writer_thread.is_alive():
            time.sleep(0.005)
        super().stop()


def _writer(path: Path, channel: str) -> can.Listener:
    if path.suffix.lower() == ".db":
        return CompleteSqliteWriter(str(path))
    mf4_ready(path)
    return can.Logger(str(path), channel=channel)


def _stop_broken(writer: can.Listener) -> None:
    """Stop a writer whose file failed, and close that file even though its last flush fails too."""
    with contextlib.suppress(OSError, ValueError):  # broken already: the first error is the one to tell
        writer.stop()
    file = getattr(writer, "file", None)
    if file is not None:
        with contextlib.suppress(OSError, ValueError):
            file.close()  # the buffer's flush fails, the file is closed all the same


class Recorder:
    """Keeps ``(timestamp, id, data)`` of every frame and optionally writes a log file."""

    def __init__(self, path: Path | str | None = None, channel: str = "vcan0", keep: bool = True) -> None:
        self.frames: list[tuple[float, int, bytes]] = []
        self.keep = keep
        self.channel = channel
        self.path = Path(path) if path is not None else None
        self.ill_typed = 0  # messages not recorded: a field not of python-can's type (frames.well_typed)
        self.unwritten = 0  # frames not written after a write failed
        self.unwritable = 0  # frames the writer refused (a value its format cannot hold), counted and left out
        self.error: ConfigError | None = None  # why writing stopped
        self._writer: can.Listener | None = None
        if self.path is not None:
            if self.path.is_dir():
                raise ConfigError(f"cannot record to {self.path}: it is a directory")
            try:
                self._writer = _writer(self.path, channel)
            except NotImplementedError as err:
                extra = " (pip install 'wastegate-bench[mf4]')" if self.path.suffix.lower() == ".mf4" else ""
                raise ConfigError(f"cannot record to {self.path}: {err}{extra}".replace("\n", " ")) from err
            except ValueError as err:
                raise ConfigError(f"cannot record to {self.path}: {err}") from err
            except OSError as err:
                raise ConfigError(f"cannot record to {self.path}: {err.strerror}") from err

    @property
    def tap(self) -> Callable[[can.Message], None]:
        """:meth:`on_frame`, or, when nothing is written to a file, its compiled equivalent (a bus port's tap)."""
        if self._writer is None and self.error is None and self.keep:
            return KeepFrames(self.frames)
        return self.on_frame

    def on_message(self, msg: can.Message) -> None:
        """Record one frame (received or sent); an ill-typed message is counted, not recorded."""
        if not well_typed(msg):
            self.ill_typed += 1
            return
        self.on_frame(msg)

    def on_frame(self, msg: can.Message) -> None:
        """Record one frame already known to be well typed (a bus port's tap: its drain checked it)."""
        if self.keep:
            self.frames.append((msg.timestamp, msg.arbitration_id, bytes(msg.data)))
        writer = self._writer
        if writer is not None:
            # a copy on the log's fixed channel name, so the same seed writes the same bytes
            out = received_copy(msg, self.channel)
            try:
                writer.on_message_received(out)
            except OSError as err:  # the file: nothing more can be written
                self._failed(err)
            except Exception:  # this frame: a value the format cannot hold (e.g. a BLF time before the first)
                self.unwritable += 1
        elif self.error is not None:
            self.unwritten += 1

    def _failed(self, err: Exception) -> None:
        why = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
        if self.error is None:
            self.error = ConfigError(f"cannot record to {self.path}: {why}")
        self.unwritten += 1
        writer, self._writer = self._writer, None
        if writer is not None:
            _stop_broken(writer)

    def check(self) -> None:
        """Raise the write error, if there was one."""
        if self.error is not None:
            raise self.error

    def close(self) -> None:
        """Flush and close the file; safe to call twice.  Raises ConfigError if any frame could not be written."""
        writer, self._writer = self._writer, None
        if writer is not None:
            try:
                writer.stop()
            except (OSError, ValueError) as err:
                why = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
                self.error = self.error or ConfigError(f"cannot record to {self.path}: {why}")
                _stop_broken(writer)
        error, self.error = self.error, None
        if error is not None:
            raise error

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
