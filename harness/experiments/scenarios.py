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
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dbc.errors import ConfigError
from ecu.app import EcuConfig
from ecu.electric import ElectricControllerParams
from ecu.lambda_pi import LambdaPIParams
from ecu.softlanding import TighteningParams
from emulator.electric import ElectricParams
from harness.analysis.metrics import StepMetrics, StepSpec, step_metrics
from harness.analysis.trace import Trace
from harness.sim import SimBench, run_in_sim_time

if TYPE_CHECKING:
    from emulator.unit import Unit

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
class XFail:
    """A row of the spec the scenario is known to miss: ``figure`` (a :meth:`StepSpec.limits` name, or a
    :class:`FigureBound` name) on ``step`` (1: the first step after t = 0; 0: every step), with the figure
    as measured (seed 1) and why."""

    figure: str
    measured: str
    step: int = 0
    seeds: tuple[int, ...] | None = None  # the units (seeds) it fails on; None: every unit


@dataclass(frozen=True)
class FigureBound:
    """``lo <= figure <= hi`` for a figure the scenario's judge computes."""

    name: str
    unit: str
    lo: float = -math.inf
    hi: float = math.inf


@dataclass(frozen=True)
class Check:
    """One row of the spec, judged: a figure, its bounds, and whether it was expected to fail."""

    name: str
    value: float
    lo: float
    hi: float
    unit: str = ""
    xfail: str = ""  # the expected failure's measured figure and reason; "" for a row that must pass

    @property
    def ok(self) -> bool:
        """The figure lies within its bounds (NaN does not)."""
        return self.lo <= self.value <= self.hi

    @property
    def verdict(self) -> str:
        """PASS, FAIL, XFAIL (failed as expected) or XPASS (expected to fail, passed)."""
        if self.xfail:
            return "XPASS" if self.ok else "XFAIL"
        return "PASS" if self.ok else "FAIL"

    @property
    def passed(self) -> bool:
        """What the run counts: a pass, or an expected failure that did fail."""
        return self.verdict in ("PASS", "XFAIL")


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
    xfail: tuple[XFail, ...] = ()  # spec rows known to fail
    figures: tuple[FigureBound, ...] = ()  # bounds on the judge's figures
    judge: Callable[[ScenarioResult], Mapping[str, float]] | None = None  # the figures of a finished run
    reference: str | None = None  # a scenario run after this one on the same unit, for the judge (ripple dB)

    def __post_init__(self) -> None:
        if self.spec is None and not self.figures:
            raise ConfigError(f"scenario {self.name}: no spec (neither a step spec nor figure bounds): it cannot fail")
        if self.figures and self.judge is None:
            raise ConfigError(f"scenario {self.name}: figure bounds need a judge that computes the figures")
        rows = {f.name for f in self.figures} | (
            {name for name, *_ in self.spec.limits(_NO_METRICS)} if self.spec is not None else set()
        )
        for x in self.xfail:
            if x.figure not in rows:
                raise ConfigError(f"scenario {self.name}: expected failure of {x.figure!r}, which its spec lacks")
            if not 0 <= x.step < len(self.steps):
                raise ConfigError(f"scenario {self.name}: expected failure on step {x.step}, which it lacks")
        if not self.steps or self.steps[0].t_s != 0.0:
            raise ConfigError(f"scenario {self.name}: the first step must be at t = 0 (the initial demand)")
        if any(b.t_s <= a.t_s for a, b in zip(self.steps, self.steps[1:], strict=False)):
            raise ConfigError(f"scenario {self.name}: steps must be in increasing time")
        if self.duration_s <= self.steps[-1].t_s:
            raise ConfigError(f"scenario {self.name}: duration must extend past the last step")


