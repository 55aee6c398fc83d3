"""``wgbench verify``: a calibration on a population of units, judged against the spec.

Units are drawn around a base unit (the nominal one, or a unit file) from a
:class:`~harness.nodes.params.Spread`, uniformly and seeded: unit ``i`` of
population seed ``s`` is always the same unit.  Each runs the spec scenarios
(:data:`SCENARIOS`: fig. 14 and 15 at 2400 rpm, the small steps 30 -> 40 -> 30 %
at 3000 rpm with the pulsation filter on) with the ECU calibrated from the
unit's end-of-line sheet, and every step is judged on the emulator's truth
(HIL_Truth.Truth_Position), never on the ECU's estimate: overshoot <= 5 %
of the step, 2 % settling <= 0.3 s, steady-state error <= 0.5 %.

*Stable* means that at the end of each step the valve is within 5 % of the
demand and its peak-to-peak over the last 0.1 s is below 2 % of travel (no
limit cycle, no divergence); a unit can be stable and still miss the spec.
"""

from __future__ import annotations

import itertools
import math
import random
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ecu.app import EcuConfig
from ecu.ident import Model
from emulator.unit import Unit, draw_unit
from harness.analysis.metrics import StepMetrics
from harness.experiments.learn import learn_plant, with_plant
from harness.experiments.scenarios import FIG14_SPEC, ScenarioResult, get, run_scenario
from harness.nodes.params import Spread, dump_unit

SCENARIOS = ("fig14", "fig15", "small3000")
METRICS = ("overshoot", "settling", "steady-state")


def draw_population(n: int, seed: int = 0, spread: Spread | None = None, base: Unit | None = None) -> list[Unit]:
    """``n`` units around ``base`` (nominal by default), drawn uniformly from ``spread``."""
    spread = spread or Spread()
    base = base or draw_unit(None)
    units = []
    for i in range(n):
        rng = random.Random(f"verify-{seed}-{i}")
        e, s = base.electric, base.sensor
        fric = rng.uniform(*spread.friction_rel)
        electric = replace(
            e,
            K_motor=e.K_motor * rng.uniform(*spread.K_motor_rel),
            T_motor=e.T_motor * rng.uniform(*spread.T_motor_rel),
            L_motor=rng.uniform(*spread.L_motor_s),
            friction_static_pct=e.friction_static_pct * fric,
            friction_coulomb_pct=e.friction_coulomb_pct * fric,
        )
        gain = 1.0 + rng.uniform(-spread.sensor_gain_rel, spread.sensor_gain_rel)
        mid = 0.5 * (s.v_open + s.v_closed)
        sensor = replace(s, v_open=mid + (s.v_open - mid) * gain, v_closed=mid + (s.v_closed - mid) * gain)
        units.append(
            replace(
                base,
                seed=i,
                theta_open=base.theta_open + rng.uniform(-spread.stop_pct, spread.stop_pct),
                theta_closed=base.theta_closed + rng.uniform(-spread.stop_pct, spread.stop_pct),
                electric=electric,
                sensor=sensor,
            )
        )
    return units


@dataclass(frozen=True)
class StepVerdict:
    """One step of one scenario on one unit."""

    scenario: str
    t_s: float
    metrics: StepMetrics
    stable: bool

    @property
    def checks(self) -> dict[str, bool]:
        m, spec = self.metrics, FIG14_SPEC
        return {
            "overshoot": m.overshoot_pct <= spec.overshoot_pct,
            "settling": m.settling_time_s <= spec.settling_s,
            "steady-state": m.steady_state_error_pct <= spec.steady_state_error_pct,
        }

    @property
    def score(self) -> float:
        """The worst ratio of a metric to its limit (> 1: out of spec)."""
        m, spec = self.metrics, FIG14_SPEC
        return max(
            m.overshoot_pct / spec.overshoot_pct,
            m.settling_time_s / spec.settling_s,
            m.steady_state_error_pct / spec.steady_state_error_pct,
            math.inf if not self.stable else 0.0,
        )


