"""``wgbench perf --realtime``: the real-time bench's figures, measured on a real bus.

Emulator and ECU run as two processes (``wgbench emulator`` / ``wgbench
ecu``) on udp_multicast by default, which is refused unless its group routes
via ``lo``.  This process plays the vehicle side (demand steps 80 % <-> 25 %
every 0.5 s at 2400 rpm) and listens to every frame.  It prints:

* each node's tick lateness p50/p99/max and ticks late by > 1.5 ms (the
  nodes' own :class:`~harness.runtime.stats.LoopStats`, since their start);
* CPU % of each process over the measured window (``/proc/<pid>/stat``);
* frames lost per message: alive-counter gaps seen by the receiving node,
  and by this listener for every message;
* command -> feedback latency: from a WG_Command frame to the next
  WG_Feedback frame, both stamped by the kernel as they reach this
  listener's socket.  The emulator applies every command at its next sample
  and sends that sample's feedback straight away, so this is the age of a
  command when the plant's answer to it leaves (transport + waiting for the
  emulator's sample); feedback -> command (the ECU's side) is printed too.
  The two add up to the loop delay the controller sees, one period by
  design (emulator at phase 0, ECU at +0.5 ms).
"""

from __future__ import annotations

import asyncio
import json
import os
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from dbc.codec import Receiver, default_codec
from dbc.e2e import E2EStatus
from dbc.errors import BenchError, BenchTimeoutError
from harness.buses.factory import TEST_GROUP, open_bus
from harness.nodes import wiring
from harness.nodes.vehicle import VehicleStep
from harness.realtime.procs import Child, Supervisor, wgbench_argv
from harness.runtime.rtclock import (
    DEFAULT_HOLD_S,
    DEFAULT_SLICE_S,
    DEFAULT_SPIN_S,
    RealtimeClock,
    Scheduling,
    quiet_gc,
    run_realtime,
)