_NO_METRICS = StepMetrics(0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _xfail(xfails: tuple[XFail, ...], figure: str, step: int, seed: int | None) -> str:
    for x in xfails:
        if x.figure == figure and x.step in (0, step) and (x.seeds is None or seed in x.seeds):
            return x.measured
    return ""


@dataclass
class StepResult:
    """One step of a scenario with its metrics and verdict."""

    t_s: float
    metrics: StepMetrics
    checks: tuple[Check, ...] = ()  # the spec's rows on this step; () without a step spec

    @property
    def passed(self) -> bool | None:
        """Every row passed or failed as expected (None: the scenario has no step spec)."""
        return all(c.passed for c in self.checks) if self.checks else None


@dataclass
class ScenarioResult:
    """What a scenario run produced."""

    scenario: Scenario
    seed: int | None
    trace: Trace
    steps: list[StepResult] = field(default_factory=list)
    t0: float = 0.0  # bench time of the scenario's t = 0 (later than 0 after a start-up auto-find)
    unit: Unit | None = None  # the unit the run was on: its truth, for the judge
    figures: list[Check] = field(default_factory=list)  # the judge's figures against their bounds
    reference: ScenarioResult | None = None  # the scenario's reference run

    @property
    def checks(self) -> list[Check]:
        """Every judged row: the steps' and the figures'."""
        return [c for s in self.steps for c in s.checks] + self.figures

    @property
    def passed(self) -> bool:
        """Every row passes, and every expected failure does fail."""
        return all(c.passed for c in self.checks)

    def verdicts(self, verdict: str) -> list[Check]:
        """The rows with ``verdict`` (PASS, FAIL, XFAIL, XPASS)."""
        return [c for c in self.checks if c.verdict == verdict]

    def figure(self, name: str) -> float:
        """The value of the judge's figure ``name``."""
        for c in self.figures:
            if c.name == name:
                return c.value
        raise KeyError(name)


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
# The paper sets no limits for these; the bench's (VACUUM_SPECS) are absolute bounds the
# direction-aware controller meets, and the lambda PI's known shortfalls are expected
# failures with their figures (VACUUM_XFAILS, measured on units 1-3).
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
# Bounds, against the direction-aware controller's worst on units 1-3 (its margin in brackets):
# fig. 17 (closing): overshoot 3.5 % (2.28: 1.2), settling 0.8 s (0.51: 0.29), steady-state error
#   0.35 % (0.24: 0.11), first reach 1.5 s (0.90: 0.6; the paper's PI about 0.75 s);
# fig. 18 (opening): overshoot 6 % (0.25; lam = 1.5 overshoots 5.1 % on unit 1, within it), settling
#   0.8 s (0.65: 0.15), steady-state error 0.15 % (0.077: 0.07); no first reach: a response settling
#   from one side (the direction-aware law, lam = 1.5 on units 2 and 3) reaches the demand late or never
#   while inside the band;
# fig. 19 (sequence, every step): overshoot 20 % (17.1 on unit 1's 20 -> 60: 2.9), settling 1.4 s
#   (1.26: 0.14), steady-state error 0.5 % (0.42: 0.08).
# ``python -m harness.experiments.vacuum_figures [seed]`` prints the figures.
VACUUM_SPECS = {
    "17": StepSpec(overshoot_pct=3.5, settling_s=0.8, steady_state_error_pct=0.35, first_reach_s=1.5),
    "18": StepSpec(overshoot_pct=6.0, settling_s=0.8, steady_state_error_pct=0.15),
    "19": StepSpec(overshoot_pct=20.0, settling_s=1.4, steady_state_error_pct=0.5),
}
# The lambda PI's shortfalls against them, as measured on units 1/2/3 (seeds 1-3).  Closing (fig. 17)
# it overshoots and settles slowly for every lam (the integral winds up during the slow closing), and
# lam = 1.5 leaves a steady-state error; opening (fig. 18) it overshoots up to 42 % of the step onto the
# open stop for lam <= 1 (the kick meets the high gain near closed), settles in 1.1-2.5 s or not at all
# and leaves up to 2.5 % error.  ``seeds``: the rows that fail on some units only.
VACUUM_XFAILS: dict[str, tuple[XFail, ...]] = {
    "fig17-l0.6": (
        XFail("overshoot_pct", "4.38 / 4.64 / 5.04 % on units 1/2/3"),
        XFail("settling_s", "1.21 / 1.28 / 1.33 s on units 1/2/3"),
    ),
    "fig17-l0.8": (
        XFail("overshoot_pct", "5.57 / 5.56 / 6.07 % on units 1/2/3"),
        XFail("settling_s", "1.42 / 1.56 / 1.61 s on units 1/2/3"),
    ),
    "fig17-l1.0": (
        XFail("overshoot_pct", "6.39 / 6.28 / 6.78 % on units 1/2/3"),
        XFail("settling_s", "1.66 / 1.81 / 1.86 s on units 1/2/3"),
    ),
    "fig17-l1.5": (
        XFail("overshoot_pct", "7.85 / 7.35 / 8.03 % on units 1/2/3"),
        XFail("settling_s", "2.17 / 2.37 / 2.46 s on units 1/2/3"),
        XFail("steady_state_error_pct", "0.49 / 0.90 / 1.11 % on units 1/2/3"),
    ),
    "fig18-l0.6": (
        XFail("overshoot_pct", "40.27 / 26.20 / 29.17 % on units 1/2/3"),
        XFail("settling_s", "1.96 / 2.02 / 2.12 s on units 1/2/3"),
        XFail("steady_state_error_pct", "0.23 / 0.37 / 0.49 % on units 1/2/3"),
    ),
    "fig18-l0.8": (
        XFail("overshoot_pct", "41.56 / 23.25 / 31.49 % on units 1/2/3"),
        XFail("settling_s", "2.47 / inf / inf s on units 1/2/3"),
        XFail("steady_state_error_pct", "1.27 / 1.35 / 1.84 % on units 1/2/3"),
    ),
    "fig18-l1.0": (
        XFail("overshoot_pct", "41.80 / 7.79 / 14.78 % on units 1/2/3"),
        XFail("settling_s", "inf / 2.46 / inf s on units 1/2/3"),
        XFail("steady_state_error_pct", "2.48 / 1.14 / 2.54 % on units 1/2/3"),
    ),
    "fig18-l1.5": (
        XFail("settling_s", "1.14 / 2.06 / 1.96 s on units 1/2/3"),
        XFail("steady_state_error_pct", "0.54 / 0.67 / 0.59 % on units 1/2/3"),
    ),
    "fig19-l0.8": (
        XFail("settling_s", "inf / inf / inf s on units 1/2/3", step=1),
        XFail("steady_state_error_pct", "1.14 / 1.80 / 2.15 % on units 1/2/3", step=1),
        XFail("settling_s", "inf / 1.48 / inf s on units 1/2/3", step=2),
        XFail("steady_state_error_pct", "0.53 / 0.58 / 0.77 % on units 1/2/3", step=2),
        XFail("overshoot_pct", "30.70 / 13.26 / 15.28 % on units 1/2/3", step=4, seeds=(1,)),
        XFail("settling_s", "inf / 1.13 / 1.15 s on units 1/2/3", step=4, seeds=(1,)),
        XFail("steady_state_error_pct", "2.90 / 0.59 / 0.86 % on units 1/2/3", step=4),
        XFail("settling_s", "inf / inf / inf s on units 1/2/3", step=5),
        XFail("steady_state_error_pct", "1.89 / 3.26 / 3.81 % on units 1/2/3", step=5),
        XFail("settling_s", "inf / 1.34 / 1.31 s on units 1/2/3", step=6, seeds=(1,)),
        XFail("steady_state_error_pct", "0.65 / 0.43 / 0.42 % on units 1/2/3", step=6, seeds=(1,)),
    ),
}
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
                spec=VACUUM_SPECS[_fig],
                xfail=VACUUM_XFAILS.get(f"fig{_fig}-l{_lam}", ()),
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
            spec=VACUUM_SPECS[_fig],
            xfail=VACUUM_XFAILS.get(f"fig{_fig}-da", ()),
            paper_figure=_fig,
        )
    )

