"""Machine-readable results: ``--json`` documents and ``--junit`` reports.

Every ``--json`` document is one JSON object on stdout with ``schema``
(``wgbench.<command>``) and ``schema_version`` first; its JSON Schema is
:data:`harness.cli.schemas.SCHEMAS` (``wgbench schema COMMAND`` prints it;
docs/json.md describes the fields).  Numbers that are not finite (a step
never reached: infinite settling) are ``null``.  A new field may appear
within a version; a field changes meaning or goes away only with a new
``schema_version``.

``--junit FILE`` writes a JUnit XML report (one ``testsuite``, one
``testcase`` per step row or fault case) that CI servers read.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dbc.errors import ConfigError

if TYPE_CHECKING:
    from harness.analysis.busload import BusLoad
    from harness.experiments.faultmatrix import FaultResult
    from harness.experiments.fuzz import FuzzReport
    from harness.experiments.scenarios import Check, ScenarioResult
    from harness.experiments.wirefuzz import WireFuzzReport
    from harness.nodes.param_schema import Model

SCHEMA_VERSION = 1


def num(x: float | None) -> float | None:
    """``x`` as a JSON number, or None when it is not finite."""
    return None if x is None or not math.isfinite(x) else float(x)


def document(command: str, **fields: Any) -> dict[str, Any]:
    """The envelope every document shares."""
    return {"schema": f"wgbench.{command}", "schema_version": SCHEMA_VERSION, **fields}


def emit(doc: Mapping[str, Any]) -> None:
    """Print ``doc`` as JSON on stdout (strict: no NaN or Infinity)."""
    json.dump(_plain(doc), sys.stdout, indent=1, allow_nan=False)
    sys.stdout.write("\n")
    sys.stdout.flush()


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """File descriptor 1 onto 2 for a while: what child processes print then goes to stderr, so that
    stdout holds the JSON document alone."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _plain(x: Any) -> Any:
    if isinstance(x, Mapping):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    if isinstance(x, float):
        return num(x)
    if hasattr(x, "tolist"):  # numpy scalars and arrays
        return _plain(x.tolist())
    return x


# --- run ----------------------------------------------------------------------
def check_json(c: Check) -> dict[str, Any]:
    return {
        "name": c.name,
        "value": num(c.value),
        "unit": c.unit,
        "lo": num(c.lo),
        "hi": num(c.hi),
        "verdict": c.verdict,
        "xfail": c.xfail,
    }


def run_json(result: ScenarioResult, log: Path | None = None, plot: Path | None = None) -> dict[str, Any]:
    """The ``wgbench run --json`` document."""
    scn = result.scenario
    spec = None
    if scn.spec is not None:
        s = scn.spec
        spec = {
            "overshoot_pct": s.overshoot_pct,
            "settling_s": s.settling_s,
            "band_frac": s.band_frac,
            "steady_state_error_pct": s.steady_state_error_pct,
            "first_reach_s": num(s.first_reach_s),
        }
    steps = []
    for st in result.steps:
        m = st.metrics
        steps.append(
            {
                "t_s": st.t_s,
                "start_pct": m.start_pct,
                "end_pct": m.end_pct,
                "rise_time_s": num(m.rise_time_s),
                "overshoot_pct": num(m.overshoot_pct),
                "settling_time_s": num(m.settling_time_s),
                "steady_state_error_pct": num(m.steady_state_error_pct),
                "first_reach_s": num(m.first_reach_s),
                "iae": num(m.iae),
                "checks": [check_json(c) for c in st.checks],
            }
        )
    return document(
        "run",
        scenario={
            "name": scn.name,
            "description": scn.description,
            "actuator": scn.actuator,
            "paper_figure": scn.paper_figure,
        },
        seed=result.seed,
        passed=result.passed,
        verdicts={v: len(result.verdicts(v)) for v in ("PASS", "FAIL", "XFAIL", "XPASS")},
        spec=spec,
        steps=steps,
        figures=[check_json(c) for c in result.figures],
        log=str(log) if log else None,
        plot=str(plot) if plot else None,
    )


# --- faults -------------------------------------------------------------------
def _ms_after(t: float, ref: float) -> float | None:
    return num(round((t - ref) * 1e3, 6))  # sums of periods: rounded to the nanosecond


def fault_json(r: FaultResult) -> dict[str, Any]:
    c = r.case
    return {
        "name": c.name,
        "family": c.family,
        "actuator": c.actuator,
        "fault": c.fault.name,
        "expected_dtc": c.expected.name if c.expected is not None else None,
        "reaction": c.reaction.name,
        "injected_s": num(r.injected_s),
        "detected_ms": _ms_after(r.detected_s, r.injected_s),
        "safe_ms": _ms_after(r.safe_s, r.injected_s),
        "open_ms": _ms_after(r.open_s, r.injected_s),
        "latency_ms": num(round(r.latency_s * 1e3, 6)),
        "min_ms": round(c.min_s * 1e3, 6),
        "bound_ms": round(c.bound_s * 1e3, 6),
        "checks": dict(r.checks),
        "passed": r.passed,
    }


def faults_json(results: list[FaultResult], seed: int) -> dict[str, Any]:
    """The ``wgbench faults --json`` document."""
    return document(
        "faults",
        seed=seed,
        passed=all(r.passed for r in results),
        cases=[fault_json(r) for r in results],
        summary={"cases": len(results), "passed": sum(r.passed for r in results)},
    )


