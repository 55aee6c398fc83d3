"""The bench's logs, byte for byte: the paper's figures and the fault matrix against recorded SHA-256 sums.

``tests/data/log_hashes.json`` holds the SHA-256 of the candump logs of
fig14, fig15, fig16, fig17-da and fig11 (units 1 and 3) and of every fault
matrix case (unit 1).  A refactoring must leave every one of them as it was;
a change of behaviour changes them on purpose, and then the file is
regenerated with ``python tests/test_log_hashes.py`` and the reason goes in
the commit.  Both the pure-Python and the compiled path are checked, each in
a process of its own.

``tests/data/log_hashes_30d0d44_without_rxstats_dtc.json`` holds the same
logs as the code before the redesign (30d0d44) wrote them, less two messages
that changed on purpose later: ECU_RxStats (counters that wrap instead of
saturating) and ECU_Dtc (the ECU's watchdog DTC joined its round robin).
Every other frame of those logs must still be what it was.  One log is not
in that file: the fault case "feedback lost" (fault08), whose safe state
comes at the 20 ms feedback timeout now and no longer at the third missing
frame (missing frames stay out of the E2E window; see ``ecu.diagnostics``).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parent / "data" / "log_hashes.json"
# the same logs as the code before the redesign (30d0d44) wrote them, without their ECU_RxStats (0x330) and
# ECU_Dtc (0x320) frames, which changed on purpose afterwards: every other frame must still be the same
BEFORE_REDESIGN = DATA.with_name("log_hashes_30d0d44_without_rxstats_dtc.json")
CHANGED_SINCE = (b" 330#", b" 320#")


def without_rxstats(log: bytes) -> str:
    """SHA-256 of a candump log without its ECU_RxStats and ECU_Dtc lines."""
    kept = (line for line in log.splitlines(keepends=True) if not any(c in line for c in CHANGED_SINCE))
    return hashlib.sha256(b"".join(kept)).hexdigest()


SCENARIOS = ("fig14", "fig15", "fig16", "fig17-da", "fig11")
SEEDS = (1, 3)


def record_logs(out: Path, filtered: dict[str, str] | None = None) -> dict[str, str]:
    """Run every scenario and fault case of the set into ``out``; their SHA-256 by log name.

    ``filtered`` gets the SHA-256 of each log without its ECU_RxStats frames."""
    from harness.experiments.faultmatrix import CASES, run_case
    from harness.experiments.scenarios import run_scenario

    hashes = {}
    for seed in SEEDS:
        for name in SCENARIOS:
            path = out / f"{name}-s{seed}.log"
            run_scenario(name, seed=seed, record=path)
            hashes[path.name] = hashlib.sha256(path.read_bytes()).hexdigest()
            if filtered is not None:
                filtered[path.name] = without_rxstats(path.read_bytes())
    for i, case in enumerate(CASES):
        path = out / f"fault{i:02d}-s1.log"
        run_case(case, seed=1, record=path)
        hashes[path.name] = hashlib.sha256(path.read_bytes()).hexdigest()
        if filtered is not None:
            filtered[path.name] = without_rxstats(path.read_bytes())
    return hashes


@pytest.mark.parametrize("pure", [True, False], ids=["pure", "compiled"])
def test_logs_are_byte_identical_to_the_recorded_ones(pure: bool, tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "WGBENCH_PURE"}
    if pure:
        env["WGBENCH_PURE"] = "1"
    proc = subprocess.run(
        [sys.executable, __file__, "--print", str(tmp_path)],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    *_, mode, payload, payload_filtered = proc.stdout.strip().splitlines()
    if not pure and not mode.startswith("compiled"):
        pytest.skip(f"the compiled build is not usable here: {mode}")
    got, got_filtered = json.loads(payload), json.loads(payload_filtered)
    expected = json.loads(DATA.read_text())
    assert sorted(got) == sorted(expected)
    changed = sorted(name for name in expected if got[name] != expected[name])
    assert changed == [], f"{mode}: logs differ from tests/data/log_hashes.json: {changed}"
    before = json.loads(BEFORE_REDESIGN.read_text())
    assert set(before) <= set(got_filtered) and len(before) >= 26  # every log of then but fault08
    changed = sorted(name for name in before if got_filtered[name] != before[name])
    assert changed == [], f"{mode}: frames but ECU_RxStats/ECU_Dtc differ from the code before the redesign: {changed}"


def _main(argv: list[str]) -> None:
    from harness import native

    native.activate()
    if argv[:1] == ["--print"]:
        filtered: dict[str, str] = {}
        hashes = record_logs(Path(argv[1]), filtered)
        print(native.status())
        print(json.dumps(hashes, sort_keys=True))
        print(json.dumps(filtered, sort_keys=True))
        return
    with tempfile.TemporaryDirectory() as tmp:
        DATA.write_text(json.dumps(record_logs(Path(tmp)), indent=1, sort_keys=True) + "\n")
    print(f"wrote {DATA}")


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    _main(sys.argv[1:])
