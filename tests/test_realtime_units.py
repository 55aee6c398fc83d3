"""Real-time bench parts that need no second process: bus specs and the loopback rule,
the real-time clock, physics under late ticks, bus load, profiles, the signal table."""

from __future__ import annotations

import asyncio
import platform
import random
import re
import selectors
import subprocess
import sys
import time
from collections.abc import Iterator

import can
import numpy as np
import pytest

from dbc.codec import Decoded, default_codec
from dbc.e2e import E2EStatus
from dbc.errors import BusSetupError, ConfigError
from dbc.rxstats import RxStats
from emulator.engine import Engine
from emulator.step import EmulatorStep
from emulator.unit import draw_unit
from harness.analysis.busload import bus_load, frame_bits
from harness.buses import factory as buses
from harness.nodes.demand_profile import Step, parse_json_profile, parse_profile
from harness.realtime.monitor import SignalTable
from harness.realtime.process import ecu_calibration
from harness.runtime.clock import LoopClock
from harness.runtime.drive import Node, first_deadline, run_lockstep
from harness.runtime.port import BusPort
from harness.runtime.rtclock import RealtimeClock, new_realtime_loop
from harness.runtime.stats import LoopStats

# --- --bus specs and the udp_multicast safety rule ------------------------------------


def test_bus_spec_parsing() -> None:
    spec = buses.parse_bus("udp_multicast:239.74.71.1,port=43999,hop_limit=0")
    assert (spec.interface, spec.channel) == ("udp_multicast", "239.74.71.1")
    assert spec.options == {"port": 43999, "hop_limit": 0}
    assert buses.parse_bus("socketcan:vcan0") == buses.BusSpec("socketcan", "vcan0")
    assert buses.parse_bus("udp_multicast") == buses.BusSpec("udp_multicast", None)
    assert buses.parse_bus(None) == buses.BusSpec()
    for bad in (":vcan0", "socketcan:vcan0,bitrate", "socketcan:vcan0,=1"):
        with pytest.raises(BusSetupError):
            buses.parse_bus(bad)


@pytest.mark.parametrize("group", ["ff15:7079:7468:6f6e:6465:6d6f:6d63:6173", "224.0.0.1", "239.74.163", "lo"])
def test_only_admin_scoped_ipv4_groups(group: str) -> None:
    with pytest.raises(BusSetupError):
        buses.check_multicast(group, allow_lan=True)


def test_udp_multicast_refused_unless_routed_via_lo(monkeypatch: pytest.MonkeyPatch) -> None:
    opened: list[dict[str, object]] = []

    class NoSocket:
        def __init__(self, **kw: object) -> None:
            opened.append(kw)

        def fileno(self) -> int:
            return -1

    monkeypatch.setattr(can, "Bus", NoSocket)
    monkeypatch.setattr(buses, "LoopbackUdpMulticastBus", NoSocket)  # what open_bus builds for udp_multicast
    monkeypatch.setattr(buses, "multicast_route_dev", lambda group: "eth0")
    with pytest.raises(BusSetupError, match="routes via dev eth0, not lo"):
        buses.open_bus(f"udp_multicast:{buses.TEST_GROUP}")
    monkeypatch.setenv("CAN_INTERFACE", "udp_multicast")  # python-can's own configuration is checked too
    with pytest.raises(BusSetupError, match="not lo"):
        buses.open_bus(None)
    assert opened == []  # no socket was ever created
    monkeypatch.setattr(buses, "multicast_route_dev", lambda group: "lo")
    buses.open_bus(f"udp_multicast:{buses.TEST_GROUP}")
    (config,) = opened
    assert config["channel"] == buses.TEST_GROUP and config["hop_limit"] == 0  # TTL 0: this host only


def test_route_check_asks_the_kernel() -> None:
    dev = buses.multicast_route_dev(buses.TEST_GROUP)
    assert dev and " " not in dev


