"""A scenario in real time: the vehicle side plays its timelines on a bus, the judge reads the truth from it.

:func:`run_realtime` runs a :class:`~harness.experiments.spec.Scenario` (a
scenario file or a catalogue name) on a
:class:`~harness.realtime.bench.RealtimeBench`: emulator and ECU as child
processes (``nodes="processes"``), already on the bus (``"external"``), or in
this process (``"local"``).  The ECU gets the configuration the simulated-time
run would (:func:`~harness.experiments.scenarios.scenario_config`) as a
calibration file; the emulator accepts fault requests when the scenario
injects faults.  The steps, figures and bounds are judged on the frames the
vehicle side received (HIL_Truth, HIL_TruthAux, ECU_Dtc, WG_Command), exactly as
in simulated time; the truth about the unit itself (its stop voltages, for the
auto-find's figures) is known only where the unit is (``nodes`` not
``"external"``).  The vehicle side stamps the frames it sends with its own clock and the
frames it receives carry the bus's timestamps (the epoch, as python-can's interfaces stamp them): the
judged trace puts them all on the bench's clock.  Timing is the host's: bounds in real time hold as long as the
host keeps its deadlines (docs/realtime.md).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from dbc.errors import ConfigError
from emulator.unit import draw_unit
from harness.analysis.trace import Trace
from harness.experiments.scenarios import evaluate, get, play, scenario_config
from harness.experiments.spec import Scenario, ScenarioResult
from harness.nodes import params
from harness.nodes.vehicle import VehicleStep
from harness.realtime.bench import RealtimeBench
from harness.runtime.rtclock import run_realtime as run_on_wall_clock


def _unsupported(scenario: Scenario) -> str | None:
    if scenario.bench.get("calibration", "eol") != "eol":
        return f"end_stops = {scenario.bench['calibration']!r} (real time uses the unit's EOL sheet)"
    if scenario.reference is not None:
        return "a reference scenario (its judge compares two runs of one unit)"
    if scenario.stalls:
        return "stalls (a node the host stops running: in real time the host does that itself, see wgbench soak)"
    return None


async def run_realtime_async(
    scenario: Scenario,
    bus: str | None,
    *,
    nodes: str = "processes",
    seed: int | None = 1,
    record: Path | str | None = None,
    allow_lan_multicast: bool = False,
    ready_timeout_s: float = 30.0,
) -> ScenarioResult:
    """Run ``scenario`` on the bus ``bus`` in real time; judged as :func:`~.scenarios.evaluate` judges."""
    why = _unsupported(scenario)
    if why is not None:
        raise ConfigError(f"scenario {scenario.name}: not in real time yet: {why}")
    base = params.load_calibration(scenario.calibration_file) if scenario.calibration_file else None
    config = scenario_config(scenario, base)
    with tempfile.TemporaryDirectory(prefix="wgbench-") as tmp:
        calibration = params.dump_calibration(config, Path(tmp) / "calibration.toml")
        async with RealtimeBench(
            bus,
            nodes=nodes,
            actuator=scenario.actuator,
            seed=seed,
            fault_injection=scenario.fault_injection,
            allow_lan_multicast=allow_lan_multicast,
            record=record,
            ready_timeout_s=ready_timeout_s,
            unit=scenario.unit_file,
            calibration=calibration,
        ) as bench:
            bench.engine(scenario.engine_rpm, scenario.throttle_pct)
            t0 = bench.now
            offset = time.time() - t0  # received frames carry the bus's (epoch) timestamps, sent ones the bench's
            await play(bench, scenario, absolute=True)
            own = {bench.codec.frame_id(name) for name in VehicleStep.tx}
            frames = [(t if fid in own else t - offset, fid, data) for t, fid, data in bench.recorder.frames]
            trace = Trace(bench.codec, sorted(frames, key=lambda f: f[0]))
    unit = None
    if nodes != "external":
        unit = params.load_unit(scenario.unit_file)[0] if scenario.unit_file else draw_unit(seed)
    return evaluate(scenario, trace, seed, t0, unit)


def run_realtime(
    name_or_scenario: str | Path | Scenario,
    bus: str | None,
    **kwargs: object,
) -> ScenarioResult:
    """Run a scenario to completion in real time (synchronous entry point; ``kwargs``: :func:`run_realtime_async`)."""
    scenario = name_or_scenario if isinstance(name_or_scenario, Scenario) else get(name_or_scenario)
    return run_on_wall_clock(lambda: run_realtime_async(scenario, bus, **kwargs))  # type: ignore[arg-type]
