"""Named scenarios: the paper's experiments as runnable, checkable bench runs.

A scenario is data: actuator and controller, engine operating point, a list
of demand steps, a duration and the spec each step must meet.
:func:`run_scenario` plays it on the simulated-time bench and returns the
trace and the per-step metrics, judged on the emulator's ground truth
(HIL_Truth.Truth_Position), not on what the ECU believes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dbc.errors import ConfigError
from ecu.app import EcuConfig
from ecu.lambda_pi import LambdaPIParams
from harness.metrics import StepMetrics, StepSpec, step_metrics
from harness.sim import SimBench, run_in_sim_time
from harness.trace import Trace

FIG14_SPEC = StepSpec(overshoot_pct=5.0, settling_s=0.3, steady_state_error_pct=0.5)


@dataclass(frozen=True)
class Step:
    """At ``t_s`` the demand becomes ``demand_pct``."""

    t_s: float
    demand_pct: float


@dataclass(frozen=True)
class Scenario:
    """One named bench experiment."""

    name: str
    description: str
    steps: tuple[Step, ...]
    duration_s: float
    actuator: str = "electric"
    controller: str | None = None  # None: the actuator's default controller
    controller_params: object | None = None
    engine_rpm: float = 2400.0
    throttle_pct: float = 25.0
    spec: StepSpec | None = FIG14_SPEC
    paper_figure: str = ""

    def __post_init__(self) -> None:
        if not self.steps or self.steps[0].t_s != 0.0:
            raise ConfigError(f"scenario {self.name}: the first step must be at t = 0 (the initial demand)")
        if any(b.t_s <= a.t_s for a, b in zip(self.steps, self.steps[1:], strict=False)):
            raise ConfigError(f"scenario {self.name}: steps must be in increasing time")
        if self.duration_s <= self.steps[-1].t_s:
            raise ConfigError(f"scenario {self.name}: duration must extend past the last step")


@dataclass
class StepResult:
    """One step of a scenario with its metrics and verdict."""

    t_s: float
    metrics: StepMetrics
    passed: bool | None  # None: the scenario has no spec


@dataclass
class ScenarioResult:
    """What a scenario run produced."""

    scenario: Scenario
    seed: int | None
    trace: Trace
    steps: list[StepResult] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        """All steps meet the spec (True for a scenario without a spec)."""
        return all(s.passed is not False for s in self.steps)


SCENARIOS: dict[str, Scenario] = {}


def register(scenario: Scenario) -> Scenario:
    """Add ``scenario`` to the registry (names are unique)."""
    if scenario.name in SCENARIOS:
        raise ConfigError(f"scenario {scenario.name!r} registered twice")
    SCENARIOS[scenario.name] = scenario
    return scenario


def get(name: str) -> Scenario:
    """The scenario called ``name``."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ConfigError(f"unknown scenario {name!r}; `wgbench scenarios` lists them") from None


register(
    Scenario(
        "fig14",
        "electric wastegate, step 80 -> 25 % at 2400 rpm, 25 % throttle",
        (Step(0.0, 80.0), Step(0.5, 25.0)),
        1.5,
        paper_figure="14",
    )
)
register(
    Scenario(
        "fig15",
        "electric wastegate, step 20 -> 75 % at 2400 rpm, 25 % throttle",
        (Step(0.0, 20.0), Step(0.5, 75.0)),
        1.5,
        paper_figure="15",
    )
)
register(
    Scenario(
        "fig16",
        "electric wastegate, a sequence of steps at 3000 rpm, 25 % throttle",
        (
            Step(0.0, 30.0),
            Step(0.5, 70.0),
            Step(1.0, 45.0),
            Step(1.5, 85.0),
            Step(2.0, 20.0),
            Step(2.5, 60.0),
            Step(3.0, 35.0),
        ),
        3.5,
        engine_rpm=3000.0,
        paper_figure="16",
    )
)

