"""Progress bars: drawn on a terminal's stderr, never on a pipe or with --quiet, never on stdout."""

from __future__ import annotations

import sys

import pytest

from harness.cli.progress import enabled, progress


def _tty(monkeypatch: pytest.MonkeyPatch, isatty: bool) -> None:
    monkeypatch.setattr(sys.stderr, "isatty", lambda: isatty, raising=False)


def test_no_bar_without_a_terminal(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    _tty(monkeypatch, False)
    assert not enabled()
    with progress("work", 3) as advance:
        advance(3)
    assert capsys.readouterr() == ("", "")


def test_a_bar_on_a_terminal_unless_quiet(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    _tty(monkeypatch, True)
    monkeypatch.setenv("TERM", "xterm")
    monkeypatch.delenv("NO_COLOR", raising=False)
    monkeypatch.setenv("FORCE_COLOR", "1")  # rich asks the stream itself; this makes it draw on the captured one
    assert enabled() and not enabled(quiet=True)
    with progress("fault cases", 2) as advance:
        advance(1)
        advance(1)
    out, err = capsys.readouterr()
    assert out == "" and "fault cases" in err
    with progress("fault cases", 2, quiet=True) as advance:
        advance(2)
    assert capsys.readouterr() == ("", "")
