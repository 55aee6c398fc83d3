"""Starting and supervising bench processes: ``wgbench bench`` and the real-time benchmark.

:class:`Supervisor` starts each child as ``wgbench <command> ...`` with the
same Python, and is an async context manager: leaving it stops every child
(SIGTERM, then SIGKILL after a grace period) and waits for it, so no child
outlives its supervisor's ``async with``.  Each child also asks the kernel
for SIGTERM should the supervisor die without cleaning up
(:func:`die_with_parent`).
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import ctypes.util
import os
import signal
import sys
from dataclasses import dataclass, field
from types import TracebackType

from dbc.errors import BenchError

PARENT_ENV = "WGBENCH_PARENT_PID"
_PR_SET_PDEATHSIG = 1
# the console script's entry point, without relying on where it is installed
_LAUNCH = "import sys; from harness.cli import main; sys.exit(main())"


def wgbench_argv(*args: str) -> list[str]:
    """argv that runs ``wgbench args...`` with this interpreter."""
    return [sys.executable, "-c", _LAUNCH, *args]


def block_stop_signals() -> None:
    """Block SIGINT and SIGTERM (inherited across exec; ``wgbench``'s main unblocks them once it handles them)."""
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_BLOCK, (signal.SIGINT, signal.SIGTERM))


def die_with_parent() -> None:
    """If started by a supervisor, get SIGTERM when it dies (Linux); harmless elsewhere."""
    parent = os.environ.get(PARENT_ENV)
    if not parent or not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):
        return
    if str(os.getppid()) != parent:  # the parent died before the request took effect
        os.kill(os.getpid(), signal.SIGTERM)


class ChildFailedError(BenchError):
    """A supervised child process exited on its own, or with a non-zero code."""


@dataclass
class Child:
    """One supervised process."""

    name: str
    argv: list[str]
    proc: asyncio.subprocess.Process | None = None
    returncode: int | None = None
    stopped_by_us: bool = False
    waiter: asyncio.Task[int] | None = field(default=None, repr=False)

    @property
    def pid(self) -> int:
        """The child's process id (-1 before it started)."""
        return self.proc.pid if self.proc is not None else -1


class Supervisor:
    """Start children, notice the first that dies, stop them all on the way out."""

    def __init__(self, children: list[Child], grace_s: float = 3.0, echo: bool = True) -> None:
        self.children = children
        self.grace_s = grace_s
        self.echo = echo

    async def __aenter__(self) -> Supervisor:
        env = {**os.environ, PARENT_ENV: str(os.getpid())}
        try:
            for child in self.children:
                # SIGINT/SIGTERM blocked until the child has its handlers (harness.cli.main unblocks them):
                # a stop that comes while it starts is not lost, and does not kill it half set up
                child.proc = await asyncio.create_subprocess_exec(*child.argv, env=env, preexec_fn=block_stop_signals)
                child.waiter = asyncio.create_task(child.proc.wait(), name=f"wait-{child.name}")
                if self.echo:
                    print(f"started {child.name} (pid {child.pid})", flush=True)
        except OSError as err:
            await self.stop()
            raise BenchError(f"cannot start {child.name}: {err.strerror}") from err
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.stop()

    async def wait_any(self) -> Child:
        """The first child to exit (the others keep running)."""
        waiters = {c.waiter: c for c in self.children if c.waiter is not None}
        done, _ = await asyncio.wait(waiters, return_when=asyncio.FIRST_COMPLETED)
        child = waiters[next(iter(done))]
        child.returncode = child.proc.returncode if child.proc is not None else None
        return child

    async def stop(self) -> None:
        """SIGTERM every child still running, SIGKILL after the grace period; wait for all.  Idempotent."""
        running = [c for c in self.children if c.proc is not None and c.proc.returncode is None]
        for child in running:
            child.stopped_by_us = True
            with contextlib.suppress(ProcessLookupError):
                child.proc.send_signal(signal.SIGTERM)  # type: ignore[union-attr]
        for child in self.children:
            if child.waiter is None:
                continue
            try:
                async with asyncio.timeout(self.grace_s):
                    await asyncio.shield(child.waiter)
            except TimeoutError:
                with contextlib.suppress(ProcessLookupError):
                    child.proc.kill()  # type: ignore[union-attr]
                await child.waiter
            child.returncode = child.proc.returncode  # type: ignore[union-attr]


async def supervise(children: list[Child], grace_s: float = 3.0) -> int:
    """``wgbench bench``: run children until SIGINT/SIGTERM or until one exits; 0 if all exit 0."""
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    signals = (signal.SIGINT, signal.SIGTERM)
    died: Child | None = None
    for sig in signals:
        loop.add_signal_handler(sig, stop.set)
    try:
        async with Supervisor(children, grace_s) as sup:
            stopper = asyncio.create_task(stop.wait(), name="signal")
            first = asyncio.create_task(sup.wait_any(), name="first-exit")
            await asyncio.wait({stopper, first}, return_when=asyncio.FIRST_COMPLETED)
            died = first.result() if first.done() else None
            stopper.cancel()
            first.cancel()
            if died is not None:
                print(f"{died.name} exited on its own with code {died.returncode}; stopping the others", flush=True)
    finally:
        for sig in signals:
            loop.remove_signal_handler(sig)
    codes = {c.name: c.returncode for c in children}
    for child in children:
        print(f"{child.name} (pid {child.pid}) exited with code {child.returncode}", flush=True)
    if died is not None:
        raise ChildFailedError(f"{died.name} exited on its own with code {died.returncode}")
    bad = [n for n, rc in codes.items() if rc != 0]
    if bad:
        raise ChildFailedError(f"exit codes not 0: {', '.join(f'{n} {codes[n]}' for n in bad)}")
    return 0
