"""Printing scenario results as tables."""

from __future__ import annotations

import math

from harness.experiments.scenarios import ScenarioResult


def _fmt(v: float, unit: str = "") -> str:
    return "inf" if math.isinf(v) else f"{v:.3f}{unit}"


def print_result(result: ScenarioResult) -> None:
    """Print one row per step: metrics and the verdict against the scenario's spec."""
    scn = result.scenario
    print(f"scenario {scn.name} (seed {result.seed}): {scn.description}")
    if scn.spec:
        s = scn.spec
        print(
            f"spec: overshoot <= {s.overshoot_pct} % of step, settling ({s.band_frac:.0%} band) <= {s.settling_s} s,"
            f" steady-state error <= {s.steady_state_error_pct} %"
        )
    head = (
        f"{'t [s]':>6} {'step':>13} {'rise [s]':>9} {'overshoot':>10} {'settle [s]':>11} {'ss err':>8} {'IAE':>8}"
        "  result"
    )
    print(head)
    print("-" * len(head))
    for st in result.steps:
        m = st.metrics
        verdict = "-" if st.passed is None else ("PASS" if st.passed else "FAIL")
        print(
            f"{st.t_s:6.2f} {m.start_pct:5.1f} -> {m.end_pct:5.1f} {_fmt(m.rise_time_s):>9} "
            f"{m.overshoot_pct:9.2f}% {_fmt(m.settling_time_s):>11} {m.steady_state_error_pct:7.3f}% "
            f"{m.iae:8.3f}  {verdict}"
        )
