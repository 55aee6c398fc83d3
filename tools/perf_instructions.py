"""Instructions per 1 ms period of the simulated-time bench, counted by valgrind's callgrind.

    python tools/perf_instructions.py [--seconds 2] [--pure] [--tree PATH]

Wall-clock figures on a shared 2-core host move by 10-30 % from run to run;
an instruction count does not (the same binary, inputs and environment give
the same count whatever else the machine does), so a change of a few
percent shows.  Each tree runs ``harness.perf.sim.sim_run`` twice in a new
process under callgrind: once for ``--seconds`` and once for 0 s (the same
start-up, no periods); the difference over the periods is the figure.
Compiled it is the same as counting inside ``Lockstep._fire`` only.  It
needs ``valgrind`` (Debian's package); a run of 2 s takes about 40 s
compiled, 90 s pure.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

_RUN = r"""
import sys
from harness import native
native.single_threaded_blas()
native.activate()
from harness.perf.sim import sim_run
sim_run(0.3)  # what a first run loads and builds, in both runs alike
sim_run(float(sys.argv[1]))
print(native.status().split(":")[0])
"""


def _instructions(tree: Path, seconds: float, pure: bool) -> tuple[int, str]:
    with tempfile.TemporaryDirectory(prefix="wgbench-cg-") as tmp:
        out = subprocess.run(
            ["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp}/cg.out",
             sys.executable, "-c", _RUN, str(seconds)],
            cwd=tree, capture_output=True, text=True, check=False,
            env={**os.environ, "PYTHONPATH": str(tree), "PYTHONHASHSEED": "0",
                 **({"WGBENCH_PURE": "1"} if pure else {})},
        )  # fmt: skip
    refs = re.search(r"I\s+refs:\s+([\d,]+)", out.stderr)
    if out.returncode != 0 or refs is None:
        raise SystemExit(f"perf_instructions: the run in {tree} failed:\n{out.stderr[-2000:]}")
    return int(refs.group(1).replace(",", "")), out.stdout.strip().splitlines()[-1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="bench seconds counted (default 2)")
    parser.add_argument("--pure", action="store_true", help="pure Python (WGBENCH_PURE=1)")
    parser.add_argument("--tree", type=Path, default=ROOT, help="the checkout to count (default this one)")
    args = parser.parse_args(argv)
    if shutil.which("valgrind") is None:
        print("perf_instructions: valgrind is not installed (apt-get install valgrind)", file=sys.stderr)
        return 2
    if args.seconds <= 0:
        print("perf_instructions: --seconds must be > 0", file=sys.stderr)
        return 2
    full, status = _instructions(args.tree, args.seconds, args.pure)
    empty, _ = _instructions(args.tree, 0.0, args.pure)
    periods = round(args.seconds / 0.001)
    print(f"{args.tree}: {(full - empty) / periods:,.0f} instructions per 1 ms period ({status}, {periods} periods)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
