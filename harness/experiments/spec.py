"""What a scenario is and what a run of it gives: its steps, its spec rows and their verdicts.

The catalogue (:mod:`harness.experiments.scenarios`) is built from these
types; :func:`~harness.experiments.scenarios.run_scenario` plays one and
returns a :class:`ScenarioResult`.  Each spec row is judged PASS, FAIL,
XFAIL (a known shortfall, :class:`XFail`, that does fail) or XPASS (one
that unexpectedly passes: it fails the run, so that the spec is tightened).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from dbc.errors import ConfigError
from harness.analysis.metrics import StepMetrics, StepSpec
from harness.analysis.trace import Trace

if TYPE_CHECKING:
    from emulator.unit import Unit
    from harness.experiments.faultcases import FaultCase

FIG14_SPEC = StepSpec(overshoot_pct=5.0, settling_s=0.3, steady_state_error_pct=0.5)
AUTOFIND_TIMEOUT_S = 10.0  # a start-up find that has not ended by then is a bench error


DEMAND_MODES = ("position", "open_loop", "standby")


@dataclass(frozen=True)
class Step:
    """At ``t_s`` the demand becomes ``demand_pct`` (``mode`` "position"), an open-loop ``duty_pct``
    ("open_loop") or standby.  A position step is judged by ``spec`` (None: the scenario's), unless
    ``judged`` is false (a step taken while a fault is active, say)."""

    t_s: float
    demand_pct: float
    mode: str = "position"
    duty_pct: float = 50.0
    judged: bool = True
    spec: StepSpec | None = None


@dataclass(frozen=True)
class FaultEvent:
    """At ``t_s`` a HIL_FaultInject request: ``fault`` (a Fault_Id), its ``action`` (Fault_Action),
    ``mode`` (Fault_Mode), parameter and duration (0: until cleared)."""

    t_s: float
    fault: int
    action: int = 1  # INJECT
    mode: int = 0  # VALUE
    param: float = 0.0
    duration_s: float = 0.0


STALL_NODES = ("emulator", "ecu", "vehicle")


@dataclass(frozen=True)
class StallEvent:
    """At ``t_s`` the host stops running ``node`` (one of :data:`STALL_NODES`) for ``duration_s`` seconds
    (:meth:`harness.sim.SimBench.stall`): simulated time only."""

    t_s: float
    node: str
    duration_s: float


@dataclass(frozen=True)
class RequestEvent:
    """At ``t_s`` a Demand_Request in the next WG_Demand (1 AUTOFIND, 2 CLEAR_DTC, 3 RESET_STATS)."""

    t_s: float
    request: int


@dataclass(frozen=True)
class DtcBound:
    """The DTC ``dtc`` (a Dtc_Index) is confirmed (ECU_Dtc, confirmedDTC set) ``lo`` to ``hi`` seconds after
    the first HIL_FaultInject at or after scenario time ``after_s``; ``hi`` inf with ``lo`` inf: never."""

    dtc: int
    after_s: float
    lo: float = 0.0
    hi: float = math.inf

    @property
    def name(self) -> str:
        from dbc.values import DtcIndex

        return f"dtc_{DtcIndex(self.dtc).name.lower()}_s"


@dataclass(frozen=True)
class SafeStateBound:
    """The ECU's reaction (a :class:`ecu.monitors.Reaction` value) is on the bus within ``hi`` seconds after
    the first HIL_FaultInject at or after ``after_s``; ``open_hi``: the valve truly >= 95 % open (HIL_Truth)
    within this many seconds of the same instant (inf: not judged)."""

    reaction: int
    after_s: float
    hi: float
    open_hi: float = math.inf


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
    faults: tuple[FaultEvent, ...] = ()  # HIL_FaultInject requests, times as the steps'
    requests: tuple[RequestEvent, ...] = ()  # Demand_Request AUTOFIND / CLEAR_DTC / RESET_STATS
    dtc_bounds: tuple[DtcBound, ...] = ()  # DTCs confirmed within bounds
    safe_bounds: tuple[SafeStateBound, ...] = ()  # safe state (and the valve open) within bounds
    seed: int | None = None  # the unit a run draws when none is given (None: the caller's default)
    unit_file: str | None = None  # a unit file the bench runs (instead of the seed's unit)
    calibration_file: str | None = None  # a calibration file the ECU starts from
    source: str = ""  # the scenario file it was read from
    stalls: tuple[StallEvent, ...] = ()  # nodes the host stops running for a while
    fault_case: FaultCase | None = None  # the fault matrix row the scenario is (its file's [fault_case])

    @property
    def fault_injection(self) -> bool:
        """Whether the emulator must accept fault requests."""
        return bool(self.faults) or bool(self.bench.get("fault_injection", False))

    def bound_rows(self) -> set[str]:
        """The names of the rows of the DTC and safe-state bounds."""
        rows = {b.name for b in self.dtc_bounds}
        for b in self.safe_bounds:
            rows.add("safe_state_s")
            if math.isfinite(b.open_hi):
                rows.add("valve_open_s")
        return rows

    def __post_init__(self) -> None:
        judged_steps = any(s.spec is not None for s in self.steps)
        if self.spec is None and not self.figures and not judged_steps and not self.bound_rows():
            raise ConfigError(f"scenario {self.name}: no spec (neither a step spec nor figure bounds): it cannot fail")
        if self.figures and self.judge is None:
            raise ConfigError(f"scenario {self.name}: figure bounds need a judge that computes the figures")
        specs = [self.spec, *(s.spec for s in self.steps)]
        rows = {f.name for f in self.figures} | self.bound_rows()
        for spec in specs:
            rows |= {name for name, *_ in spec.limits(_NO_METRICS)} if spec is not None else set()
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
        for s in self.steps:
            if s.mode not in DEMAND_MODES:
                raise ConfigError(f"scenario {self.name}: demand mode {s.mode!r} is not one of {DEMAND_MODES}")
        times = [e.t_s for e in self.faults] + [e.t_s for e in self.requests] + [e.t_s for e in self.engine_steps]
        times += [e.t_s for e in self.stalls]
        late = [t for t in times if not 0 <= t < self.duration_s]
        if late:
            raise ConfigError(f"scenario {self.name}: an event at {late[0]:g} s lies outside 0 .. duration")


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
