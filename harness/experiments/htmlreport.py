"""A scenario's plot with its spec drawn, and the multi-scenario report: one self-contained HTML page.

The page holds, per scenario, its verdict, the spec, the step table, the
judged figures and the plot (a PNG embedded as a ``data:`` URI), so it can
be mailed or archived as one file.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import math
from pathlib import Path

from dbc.errors import ConfigError
from harness.analysis.plot import Marks, plot_run, png_bytes
from harness.experiments.spec import Check, ScenarioResult


def marks_of(result: ScenarioResult) -> Marks:
    """The spec marks of a run: its steps (bench time), settling band and allowed settling time."""
    scn = result.scenario
    spec = scn.spec
    return Marks(
        steps=tuple((result.t0 + s.t_s, s.demand_pct) for s in scn.steps),
        end_s=result.t0 + scn.duration_s,
        band_frac=spec.band_frac if spec is not None else None,
        settling_s=spec.settling_s if spec is not None else None,
    )


def title_of(result: ScenarioResult) -> str:
    return f"{result.scenario.name}: {result.scenario.description}"


def plot_result(result: ScenarioResult, path: Path | str) -> Path:
    """Write the run's plot with its spec's marks to exactly ``path`` (format by extension)."""
    return plot_run(result.trace, path, title_of(result), actuator=result.scenario.actuator, marks=marks_of(result))


def _f(v: float, digits: int = 3) -> str:
    return "∞" if math.isinf(v) else ("–" if math.isnan(v) else f"{v:.{digits}f}")


def _bounds(c: Check) -> str:
    lo = "" if math.isinf(c.lo) else f"{c.lo:g} ≤ "
    hi = "" if math.isinf(c.hi) else f" ≤ {c.hi:g}"
    return f"{lo}x{hi}" if lo or hi else "–"


_CSS = """
body{font-family:system-ui,sans-serif;margin:2em;max-width:1000px;color:#222}
table{border-collapse:collapse;margin:.5em 0 1em}td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}
th{background:#f3f3f3}td.l,th.l{text-align:left}.PASS{color:#137333}.FAIL,.XPASS{color:#b3261e;font-weight:bold}
.XFAIL{color:#8a6d00}section{border-top:2px solid #ddd;margin-top:2em}img{max-width:100%}
"""


def _verdict(v: str) -> str:
    return f'<span class="{v}">{v}</span>'


def _section(result: ScenarioResult, png: bytes) -> str:
    scn = result.scenario
    out = [
        f'<section id="{html.escape(scn.name)}"><h2>{html.escape(scn.name)} '
        f"{_verdict('PASS' if result.passed else 'FAIL')}</h2>",
        f"<p>{html.escape(scn.description)} — {scn.actuator} actuator, seed {result.seed}</p>",
    ]
    if scn.spec is not None:
        s = scn.spec
        reach = f", first reach ≤ {s.first_reach_s} s" if math.isfinite(s.first_reach_s) else ""
        out.append(
            f"<p>spec: overshoot ≤ {s.overshoot_pct} % of the step, settling ({s.band_frac:.0%} band) ≤ "
            f"{s.settling_s} s, steady-state error ≤ {s.steady_state_error_pct} %{reach}</p>"
        )
    if result.steps:
        out.append(
            "<table><tr><th>t [s]</th><th>step [%]</th><th>rise [s]</th><th>overshoot [%]</th>"
            "<th>settling [s]</th><th>ss error [%]</th><th>first reach [s]</th><th>IAE</th>"
            '<th class="l">verdict</th></tr>'
        )
        for st in result.steps:
            m = st.metrics
            verdicts = " ".join(
                f"{_verdict(c.verdict)} {html.escape(c.name)}" for c in st.checks if c.verdict != "PASS"
            ) or (_verdict("PASS") if st.checks else "–")
            out.append(
                f"<tr><td>{st.t_s:.2f}</td><td>{m.start_pct:.1f} → {m.end_pct:.1f}</td>"
                f"<td>{_f(m.rise_time_s)}</td><td>{_f(m.overshoot_pct, 2)}</td><td>{_f(m.settling_time_s)}</td>"
                f"<td>{_f(m.steady_state_error_pct)}</td><td>{_f(m.first_reach_s)}</td><td>{_f(m.iae)}</td>"
                f'<td class="l">{verdicts}</td></tr>'
            )
        out.append("</table>")
    if result.figures:
        out.append(
            '<table><tr><th class="l">figure</th><th>value</th><th class="l">unit</th><th>bounds</th>'
            '<th class="l">verdict</th></tr>'
        )
        for c in result.figures:
            note = f" (expected: {html.escape(c.xfail)})" if c.xfail else ""
            out.append(
                f'<tr><td class="l">{html.escape(c.name)}</td><td>{_f(c.value)}</td><td class="l">'
                f"{html.escape(c.unit)}</td><td>{_bounds(c)}</td>"
                f'<td class="l">{_verdict(c.verdict)}{note}</td></tr>'
            )
        out.append("</table>")
    data = base64.b64encode(png).decode("ascii")
    out.append(f'<img alt="{html.escape(scn.name)} plot" src="data:image/png;base64,{data}"></section>')
    return "\n".join(out)


def html_report(results: list[ScenarioResult], path: Path | str, title: str = "wastegate-bench report") -> Path:
    """Write one self-contained HTML page with every result's tables and plot; returns the path."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"cannot write report {path}: it is a directory")
    passed = sum(r.passed for r in results)
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    rows = "".join(
        f'<tr><td class="l"><a href="#{html.escape(r.scenario.name)}">{html.escape(r.scenario.name)}</a></td>'
        f'<td>{r.seed}</td><td class="l">{_verdict("PASS" if r.passed else "FAIL")}</td></tr>'
        for r in results
    )
    sections = "\n".join(
        _section(r, png_bytes(r.trace, title_of(r), actuator=r.scenario.actuator, marks=marks_of(r))) for r in results
    )
    page = (
        f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
        f"<style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>"
        f"<p>{passed} of {len(results)} scenarios pass · written {stamp}</p>"
        f'<table><tr><th class="l">scenario</th><th>seed</th><th class="l">verdict</th></tr>{rows}</table>'
        f"{sections}</body></html>\n"
    )
    try:
        path.write_text(page, encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"cannot write report {path}: {err.strerror}") from err
    return path
