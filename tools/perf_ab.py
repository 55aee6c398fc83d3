"""A/B benchmark of the simulated-time bench: this tree against a git revision, in alternating rounds.

    python tools/perf_ab.py REV [--seconds 10] [--rounds 3]

Checks ``REV`` out into a temporary worktree, builds its compiled hot path
with its own ``tools/build_native.py``, then runs ``--seconds`` of bench
time in each tree by turns (A, B, A, B, ...: a busy host's drift hits both
alike) and prints each run's real-time factor and its CPU time per 1 ms
period, and the best and median of both.  Each run is a fresh process with
that tree first on ``sys.path``, and a 0.5 s run first (what a first run
loads and builds is not in the figures).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BLAS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

# one run in a tree: its bench, its loader, its in-process interface, whatever its layout
_RUN = r"""
import importlib, os, sys, time
if os.path.exists("harness/native.py"):  # an explicit loader, first ...
    from harness import native
    native.activate()
else:
    import dbc  # ... or the older one, activated on importing dbc
import can.interfaces
for mod in ("harness.buses.simbus", "harness.simbus"):  # the in-process interface, where this tree keeps it
    try:
        importlib.import_module(mod)
    except ImportError:
        continue
    can.interfaces.BACKENDS["wgsim"] = (mod, "SimBus")
    break
perf = None
for mod in ("harness.perf.sim", "harness.perf"):
    try:
        perf = importlib.import_module(mod)
        break
    except ImportError:
        continue
perf.sim_run(0.5)  # first: what a first run loads and builds
cpu0 = time.process_time()
wall, frames = perf.sim_run(float(sys.argv[1]))
cpu = time.process_time() - cpu0
loader = "harness.native" if os.path.exists("harness/native.py") else "dbc.native"
status = importlib.import_module(loader).status()
print(wall, cpu, frames, status.split(":")[0])
"""


def _run(tree: Path, seconds: float, pure: bool = False) -> tuple[float, float, int, str]:
    out = subprocess.run(
        [sys.executable, "-c", _RUN, str(seconds)],
        cwd=tree,
        # the BLAS thread variables pass through: the bench sets them to 1 itself (harness.native), and a
        # tree that does not runs with BLAS's default pool, whose spinning threads slow the run beside them
        env={
            "PYTHONPATH": str(tree),
            "PATH": "/usr/bin:/bin",
            **{k: os.environ[k] for k in BLAS if k in os.environ},
            **({"WGBENCH_PURE": "1"} if pure else {}),
        },
        capture_output=True,
        text=True,
        check=False,
    )
    if out.returncode != 0:
        raise SystemExit(f"perf_ab: the run in {tree} failed:\n{out.stderr[-2000:]}")
    wall, cpu, frames, status = out.stdout.split(maxsplit=3)
    return float(wall), float(cpu), int(frames), status.strip()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rev", help="the git revision to compare with (e.g. main~3 or a commit)")
    parser.add_argument("--seconds", type=float, default=10.0, help="bench seconds per run (default 10)")
    parser.add_argument("--rounds", type=int, default=3, help="runs per tree (default 3)")
    parser.add_argument("--pure", action="store_true", help="both trees in pure Python (WGBENCH_PURE=1)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="wgbench-ab-") as tmp:
        other = Path(tmp) / "b"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(other), args.rev], cwd=ROOT, check=True)
        try:
            for tree in (ROOT, other):
                subprocess.run([sys.executable, "tools/build_native.py"], cwd=tree, check=True, capture_output=True)
            trees = {"this tree": ROOT, args.rev: other}
            factors: dict[str, list[float]] = {name: [] for name in trees}
            cpus: dict[str, list[float]] = {name: [] for name in trees}
            periods = args.seconds / 0.001  # the bench's 1 ms periods in a run
            for r in range(args.rounds):
                for name, tree in trees.items():
                    wall, cpu, frames, status = _run(tree, args.seconds, args.pure)
                    factors[name].append(args.seconds / wall)
                    cpus[name].append(1e6 * cpu / periods)
                    print(
                        f"round {r + 1}: {name:>12}: {args.seconds / wall:5.1f}x, CPU {1e6 * cpu / periods:5.1f} us "
                        f"per 1 ms period  ({frames} frames, {status})"
                    )
            for name, f in factors.items():
                c = cpus[name]
                print(
                    f"{name:>12}: best {max(f):.1f}x, median {statistics.median(f):.1f}x real time; CPU per period "
                    f"best {min(c):.1f} us, median {statistics.median(c):.1f} us"
                )
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(other)], cwd=ROOT, check=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
