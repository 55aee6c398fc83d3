"""Named scenarios: the paper's experiments as runnable, checkable bench runs.

A scenario is data: actuator and controller, engine operating point (and
its changes), a list of demand steps, a duration and the spec it must meet,
plus overrides of the ECU's configuration and of the bench's set-up (e.g.
``calibration="autofind"``: the steps start once the ECU has learned the
stops).
:func:`run_scenario` plays it on the simulated-time bench and returns the
trace and the per-step metrics, judged on the emulator's ground truth
(HIL_Truth.Truth_Position), not on what the ECU believes.

Every scenario has a spec, so every scenario can fail (one without is
refused when it is defined): a :class:`StepSpec` every step must meet, and
or bounds on figures of its own (:class:`FigureBound`: the learned stops'
error, an impact speed, a ripple reduction) that its ``judge`` reads off the
trace and the unit's truth.  A spec row the scenario is known to miss (the
lambda PI's overshoot on an opening step) is an :class:`XFail` with the
figure measured: it is reported XFAIL and the run passes only while it does
fail; an expected failure that passes is an XPASS, and fails the run
(strict, like pytest's ``xfail_strict``), so that the spec is tightened.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from dbc.errors import ConfigError
from ecu.app import EcuConfig
from ecu.registry import DEFAULT_CONTROLLER
from harness.analysis.metrics import step_metrics
from harness.analysis.trace import Trace
from harness.experiments import catalogue
from harness.experiments.catalogue import VACUUM_LAMBDAS
from harness.experiments.figures import AUTOFIND_ACCURACY_PCT, AUTOFIND_TIME_S, SOFT_LANDING_BAND, fault_bounds
from harness.experiments.spec import (
    AUTOFIND_TIMEOUT_S,
    FIG14_SPEC,
    Check,
    DtcBound,
    EngineStep,
    FaultEvent,
    FigureBound,
    RequestEvent,
    SafeStateBound,
    Scenario,
    ScenarioResult,
    StallEvent,
    Step,
    StepResult,
    XFail,
    _xfail,
)
from harness.nodes import params
from harness.nodes.vehicle import VehicleStep
from harness.sim import SimBench, run_in_sim_time

if TYPE_CHECKING:
    from emulator.unit import Unit

# the names scenario code and tests use, in one place (the types, the catalogue's constants, the runner)
__all__ = [
    "AUTOFIND_ACCURACY_PCT",
    "AUTOFIND_TIME_S",
    "FIG14_SPEC",
    "SCENARIOS",
    "SOFT_LANDING_BAND",
    "VACUUM_LAMBDAS",
    "Check",
    "DtcBound",
    "EngineStep",
    "FaultEvent",
    "FigureBound",
    "RequestEvent",
    "SafeStateBound",
    "Scenario",
    "ScenarioResult",
    "StallEvent",
    "Step",
    "StepResult",
    "XFail",
    "evaluate",
    "get",
    "play",
    "run_scenario",
    "scenario_config",
]


# every shipped scenario by name, each file loaded when its scenario is first asked for
SCENARIOS: catalogue.Catalogue = catalogue.BY_NAME


def __getattr__(name: str) -> Any:
    """The catalogue's constants read from its files (:mod:`harness.experiments.catalogue`), when first used."""
    if name in ("FIG19_STEPS", "VACUUM_SPECS"):
        return getattr(catalogue, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def get(name: str | Path) -> Scenario:
    """The scenario called ``name``, or the scenario file ``name`` (a path ending in ``.toml``)."""
    if str(name).endswith(".toml"):
        from harness.experiments.scenario_file import load

        return load(name)
    try:
        return SCENARIOS[str(name)]
    except KeyError:
        raise ConfigError(
            f"unknown scenario {str(name)!r}; `wgbench scenarios` lists them (or give a scenario file, FILE.toml)"
        ) from None


class Driven(Protocol):
    """What :func:`play` drives: :class:`~harness.sim.SimBench` or
    :class:`~harness.realtime.bench.RealtimeBench`."""

    vehicle: VehicleStep

    async def run_for(self, seconds: float) -> None: ...
    def demand(self, position_pct: float) -> None: ...
    def open_loop(self, duty_pct: float) -> None: ...
    def standby(self) -> None: ...
    def engine(self, speed_rpm: float, throttle_pct: float, ramp_rpm_s: float = 0.0) -> None: ...

    @property
    def now(self) -> float: ...


_Event = Step | EngineStep | RequestEvent | FaultEvent | StallEvent


def _apply(bench: Driven, event: _Event) -> None:
    if isinstance(event, Step):
        if event.mode == "position":
            bench.demand(event.demand_pct)
        elif event.mode == "open_loop":
            bench.open_loop(event.duty_pct)
        else:
            bench.standby()
    elif isinstance(event, EngineStep):
        bench.engine(event.speed_rpm, event.throttle_pct, event.ramp_rpm_s)
    elif isinstance(event, RequestEvent):
        bench.vehicle.send_request(event.request)
    elif isinstance(event, StallEvent):
        if not isinstance(bench, SimBench):
            raise ConfigError(f"a stall of the {event.node} runs in simulated time only")
        bench.stall(event.node, event.duration_s)
    else:
        bench.vehicle.inject(
            event.fault, mode=event.mode, param=event.param, duration_s=event.duration_s, action=event.action
        )


async def play(bench: Driven, scenario: Scenario, absolute: bool = False) -> None:
    """Drive a running bench through the scenario's demand steps, engine changes, requests, faults and stalls.

    In simulated time each wait is the time to the next event; ``absolute`` (real time) waits until the
    event's time from the start, so that the host's delays do not add up.
    """
    events: list[tuple[float, int, _Event]] = [(s.t_s, 0, s) for s in scenario.steps]
    events += [(e.t_s, 1, e) for e in scenario.engine_steps]
    events += [(r.t_s, 2, r) for r in scenario.requests]
    events += [(f.t_s, 3, f) for f in scenario.faults]
    events += [(s.t_s, 4, s) for s in scenario.stalls]
    t_prev = 0.0
    t0 = bench.now
    for t_s, _, event in sorted(events, key=lambda ev: (ev[0], ev[1])):
        await bench.run_for(max(0.0, t0 + t_s - bench.now) if absolute else t_s - t_prev)
        _apply(bench, event)
        t_prev = t_s
    await bench.run_for(max(0.0, t0 + scenario.duration_s - bench.now) if absolute else scenario.duration_s - t_prev)


def evaluate(
    scenario: Scenario,
    trace: Trace,
    seed: int | None,
    t0: float = 0.0,
    unit: Unit | None = None,
    reference: ScenarioResult | None = None,
) -> ScenarioResult:
    """Per-step metrics of a finished run, on the true position, judged against the scenario's spec.

    A step starts where the valve truly was (the last HIL_Truth before the step), not at the
    previous demand: a step taken before the valve got there is measured from where it was.
    """
    result = ScenarioResult(scenario, seed, trace, t0=t0, unit=unit, reference=reference)
    t, y = trace.signal("Truth_Position")
    steps = scenario.steps
    for i in range(1, len(steps)):
        prev, step = steps[i - 1], steps[i]
        if step.mode != "position":
            continue
        spec = step.spec or scenario.spec
        t_step = t0 + step.t_s
        t_end = steps[i + 1].t_s if i + 1 < len(steps) else scenario.duration_s
        # a step is judged until the next step, or the next fault injected after it
        t_end = min([t_end] + [f.t_s for f in scenario.faults if step.t_s < f.t_s < t_end])
        before = np.nonzero(t < t_step)[0]
        start = float(y[before[-1]]) if before.size else prev.demand_pct
        band = spec.band_frac if spec else 0.02
        m = step_metrics(t, y, t_step, start, step.demand_pct, t0 + t_end, band_frac=band)
        checks: tuple[Check, ...] = ()
        if spec is not None and step.judged:
            checks = tuple(
                Check(name, value, lo, hi, _UNITS[name], _xfail(scenario.xfail, name, i, seed))
                for name, value, lo, hi in spec.limits(m)
            )
        result.steps.append(StepResult(step.t_s, m, checks))
    if scenario.judge is not None:
        values = scenario.judge(result)
        for b in scenario.figures:
            value = float(values.get(b.name, math.nan))
            result.figures.append(Check(b.name, value, b.lo, b.hi, b.unit, _xfail(scenario.xfail, b.name, 0, seed)))
    for row in fault_bounds(scenario, trace, t0):
        result.figures.append(replace(row, xfail=_xfail(scenario.xfail, row.name, 0, seed)))
    return result


_UNITS = {"overshoot_pct": "%", "settling_s": "s", "steady_state_error_pct": "%", "first_reach_s": "s"}


def scenario_config(scenario: Scenario, base: EcuConfig | None = None) -> EcuConfig:
    """The ECU configuration a scenario runs with: ``base`` (a calibration; default the ECU's own)
    with the scenario's controller, controller parameters and ECU overrides where it sets them."""
    if base is None:
        if scenario.controller is None and scenario.controller_params is None:
            return replace(params.ecu_default(scenario.actuator), **scenario.ecu)
        return EcuConfig(controller=scenario.controller, controller_params=scenario.controller_params, **scenario.ecu)
    changes: dict[str, Any] = dict(scenario.ecu)
    if scenario.controller is not None:
        changes["controller"] = scenario.controller
        if scenario.controller != (base.controller or DEFAULT_CONTROLLER.get(base.actuator)):
            changes["controller_params"] = None  # the calibration's parameters are another controller's
    if scenario.controller_params is not None:
        changes["controller_params"] = scenario.controller_params
    return replace(base, **changes)


async def run_scenario_async(
    scenario: Scenario,
    seed: int | None = 1,
    record: Path | str | None = None,
    ecu_config: EcuConfig | None = None,
    **bench_kwargs: Any,
) -> ScenarioResult:
    """Run ``scenario`` on a new :class:`SimBench` in the running (simulated-time) loop.

    ``ecu_config`` is the calibration to start from (:func:`scenario_config`);
    ``bench_kwargs`` go to the bench (e.g. ``unit=``).
    """
    if ecu_config is None and scenario.calibration_file is not None:
        ecu_config = params.load_calibration(scenario.calibration_file)
    cfg = scenario_config(scenario, ecu_config)
    kwargs: dict[str, Any] = {"start_pct": scenario.steps[0].demand_pct, **scenario.bench, **bench_kwargs}
    if scenario.unit_file is not None:
        kwargs.setdefault("unit", scenario.unit_file)
    if scenario.faults:
        kwargs["fault_injection"] = True
    async with SimBench(
        actuator=scenario.actuator,
        seed=seed,
        ecu_config=cfg,
        engine_rpm=scenario.engine_rpm,
        throttle_pct=scenario.throttle_pct,
        record=record,
        **kwargs,
    ) as bench:
        if bench.calibration == "autofind":
            # the ECU learns the stops at start-up; the demand waits, the steps start after it
            bench.demand(scenario.steps[0].demand_pct)
            await bench.until_learned(AUTOFIND_TIMEOUT_S)
        t0 = bench.now
        await play(bench, scenario)
        trace = bench.trace
        unit = bench.unit
    reference = None
    if scenario.reference is not None:  # after the run: the recorded run is the same with or without it
        reference = await run_scenario_async(get(scenario.reference), seed, None, ecu_config, **bench_kwargs)
    return evaluate(scenario, trace, seed, t0, unit, reference)


def run_scenario(
    name_or_scenario: str | Path | Scenario,
    seed: int | None = 1,
    record: Path | str | None = None,
    ecu_config: EcuConfig | None = None,
    **bench_kwargs: Any,
) -> ScenarioResult:
    """Run a scenario to completion in simulated time (synchronous entry point)."""
    scenario = name_or_scenario if isinstance(name_or_scenario, Scenario) else get(name_or_scenario)
    return run_in_sim_time(lambda: run_scenario_async(scenario, seed, record, ecu_config, **bench_kwargs))