# electric wastegate features: auto-find (fig. 11), soft-landing and
# tightening (fig. 13), the eq. (13) pulsation filter on and off.  fig14,
# fig15 and fig16 above run with all features on: they are the ECU's defaults.
# Each judges figures of its own, read off the trace and the unit's truth
# (which the harness knows and the ECU does not).
AUTOFIND_ACCURACY_PCT = 0.5  # of travel, either way
AUTOFIND_TIME_S = (0.5, 4.0)  # the paper's fig. 11 finds the lower stop after about 6.5 s
SOFT_LANDING_IMPACT_PCT_S = 60.0  # %/s at the seat: the creep (30 %/s) plus what the stop's spread adds
HARD_IMPACT_PCT_S = 300.0  # %/s: without soft-landing the approach drive meets the seat (765-863 measured)
SOFT_LANDING_BAND = (40.0, 60.0)  # the paper's PWM band while soft-landing acts
SEAL_N = ElectricParams().seal_threshold_n  # N: the emulated actuator seals above this
PULSATION_DB = 10.0  # ripple reduction the eq. (13) filter must give
RIPPLE_UNFILTERED_PCT = 1.0  # % PWM rms: the flutter really is there to be filtered (measured 5.5)
RIPPLE_FILTERED_PCT = 2.0  # % PWM rms left with the filter (measured 0.25 at 2400 rpm, 1.03 at 3000 rpm)
HOLD_PCT = 0.5  # % position held while the filter retunes


