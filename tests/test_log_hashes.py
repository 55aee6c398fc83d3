"""The bench's logs, byte for byte: the paper's figures and the fault matrix against recorded SHA-256 sums.

``tests/data/log_hashes.json`` holds the SHA-256 of the candump logs of
fig14, fig15, fig16, fig17-da and fig11 (units 1 and 3) and of every fault
matrix case (unit 1), all on the ECU's built-in parameters
(``EcuConfig()``); of fig14 (unit 1), fig13, pulsation-ramp and fig18-l0.8
(unit 3) on what the ECU is flashed with when nobody says otherwise (the
shipped calibration, :func:`harness.nodes.params.ecu_default`; fig13 sets
its own controller parameters); and of the
udp_multicast wire codec's output on 3000 random frames.  A refactoring
must leave every one of them as it was; a change of behaviour changes them
on purpose, and then the file is regenerated with ``python
tests/test_log_hashes.py`` and the reason goes in the commit.  Both the
pure-Python and the compiled (mypyc) path are checked, each in a process of
its own, and each must match the file: so the compiled modules record what
their pure source records, byte for byte.  The compiled run also checks that
every built module really ran compiled, and the pure run that none did.

``tests/data/log_hashes_30d0d44_without_rxstats_dtc.json`` holds the same
logs of the built-in parameters as the code before the redesign (30d0d44)
wrote them, less two messages that changed on purpose later: ECU_RxStats
(counters that wrap instead of saturating) and ECU_Dtc (the ECU's watchdog
DTC joined its round robin).  Every other frame of those logs must still be
what it was.  One log is not in that file: the fault case "feedback lost"
(fault08), whose safe state comes at the 20 ms feedback timeout now and no
longer at the third missing frame (missing frames stay out of the E2E
window; see ``ecu.diagnostics``).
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
# on the shipped calibration: the paper's step, soft-landing, the retuned filter, vacuum λ-PI
EXTRA = (("fig14", 1), ("fig13", 3), ("pulsation-ramp", 3), ("fig18-l0.8", 3))
WIRE = "udpwire.txt"  # the udp_multicast wire path on frames of every shape, and on corrupted datagrams


def wire_lines() -> str:
    """udpwire's encoding of 3000 random frames (seeded) and its decoding of them, whole and with one
    byte corrupted, as text: what the compiled and the pure module must agree on."""
    import random

    import can

    from harness.buses import udpwire

    rng = random.Random(5)
    lines = []
    for _ in range(3000):
        ext = rng.random() < 0.3
        msg = can.Message(
            timestamp=rng.choice([0.0, 1.5, rng.uniform(0, 1e9)]),
            arbitration_id=rng.randrange(0x20000000 if ext else 0x800),
            is_extended_id=ext,
            is_fd=rng.random() < 0.1,
            channel=rng.choice([None, None, None, "vcan0"]),
            data=bytes(rng.randrange(256) for _ in range(rng.randrange(9))),
        )
        data = udpwire.encode(msg)
        lines.append(repr(data))
        if data is not None:
            cut = bytearray(data)
            cut[rng.randrange(len(cut))] = rng.randrange(256)
            for datagram in (data, bytes(cut)):
                got = udpwire.decode(datagram, rng.uniform(0, 1e9))
                lines.append(repr(None if got is None else [getattr(got, k) for k in sorted(got.__slots__)]))
    return "\n".join(lines)


SHARDS = 3  # the runs are split in this many tests per mode, so that the test workers share them


def runs() -> list[tuple[str, str, int, bool]]:
    """Every run of the set, in order: (log name, scenario or fault case, seed, built-in parameters)."""
    from harness.experiments.faultmatrix import CASES

    out = [(f"{name}-s{seed}.log", name, seed, True) for seed in SEEDS for name in SCENARIOS]
    out += [(f"{name}-s{seed}-shipped.log", name, seed, False) for name, seed in EXTRA]
    out += [(f"fault{i:02d}-s1.log", f"fault:{i}", 1, True) for i in range(len(CASES))]
    return out


def shard_logs(shard: int) -> list[str]:
    """The log names of shard ``shard`` (of :data:`SHARDS`): every third run; the wire text with shard 0."""
    names = [name for j, (name, *_) in enumerate(runs()) if j % SHARDS == shard]
    return names + ([WIRE] if shard == 0 else [])


def record_logs(out: Path, filtered: dict[str, str] | None = None, shard: int | None = None) -> dict[str, str]:
    """Run every scenario and fault case of the set (of shard ``shard`` only, when given) into ``out``;
    their SHA-256 by log name.

    ``filtered`` gets the SHA-256 of each log of the built-in parameters without its ECU_RxStats frames."""
    from ecu.app import EcuConfig
    from harness.experiments.faultmatrix import CASES, run_case
    from harness.experiments.scenarios import run_scenario

    builtin = EcuConfig()  # the ECU's built-in parameters, as the logs before the redesign
    hashes = {}
    for j, (log, what, seed, own) in enumerate(runs()):
        if shard is not None and j % SHARDS != shard:
            continue
        path = out / log
        if what.startswith("fault:"):
            run_case(CASES[int(what[6:])], seed=seed, record=path, ecu_config=builtin)
        else:
            run_scenario(what, seed=seed, record=path, **({"ecu_config": builtin} if own else {}))
        hashes[log] = hashlib.sha256(path.read_bytes()).hexdigest()
        if filtered is not None and own:
            filtered[log] = without_rxstats(path.read_bytes())
    for path in out.glob("*.log"):
        assert path.stat().st_size > 10_000, path.name  # every run recorded a log worth comparing
    if shard is None or shard == 0:
        hashes[WIRE] = hashlib.sha256(wire_lines().encode()).hexdigest()
    return hashes


def test_the_shards_are_the_whole_set() -> None:
    names = [n for k in range(SHARDS) for n in shard_logs(k)]
    assert sorted(names) == sorted(json.loads(DATA.read_text()))  # each log once
    before = json.loads(BEFORE_REDESIGN.read_text())
    assert set(before) <= set(names) and len(before) >= 26  # every log of then but fault08


@pytest.mark.parametrize("shard", range(SHARDS))
@pytest.mark.parametrize("pure", [True, False], ids=["pure", "compiled"])
def test_logs_are_byte_identical_to_the_recorded_ones(pure: bool, shard: int, tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "WGBENCH_PURE"}
    if pure:
        env["WGBENCH_PURE"] = "1"
    proc = subprocess.run(
        [sys.executable, __file__, "--print", str(tmp_path), str(shard)],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    *_, mode, modules, payload, payload_filtered = proc.stdout.strip().splitlines()
    if not pure and not mode.startswith("compiled"):
        pytest.skip(f"the compiled build is not usable here: {mode}")
    from conftest import load_tool

    from harness import native

    ran_compiled = json.loads(modules)
    if pure:
        assert ran_compiled == []  # none ran compiled under WGBENCH_PURE
    else:
        # every built module really ran compiled (the wire codec only where the wire text is made) ...
        loaded = [m for m in native.built_modules() if shard == 0 or m != "harness.buses.udpwire"]
        assert ran_compiled == loaded
        assert set(native.built_modules()) == set(load_tool("build_native").MODULES)  # ... of the build tool's list
    got, got_filtered = json.loads(payload), json.loads(payload_filtered)
    expected = {k: v for k, v in json.loads(DATA.read_text()).items() if k in shard_logs(shard)}
    assert sorted(got) == sorted(expected) and got
    changed = sorted(name for name in expected if got[name] != expected[name])
    assert changed == [], f"{mode}: logs differ from tests/data/log_hashes.json: {changed}"
    before = {k: v for k, v in json.loads(BEFORE_REDESIGN.read_text()).items() if k in got}
    assert set(before) <= set(got_filtered)
    changed = sorted(name for name in before if got_filtered[name] != before[name])
    assert changed == [], f"{mode}: frames but ECU_RxStats/ECU_Dtc differ from the code before the redesign: {changed}"


def _main(argv: list[str]) -> None:
    from harness import native

    native.activate()
    if argv[:1] == ["--print"]:
        filtered: dict[str, str] = {}
        hashes = record_logs(Path(argv[1]), filtered, int(argv[2]) if len(argv) > 2 else None)
        print(native.status())
        print(json.dumps(native.compiled_modules()))
        print(json.dumps(hashes, sort_keys=True))
        print(json.dumps(filtered, sort_keys=True))
        return
    with tempfile.TemporaryDirectory() as tmp:
        DATA.write_text(json.dumps(record_logs(Path(tmp)), indent=1, sort_keys=True) + "\n")
    print(f"wrote {DATA}")


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    _main(sys.argv[1:])