@dataclass(frozen=True)
class UnitVerdict:
    """Every step of every scenario on one unit."""

    index: int
    unit: Unit
    steps: tuple[StepVerdict, ...]
    plant: Model | None = None  # what the ECU learned on the unit (None: not learned, or refused)
    learn_reason: str = ""  # why a plant learning left no model

    @property
    def passed(self) -> bool:
        return all(all(s.checks.values()) and s.stable for s in self.steps)

    @property
    def stable(self) -> bool:
        return all(s.stable for s in self.steps)

    @property
    def score(self) -> float:
        return max(s.score for s in self.steps)


def _stable(result: ScenarioResult) -> list[bool]:
    t, y = result.trace.signal("Truth_Position")
    steps = result.scenario.steps
    out = []
    for i in range(1, len(steps)):
        t_end = result.t0 + (steps[i + 1].t_s if i + 1 < len(steps) else result.scenario.duration_s)
        tail = y[(t >= t_end - 0.1) & (t < t_end)]
        ok = tail.size > 0 and float(np.max(np.abs(tail - steps[i].demand_pct))) < 5.0
        out.append(bool(ok and float(np.ptp(tail)) < 2.0))
    return out


def verify_unit(index: int, unit: Unit, config: EcuConfig | None, seed: int = 0, learn: bool = False) -> UnitVerdict:
    """Run the spec scenarios on one unit; with ``learn``, after the ECU has learned its motor on it.

    The learning is one bench run of its own (:func:`harness.experiments.learn.learn_plant`, engine
    off, the unit's noise seed); the ECU keeps the model and starts each scenario designed for it.
    A learning that the ECU refuses leaves it on its calibration, as a real ECU would run.
    """
    steps: list[StepVerdict] = []
    plant, reason = None, ""
    if learn and (config is None or config.actuator == "electric"):
        learned = learn_plant(unit, config, seed=run_seed(seed, index))
        plant, reason = learned.model, learned.reason
        config = with_plant(config, plant)
    for name in SCENARIOS:
        result = run_scenario(name, seed=run_seed(seed, index), ecu_config=config, unit=unit)
        for step, stable in zip(result.steps, _stable(result), strict=True):
            steps.append(StepVerdict(name, step.t_s, step.metrics, stable))
    return UnitVerdict(index, unit, tuple(steps), plant, reason)


def _verify_one(args: tuple[int, Unit, EcuConfig | None, int, bool]) -> UnitVerdict:
    return verify_unit(*args)


@dataclass
class Population:
    """The verdicts of a population and what it took."""

    units: list[UnitVerdict]
    wall_s: float

    def pass_table(self) -> list[tuple[str, str, int, int]]:
        """(scenario step, metric, passed, of) rows; metric "stable" and "all" included."""
        rows: list[tuple[str, str, int, int]] = []
        if not self.units:
            return rows
        for k, ref in enumerate(self.units[0].steps):
            # the demands (a step's measured start is the unit's own: where its valve truly was)
            steps = get(ref.scenario).steps
            before = next(a for a, b in itertools.pairwise(steps) if b.t_s == ref.t_s)
            label = f"{ref.scenario} @{ref.t_s:g}s {before.demand_pct:g}->{ref.metrics.end_pct:g}%"
            for metric in (*METRICS, "stable"):
                ok = sum((u.steps[k].stable if metric == "stable" else u.steps[k].checks[metric]) for u in self.units)
                rows.append((label, metric, ok, len(self.units)))
        return rows

    def worst(self, k: int = 3) -> list[UnitVerdict]:
        return sorted(self.units, key=lambda u: (u.stable, -u.score, u.index))[:k]  # unstable units first


