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
from typing import TYPE_CHECKING, Any

import numpy as np

from dbc.errors import ConfigError
from ecu.app import EcuConfig
from harness.analysis.metrics import step_metrics
from harness.analysis.trace import Trace
from harness.experiments.catalogue import CATALOGUE, FIG19_STEPS, VACUUM_LAMBDAS, VACUUM_SPECS
from harness.experiments.figures import AUTOFIND_ACCURACY_PCT, AUTOFIND_TIME_S, SOFT_LANDING_BAND
from harness.experiments.spec import (
    AUTOFIND_TIMEOUT_S,
    FIG14_SPEC,
    Check,
    EngineStep,
    FigureBound,
    Scenario,
    ScenarioResult,
    Step,
    StepResult,
    XFail,
    _xfail,
)
from harness.sim import SimBench, run_in_sim_time

if TYPE_CHECKING:
    from emulator.unit import Unit

# the names scenario code and tests use, in one place (the types, the catalogue's constants, the runner)
__all__ = [
    "AUTOFIND_ACCURACY_PCT",
    "AUTOFIND_TIME_S",
    "FIG14_SPEC",
    "FIG19_STEPS",
    "SCENARIOS",
    "SOFT_LANDING_BAND",
    "VACUUM_LAMBDAS",
    "VACUUM_SPECS",
    "Check",
    "EngineStep",
    "FigureBound",
    "Scenario",
    "ScenarioResult",
    "Step",
    "StepResult",
    "XFail",
    "evaluate",
    "get",
    "play",
    "run_scenario",
    "scenario_config",
]


def _index(scenarios: list[Scenario]) -> dict[str, Scenario]:
    out: dict[str, Scenario] = {}
    for scenario in scenarios:
        if scenario.name in out:
            raise ConfigError(f"scenario {scenario.name!r} defined twice")
        out[scenario.name] = scenario
    return out


SCENARIOS: dict[str, Scenario] = _index(CATALOGUE)


def get(name: str) -> Scenario:
    """The scenario called ``name``."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ConfigError(f"unknown scenario {name!r}; `wgbench scenarios` lists them") from None


async def play(bench: SimBench, scenario: Scenario) -> None:
    """Drive a running bench through the scenario's demand steps and engine changes."""
    events: list[tuple[float, int, Step | EngineStep]] = [(s.t_s, 0, s) for s in scenario.steps]
    events += [(e.t_s, 1, e) for e in scenario.engine_steps]
    t_prev = 0.0
    for t_s, _, event in sorted(events, key=lambda ev: (ev[0], ev[1])):
        await bench.run_for(t_s - t_prev)
        if isinstance(event, Step):
            bench.demand(event.demand_pct)
        else:
            bench.engine(event.speed_rpm, event.throttle_pct, event.ramp_rpm_s)
        t_prev = t_s
    await bench.run_for(scenario.duration_s - t_prev)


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
    spec = scenario.spec
    for i in range(1, len(steps)):
        prev, step = steps[i - 1], steps[i]
        t_step = t0 + step.t_s
        t_end = steps[i + 1].t_s if i + 1 < len(steps) else scenario.duration_s
        before = np.nonzero(t < t_step)[0]
        start = float(y[before[-1]]) if before.size else prev.demand_pct
        band = spec.band_frac if spec else 0.02
        m = step_metrics(t, y, t_step, start, step.demand_pct, t0 + t_end, band_frac=band)
        checks: tuple[Check, ...] = ()
        if spec is not None:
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
    return result


_UNITS = {"overshoot_pct": "%", "settling_s": "s", "steady_state_error_pct": "%", "first_reach_s": "s"}


def scenario_config(scenario: Scenario, base: EcuConfig | None = None) -> EcuConfig:
    """The ECU configuration a scenario runs with: ``base`` (a calibration; default the ECU's own)
    with the scenario's controller, controller parameters and ECU overrides where it sets them."""
    if base is None:
        return EcuConfig(controller=scenario.controller, controller_params=scenario.controller_params, **scenario.ecu)
    changes: dict[str, Any] = dict(scenario.ecu)
    if scenario.controller is not None:
        changes["controller"] = scenario.controller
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
    cfg = scenario_config(scenario, ecu_config)
    kwargs: dict[str, Any] = {"start_pct": scenario.steps[0].demand_pct, **scenario.bench, **bench_kwargs}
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
    name_or_scenario: str | Scenario,
    seed: int | None = 1,
    record: Path | str | None = None,
    ecu_config: EcuConfig | None = None,
    **bench_kwargs: Any,
) -> ScenarioResult:
    """Run a scenario to completion in simulated time (synchronous entry point)."""
    scenario = get(name_or_scenario) if isinstance(name_or_scenario, str) else name_or_scenario
    return run_in_sim_time(lambda: run_scenario_async(scenario, seed, record, ecu_config, **bench_kwargs))