# vacuum wastegate: figs. 17-19 with the lambda-tuned PI (eq. 19/20) for each
# lam of the paper, and the same steps with the direction-aware controller.
# No fig. 14 spec: the paper shows these, it does not set limits for them.
VACUUM_LAMBDAS = (0.6, 0.8, 1.0, 1.5)
FIG19_STEPS = (
    Step(0.0, 30.0),
    Step(1.0, 70.0),
    Step(2.5, 45.0),
    Step(4.0, 85.0),
    Step(5.5, 20.0),
    Step(7.0, 60.0),
    Step(8.5, 35.0),
)
for _what, _fig, _steps, _dur, _rpm, _thr in (
    ("step 20 -> 75 % at 2400 rpm, 30 % throttle", "17", (Step(0.0, 20.0), Step(0.5, 75.0)), 3.0, 2400.0, 30.0),
    ("step 85 -> 25 % at 2400 rpm, 30 % throttle", "18", (Step(0.0, 85.0), Step(0.5, 25.0)), 3.0, 2400.0, 30.0),
    ("a sequence of steps at 3000 rpm, 25 % throttle", "19", FIG19_STEPS, 10.0, 3000.0, 25.0),
):
    for _lam in VACUUM_LAMBDAS if _fig != "19" else (0.8,):
        register(
            Scenario(
                f"fig{_fig}-l{_lam}",
                f"vacuum wastegate, {_what}, lambda PI, lam = {_lam}",
                _steps,
                _dur,
                actuator="vacuum",
                controller="lambda-pi",
                controller_params=LambdaPIParams(lam=_lam),
                engine_rpm=_rpm,
                throttle_pct=_thr,
                spec=None,
                paper_figure=_fig,
            )
        )
    register(
        Scenario(
            f"fig{_fig}-da",
            f"vacuum wastegate, {_what}, direction-aware controller",
            _steps,
            _dur,
            actuator="vacuum",
            controller="direction-aware",
            engine_rpm=_rpm,
            throttle_pct=_thr,
            spec=None,
            paper_figure=_fig,
        )
    )


async def play(bench: SimBench, scenario: Scenario) -> None:
    """Drive a running bench through the scenario's demand steps."""
    t_prev = 0.0
    for step in scenario.steps:
        await bench.run_for(step.t_s - t_prev)
        bench.demand(step.demand_pct)
        t_prev = step.t_s
    await bench.run_for(scenario.duration_s - t_prev)


def evaluate(scenario: Scenario, trace: Trace, seed: int | None, t0: float = 0.0) -> ScenarioResult:
    """Per-step metrics of a finished run, on the true position."""
    result = ScenarioResult(scenario, seed, trace)
    t, y = trace.signal("Truth_Position")
    steps = scenario.steps
    for i in range(1, len(steps)):
        start, step = steps[i - 1], steps[i]
        t_end = steps[i + 1].t_s if i + 1 < len(steps) else scenario.duration_s
        band = scenario.spec.band_frac if scenario.spec else 0.02
        m = step_metrics(t, y, t0 + step.t_s, start.demand_pct, step.demand_pct, t0 + t_end, band_frac=band)
        passed = m.meets(scenario.spec) if scenario.spec else None
        result.steps.append(StepResult(step.t_s, m, passed))
    return result


async def run_scenario_async(
    scenario: Scenario, seed: int | None = 1, record: Path | str | None = None, **bench_kwargs: Any
) -> ScenarioResult:
    """Run ``scenario`` on a new :class:`SimBench` in the running (simulated-time) loop."""
    cfg = EcuConfig(
        controller=scenario.controller,
        controller_params=scenario.controller_params,
    )
    async with SimBench(
        actuator=scenario.actuator,
        seed=seed,
        ecu_config=cfg,
        engine_rpm=scenario.engine_rpm,
        throttle_pct=scenario.throttle_pct,
        start_pct=scenario.steps[0].demand_pct,
        record=record,
        **bench_kwargs,
    ) as bench:
        t0 = bench.now
        await play(bench, scenario)
        trace = bench.trace
    return evaluate(scenario, trace, seed, t0)


def run_scenario(
    name_or_scenario: str | Scenario, seed: int | None = 1, record: Path | str | None = None, **bench_kwargs: Any
) -> ScenarioResult:
    """Run a scenario to completion in simulated time (synchronous entry point)."""
    scenario = get(name_or_scenario) if isinstance(name_or_scenario, str) else name_or_scenario
    return run_in_sim_time(lambda: run_scenario_async(scenario, seed, record, **bench_kwargs))
