"""Named scenarios: the paper's experiments as runnable, checkable bench runs.

A scenario is data: actuator and controller, engine operating point (and
its changes), a list of demand steps, a duration and the spec each step
must meet, plus overrides of the ECU's configuration and of the bench's
set-up (e.g. ``calibration="autofind"``: the steps start once the ECU has
learned the stops).
:func:`run_scenario` plays it on the simulated-time bench and returns the
trace and the per-step metrics, judged on the emulator's ground truth
(HIL_Truth.Truth_Position), not on what the ECU believes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from dbc.errors import ConfigError
from ecu.app import EcuConfig
from ecu.electric import ElectricControllerParams
from ecu.lambda_pi import LambdaPIParams
from ecu.softlanding import TighteningParams
from harness.analysis.metrics import StepMetrics, StepSpec, step_metrics
from harness.analysis.trace import Trace
from harness.sim import SimBench, run_in_sim_time

FIG14_SPEC = StepSpec(overshoot_pct=5.0, settling_s=0.3, steady_state_error_pct=0.5)
AUTOFIND_TIMEOUT_S = 10.0  # a start-up find that has not ended by then is a bench error


@dataclass(frozen=True)
class Step:
    """At ``t_s`` the demand becomes ``demand_pct``."""

    t_s: float
    demand_pct: float


@dataclass(frozen=True)
class EngineStep:
    """At ``t_s`` the engine goes to ``speed_rpm`` and ``throttle_pct`` (``ramp_rpm_s`` 0: a step)."""

    t_s: float
    speed_rpm: float
    throttle_pct: float
    ramp_rpm_s: float = 0.0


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
    engine_steps: tuple[EngineStep, ...] = ()  # changes of the operating point, times as the steps'
    ecu: Mapping[str, Any] = field(default_factory=dict)  # EcuConfig fields, e.g. {"pulsation": None}
    bench: Mapping[str, Any] = field(default_factory=dict)  # SimBench arguments, e.g. {"calibration": "autofind"}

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
    t0: float = 0.0  # bench time of the scenario's t = 0 (later than 0 after a start-up auto-find)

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

# electric wastegate features: auto-find (fig. 11), soft-landing and
# tightening (fig. 13), the eq. (13) pulsation filter on and off.  fig14,
# fig15 and fig16 above run with all features on: they are the ECU's defaults.
register(
    Scenario(
        "fig11",
        "electric wastegate, auto-find of the end stops at start-up (engine idling), then 50 % and a step to 20 %",
        (Step(0.0, 50.0), Step(1.0, 20.0)),
        2.0,
        engine_rpm=800.0,
        throttle_pct=5.0,
        paper_figure="11",
        bench={"calibration": "autofind", "start_pct": 0.0},  # de-energised, the spring holds it open
    )
)
NO_TIGHTENING = TighteningParams(tighten_pct=0.0)  # the closed-demand sequence, no extra PWM on the seat
for _name, _what, _params in (
    ("fig13", "soft-landing and tightening", ElectricControllerParams()),
    ("fig13-nosl", "tightening, no soft-landing", ElectricControllerParams(soft_landing=None)),
    ("fig13-notight", "soft-landing, no tightening", ElectricControllerParams(tightening=NO_TIGHTENING)),
):
    register(
        Scenario(
            _name,
            f"electric wastegate, closed demanded from 20 %: {_what} at 2400 rpm, 25 % throttle",
            (Step(0.0, 20.0), Step(0.5, 100.0)),
            2.5,
            controller_params=_params,
            spec=None,  # landing and sealing, not a position step: judged in tests/test_features_softlanding.py
            paper_figure="13",
        )
    )
for _rpm in (2400.0, 3000.0):
    for _on in (True, False):
        register(
            Scenario(
                f"pulsation{int(_rpm)}{'' if _on else '-off'}",
                f"electric wastegate, step 80 -> 25 % at {int(_rpm)} rpm, 25 % throttle, pulsation filter "
                + ("on" if _on else "off"),
                (Step(0.0, 80.0), Step(0.5, 25.0)),
                2.5,
                engine_rpm=_rpm,
                spec=FIG14_SPEC if _on else None,  # off, the spec is not claimed
                paper_figure="14",
                ecu={} if _on else {"pulsation": None},
            )
        )
register(
    Scenario(
        "small3000",
        "electric wastegate, small steps 30 -> 40 -> 30 % at 3000 rpm, 25 % throttle, pulsation filter on",
        (Step(0.0, 30.0), Step(0.5, 40.0), Step(1.0, 30.0)),
        1.5,
        engine_rpm=3000.0,
        paper_figure="14",
    )
)
register(
    Scenario(
        "pulsation-ramp",
        "electric wastegate, holding 50 % while the engine ramps 2400 -> 3000 rpm: the filter retunes",
        (Step(0.0, 50.0), Step(2.5, 30.0)),
        3.5,
        spec=None,
        engine_steps=(EngineStep(0.5, 3000.0, 25.0, ramp_rpm_s=500.0),),
    )
)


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


def evaluate(scenario: Scenario, trace: Trace, seed: int | None, t0: float = 0.0) -> ScenarioResult:
    """Per-step metrics of a finished run, on the true position."""
    result = ScenarioResult(scenario, seed, trace, t0=t0)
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
    return evaluate(scenario, trace, seed, t0)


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
