"""MDF4 (ASAM MDF 4, .mf4) logs through python-can's MF4 writer, read back frame for frame."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from harness.cli import main
from harness.sim import SimBench

mf4 = pytest.importorskip("asammdf", reason="the optional extra wastegate-bench[mf4]")


@pytest.mark.asyncio
async def test_an_mf4_log_reads_back_frame_for_frame(tmp_path: Path) -> None:
    path = tmp_path / "run.mf4"
    async with SimBench(seed=2, start_pct=40.0, record=path) as bench:
        bench.demand(70.0)
        await bench.run_for(0.3)
        recorded = list(bench.recorder.frames)
    with can.LogReader(str(path)) as reader:
        back = [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in reader]
    assert len(back) == len(recorded) > 500
    for (t0, id0, d0), (t1, id1, d1) in zip(recorded, back, strict=True):
        assert (id1, d1) == (id0, d0) and t1 == pytest.approx(t0, abs=1e-6)


def test_wgbench_run_writes_mf4(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "fig14.mf4"
    assert main(["run", "fig14", "--log", str(path)]) == 0
    assert f"log: {path}" in capsys.readouterr().out
    with can.LogReader(str(path)) as reader:
        ids = {m.arbitration_id for m in reader}
    assert {0x110, 0x120, 0x210, 0x300, 0x610} <= ids


_DEFERRED_RUN = """
import sys
from harness.buses import logformats
logformats.defer_mf4()
import can
from harness.cli import main
hidden = "asammdf" not in sys.modules and logformats.deferred()
assert main(["run", "fig14", "--log", sys.argv[1]]) == 0
with can.LogReader(sys.argv[1]) as reader:
    ids = {m.arbitration_id for m in reader}
print(hidden, "asammdf" in sys.modules, sorted(ids)[:3])
"""


def test_mf4_works_when_its_import_was_deferred(tmp_path: Path) -> None:
    """The entry point defers asammdf (start-up); an .mf4 log still records and reads back in that process."""
    import subprocess
    import sys

    path = tmp_path / "deferred.mf4"
    done = subprocess.run(
        [sys.executable, "-c", _DEFERRED_RUN, str(path)], capture_output=True, text=True, timeout=300, check=False
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.splitlines()[-1] == "True True [272, 288, 512]"
