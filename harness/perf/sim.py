"""Benchmarks that print figures (wall-clock numbers never go into assertions)."""

from __future__ import annotations

import statistics
import time
from typing import Any

from dbc.codec import default_codec
from ecu.app import EcuApp, EcuConfig
from harness import native
from harness.sim import SimBench, run_in_sim_time


def sim_run(seconds: float, interface: str = "wgsim") -> tuple[float, int]:
    """Run the simulated-time bench for ``seconds`` of bench time; (wall s, frames sent).

    Nothing is left out: the three nodes, every frame on the python-can bus
    with E2E, and the recording every scenario run keeps (the frames in
    memory, as a scenario's judge reads them).
    """
    default_codec()  # load the DBC outside the timed part ...
    EcuApp(EcuConfig())  # ... and the controller design's imports (scipy, loaded on first use)

    async def main() -> int:
        async with SimBench(seed=1, start_pct=80.0, keep_frames=True, interface=interface) as bench:
            bench.demand(80.0)
            t = 0.0
            k = 0
            while t < seconds:
                span = min(0.5, seconds - t)
                bench.demand(25.0 if k % 2 else 80.0)
                await bench.run_for(span)
                t += span
                k += 1
            return sum(node.port.tx_count for node in bench.nodes.values())

    start = time.perf_counter()
    frames = run_in_sim_time(main)
    return time.perf_counter() - start, frames


def sim_perf(seconds: float, repeat: int, interface: str) -> dict[str, Any]:
    """The real-time factor of the simulated-time bench over ``repeat`` runs, as figures."""
    walls: list[float] = []
    frames = 0
    for _ in range(max(1, repeat)):
        wall, frames = sim_run(seconds, interface)
        walls.append(wall)
    best, median = min(walls), statistics.median(walls)
    return {
        "seconds": seconds,
        "interface": interface,
        "hot_path": native.status(),
        "frames_per_run": frames,
        "wall_s": walls,
        "best_wall_s": best,
        "median_wall_s": median,
        "realtime_factor_best": seconds / best,
        "realtime_factor_median": seconds / median,
        "us_per_period_best": best / seconds * 1e6 / 1000,
    }


def print_sim_perf(seconds: float, repeat: int, interface: str) -> None:
    """Print the real-time factor of the simulated-time bench."""
    r = sim_perf(seconds, repeat, interface)
    print(f"simulated-time bench, {seconds:g} s of bench time, interface {interface}, {len(r['wall_s'])} run(s)")
    print(f"hot-path modules: {r['hot_path']}")
    frames = r["frames_per_run"]
    print(f"frames on the bus per run: {frames} ({frames / seconds:.0f} per bench second)")
    print(f"wall time: best {r['best_wall_s']:.3f} s, median {r['median_wall_s']:.3f} s")
    print(f"real-time factor: best {r['realtime_factor_best']:.1f}x, median {r['realtime_factor_median']:.1f}x")
    print(f"cost per 1 ms bench period: {r['us_per_period_best']:.1f} us (best)")