def test_a_bus_that_cannot_open_is_one_bench_error() -> None:
    with pytest.raises(BusSetupError, match="cannot open bus socketcan:wgb-no-such-if"):
        buses.open_bus("socketcan:wgb-no-such-if")
    with pytest.raises(BusSetupError, match="nosuch"):
        buses.open_bus("nosuch:x")


def test_no_bus_and_no_configuration(monkeypatch: pytest.MonkeyPatch) -> None:
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(can.util, "load_file_config", lambda *a, **k: {})
    monkeypatch.setattr(can, "rc", {})
    with pytest.raises(BusSetupError, match="no --bus given"):
        buses.open_bus(None)


# --- the real-time clock ----------------------------------------------------------------


def test_realtime_loop_uses_a_microsecond_timer() -> None:
    loop = new_realtime_loop()
    try:
        assert isinstance(loop._selector, selectors.SelectSelector)  # type: ignore[attr-defined]
    finally:
        loop.close()


class _Times:
    """A step that records when it ran and on which deadline; with ``fail_at``, raises on that call."""

    name, period_s, rx, tx = "counter", 0.001, (), ()

    def __init__(self, fail_at: int = 0) -> None:
        self.times: list[float] = []
        self.deadlines: list[int] = []
        self.fail_at = fail_at

    def step(self, now: float, k: int, *args: object) -> list[tuple[int, bytes]]:
        self.times.append(now)
        self.deadlines.append(k)
        if len(self.times) == self.fail_at:
            raise RuntimeError(f"tick {self.fail_at} failed")
        return []


@pytest.fixture
def quiet_port() -> Iterator[BusPort]:
    """A port on a bus of its own, for nodes that only tick (``reads=False``, nothing sent)."""
    bus = can.Bus(interface="virtual", channel=f"tick-only-{id(object())}")
    try:
        yield BusPort(bus, default_codec(), (), ())
    finally:
        bus.shutdown()


def _ticker(clock: RealtimeClock, port: BusPort, fail_at: int = 0) -> tuple[Node, _Times]:
    step = _Times(fail_at)
    return Node(step, clock, port, reads=False), step


@pytest.mark.realtime
@pytest.mark.asyncio
@pytest.mark.parametrize("hold_s", [0.0, 0.01], ids=["every-tick-through-the-loop", "hold-10ms"])
async def test_realtime_clock_ticks_on_absolute_deadlines(hold_s: float, quiet_port: BusPort) -> None:
    clock = RealtimeClock(hold_s=hold_s)
    await clock.start_on_grid()
    assert clock.epoch / 0.01 == pytest.approx(round(clock.epoch / 0.01), abs=1e-6)  # on the shared 10 ms grid
    assert 0.0 <= clock.now() < 0.05  # time counts from the epoch, like simulated time
    node, ticks = _ticker(clock, quiet_port)
    task = asyncio.create_task(run_lockstep(clock, [node], 0.001))
    await asyncio.sleep(0.3)
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    t = np.asarray(ticks.times)
    # gross bounds only (2 busy cores): ~300 ticks, deadlines absolute so the
    # mean period is 1 ms whatever the single-tick lateness; under a hold the
    # test's own sleep may end up to hold_s late
    assert 200 <= t.size <= 302 + round(hold_s / 0.001)
    assert np.all(np.diff(t) > 0)
    assert np.mean(np.diff(t)) == pytest.approx(0.001, rel=0.1)
    assert node.loop_stats.percentile(50) < 1e-3


@pytest.mark.realtime
@pytest.mark.asyncio
async def test_a_node_started_late_keeps_its_phase_on_the_grid(quiet_port: BusPort) -> None:
    clock = RealtimeClock()
    await clock.start_on_grid()
    await asyncio.sleep(0.0033)  # start-up work between the epoch and the node's first tick
    node, ticks = _ticker(clock, quiet_port)
    task = asyncio.create_task(run_lockstep(clock, [node], 0.001, phase_s=0.0005))
    await asyncio.sleep(0.1)
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    t = np.asarray(ticks.times)
    assert t[0] >= 0.0035
    offset = (t - 0.0005) % 0.001  # how far past its phase each tick ran: only its lateness
    assert np.median(offset) < 0.3e-3  # gross: a busy machine wakes late, but not by a phase
    assert first_deadline(clock, 0.001, 0.0005) % 0.001 == pytest.approx(0.0005, abs=1e-9)
    assert first_deadline(LoopClock(), 0.001, 0.0005) == pytest.approx(LoopClock().now() + 0.0005, abs=1e-3)


