"""The README tells the truth: its HIL test example runs and passes."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_the_hil_example() -> None:
    blocks = _python_blocks()
    assert len(blocks) == 1 and "async def test_" in blocks[0]


@pytest.mark.asyncio
async def test_readme_example_passes() -> None:
    namespace: dict[str, object] = {}
    exec(compile(_python_blocks()[0], str(README), "exec"), namespace)  # the example as a user would paste it
    test = next(v for k, v in namespace.items() if k.startswith("test_"))
    await test()  # type: ignore[operator]
