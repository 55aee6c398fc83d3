"""The bench's one exception tree.

Every error the bench raises on purpose derives from :class:`BenchError`, so a
CLI can catch exactly these and print one line, while programming errors and
Ctrl-C pass through.
"""

from __future__ import annotations


class BenchError(Exception):
    """Base of every error raised by wastegate-bench on purpose."""


class ConfigError(BenchError, ValueError):
    """A parameter, scenario name or command-line value is not acceptable."""


class CodecError(BenchError):
    """A frame could not be encoded or decoded against the DBC."""


class EncodeError(CodecError, ValueError):
    """Physical values cannot be put into a frame (unknown, missing, NaN or out of range)."""


class UnknownMessageError(CodecError, KeyError):
    """A message name or frame ID is not in the DBC."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class BusSetupError(BenchError):
    """A CAN bus could not be opened, or opening it would break a safety rule."""


class BenchTimeoutError(BenchError, TimeoutError):
    """Something the bench waited for did not happen in time."""