@pytest.mark.realtime
@pytest.mark.asyncio
@pytest.mark.parametrize(("spin_s", "hold_s"), [(0.0, 0.0), (0.0, 0.01), (1e-4, 0.0)])
async def test_a_failing_tick_ends_the_driver_with_its_error(spin_s: float, hold_s: float, quiet_port: BusPort) -> None:
    # without a spin the ticks run from loop timers (under a hold: several per
    # callback), with one from a sleeping task
    clock = RealtimeClock(spin_s, hold_s)
    assert (clock.loop_epoch is None) == (spin_s > 0)
    node, ticks = _ticker(clock, quiet_port, fail_at=5)
    with pytest.raises(RuntimeError, match="tick 5 failed"):
        await asyncio.wait_for(run_lockstep(clock, [node], 0.001), timeout=5.0)
    assert len(ticks.times) == 5
    # on the 1 ms deadlines, not in a burst: one tick per deadline, none before its deadline
    assert np.all(np.diff(ticks.deadlines) >= 1)
    assert node.loop_stats.percentile(0) >= -1e-6


@pytest.mark.realtime
@pytest.mark.asyncio
async def test_loop_clock_and_realtime_clock_agree_on_the_wall() -> None:
    clock, loop_clock = RealtimeClock(), LoopClock()
    t0, l0, w0 = clock.now(), loop_clock.now(), time.monotonic()
    await clock.sleep_until(t0 + 0.02)
    assert clock.now() - t0 == pytest.approx(time.monotonic() - w0, abs=1e-4)
    assert loop_clock.now() - l0 == pytest.approx(time.monotonic() - w0, abs=2e-3)


def _kernel_at_least(major: int, minor: int) -> bool:
    nums = re.match(r"(\d+)\.(\d+)", platform.release())
    return sys.platform.startswith("linux") and nums is not None and (int(nums[1]), int(nums[2])) >= (major, minor)


@pytest.mark.parametrize(("slice_us", "granted"), [(100, "0.1 ms slice"), (2000, "2 ms slice"), (0, None)])
def test_fair_scheduler_slice(slice_us: int, granted: str | None) -> None:
    # in a child process: the scheduling of the test process itself stays as it is
    code = f"from harness.runtime.rtclock import apply_scheduling; print(apply_scheduling(0, {slice_us} * 1e-6))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    got = out.stdout.strip()
    if granted is None or not (_kernel_at_least(6, 12) and platform.machine() in ("x86_64", "aarch64")):
        assert got == "SCHED_OTHER"  # no slice asked for, or a kernel that has no per-task slice
    else:
        assert got == f"SCHED_OTHER, {granted}"


def test_clock_refuses_a_silly_spin_or_hold() -> None:
    with pytest.raises(ConfigError, match="spin"):
        RealtimeClock(spin_s=0.01)
    with pytest.raises(ConfigError, match="hold"):
        RealtimeClock(hold_s=1.0)
    with pytest.raises(ConfigError, match="hold"):
        RealtimeClock(hold_s=-0.001)


@pytest.mark.realtime
@pytest.mark.asyncio
async def test_under_a_hold_the_loop_gets_a_turn_every_hold(quiet_port: BusPort) -> None:
    hold_s = 0.01
    clock = RealtimeClock(hold_s=hold_s)
    await clock.start_on_grid()
    node, ticks = _ticker(clock, quiet_port)
    turns: list[float] = []
    task = asyncio.create_task(run_lockstep(clock, [node], 0.001))
    t_end = clock.now() + 0.3
    while clock.now() < t_end:
        await asyncio.sleep(0)  # a task that only wants a turn
        turns.append(clock.now())
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    t = np.asarray(ticks.times)
    # the ticks: one per deadline, on the grid, none before its deadline
    assert np.all(np.diff(t) > 0) and 200 <= t.size <= 320
    assert node.loop_stats.percentile(0) >= -1e-6
    # the loop: between two turns of that task runs at most one pass of the driver's
    # callback: its tick and the ones due within hold_s after it, at most 11
    ticks_between = np.diff(np.searchsorted(t, np.asarray(turns)))
    assert ticks_between.max() <= round(hold_s / 0.001) + 1
    assert np.median(ticks_between[ticks_between > 0]) >= 5  # held: not one tick per pass