def _autofind_figures(result: ScenarioResult) -> dict[str, float]:
    """The learned stops' error against the unit's true stop voltages, % of travel; the find's duration."""
    assert result.unit is not None
    v_closed, v_open = result.unit.stop_voltages()
    span = v_open - v_closed
    _, cal_closed = result.trace.signal("Learn_StopVoltageClosed")
    _, cal_open = result.trace.signal("Learn_StopVoltageOpen")
    _, duration = result.trace.signal("Learn_Duration")
    if not duration.size:
        return {}
    return {
        "stop_closed_error_pct": 100.0 * (float(cal_closed[-1]) - v_closed) / span,
        "stop_open_error_pct": 100.0 * (float(cal_open[-1]) - v_open) / span,
        "learning_time_s": float(duration[-1]),
        "steps_start_after_find_s": result.t0 - float(duration[-1]),
    }


def _closed_stop_contact(result: ScenarioResult, t_demand: float) -> float:
    """Bench time of the first contact with the closed stop after ``t_demand`` (nan: none)."""
    t, at_stop = result.trace.signal("Truth_AtStop")
    hit = t[(at_stop == 2) & (t > t_demand)]
    return float(hit[0]) if hit.size else math.nan


def _landing_figures(result: ScenarioResult) -> dict[str, float]:
    """Fig. 13: impact speed at the seat, the PWM while landing, the seal force once seated.

    Landing: from the end of the approach (the full closing drive, the PWM's lowest after the closed
    demand) until the valve is truly within 0.5 % of its seat (tightening starts about there).
    """
    t_demand = result.t0 + result.scenario.steps[-1].t_s
    out: dict[str, float] = {}
    contact = _closed_stop_contact(result, t_demand)
    if math.isfinite(contact):
        ti, impact = result.trace.signal("TruthAux_ImpactSpeed")
        out["impact_speed_pct_s"] = float(impact[(ti >= contact) & (ti < contact + 0.05)].max())
    tu, duty = result.trace.signal("Command_Duty")
    t, y = result.trace.signal("Truth_Position")
    near = t[(t > t_demand) & (y >= 99.5)]
    after = (tu > t_demand) & (tu < (near[0] if near.size else math.inf))
    tw, uw = tu[after], duty[after]
    if uw.size:
        approach_end = int(np.nonzero(uw == uw.min())[0][-1]) + 1
        landing = uw[approach_end:]
        if landing.size:
            out["landing_pwm_min_pct"] = float(landing.min())
            out["landing_pwm_max_pct"] = float(landing.max())
            out["landing_time_s"] = float(tw[-1] - tw[approach_end])
    _, seal = result.trace.window("TruthAux_SealForce", result.t0 + 2.0, result.t0 + 2.5)
    _, sealed = result.trace.window("TruthAux_Sealed", result.t0 + 2.0, result.t0 + 2.5)
    if seal.size:
        out["seal_force_n"] = float(np.mean(seal))
        out["sealed"] = float(np.min(sealed))
    return out


def _ripple(result: ScenarioResult) -> float:
    from ecu.pulsation import PulsationParams
    from harness.analysis.metrics import ripple_rms

    t, duty = result.trace.window("Command_Duty", result.t0 + 1.5, result.t0 + 3.0)
    return ripple_rms(t, duty, PulsationParams().n_v * result.scenario.engine_rpm / 60.0)


def _pulsation_figures(result: ScenarioResult) -> dict[str, float]:
    """The PWM ripple at the pulsation frequency, % PWM rms, and (filter on) its reduction against the
    same unit with the filter off, in dB."""
    _, flag = result.trace.signal("Status_PulsationFilter")
    out = {"ripple_pct": _ripple(result), "filter_flag": float(np.mean(flag)) if flag.size else math.nan}
    if result.reference is not None:
        out["ripple_off_pct"] = off = _ripple(result.reference)
        out["ripple_reduction_db"] = 20.0 * math.log10(off / out["ripple_pct"])
    return out


