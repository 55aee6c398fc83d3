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