# --- a late tick is latency, never wrong physics ----------------------------------------


def _emulator_run(tick_times: list[float]) -> float:
    # the emulator's step alone, called at the tick times a late-ticking driver would call it
    step = EmulatorStep(
        default_codec(),
        draw_unit(4),
        noise_seed=4,
        theta0=30.0,
        engine=Engine(speed_rpm=2400.0, throttle_pct=25.0),
    )
    command = Decoded("WG_Command", {"Command_Mode": 1, "Command_Duty": 42.0}, E2EStatus.OK)  # closing, constant
    rx, loop = RxStats(), LoopStats(0.001)
    for k, now in enumerate(tick_times):
        step.step(now, k, [command], rx, loop)
    return float(step.actuator.position_pct)


def test_late_ticks_integrate_over_the_elapsed_time() -> None:
    end = 0.25
    regular = [k * 0.001 for k in range(int(end / 0.001) + 1)]
    rng = random.Random(11)
    jittered = sorted({0.0, end} | {min(end, t + rng.uniform(0.0, 0.0009)) for t in regular[1:] if rng.random() > 0.1})
    jittered = [t for t in jittered if not 0.100 < t < 0.106] + [end]  # and one 6 ms stall
    jittered = sorted(set(jittered))
    assert len(jittered) < len(regular) - 20
    y_regular, y_late = _emulator_run(regular), _emulator_run(jittered)
    assert abs(y_regular - 30.0) > 5.0  # the valve did move
    assert y_late == pytest.approx(y_regular, abs=0.02)


# --- bus load ------------------------------------------------------------------------------


def test_frame_bits_known_values() -> None:
    assert [frame_bits(n) for n in (0, 4, 8)] == [47, 79, 111]
    assert [frame_bits(n, worst_case=True) for n in (0, 4, 8)] == [55, 95, 135]
    with pytest.raises(ValueError):
        frame_bits(9)


def test_dbc_bus_load_from_cycle_times() -> None:
    load = bus_load()
    assert load.bitrate == 500_000
    # by hand from the DBC: 1 ms: WG_Command (4 B), WG_Feedback (6 B); 10 ms: two 6-byte and
    # four 8-byte messages; 100 ms: five 8-byte messages; events not counted
    nominal = 1000 * (79 + 95) + 100 * (2 * 95 + 4 * 111) + 10 * (5 * 111)
    worst = 1000 * (95 + 115) + 100 * (2 * 115 + 4 * 135) + 10 * (5 * 135)
    assert load.nominal_pct == pytest.approx(100 * nominal / 500_000)
    assert load.worst_pct == pytest.approx(100 * worst / 500_000)
    assert load.frames_per_s == pytest.approx(2000 + 600 + 50)


# --- demand profiles -----------------------------------------------------------------------