def _hold_figures(result: ScenarioResult) -> dict[str, float]:
    """The largest deviation from the held 50 % while the engine ramps (from the ramp's start to the step)."""
    _, y = result.trace.window("Truth_Position", result.t0 + 0.5, result.t0 + 2.5)
    return {"hold_deviation_pct": float(np.max(np.abs(y - 50.0))) if y.size else math.nan}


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
        judge=_autofind_figures,
        figures=(
            FigureBound("stop_closed_error_pct", "% travel", -AUTOFIND_ACCURACY_PCT, AUTOFIND_ACCURACY_PCT),
            FigureBound("stop_open_error_pct", "% travel", -AUTOFIND_ACCURACY_PCT, AUTOFIND_ACCURACY_PCT),
            FigureBound("learning_time_s", "s", *AUTOFIND_TIME_S),
            # the steps wait for the find and no longer (Learn_Duration is in 1 ms: a period either way)
            FigureBound("steps_start_after_find_s", "s", -0.002, 0.05),
        ),
    )
)
NO_TIGHTENING = TighteningParams(tighten_pct=0.0)  # the closed-demand sequence, no extra PWM on the seat
_IMPACT_SOFT = FigureBound("impact_speed_pct_s", "%/s", 1.0, SOFT_LANDING_IMPACT_PCT_S)
_LANDING_BAND = (
    FigureBound("landing_pwm_min_pct", "% PWM", SOFT_LANDING_BAND[0] - 1e-6, SOFT_LANDING_BAND[1]),
    FigureBound("landing_pwm_max_pct", "% PWM", SOFT_LANDING_BAND[0], SOFT_LANDING_BAND[1] + 1e-6),
    FigureBound("landing_time_s", "s", 0.03, 0.5),  # it did act, for at least 30 ms
)
_SEALED = (FigureBound("seal_force_n", "N", SEAL_N, math.inf), FigureBound("sealed", "", 1.0, 1.0))
_LEAKS = (FigureBound("seal_force_n", "N", 0.0, SEAL_N), FigureBound("sealed", "", 0.0, 0.0))
for _name, _what, _params, _figures in (
    ("fig13", "soft-landing and tightening", ElectricControllerParams(), (_IMPACT_SOFT, *_LANDING_BAND, *_SEALED)),
    (
        "fig13-nosl",
        "tightening, no soft-landing",
        ElectricControllerParams(soft_landing=None),
        (FigureBound("impact_speed_pct_s", "%/s", HARD_IMPACT_PCT_S, math.inf), *_SEALED),
    ),
    (
        "fig13-notight",
        "soft-landing, no tightening",
        ElectricControllerParams(tightening=NO_TIGHTENING),
        (*_LANDING_BAND, *_LEAKS),  # it stops short of the seat: no contact, no impact
    ),
):
    register(
        Scenario(
            _name,
            f"electric wastegate, closed demanded from 20 %: {_what} at 2400 rpm, 25 % throttle",
            (Step(0.0, 20.0), Step(0.5, 100.0)),
            2.5,
            controller_params=_params,
            spec=None,  # landing and sealing, not a position step: the figures are the spec
            paper_figure="13",
            judge=_landing_figures,
            figures=_figures,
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
                judge=_pulsation_figures,
                reference=f"pulsation{int(_rpm)}-off" if _on else None,
                figures=(
                    (
                        FigureBound("ripple_pct", "% PWM rms", 0.0, RIPPLE_FILTERED_PCT),
                        FigureBound("ripple_off_pct", "% PWM rms", RIPPLE_UNFILTERED_PCT, math.inf),
                        FigureBound("ripple_reduction_db", "dB", PULSATION_DB, math.inf),
                        FigureBound("filter_flag", "", 1.0, 1.0),
                    )
                    if _on
                    else (
                        FigureBound("ripple_pct", "% PWM rms", RIPPLE_UNFILTERED_PCT, math.inf),
                        FigureBound("filter_flag", "", 0.0, 0.0),
                    )
                ),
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
        engine_steps=(EngineStep(0.5, 3000.0, 25.0, ramp_rpm_s=500.0),),
        judge=_hold_figures,
        figures=(FigureBound("hold_deviation_pct", "%", 0.0, HOLD_PCT),),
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
