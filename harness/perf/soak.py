"""``wgbench soak``: the real-time bench for minutes beside a competing CPU load, and what it confirmed.

Emulator and ECU run as processes (``wgbench emulator`` / ``wgbench ecu``)
on udp_multicast by default (refused unless its group routes via ``lo``) or
on the ``--bus`` given; this process plays the vehicle side (demand steps
80 % <-> 25 % every 2 s at 2400 rpm) and listens to every frame.  Beside
them ``load`` processes each spin a busy loop at normal priority (what
``stress-ng --cpu L`` does), and every ``spawn_every_s`` a short-lived
``wgbench scenarios`` process starts: a new process starting was what
stalled the bench into false safe states before its supervision told a
host stall from a lost actuator.

What it counts, from the frames (:class:`SoakWatch`):

* confirmed DTCs: every DTC an ECU_Dtc frame shows confirmed, and
  ECU_Status's DTC-confirmed flag (must be none with no fault injected);
* pending DTCs: each DTC's failures that qualified (testFailed 0 -> 1 in
  its ECU_Dtc frames), confirmed or not: the host's stalls the ECU saw;
* safe-state entries: ECU_Status going into SAFE_STATE;
* the largest gaps between successive WG_Feedback, WG_Command and
  ECU_Status frames (receive timestamps of this process's socket: the
  kernel's on udp_multicast), and each node's largest tick lateness;
* frames lost: alive-counter gaps as this listener and as the receiving
  nodes saw them.

A benchmark, not a test: its figures depend on the machine.  The exit code
says whether the bench held: 0 with no confirmed DTC and no safe state,
3 otherwise.
"""

from __future__ import annotations

import asyncio
import contextlib
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import can

from dbc import values
from dbc.codec import Codec, Receiver, default_codec
from dbc.e2e import E2EStatus
from dbc.errors import BenchError
from harness.buses.factory import TEST_GROUP, open_bus
from harness.nodes import wiring
from harness.nodes.vehicle import VehicleStep
from harness.perf.realtime import read_reports, steal_seconds, wait_for_frames
from harness.realtime.procs import PARENT_ENV, Child, Supervisor, wgbench_argv
from harness.runtime.rtclock import RealtimeClock, Scheduling, quiet_gc, run_realtime

STEP_S = 2.0
WARMUP_S = 1.5
GAPS = ("WG_Feedback", "WG_Command", "ECU_Status")
SAFE_STATE = int(values.StatusMode.SAFE_STATE)
# a CPU hog: stops on SIGTERM (the supervisor blocks it while a child starts) and with its parent
HOG = (
    "import os, signal, sys, time\n"
    "signal.pthread_sigmask(signal.SIG_UNBLOCK, (signal.SIGINT, signal.SIGTERM))\n"
    f"parent = int(os.environ.get({PARENT_ENV!r}, '0'))\n"
    "while os.getppid() == parent or not parent:\n"
    "    end = time.monotonic() + 0.5\n"
    "    while time.monotonic() < end:\n"
    "        pass\n"
)


