"""``wgbench soak``: its frame accounting on its own, and one short run across processes with a CPU hog.

The run across processes asserts only what must hold on any host (no confirmed DTC, no safe state,
the report complete); the soak's figures are printed by the command, not judged here.
"""

from __future__ import annotations

import itertools
import re
import subprocess

import can
import pytest

from dbc.codec import default_codec
from ecu.diagnostics import DiagnosticLimits, DtcId
from harness.buses import factory as buses
from harness.perf.soak import SoakWatch
from harness.realtime.procs import wgbench_argv

CODEC = default_codec()
_ports = itertools.count(43900)
_counters: dict[str, itertools.count[int]] = {}


def _frame(name: str, t: float, **signals: float) -> can.Message:
    spec = CODEC.spec(name)
    values = {s: min(max(0.0, spec.ranges[s][0]), spec.ranges[s][1]) for s in spec.app_signals} | signals
    fid, data = CODEC.encode(name, values, next(_counters.setdefault(name, itertools.count())) % 16)
    return can.Message(timestamp=t, arbitration_id=fid, data=data, is_extended_id=False)


def _dtc(t: float, index: DtcId, failed: int, confirmed: int) -> can.Message:
    bits = {"Dtc_TestFailed": failed, "Dtc_Pending": failed, "Dtc_Confirmed": confirmed}
    return _frame("ECU_Dtc", t, Dtc_Index=int(index), **bits)


def test_the_watch_counts_pending_failures_confirmations_safe_states_and_gaps() -> None:
    w = SoakWatch(CODEC)
    frames = [
        _frame("ECU_Status", 0.00, Status_Mode=3),
        _dtc(0.001, DtcId.FEEDBACK_TIMEOUT, 1, 0),  # pending
        _dtc(0.002, DtcId.FEEDBACK_TIMEOUT, 1, 0),  # the same failure, round robin: not counted again
        _dtc(0.060, DtcId.FEEDBACK_TIMEOUT, 0, 0),  # healed
        _dtc(0.070, DtcId.ECU_WATCHDOG, 1, 0),
        _frame("ECU_Status", 0.010, Status_Mode=3),
        _frame("ECU_Status", 0.035, Status_Mode=3),  # a 25 ms gap
    ]
    for f in frames:
        w.on_message(f)
    assert w.pending == {"FEEDBACK_TIMEOUT": 1, "ECU_WATCHDOG": 1}
    assert w.confirmed == {} and w.safe_entries == 0 and w.held
    assert w.gaps["ECU_Status"] == pytest.approx(0.025)
    # and the verdict can fail: a confirmed DTC, a safe state
    w.on_message(_dtc(0.1, DtcId.FEEDBACK_TIMEOUT, 1, 1))
    w.on_message(_frame("ECU_Status", 0.11, Status_Mode=4))
    w.on_message(_frame("ECU_Status", 0.12, Status_Mode=4))  # still in it: one entry
    assert w.confirmed == {"FEEDBACK_TIMEOUT": pytest.approx(0.1)} and w.safe_entries == 1 and not w.held
    assert w.pending["FEEDBACK_TIMEOUT"] == 2


def test_a_corrupted_frame_is_counted_as_rejected_not_read() -> None:
    w = SoakWatch(CODEC)
    msg = _dtc(0.0, DtcId.FEEDBACK_E2E, 1, 1)
    msg.data = bytearray(msg.data)
    msg.data[0] ^= 0xFF  # the CRC no longer matches
    w.on_message(msg)
    assert w.rejected == {"ECU_Dtc": 1} and w.confirmed == {} and w.held


@pytest.mark.multiproc
@pytest.mark.realtime
def test_a_short_soak_beside_a_cpu_hog_confirms_nothing(loopback_multicast: None) -> None:
    """About 6 s of the bench beside one busy loop, a process started every 3 s: no confirmed DTC,
    unless the host itself stalled a node beyond the feedback timeout (the hypervisor's steal time
    did that here once, 100 ms), and then only the timing DTCs such a stall raises."""
    bus = f"udp_multicast:{buses.TEST_GROUP},port={next(_ports)}"
    proc = subprocess.run(
        wgbench_argv("soak", "--minutes", "0.1", "--load", "1", "--spawn-every", "3", "--bus", bus),
        capture_output=True,
        text=True,
        timeout=90,
        check=False,
    )
    out = proc.stdout
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert re.search(r"^frames lost: \d+", out, re.M) and "largest gap between frames: WG_Feedback" in out
    confirmed = re.search(r"^confirmed DTCs: (\d+)(?: \((.*)\))?$", out, re.M)
    stalls = re.search(r"^largest tick lateness since each process started: (.*)$", out, re.M)
    assert confirmed and stalls, out[-2000:]
    if int(confirmed.group(1)) == 0:
        assert re.search(r"^safe-state entries: 0$", out, re.M), out[-2000:]
        assert proc.returncode == 0, out[-2000:]
        return
    worst_ms = max(float(m) for m in re.findall(r"([\d.]+) ms", stalls.group(1)))
    timing = {"FEEDBACK_TIMEOUT", "ENGINE_SPEED_LOST", "ECU_WATCHDOG"}
    assert worst_ms >= 1000.0 * DiagnosticLimits().feedback_timeout_s, out[-2000:]  # the host stalled a node
    assert set(confirmed.group(2).split(", ")) <= timing, out[-2000:]  # ... and nothing else was confirmed
    assert proc.returncode == 3, out[-2000:]  # the soak itself still reports it


@pytest.mark.parametrize("args", [["--minutes", "nan"], ["--minutes", "0"], ["--load", "-1"], ["--spawn-every", "-2"]])
def test_soak_refuses_numbers_that_mean_nothing_in_one_line(args: list[str]) -> None:
    proc = subprocess.run(wgbench_argv("soak", *args), capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()[-1]) and "error:" in proc.stderr
