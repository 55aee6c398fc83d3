"""Start-up: what a command imports before it does anything (the time is printed by ``wgbench perf --startup``)."""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("numpy", "scipy", "can", "cantools", "asammdf", "pandas")

_PROBE = """
import sys
from harness.cli import main
try:
    main(sys.argv[1:])
except SystemExit:
    pass
print("IMPORTED", *[m for m in {heavy!r} if m in sys.modules])
"""


def _imported(*argv: str) -> list[str]:
    done = subprocess.run(
        [sys.executable, "-c", _PROBE.format(heavy=HEAVY), *argv],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    line = [x for x in done.stdout.splitlines() if x.startswith("IMPORTED")]
    assert line, done.stdout[-2000:] + done.stderr[-2000:]
    return line[-1].split()[1:]


@pytest.mark.parametrize("argv", [("--help",), ("scenarios",), ("run", "--help"), ("sweep", "--help")])
def test_listing_and_help_import_nothing_heavy(argv: tuple[str, ...]) -> None:
    assert _imported(*argv) == []


def test_a_run_imports_python_can_without_asammdf() -> None:
    """A command that runs the bench needs numpy and python-can, not asammdf (pandas) unless it writes .mf4."""
    imported = _imported("run", "no-such-scenario")  # refused after the catalogue is loaded
    assert "can" in imported and "numpy" in imported
    assert "asammdf" not in imported and "pandas" not in imported