# --- identify, fuzz, busload ---------------------------------------------------
def identify_json(model: Model, source: Mapping[str, Any], output: Path | None) -> dict[str, Any]:
    """The ``wgbench identify --json`` document."""
    fields = dataclasses.asdict(model)
    keys = ("K_motor", "T_motor", "L_motor", "u0_pct", "friction_coulomb_pct")
    return document(
        "identify",
        source=dict(source),
        model={k: num(fields[k]) for k in keys},
        std={k: num(fields[f"{k.removesuffix('_pct')}_std"]) for k in keys if k != "u0_pct"},
        fit={"ident_pct": num(model.fit_ident_pct), "valid_pct": num(model.fit_valid_pct) or None},
        samples=model.samples,
        model_file=str(output) if output else None,
    )


def _fuzz_part(r: FuzzReport) -> dict[str, Any]:
    return {
        "frames": r.frames,
        "ticks": r.ticks,
        "kinds": dict(sorted(r.kinds.items())),
        "accepted": r.accepted,
        "rejected": r.rejected,
        "exceptions": len(r.exceptions),
        "first_exception": r.exceptions[0] if r.exceptions else None,
        "foreign": len(r.foreign),
        "first_foreign": r.foreign[0] if r.foreign else None,
    }


def fuzz_json(robustness: FuzzReport, integrity: FuzzReport, wire: WireFuzzReport, seed: int) -> dict[str, Any]:
    """The ``wgbench fuzz --json`` document."""
    bad = len(robustness.exceptions) + len(integrity.exceptions) + len(integrity.foreign)
    bad += len(wire.exceptions) + wire.ill_typed_frames
    return document(
        "fuzz",
        seed=seed,
        passed=bad == 0,
        robustness=_fuzz_part(robustness),
        integrity=_fuzz_part(integrity),
        wire={
            "datagrams": wire.datagrams,
            "kinds": dict(sorted(wire.kinds.items())),
            "frames": wire.frames,
            "refused": wire.refused,
            "fd_dropped": wire.fd_dropped,
            "ill_typed_frames": wire.ill_typed_frames,
            "messages": wire.messages,
            "node_counted": dict(wire.node_counted),
            "not_recorded": wire.not_recorded,
            "exceptions": len(wire.exceptions),
            "first_exception": wire.exceptions[0] if wire.exceptions else None,
        },
    )


def busload_json(load: BusLoad) -> dict[str, Any]:
    """The ``wgbench busload --json`` document."""
    return document(
        "busload",
        bitrate=load.bitrate,
        nominal_pct=load.nominal_pct,
        worst_pct=load.worst_pct,
        frames_per_s=load.frames_per_s,
        messages=[
            {
                "name": m.name,
                "frame_id": m.frame_id,
                "length": m.length,
                "cycle_s": m.cycle_s,
                "nominal_bps": m.nominal_bps,
                "worst_bps": m.worst_bps,
            }
            for m in load.messages
        ],
    )


# --- JUnit --------------------------------------------------------------------
def write_junit(path: Path, suite: str, cases: Iterable[tuple[str, str, float, str | None, str]]) -> None:
    """A JUnit XML file: ``cases`` are (classname, name, seconds, failure message or None, details)."""
    root = ET.Element("testsuites")
    ts = ET.SubElement(root, "testsuite", name=suite)
    n = failures = 0
    for classname, name, seconds, failure, details in cases:
        n += 1
        tc = ET.SubElement(ts, "testcase", classname=classname, name=name, time=f"{seconds:.3f}")
        if failure is not None:
            failures += 1
            ET.SubElement(tc, "failure", message=failure).text = details
        elif details:
            ET.SubElement(tc, "system-out").text = details
    ts.set("tests", str(n))
    ts.set("failures", str(failures))
    ts.set("errors", "0")
    ts.set("skipped", "0")
    root.set("tests", str(n))
    root.set("failures", str(failures))
    try:
        ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    except OSError as err:
        raise ConfigError(f"cannot write {path}: {err.strerror}") from err


def run_junit_cases(result: ScenarioResult) -> list[tuple[str, str, float, str | None, str]]:
    """One testcase per judged row of a scenario (an expected failure that failed passes, XPASS fails)."""
    name = result.scenario.name
    out = []
    for i, st in enumerate(result.steps, 1):
        for c in st.checks:
            out.append(_case(f"wgbench.run.{name}", f"step {i} at {st.t_s:g} s: {c.name}", c))
    for c in result.figures:
        out.append(_case(f"wgbench.run.{name}", f"figure: {c.name}", c))
    return out


def _case(classname: str, name: str, c: Check) -> tuple[str, str, float, str | None, str]:
    detail = f"{c.name} = {num(c.value)} {c.unit}, bounds {num(c.lo)} .. {num(c.hi)}: {c.verdict}"
    if c.xfail:
        detail += f" (expected failure: {c.xfail})"
    return classname, name, 0.0, None if c.passed else f"{c.verdict}: {detail}", detail


def faults_junit_cases(results: list[FaultResult]) -> list[tuple[str, str, float, str | None, str]]:
    """One testcase per fault case."""
    out = []
    for r in results:
        doc = fault_json(r)
        failed = [k for k, ok in r.checks.items() if not ok]
        detail = json.dumps(_plain(doc))
        out.append(("wgbench.faults", r.case.name, 0.0, f"failed: {', '.join(failed)}" if failed else None, detail))
    return out