def test_profile_text_and_json() -> None:
    text = "# t, demand, rpm, throttle\n0, 80, 2400\n0.5 25\n1.0, 25, 3000, 40  # faster\n"
    assert parse_profile(text) == [Step(0.0, 80.0, 2400.0), Step(0.5, 25.0), Step(1.0, 25.0, 3000.0, 40.0)]
    rows = '[{"t": 0, "demand": 80, "rpm": 2400}, [0.5, 25]]'
    assert parse_json_profile(rows) == [Step(0.0, 80.0, 2400.0), Step(0.5, 25.0)]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("0, 80\n0.5, 120\n", r"p:2: demand % 120 outside"),
        ("0, 80\nx, 20\n", r"p:2: time 'x' is not a number"),
        ("1, 80\n0.5, 20\n", "must not decrease"),
        ("0, 80, 2400, 20, 9\n", "got 5 fields"),
        ("# nothing\n", "no steps"),
        ("0, nan\n", "outside"),
    ],
)
def test_profile_errors_name_the_line(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_profile(text, "p")


# --- the monitor's table -------------------------------------------------------------------


def test_signal_table_latest_values_and_e2e() -> None:
    codec = default_codec()
    table = SignalTable(codec)
    values = {"Command_Mode": 1, "Command_Duty": 61.25}
    for counter in (0, 1, 3):  # one frame lost between 1 and 3
        table.update(counter * 0.001, *codec.encode("WG_Command", values, counter))
    fid, data = codec.encode("WG_Command", {"Command_Mode": 0, "Command_Duty": 50.0}, 4)
    table.update(0.004, fid, bytes([data[0] ^ 0xFF]) + data[1:])  # CRC broken: counted, value kept
    table.update(0.005, 0x7FF, b"\x00")
    assert table.value("Command_Duty") == pytest.approx(61.25)
    view = table.views[fid]
    assert (view.count, view.counters.lost, view.counters.crc_errors) == (4, 1, 1)
    text = table.render()
    assert "WG_Command (0x110)" in text and "E2E WRONG_CRC" in text and "lost 1" in text
    assert "DRIVE (1)" in text and "61.25 %" in text and "0x7FF x1" in text


def test_ecu_calibration_is_the_units_eol_sheet() -> None:
    assert ecu_calibration(None).source == "nominal"
    cal = ecu_calibration(5)
    assert (cal.v_closed, cal.v_open) == draw_unit(5).stop_voltages()
    assert cal.source == "eol"


def test_realtime_commands_refuse_a_lan_route_in_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from harness.cli import main

    spawned: list[object] = []

    async def no_spawn(*args: object, **kwargs: object) -> None:
        spawned.append(args)
        raise AssertionError("a child was started")

    monkeypatch.setattr(asyncio, "create_subprocess_exec", no_spawn)
    monkeypatch.setattr(buses, "multicast_route_dev", lambda group: "eth0")
    for argv in (
        ["perf", "--realtime", "--seconds", "1"],
        ["ecu", "--bus", "udp_multicast"],
        ["record", "never.log", "--bus", "udp_multicast"],
        ["monitor", "--bus", "udp_multicast", "--once"],
    ):
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "routes via dev eth0, not lo: refusing" in err, err
    assert spawned == []


_SERVE_FAILING = """
import time
from dbc.codec import default_codec
from harness.errors import NodeFailedError
from harness.runtime.drive import Node
from harness.runtime.port import BusPort
from harness.runtime.rtclock import RealtimeClock, run_realtime
from harness.realtime.process import serve_node

class Failing:
    name, period_s, rx, tx = "failing", 0.001, (), ()
    def __init__(self):
        self.n = 0
    def step(self, now, k, frames, rx, loop):
        self.n += 1
        if self.n == 50:
            raise RuntimeError("tick 50 failed")
        return []

def build(clock, bus):
    return Node(Failing(), clock, BusPort(bus, default_codec(), (), ()))

t0 = time.monotonic()
try:
    run_realtime(lambda: serve_node(build, "virtual:wgbench-serve-test", slice_s=0.0, quiet=True))
except NodeFailedError as err:
    print(f"{err} after {time.monotonic() - t0:.3f} s")
"""


@pytest.mark.realtime
def test_serve_node_ends_with_the_nodes_error() -> None:
    # in a child: serving schedules and freezes the collector of its process
    out = subprocess.run([sys.executable, "-c", _SERVE_FAILING], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    line = out.stdout.strip()
    assert line.startswith("failing failed: RuntimeError('tick 50 failed')"), line
    assert float(line.rsplit(" ", 2)[1]) < 10.0  # 50 ticks and the start on the grid; a gross bound
