"""The start-up benchmark: how long a ``wgbench`` command takes before it does its work.

Each command is run as a new process (``python -m harness.cli ...``, as the
console script does) and timed from its start to its exit, best of
``repeat``:

* ``--help`` and every command's ``--help``: the parser of every command group;
* ``scenarios``: the catalogue listed from its files;
* ``run NO-SUCH-SCENARIO``: everything a bench run imports (numpy, python-can,
  cantools, the DBC, the controller and the catalogue) up to where it would
  start simulating; it then exits 1 with its one-line error.

The interpreter's own start (``python -c pass``) is printed beside them.
"""

from __future__ import annotations

import subprocess
import sys
import time
from typing import Any

NO_SUCH = "no-such-scenario"


def _timed(argv: list[str], repeat: int) -> float:
    best = float("inf")
    for _ in range(max(1, repeat)):
        start = time.perf_counter()
        subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
        best = min(best, time.perf_counter() - start)
    return best


def startup_cases(commands: list[str]) -> list[tuple[str, list[str]]]:
    """(label, wgbench arguments) of every case timed; ``commands`` the CLI's command names."""
    cases = [("--help", ["--help"]), ("scenarios", ["scenarios"]), (f"run {NO_SUCH}", ["run", NO_SUCH])]
    cases += [(f"{name} --help", [name, "--help"]) for name in commands]
    return cases


def startup_perf(repeat: int, commands: list[str]) -> dict[str, Any]:
    """Best wall time (s) of each case, the slowest, and the bare interpreter's."""
    python = [sys.executable]
    times = {label: _timed([*python, "-m", "harness.cli", *argv], repeat) for label, argv in startup_cases(commands)}
    slowest = max(times, key=lambda k: times[k])
    return {
        "repeat": repeat,
        "interpreter_s": _timed([*python, "-c", "pass"], repeat),
        "commands_s": times,
        "slowest": slowest,
        "slowest_s": times[slowest],
    }


def print_startup_perf(repeat: int, commands: list[str]) -> None:
    """Print :func:`startup_perf`: the slowest cases first."""
    r = startup_perf(repeat, commands)
    print(f"start-up of wgbench commands (a new process each, best of {r['repeat']}):")
    for label, seconds in sorted(r["commands_s"].items(), key=lambda kv: -kv[1])[:8]:
        print(f"  {seconds * 1e3:6.0f} ms  wgbench {label}")
    others = len(r["commands_s"]) - 8
    if others > 0:
        print(f"  ... and {others} more, each faster")
    print(f"  {r['interpreter_s'] * 1e3:6.0f} ms  python -c pass (the interpreter alone)")
    print(f"slowest: wgbench {r['slowest']}, {r['slowest_s']:.3f} s")
