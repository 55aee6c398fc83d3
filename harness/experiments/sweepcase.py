"""One case of a sweep: a simulated-time bench run from plain data, to one row of plain data.

:func:`run_case` is what a sweep worker runs, in this process (``--workers
1``) or in a Dask worker on this machine or another.  Its input and output
are plain dicts (numbers, strings, bools), so they pickle anywhere, and it
imports the bench only when it runs, after :func:`harness.native.activate`:
a Dask worker that unpickles it starts with nothing of the bench imported,
and so runs the compiled hot path when the build there matches its source.

The case dict (made by :mod:`harness.experiments.sweep`) holds ``index``,
``seed`` and the factors: ``scenario`` (a catalogue name) or ``fault`` (a
fault-matrix case), ``population`` (unit index of the verify spread) or
``unit_seed`` (the bench's own draw), ``engine_rpm``, ``throttle_pct``,
``calibration`` (a file) and unit-file keys such as ``electric.K_motor``;
and ``_spec``: the spec's base unit and calibration files and its
population seed and spread.
"""

from __future__ import annotations

import math
import time
from dataclasses import fields, is_dataclass, replace
from pathlib import Path
from typing import Any

from harness import native

UNIT_SECTIONS = ("electric", "vacuum", "sensor")
UNIT_TOP = ("theta_open", "theta_closed")


def _unit(case: dict[str, Any], base_file: str | None) -> Any:
    """The case's unit: the base (file or nominal), the population's unit, unit-file keys applied."""
    from emulator.unit import draw_unit
    from harness.nodes.params import load_unit

    spec = case["_spec"]
    if "unit_seed" in case:
        unit = draw_unit(int(case["unit_seed"]))
    else:
        unit = load_unit(base_file)[0] if base_file else draw_unit(None)
    if "population" in case:
        from harness.experiments.verify import draw_population
        from harness.nodes.params import load_spread

        spread = load_spread(spec["spread"]) if spec.get("spread") else None
        index = int(case["population"])
        unit = draw_population(index + 1, int(spec.get("population_seed", 0)), spread, unit)[index]
    changes: dict[str, Any]
    for key, value in case.items():
        section, _, name = key.partition(".")
        if section in UNIT_SECTIONS and name:
            changes = {name: float(value)}
            changes = {section: replace(getattr(unit, section), **changes)}
            unit = replace(unit, **changes)
        elif key in UNIT_TOP:
            changes = {key: float(value)}
            unit = replace(unit, **changes)
    return unit


def unit_keys(unit: Any) -> set[str]:
    """The unit-file keys a sweep can set (``electric.K_motor``, ``theta_open``, ...)."""
    keys = set(UNIT_TOP)
    for section in UNIT_SECTIONS:
        part = getattr(unit, section)
        if is_dataclass(part):
            keys |= {f"{section}.{f.name}" for f in fields(part) if f.init}
    return keys


def _flat(value: float) -> float | None:
    return None if math.isnan(value) else (value if math.isfinite(value) else None)


def run_case(case: dict[str, Any], record: str | None = None, plot: str | None = None) -> dict[str, Any]:
    """Run one case; its row: the factors, every figure, a pass column per spec row, ``passed``, ``run_s``."""
    _prepare()  # first: a worker process imports the bench here
    from harness.nodes.params import load_calibration

    t0 = time.perf_counter()
    spec = case["_spec"]
    cal_file = case.get("calibration") or spec.get("calibration")
    config = load_calibration(cal_file) if cal_file else None
    unit = _unit(case, spec.get("unit"))
    row: dict[str, Any] = {k: v for k, v in case.items() if not k.startswith("_")}
    seed = int(case["unit_seed"]) if "unit_seed" in case else int(case["seed"])
    if "fault" in case:
        from harness.experiments.faultmatrix import CASES
        from harness.experiments.faultmatrix import run_case as run_fault

        fault = next(c for c in CASES if c.name == case["fault"])
        fr = run_fault(fault, seed=seed, record=record, ecu_config=config, unit=unit)
        row.update(detected_s=_flat(fr.detected_s), safe_s=_flat(fr.safe_s), open_s=_flat(fr.open_s))
        row["latency_s"] = _flat(fr.latency_s)
        row.update({f"{name}.pass": bool(ok) for name, ok in fr.checks.items()})
        row["passed"] = bool(fr.passed)
    else:
        from harness.experiments.scenarios import get, run_scenario
        from harness.experiments.spec import EngineStep

        scenario = get(str(case["scenario"]))
        if "engine_rpm" in case:
            scenario = replace(scenario, engine_rpm=float(case["engine_rpm"]))
        if "throttle_pct" in case:
            scenario = replace(scenario, throttle_pct=float(case["throttle_pct"]))
        if "ramp_rpm_s" in case:  # the engine ramps from where it starts, from t = 0, as the scenario goes on
            ramp = EngineStep(0.0, float(case["ramp_to_rpm"]), scenario.throttle_pct, float(case["ramp_rpm_s"]))
            scenario = replace(scenario, engine_steps=(ramp, *scenario.engine_steps))
        result = run_scenario(scenario, seed=seed, record=record, ecu_config=config, unit=unit)
        for k, step in enumerate(result.steps, start=1):
            for check in step.checks:
                row[f"step{k}.{check.name}"] = _flat(check.value)
                row[f"step{k}.{check.name}.pass"] = bool(check.passed)
        for check in result.figures:
            row[check.name] = _flat(check.value)
            row[f"{check.name}.pass"] = bool(check.passed)
        row["passed"] = bool(result.passed)
        if plot:
            from harness.experiments.htmlreport import plot_result

            plot_result(result, Path(plot))
    row["run_s"] = round(time.perf_counter() - t0, 3)
    return row


def run_and_keep(case: dict[str, Any], out: str) -> dict[str, Any]:
    """:func:`run_case`; a failing case once more, recording its frames to ``OUT/failed/case-N.log``
    (the bench is deterministic: the same run).  What a sweep's worker runs, so the re-run is
    spread like the cases (on a remote cluster the log is on the worker's file system)."""
    row = run_case(case)
    if not row["passed"]:
        log = Path(out) / "failed" / f"case-{case['index']}.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        run_case(case, record=str(log))
        row["log"] = str(log)
    return row


def _prepare() -> None:
    """Before the bench is imported: its compiled hot path when built, and asammdf (with pandas,
    0.35 s) only if a case opens an .mf4 (python-can imports it with its log formats otherwise)."""
    from harness.buses import logformats

    logformats.defer_mf4()
    native.activate()


def warm() -> None:
    """Load what a case needs (the bench, and scipy.linalg for the controller's design) into this
    process: a local cluster's workers forked after it start with it loaded, not each importing it."""
    _prepare()
    import scipy.linalg  # noqa: F401

    import emulator.unit  # noqa: F401
    import harness.experiments.faultmatrix
    import harness.experiments.scenarios
    import harness.experiments.verify
    import harness.nodes.params  # noqa: F401


def run_chunk(cases: list[dict[str, Any]], out: str) -> list[dict[str, Any]]:
    """:func:`run_and_keep` for several cases: one task of a sweep's worker (fewer, longer tasks keep
    the scheduler's share of the two cores small)."""
    native.single_threaded_blas()  # a worker of a cluster the bench did not start may have BLAS's default pool
    return [run_and_keep(case, out) for case in cases]