@dataclass
class SoakWatch:
    """What the frames of a soak show: DTCs, safe states, gaps, losses.  Frames in, counts out (pure)."""

    codec: Codec
    own_ids: frozenset[int] = frozenset()
    receiver: Receiver = field(init=False)
    confirmed: dict[str, float] = field(default_factory=dict)  # DTC -> when first seen confirmed
    status_confirmed: bool = False  # ECU_Status said a DTC is confirmed
    pending: dict[str, int] = field(default_factory=dict)  # DTC -> failures that qualified
    safe_entries: int = 0
    gaps: dict[str, float] = field(default_factory=dict)  # message -> largest interval, s
    lost: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
    frames: int = 0
    _failed: dict[int, bool] = field(default_factory=dict)
    _last: dict[str, float] = field(default_factory=dict)
    _mode: int | None = None

    def __post_init__(self) -> None:
        self.receiver = Receiver(self.codec)

    def on_message(self, msg: can.Message) -> None:
        """Account one received frame (own frames and frames not in the DBC are ignored)."""
        fid = msg.arbitration_id
        if fid in self.own_ids:
            return
        decoded = self.receiver.decode(fid, msg.data)
        name = decoded.name
        if name is None:
            return
        self.frames += 1
        if decoded.status is not E2EStatus.OK:
            self.rejected[name] = self.rejected.get(name, 0) + 1
            return
        if decoded.lost:
            self.lost[name] = self.lost.get(name, 0) + decoded.lost
        if name in GAPS:
            last = self._last.get(name)
            if last is not None and msg.timestamp - last > self.gaps.get(name, 0.0):
                self.gaps[name] = msg.timestamp - last
            self._last[name] = msg.timestamp
        sig = decoded.signals
        if name == "ECU_Dtc":
            index = int(sig["Dtc_Index"])
            try:
                dtc = values.DtcIndex(index).name
            except ValueError:
                dtc = f"DTC {index}"
            failed = sig["Dtc_TestFailed"] == 1
            if failed and not self._failed.get(index, False):
                self.pending[dtc] = self.pending.get(dtc, 0) + 1
            self._failed[index] = failed
            if sig["Dtc_Confirmed"] == 1 and dtc not in self.confirmed:
                self.confirmed[dtc] = msg.timestamp
        elif name == "ECU_Status":
            mode = int(sig["Status_Mode"])
            if mode == SAFE_STATE and self._mode != SAFE_STATE:
                self.safe_entries += 1
            self._mode = mode
            self.status_confirmed = self.status_confirmed or sig["Status_DtcConfirmed"] == 1

    @property
    def held(self) -> bool:
        """No confirmed DTC and no safe state: the bench held."""
        return not self.confirmed and not self.status_confirmed and self.safe_entries == 0


async def _spawn(argv: list[str]) -> None:
    """Start a short-lived process, quietly, and wait for it."""
    proc = await asyncio.create_subprocess_exec(
        *argv, stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL
    )
    try:
        async with asyncio.timeout(30.0):
            await proc.wait()
    except TimeoutError:
        with contextlib.suppress(ProcessLookupError):
            proc.kill()
        await proc.wait()


async def soak(
    minutes: float,
    load: int,
    bus_spec: str,
    seed: int = 1,
    sched: Scheduling | None = None,
    spawn_every_s: float = 30.0,
    progress: bool = True,
) -> dict:
    """Run the bench for ``minutes`` beside ``load`` CPU hogs; the counts and figures as a dict."""
    sched = sched or Scheduling()
    codec = default_codec()
    watch = SoakWatch(codec, frozenset(codec.spec(n).frame_id for n in VehicleStep.tx))
    seen: dict[str, bool] = {}

    def tap(msg: can.Message) -> None:
        spec = codec.by_id.get(msg.arbitration_id)
        if spec is not None:
            seen[spec.name] = True
        if measuring:
            watch.on_message(msg)

    measuring = False
    clock = RealtimeClock(0.0)
    bus = open_bus(bus_spec)  # the loopback check, before any child starts
    spawned = 0
    spawner: asyncio.Task[None] | None = None
    with tempfile.TemporaryDirectory(prefix="wgbench-soak-") as tmp:
        stats = {name: Path(tmp) / f"{name}.json" for name in ("emulator", "ecu")}
        common = ["--bus", bus_spec, "--seed", str(seed), *sched.argv()]
        hogs = [Child(f"hog{i + 1}", [sys.executable, "-c", HOG]) for i in range(load)]
        nodes = [Child(n, wgbench_argv(n, *common, "--stats-out", str(stats[n]))) for n in ("emulator", "ecu")]
        try:
            async with Supervisor([*hogs, *nodes], echo=False, grace_s=5.0) as sup:
                await clock.start_on_grid()
                vehicle = wiring.vehicle_step(codec)
                vehicle.set_engine(2400.0, 25.0)
                vehicle.set_demand(80.0)
                node = wiring.node_for(vehicle, clock, bus, codec, realtime=True, tap=tap)
                async with node:
                    await wait_for_frames(seen, ("WG_Feedback", "WG_Command", "ECU_Status"), 60.0)
                    quiet_gc()
                    await asyncio.sleep(WARMUP_S)
                    steal0 = steal_seconds()
                    t0 = clock.now()
                    measuring = True
                    k = 0
                    next_spawn = t0 + spawn_every_s if spawn_every_s > 0 else float("inf")
                    next_report = t0 + 60.0
                    end = t0 + minutes * 60.0
                    while clock.now() < end:
                        k += 1
                        vehicle.set_demand(25.0 if k % 2 else 80.0)
                        await clock.sleep_until(min(t0 + k * STEP_S, end))
                        for child in sup.children:
                            if child.waiter is not None and child.waiter.done():
                                raise BenchError(f"{child.name} exited during the soak (code {child.waiter.result()})")
                        if clock.now() >= next_spawn and (spawner is None or spawner.done()):
                            next_spawn += spawn_every_s
                            spawned += 1
                            spawner = asyncio.create_task(_spawn(wgbench_argv("scenarios")), name="spawn")
                        if progress and clock.now() >= next_report:
                            next_report += 60.0
                            print(_progress(watch, (clock.now() - t0) / 60.0), flush=True)
                    measuring = False
                    wall = clock.now() - t0
                    if spawner is not None:
                        await spawner
                    steal1 = steal_seconds()
                    loop_max = node.loop_stats.max_s
                await sup.stop()
        finally:
            bus.shutdown()
        reports = read_reports(stats, nodes, BenchError)
    return {
        "seconds": wall,
        "bus": bus_spec,
        "load": load,
        "spawned": spawned,
        "watch": watch,
        "reports": reports,
        "vehicle_max_s": loop_max,
        "steal_s": None if steal0 is None or steal1 is None else steal1 - steal0,
    }


