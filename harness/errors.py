"""The harness's errors: children of :class:`dbc.errors.BenchError`, the bench's one exception tree."""

from __future__ import annotations

from dbc.errors import BenchError, BenchTimeoutError


class HarnessError(BenchError):
    """An error of the bench's runtimes: a node, a driver, a process."""


class NodeFailedError(HarnessError):
    """A node's step raised during a run (simulated time or a real-time process); chained to that error."""


class LearnTimeoutError(HarnessError, BenchTimeoutError):
    """The ECU's end-stop find did not end in time."""


class SimDeadlockError(HarnessError):
    """Every task waits for I/O and none for a timer: simulated time cannot advance."""
