"""The vacuum wastegate's figures 17-19 as numbers: per lam and for the direction-aware controller.

For each step of a scenario (from where the valve truly was at the step): the time from the step until
the true position first reaches the demand (the paper's "reaches the set reference the first
time", fig. 17), rise, overshoot and settling time (2 % band, as
:mod:`harness.analysis.metrics`), and the range of the control signal after the step
(does it saturate, fig. 17/18).

``python -m harness.experiments.vacuum_figures [seed]`` prints them.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

from harness.experiments.scenarios import VACUUM_LAMBDAS, ScenarioResult, run_scenario


@dataclass(frozen=True)
class StepFigures:
    """One step of a vacuum scenario."""

    start_pct: float
    end_pct: float
    first_reach_s: float  # inf: never reached
    rise_s: float
    overshoot_pct: float  # % of the step
    settling_s: float
    duty_min_pct: float
    duty_max_pct: float
    steady_state_error_pct: float = 0.0

    @property
    def saturated(self) -> bool:
        """Whether the control signal hit 0 % or 100 % after the step."""
        return self.duty_min_pct <= 0.0 or self.duty_max_pct >= 100.0


def figures(result: ScenarioResult) -> list[StepFigures]:
    """Per-step figures of a finished run (times relative to each step)."""
    trace, scn = result.trace, result.scenario
    t_u, u = trace.signal("Command_Duty")
    out = []
    for i, st in enumerate(result.steps):
        m = st.metrics
        t_step = result.t0 + st.t_s
        t_end = result.t0 + (scn.steps[i + 2].t_s if i + 2 < len(scn.steps) else scn.duration_s)
        uw = u[(t_u >= t_step) & (t_u < t_end)]
        out.append(
            StepFigures(
                m.start_pct,
                m.end_pct,
                m.first_reach_s,
                m.rise_time_s,
                m.overshoot_pct,
                m.settling_time_s,
                float(uw.min()),
                float(uw.max()),
                m.steady_state_error_pct,
            )
        )
    return out


def names() -> list[str]:
    """The vacuum scenarios, in the paper's order."""
    out = []
    for fig in ("17", "18"):
        out += [f"fig{fig}-l{lam}" for lam in VACUUM_LAMBDAS] + [f"fig{fig}-da"]
    return [*out, "fig19-l0.8", "fig19-da"]


def main(argv: list[str] | None = None) -> int:
    """Print the figures of every vacuum scenario."""
    args = sys.argv[1:] if argv is None else argv
    seed = int(args[0]) if args else 1
    print(f"vacuum scenarios, unit {seed}; times from each step, overshoot in % of the step")
    print(
        f"{'scenario':<12} {'step':>13} {'first [s]':>9} {'rise [s]':>8} {'oversh.':>8} {'settle':>7} {'ss err':>7}"
        "  duty range"
    )
    for name in names():
        for f in figures(run_scenario(name, seed=seed)):
            sat = "  saturates" if f.saturated else ""
            print(
                f"{name:<12} {f.start_pct:5.1f} -> {f.end_pct:5.1f} {f.first_reach_s:9.3f} {f.rise_s:8.3f}"
                f" {f.overshoot_pct:7.1f}% {f.settling_s:7.3f} {f.steady_state_error_pct:6.2f}%"
                f"  {f.duty_min_pct:5.1f}..{f.duty_max_pct:5.1f}{sat}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