def verify(
    config: EcuConfig | None,
    n: int,
    *,
    seed: int = 0,
    spread: Spread | None = None,
    base: Unit | None = None,
    jobs: int = 1,
    progress: Callable[[int], None] | None = None,
    learn: bool = False,
) -> Population:
    """``config`` on ``n`` units of ``spread`` around ``base`` (``jobs`` processes); with ``learn``,
    each unit's ECU first learns its motor (:func:`verify_unit`)."""
    units = draw_population(n, seed, spread, base)
    t0 = time.perf_counter()
    work = [(i, u, config, seed, learn) for i, u in enumerate(units)]
    verdicts: list[UnitVerdict] = []
    if jobs <= 1:
        for w in work:
            verdicts.append(_verify_one(w))
            if progress:
                progress(len(verdicts))
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for v in pool.map(_verify_one, work):
                verdicts.append(v)
                if progress:
                    progress(len(verdicts))
    return Population(verdicts, time.perf_counter() - t0)


def run_seed(population_seed: int, index: int) -> int:
    """The bench seed (noise) unit ``index`` of a population runs with: what ``wgbench run --seed`` needs."""
    return population_seed * 100003 + index


def write_worst(
    pop: Population, out: Path, k: int = 3, seed: int = 0, calibration: Path | str | None = None, learn: bool = False
) -> list[tuple[Path, str]]:
    """A unit file for each of the ``k`` worst units, and the command that re-runs its worst step's
    scenario exactly as verify ran it (the unit, its noise seed, the calibration)."""
    written = []
    for rank, v in enumerate(pop.worst(k), start=1):
        bad = [f"{s.scenario}@{s.t_s:g}s" for s in v.steps if not (all(s.checks.values()) and s.stable)]
        header = f"worst unit {rank} of a verify run (population unit {v.index}); out of spec: {', '.join(bad) or '-'}"
        path = dump_unit(v.unit, out / f"worst-{rank}.toml", "electric", header=header)
        worst = max(v.steps, key=lambda s: s.score)
        command = f"wgbench run {worst.scenario} --unit {path} --seed {run_seed(seed, v.index)}"
        if calibration is not None:
            command += f" --calibration {calibration}"
        if learn:
            command += " --learn"
        written.append((path, command))
    return written


def format_table(pop: Population, worst: Sequence[UnitVerdict] = ()) -> str:
    """The pass table, the totals and the worst units, as printed by ``wgbench verify``."""
    n = len(pop.units)
    lines = [f"{'scenario step':<34} {'metric':<13} {'pass':>9} {'rate':>7}"]
    for label, metric, ok, of in pop.pass_table():
        lines.append(f"{label:<34} {metric:<13} {ok:>4}/{of:<4} {100.0 * ok / of:6.1f}%")
    passed = sum(u.passed for u in pop.units)
    stable = sum(u.stable for u in pop.units)
    lines.append(f"units within spec (every step, every metric): {passed}/{n} ({100.0 * passed / max(n, 1):.1f} %)")
    lines.append(f"units stable: {stable}/{n} ({100.0 * stable / max(n, 1):.1f} %)")
    calm = sum(all(s.checks["overshoot"] for s in u.steps) for u in pop.units)
    lines.append(f"units whose every step overshoots <= 5 %: {calm}/{n} ({100.0 * calm / max(n, 1):.1f} %)")
    refused = [u.index for u in pop.units if u.learn_reason]
    if refused:
        lines.append(f"plant learning refused on {len(refused)} unit(s): {', '.join(map(str, refused[:10]))}")
    for v in worst:
        e = v.unit.electric
        s = max(v.steps, key=lambda s: s.score)
        m = s.metrics
        lines.append(
            f"worst: unit {v.index}: K {e.K_motor:.1f} T {e.T_motor * 1e3:.1f} ms L {e.L_motor * 1e3:.1f} ms "
            f"friction {e.friction_coulomb_pct:.2f}/{e.friction_static_pct:.2f} %; {s.scenario}@{s.t_s:g}s: "
            f"overshoot {m.overshoot_pct:.1f} %, settling {m.settling_time_s:.3f} s, "
            f"error {m.steady_state_error_pct:.2f} %{'' if s.stable else ', UNSTABLE'}"
        )
    lines.append(f"run time {pop.wall_s:.1f} s, {pop.wall_s / max(n, 1):.2f} s per unit")
    return "\n".join(lines)
