"""Golden data: a recorded candump log of the bench and its expected decode by cantools itself.

``tests/data/bench_head.log`` is the first 20 ms of ``SimBench(seed=1,
start_pct=80)`` holding 80 %; ``bench_head.decoded`` is what
``cantools decode dbc/wastegate.dbc`` printed for it when it was recorded.
A change to the DBC that moves, renames or rescales a signal shows here.
Regenerate both only for an intended change of the contract: record 20.5 ms
of that bench with ``record="tests/data/bench_head.log"``, then
``cantools decode dbc/wastegate.dbc < tests/data/bench_head.log >
tests/data/bench_head.decoded``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import can

from dbc import DBC_PATH, E2EStatus, Receiver, default_codec

DATA = Path(__file__).resolve().parent / "data"
LOG = DATA / "bench_head.log"


def test_cantools_decodes_the_golden_log_as_recorded() -> None:
    with LOG.open("rb") as log:
        proc = subprocess.run(
            [sys.executable, "-m", "cantools", "decode", str(DBC_PATH)],
            stdin=log,
            capture_output=True,
            timeout=60,
            check=True,
        )
    assert proc.stdout.decode() == (DATA / "bench_head.decoded").read_text()


def test_every_golden_frame_passes_the_codec_and_e2e() -> None:
    codec = default_codec()
    rx = Receiver(codec)
    names = set()
    with can.LogReader(str(LOG)) as reader:
        frames = list(reader)
    for msg in frames:
        decoded = rx.decode(msg.arbitration_id, msg.data)
        assert decoded.status is E2EStatus.OK, (hex(msg.arbitration_id), decoded.status)
        names.add(decoded.name)
    assert len(frames) == 76
    assert {"WG_Command", "WG_Feedback", "ENG_Status", "WG_Demand", "ECU_Status", "ECU_Dtc", "HIL_Truth"} <= names
