"""The README tells the truth: it has one HIL test example (tests/test_pytest_plugin.py runs it, as a user's
repository would, through the bench's pytest plugin)."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_the_hil_example() -> None:
    blocks = _python_blocks()
    assert len(blocks) == 1 and "async def test_" in blocks[0]