def _progress(watch: SoakWatch, minutes: float) -> str:
    gap = watch.gaps.get("WG_Feedback", 0.0)
    return (
        f"{minutes:5.1f} min: confirmed DTCs {len(watch.confirmed)}, pending {sum(watch.pending.values())}, "
        f"safe-state entries {watch.safe_entries}, largest feedback gap {gap * 1e3:.1f} ms"
    )


def _counts(d: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(d.items()) if v) or "none"


def format_soak(r: dict) -> str:
    """The soak's result as text."""
    w: SoakWatch = r["watch"]
    loads = f"{r['load']} busy-loop process{'es' if r['load'] != 1 else ''}"
    lines = [
        f"soak: {r['seconds'] / 60:.1f} min on {r['bus']}, beside {loads}; "
        f"{r['spawned']} short-lived process{'es' if r['spawned'] != 1 else ''} started; {w.frames} frames heard",
        f"confirmed DTCs: {len(w.confirmed)}"
        + (f" ({', '.join(sorted(w.confirmed))})" if w.confirmed else "")
        + ("; ECU_Status reports a confirmed DTC" if w.status_confirmed and not w.confirmed else ""),
        f"pending DTCs (failures qualified, confirmed or not): {sum(w.pending.values())} ({_counts(w.pending)})",
        f"safe-state entries: {w.safe_entries}",
        "largest gap between frames: "
        + ", ".join(f"{n} {w.gaps.get(n, 0.0) * 1e3:.1f} ms" for n in GAPS)
        + " (periods 1, 1, 10 ms)",
        "largest tick lateness since each process started: "
        + ", ".join(f"{n} {r['reports'][n]['loop']['max_ms']:.1f} ms" for n in ("emulator", "ecu"))
        + f", vehicle side {r['vehicle_max_s'] * 1e3:.1f} ms",
    ]
    node_lost = {
        f"{n}/{m}": c["lost"] for n in ("emulator", "ecu") for m, c in r["reports"][n]["rx"].items() if m[0] != "_"
    }
    total = sum(w.lost.values()) + sum(node_lost.values())
    lines.append(
        f"frames lost: {total} (listener: {_counts(w.lost)}; nodes: {_counts(node_lost)}); "
        f"rejected by the listener: {sum(w.rejected.values())}"
    )
    if r.get("steal_s") is not None:
        lines.append(f"the VM's CPUs lost {r['steal_s']:.2f} s to steal time (hypervisor) meanwhile")
    lines.append("result: " + ("held (no confirmed DTC, no safe state)" if w.held else "FAILED"))
    return "\n".join(lines)


def run_soak(
    minutes: float,
    load: int,
    bus_spec: str | None,
    seed: int = 1,
    sched: Scheduling | None = None,
    spawn_every_s: float = 30.0,
) -> int:
    """``wgbench soak``: run, print, and 0 if the bench held, 3 if not."""
    spec = bus_spec or f"udp_multicast:{TEST_GROUP}"
    r = run_realtime(lambda: soak(minutes, load, spec, seed, sched, spawn_every_s))
    print(format_soak(r), flush=True)
    return 0 if r["watch"].held else 3
