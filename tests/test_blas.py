"""One BLAS thread per bench process (harness.native), before or after numpy; the user's setting wins."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from harness.native import BLAS_VARIABLES as VARIABLES

_PROBE = """
import json, sys
if sys.argv[1] == "numpy-first":
    import numpy
from harness import native
native.single_threaded_blas()
import numpy, scipy.linalg  # scipy's own OpenBLAS too
from threadpoolctl import threadpool_info
print(json.dumps(sorted({lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"})))
"""


def _threads(order: str, **env: str) -> list[int]:
    clean = {k: v for k, v in os.environ.items() if k not in VARIABLES}
    done = subprocess.run(
        [sys.executable, "-c", _PROBE, order], env={**clean, **env}, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr[-2000:]
    threads: list[int] = json.loads(done.stdout.splitlines()[-1])
    return threads


@pytest.mark.parametrize("order", ["bench-first", "numpy-first"])
def test_one_blas_thread_whichever_loads_first(order: str) -> None:
    assert _threads(order) == [1]


def test_the_users_setting_wins() -> None:
    if (os.cpu_count() or 1) < 2:
        pytest.skip("one core: OpenBLAS gives one thread whatever is asked")
    assert _threads("bench-first", OPENBLAS_NUM_THREADS="2") == [2]
