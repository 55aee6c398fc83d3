"""Progress bars (rich) for the commands that take more than a few seconds, on stderr.

Off when stderr is not a terminal (CI logs, pipes, ``--json`` captured by a
script) or with ``--quiet``: then :func:`progress` yields a no-op.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator


def enabled(quiet: bool = False) -> bool:
    """Whether a bar would be drawn: not quiet, and stderr is a terminal."""
    return not quiet and sys.stderr.isatty()


@contextlib.contextmanager
def progress(
    label: str, total: float | None, *, quiet: bool = False, eta: bool = False
) -> Iterator[Callable[[float], None]]:
    """``with progress("fault cases", 12) as advance: ... advance(1)``; a bar on stderr, or nothing."""
    if not enabled(quiet):
        yield lambda _n: None
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        ProgressColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns: tuple[ProgressColumn, ...] = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    if eta:
        columns += (TextColumn("ETA"), TimeRemainingColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task(label, total=total)
        yield lambda n: bar.advance(task, n)