STEP_S = 0.5
TARGETS = {"p99_ms": 0.5, "late_pct": 0.1, "cpu_pct": 15.0}


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` (Linux /proc; 10 ms resolution)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def steal_seconds() -> float | None:
    """Time the hypervisor ran something else while this VM's CPUs wanted to run, summed over
    CPUs (``steal`` of /proc/stat, 10 ms resolution); None where there is no /proc/stat."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
    except OSError:
        return None
    if len(fields) < 9 or fields[0] != "cpu":
        return None
    return int(fields[8]) / os.sysconf("SC_CLK_TCK")


@dataclass
class Listener:
    """Every frame this process receives: command/feedback times and E2E per message."""

    own_ids: frozenset[int]
    cmd_id: int
    fb_id: int
    receiver: Receiver
    events: list[tuple[float, int]] = field(default_factory=list)
    lost: dict[str, int] = field(default_factory=dict)
    errors: dict[str, int] = field(default_factory=dict)
    measuring: bool = False

    def on_message(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        if fid in self.own_ids:
            return  # own frames, sent or echoed: not the nodes' traffic
        decoded = self.receiver.decode(fid, msg.data)
        if decoded.name is None:
            return
        if not self.measuring:
            return
        if decoded.status is E2EStatus.OK:
            self.lost[decoded.name] = self.lost.get(decoded.name, 0) + decoded.lost
        else:
            self.errors[decoded.name] = self.errors.get(decoded.name, 0) + 1
        if fid in (self.cmd_id, self.fb_id):
            self.events.append((msg.timestamp, fid))

    def latencies(self) -> tuple[np.ndarray, np.ndarray]:
        """(command -> next feedback, feedback -> next command) delays in seconds."""
        cmd_fb: list[float] = []
        fb_cmd: list[float] = []
        last_cmd: float | None = None
        last_fb: float | None = None
        for t, fid in sorted(self.events):
            if fid == self.cmd_id:
                if last_fb is not None:
                    fb_cmd.append(t - last_fb)
                    last_fb = None
                last_cmd = t
            else:
                if last_cmd is not None:
                    cmd_fb.append(t - last_cmd)
                    last_cmd = None
                last_fb = t
        return np.asarray(cmd_fb), np.asarray(fb_cmd)


async def wait_for_frames(listener_seen: dict[str, bool], names: tuple[str, ...], timeout_s: float) -> None:
    """Until every message of ``names`` has been seen (``listener_seen``); BenchTimeoutError after ``timeout_s``."""
    try:
        async with asyncio.timeout(timeout_s):
            while not all(listener_seen.get(n) for n in names):
                await asyncio.sleep(0.05)
    except TimeoutError:
        missing = [n for n in names if not listener_seen.get(n)]
        raise BenchTimeoutError(f"no {', '.join(missing)} within {timeout_s:g} s: did the nodes start?") from None


async def measure(
    seconds: float,
    bus_spec: str,
    seed: int,
    spin_s: float,
    rt_priority: int = 0,
    warmup_s: float = 1.5,
    slice_s: float = DEFAULT_SLICE_S,
    hold_s: float = DEFAULT_HOLD_S,
) -> dict:
    """Run the two-process bench for ``seconds`` after a warm-up; every figure as a dict."""
    codec = default_codec()
    own = frozenset(codec.spec(n).frame_id for n in VehicleStep.tx)
    listener = Listener(own, codec.spec("WG_Command").frame_id, codec.spec("WG_Feedback").frame_id, Receiver(codec))
    seen: dict[str, bool] = {}

    def tap(msg: can.Message) -> None:
        spec = codec.by_id.get(msg.arbitration_id)
        if spec is not None:
            seen[spec.name] = True
        listener.on_message(msg)

    clock = RealtimeClock(0.0)
    bus = open_bus(bus_spec)  # the loopback check, before any child starts
    with tempfile.TemporaryDirectory(prefix="wgbench-perf-") as tmp:
        stats = {name: Path(tmp) / f"{name}.json" for name in ("emulator", "ecu")}
        common = ["--bus", bus_spec, "--seed", str(seed), *Scheduling(spin_s, rt_priority, slice_s, hold_s).argv()]
        children = [Child(n, wgbench_argv(n, *common, "--stats-out", str(stats[n]))) for n in ("emulator", "ecu")]
        try:
            async with Supervisor(children, echo=False) as sup:
                await clock.start_on_grid()
                vehicle = wiring.vehicle_step(codec)
                vehicle.set_engine(2400.0, 25.0)
                vehicle.set_demand(80.0)
                async with wiring.node_for(vehicle, clock, bus, codec, realtime=True, tap=tap):
                    await wait_for_frames(seen, ("WG_Feedback", "WG_Command", "ECU_Status"), 60.0)
                    quiet_gc()
                    await asyncio.sleep(warmup_s)
                    pids = {c.name: c.pid for c in children}
                    cpu0 = {n: cpu_seconds(p) for n, p in pids.items()}
                    self0 = time.process_time()
                    steal0 = steal_seconds()
                    t0 = clock.now()
                    listener.measuring = True
                    k = 0
                    while clock.now() - t0 < seconds:
                        k += 1
                        vehicle.set_demand(25.0 if k % 2 else 80.0)
                        await clock.sleep_until(t0 + k * STEP_S)
                        if any(c.waiter is not None and c.waiter.done() for c in children):
                            break
                    listener.measuring = False
                    wall = clock.now() - t0
                    cpu = {n: 100.0 * (cpu_seconds(p) - cpu0[n]) / wall for n, p in pids.items()}
                    cpu["perf"] = 100.0 * (time.process_time() - self0) / wall
                    steal1 = steal_seconds()
                    steal = None if steal0 is None or steal1 is None else steal1 - steal0
                    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
                await sup.stop()
        finally:
            bus.shutdown()
        reports = read_reports(stats, children)
    cmd_fb, fb_cmd = listener.latencies()
    return {
        "seconds": wall,
        "bus": bus_spec,
        "rt_priority": rt_priority,
        "hold_s": hold_s,
        "reports": reports,
        "cpu_pct": cpu,
        "listener_lost": listener.lost,
        "listener_errors": listener.errors,
        "cmd_fb_ms": cmd_fb * 1e3,
        "fb_cmd_ms": fb_cmd * 1e3,
        "steal_s": steal,
        "load": load,
    }


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else float("nan")


def format_perf(r: dict) -> str:
    """The figures as text, each next to its target."""
    scheds = {r["reports"][n].get("sched") or "?" for n in ("emulator", "ecu")}
    sched = " / ".join(sorted(scheds))
    hold = f"; event loop every {r['hold_s'] * 1e3:g} ms of ticks" if r.get("hold_s") else ""
    lines = [f"real-time bench: emulator + ECU processes ({sched}{hold}) on {r['bus']}, {r['seconds']:.1f} s measured"]
    head = ("process", "ticks", "p50 ms", "p99 ms", "max ms", "late>1.5ms", "cpu %")
    lines.append(f"{head[0]:<10} " + " ".join(f"{h:>{w}}" for h, w in zip(head[1:], (7, 7, 7, 7, 11, 6), strict=True)))
    for name in ("emulator", "ecu"):
        lp = r["reports"][name]["loop"]
        lines.append(
            f"{name:<10} {lp['ticks']:>7.0f} {lp['p50_ms']:>7.3f} {lp['p99_ms']:>7.3f} {lp['max_ms']:>7.3f} "
            f"{lp['late_pct']:>10.3f}% {r['cpu_pct'][name]:>6.1f}"
        )
    lines.append(
        f"targets: p99 <= {TARGETS['p99_ms']} ms (goal 0.3), late > 1.5 ms < {TARGETS['late_pct']} %, "
        f"cpu <= {TARGETS['cpu_pct']:g} % per process, 0 frames lost"
    )
    lines.append(f"cpu of this process (vehicle side + listener): {r['cpu_pct']['perf']:.1f} %")
    machine = []
    if r.get("load") is not None:
        machine.append(f"load average {r['load']:.2f} at the end")
    if r.get("steal_s") is not None:
        machine.append(f"the VM's CPUs lost {r['steal_s'] * 1e3:.0f} ms to steal time (hypervisor) in the window")
    if machine:
        lines.append("machine: " + "; ".join(machine))
    lines.append("frames lost (alive-counter gaps) / rejected, as seen by the receiving node:")
    for name in ("emulator", "ecu"):
        for msg, c in r["reports"][name]["rx"].items():
            if msg.startswith("_"):
                continue
            rejected = sum(v for k, v in c.items() if k not in ("ok", "lost"))
            lines.append(f"  {name:<9} {msg:<16} received {c['ok']:>7}  lost {c['lost']:>3}  rejected {rejected:>3}")
    total_lost = sum(r["listener_lost"].values())
    detail = ", ".join(f"{k} {v}" for k, v in sorted(r["listener_lost"].items()) if v) or "none"
    rejected = sum(r["listener_errors"].values())
    lines.append(f"  listener, every message: lost {total_lost} ({detail}); rejected {rejected}")
    for label, a in (("command -> feedback", r["cmd_fb_ms"]), ("feedback -> command", r["fb_cmd_ms"])):
        lines.append(
            f"{label}: p50 {_pct(a, 50):.3f} ms, p99 {_pct(a, 99):.3f} ms, max {float(a.max()) if a.size else 0:.3f} ms"
            f" ({a.size} pairs)"
        )
    return "\n".join(lines)


def run_figures(r: dict) -> dict[str, float]:
    """One run's headline figures, per process: p99 (ms), late > 1.5 ms (%), CPU (%); frames lost."""
    out: dict[str, float] = {}
    for name in ("emulator", "ecu"):
        lp = r["reports"][name]["loop"]
        out[f"{name} p99 ms"] = lp["p99_ms"]
        out[f"{name} late %"] = lp["late_pct"]
        out[f"{name} cpu %"] = r["cpu_pct"][name]
    nodes_lost = sum(c["lost"] for n in ("emulator", "ecu") for m, c in r["reports"][n]["rx"].items() if m[0] != "_")
    out["frames lost"] = float(nodes_lost + sum(r["listener_lost"].values()))
    return out


def _meets(key: str, value: float) -> bool:
    if key.endswith("p99 ms"):
        return value <= TARGETS["p99_ms"]
    if key.endswith("late %"):
        return value < TARGETS["late_pct"]
    if key.endswith("cpu %"):
        return value <= TARGETS["cpu_pct"]
    return value == 0  # frames lost


def format_repeats(runs: list[dict]) -> str:
    """Median and range of each headline figure over the runs, and how many runs meet its target."""
    figures = [run_figures(r) for r in runs]
    lines = [f"over {len(runs)} runs of {runs[0]['seconds']:.0f} s: median [min, max], runs meeting the target"]
    for key in figures[0]:
        vals = np.array([f[key] for f in figures])
        meets = sum(_meets(key, float(v)) for v in vals)
        lines.append(
            f"  {key:<16} {float(np.median(vals)):8.3f} [{vals.min():.3f}, {vals.max():.3f}]   {meets}/{len(vals)}"
        )
    steals = [r["steal_s"] for r in runs if r.get("steal_s") is not None]
    if steals:
        lines.append(f"  steal time per run: {', '.join(f'{s * 1e3:.0f}' for s in steals)} ms")
    return "\n".join(lines)


def print_realtime_perf(
    seconds: float,
    bus_spec: str | None,
    seed: int = 1,
    spin_s: float = DEFAULT_SPIN_S,
    rt_priority: int = 0,
    slice_s: float = DEFAULT_SLICE_S,
    hold_s: float = DEFAULT_HOLD_S,
    repeat: int = 1,
) -> None:
    """``wgbench perf --realtime``: ``repeat`` runs, each printed, then their spread."""
    runs = realtime_runs(seconds, bus_spec, seed, spin_s, rt_priority, slice_s, hold_s, repeat, each=_print_run)
    if repeat > 1:
        print(format_repeats(runs))


def _print_run(i: int, repeat: int, r: dict) -> None:
    if repeat > 1:
        print(f"--- run {i + 1} of {repeat}")
    print(format_perf(r), flush=True)


def realtime_runs(
    seconds: float,
    bus_spec: str | None,
    seed: int = 1,
    spin_s: float = DEFAULT_SPIN_S,
    rt_priority: int = 0,
    slice_s: float = DEFAULT_SLICE_S,
    hold_s: float = DEFAULT_HOLD_S,
    repeat: int = 1,
    each: Callable[[int, int, dict], None] | None = None,
) -> list[dict]:
    """``repeat`` runs of :func:`measure` (``each(i, repeat, figures)`` after each)."""
    spec = bus_spec or f"udp_multicast:{TEST_GROUP}"
    runs = []
    for i in range(max(1, repeat)):
        r = run_realtime(lambda: measure(seconds, spec, seed, spin_s, rt_priority, slice_s=slice_s, hold_s=hold_s))
        runs.append(r)
        if each is not None:
            each(i, repeat, r)
    return runs


def run_json(r: dict) -> dict[str, Any]:
    """One run's figures as plain data (``wgbench perf --realtime --json``)."""
    figures = run_figures(r)

    def latency(a: np.ndarray) -> dict[str, Any]:
        top = float(a.max()) if a.size else None
        return {"p50_ms": _pct(a, 50), "p99_ms": _pct(a, 99), "max_ms": top, "pairs": int(a.size)}

    loop_keys = ("ticks", "p50_ms", "p99_ms", "max_ms", "late_pct")
    return {
        "seconds": r["seconds"],
        "bus": r["bus"],
        "processes": {
            n: {"loop": {k: r["reports"][n]["loop"][k] for k in loop_keys}, "cpu_pct": r["cpu_pct"][n]}
            for n in ("emulator", "ecu")
        },
        "cpu_pct_self": r["cpu_pct"]["perf"],
        "frames_lost": figures["frames lost"],
        "cmd_to_feedback": latency(r["cmd_fb_ms"]),
        "feedback_to_command": latency(r["fb_cmd_ms"]),
        "steal_s": r.get("steal_s"),
        "load": r.get("load"),
    }


def read_reports(
    stats: dict[str, Path], children: Sequence[Child], error: type[BenchError] = BenchTimeoutError
) -> dict[str, dict]:
    """The exit reports (``--stats-out``) the node processes wrote; ``error`` names one that wrote none."""
    reports = {}
    for name, path in stats.items():
        if not path.exists():
            rc = next(c.returncode for c in children if c.name == name)
            raise error(f"{name} wrote no statistics (exit code {rc})")
        reports[name] = json.loads(path.read_text())
    return reports
