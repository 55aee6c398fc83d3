"""Printing scenario results as tables: the steps against the step spec, the judge's figures against
their bounds, and the verdict (expected failures as XFAIL, an expected failure that passed as XPASS)."""

from __future__ import annotations

import math

from harness.experiments.scenarios import Check, ScenarioResult, StepResult

_SHORT = {
    "overshoot_pct": "overshoot",
    "settling_s": "settling",
    "steady_state_error_pct": "ss err",
    "first_reach_s": "first reach",
}


def _fmt(v: float, unit: str = "") -> str:
    return "inf" if math.isinf(v) else f"{v:.3f}{unit}"


def _bounds(c: Check) -> str:
    if math.isinf(c.lo) and math.isinf(c.hi):
        return "-"
    if math.isinf(c.lo):
        return f"<= {c.hi:g}"
    if math.isinf(c.hi):
        return f">= {c.lo:g}"
    if c.lo == c.hi:
        return f"== {c.lo:g}"
    return f"{c.lo:g} .. {c.hi:g}"


def _step_verdict(st: StepResult) -> str:
    if not st.checks:
        return "-"
    parts = []
    for verdict in ("FAIL", "XPASS", "XFAIL"):
        rows = [_SHORT.get(c.name, c.name) for c in st.checks if c.verdict == verdict]
        if rows:
            parts.append(f"{verdict} ({', '.join(rows)})")
    return " ".join(parts) or "PASS"


def print_result(result: ScenarioResult) -> None:
    """Print one row per step and one per figure, each with its verdict, then the run's verdict."""
    scn = result.scenario
    print(f"scenario {scn.name} (seed {result.seed}): {scn.description}")
    if scn.spec:
        s = scn.spec
        reach = f", first reach <= {s.first_reach_s} s" if math.isfinite(s.first_reach_s) else ""
        print(
            f"spec: overshoot <= {s.overshoot_pct} % of step, settling ({s.band_frac:.0%} band) <= {s.settling_s} s,"
            f" steady-state error <= {s.steady_state_error_pct} %{reach}"
        )
    if result.steps:
        head = (
            f"{'t [s]':>6} {'step':>13} {'rise [s]':>9} {'overshoot':>10} {'settle [s]':>11} {'ss err':>8}"
            f" {'first [s]':>9} {'IAE':>8}  result"
        )
        print(head)
        print("-" * len(head))
        for st in result.steps:
            m = st.metrics
            print(
                f"{st.t_s:6.2f} {m.start_pct:5.1f} -> {m.end_pct:5.1f} {_fmt(m.rise_time_s):>9} "
                f"{m.overshoot_pct:9.2f}% {_fmt(m.settling_time_s):>11} {m.steady_state_error_pct:7.3f}% "
                f"{_fmt(m.first_reach_s):>9} {m.iae:8.3f}  {_step_verdict(st)}"
            )
    if result.figures:
        width = max(len(c.name) for c in result.figures)
        print(f"{'figure':<{width}} {'value':>10} {'unit':<10} {'bounds':<14} result")
        for c in result.figures:
            print(f"{c.name:<{width}} {_fmt(c.value):>10} {c.unit:<10} {_bounds(c):<14} {c.verdict}")
    for c in result.checks:
        if c.xfail:
            what = "failed as expected" if c.verdict == "XFAIL" else "PASSED UNEXPECTEDLY (tighten the spec)"
            print(f"expected failure {c.name} {_bounds(c)}: {_fmt(c.value)} {c.unit}, {what}; known: {c.xfail}")
    counts = {v: len(result.verdicts(v)) for v in ("PASS", "FAIL", "XFAIL", "XPASS")}
    summary = ", ".join(f"{n} {v}" for v, n in counts.items() if n)
    print(f"verdict: {'PASS' if result.passed else 'FAIL'} ({summary})")
