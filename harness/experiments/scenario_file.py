"""Scenario files (TOML): a scenario as data, checked on load, with errors that name file, line and key.

A file says everything a :class:`~harness.experiments.spec.Scenario` is::

    name = "my-sequence"            # default: the file's stem
    description = "..."
    actuator = "electric"           # or "vacuum"; controller = "lambda-pi" and [controller_params] optional
    duration_s = 3.0
    seed = 4                        # the unit drawn (or unit = "my-actuator.toml"; calibration = "my-cal.toml")
    end_stops = "eol"               # how the ECU knows the stops: eol | nominal | autofind | config

    [engine]                        # the operating point at t = 0; [[engine.steps]] change it (ramp_rpm_s)
    speed_rpm = 2400.0
    throttle_pct = 25.0

    [spec]                          # every position step (or spec = {...} on one step; judged = false: none)
    overshoot_pct = 5.0
    settling_s = 0.3
    steady_state_error_pct = 0.5

    [[demand]]                      # position_pct, duty_pct (open loop) or standby = true
    t_s = 0.0
    position_pct = 20.0

    [[faults]]                      # HIL_FaultInject: fault, action, mode, param, duration_s
    t_s = 1.0
    fault = "SENSOR_SHORT_GND"

    [[dtc]]                         # confirmed within_s (and not before not_before_s) after the fault
    dtc = "SENSOR_RANGE_LOW"
    within_s = 0.02

    [[safe_state]]                  # the reaction on the bus within_s, the valve open within open_within_s
    reaction = "DRIVE_OPEN"
    within_s = 0.05

plus ``[[requests]]`` (AUTOFIND, CLEAR_DTC, RESET_STATS at ``t_s``), ``[[stalls]]`` (``node``:
emulator, ecu or vehicle not run by the host for ``duration_s`` from ``t_s``; simulated time only),
``judge`` (a name in :data:`~harness.experiments.figures.JUDGES`) with its ``[[figures]]`` bounds,
``reference`` (a scenario run after this one on the same unit), ``[ecu]`` (fields of
:class:`~ecu.app.EcuConfig`) and ``[[xfail]]`` (rows known to fail).

A row of the fault matrix (``scenarios/fault-*.toml``) adds ``[fault_case]``: the DTC and reaction
expected and the bounds, by name (computed from the ECU's limits) or in seconds; what such a file
may say and how its bounds are named is :func:`harness.experiments.faultfile.fault_case`'s to check.

Every key is checked; an error is one line, ``FILE:LINE: KEY: what is wrong``.  :mod:`tomllib`
gives no positions, so the line is found by reading the text for the key's table and assignment
(:class:`~harness.experiments.toml_reader.Locator`).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

from dbc.errors import ConfigError
from dbc.values import DemandRequest, DtcIndex, FaultAction, FaultId, FaultMode
from ecu.app import EcuConfig
from ecu.monitors import Reaction
from ecu.registry import CONTROLLER_PARAMS, DEFAULT_CONTROLLER
from harness.analysis.metrics import StepSpec
from harness.experiments.faultfile import fault_case
from harness.experiments.figures import JUDGE_FIGURES, JUDGES
from harness.experiments.scenario_list import shipped_files
from harness.experiments.spec import (
    STALL_NODES,
    DtcBound,
    EngineStep,
    FaultEvent,
    FigureBound,
    RequestEvent,
    SafeStateBound,
    Scenario,
    StallEvent,
    Step,
    XFail,
)
from harness.experiments.toml_reader import TomlReader
from harness.nodes import params
from harness.nodes.param_schema import ACTUATORS
from harness.sim import CALIBRATIONS

__all__ = ["load", "shipped_files"]

_TOP_KEYS = {
    "name", "description", "paper_figure", "actuator", "controller", "controller_params", "seed", "unit",
    "calibration", "end_stops", "start_pct", "fault_injection", "duration_s", "engine", "spec", "demand",
    "requests", "faults", "stalls", "dtc", "safe_state", "judge", "figures", "reference", "ecu", "xfail",
    "fault_case",
}  # fmt: skip


def _step_spec(r: TomlReader, value: Any, where: str) -> StepSpec | None:
    if value is False:
        return None
    if not isinstance(value, dict):
        raise r.fail(where.rstrip("."), "must be a table of step limits or false")
    spec = r.build(StepSpec, value, where)
    for name, bound in vars(spec).items():
        if not bound >= 0 or (name == "band_frac" and not 0 < bound < 1):
            allowed = "0 < band_frac < 1" if name == "band_frac" else "0 or more"
            raise r.fail(where + name, f"{bound!r} is out of range (allowed {allowed})")
    return spec


def _demand(r: TomlReader, tables: list[dict[str, Any]]) -> tuple[Step, ...]:
    steps = []
    for i, d in enumerate(tables):
        w = f"demand[{i}]."
        r.only(d, w, ("t_s", "position_pct", "duty_pct", "standby", "judged", "spec"))
        given = [k for k in ("position_pct", "duty_pct", "standby") if k in d]
        if len(given) != 1:
            raise r.fail(w.rstrip("."), "needs exactly one of position_pct, duty_pct (open loop), standby = true")
        t_s = r.number(d, "t_s", w, 0.0)
        spec = _step_spec(r, d["spec"], w + "spec.") if "spec" in d else None
        judged = r.flag(d, "judged", w, True)
        if "spec" in d and d["spec"] is False:
            judged = False
        if given[0] == "position_pct":
            steps.append(Step(t_s, r.number(d, "position_pct", w, 0.0, 100.0), judged=judged, spec=spec))
        elif given[0] == "duty_pct":
            steps.append(Step(t_s, 0.0, mode="open_loop", duty_pct=r.number(d, "duty_pct", w, 0.0, 100.0)))
        else:
            if d["standby"] is not True:
                raise r.fail(w + "standby", "must be true (or leave the key out)")
            steps.append(Step(t_s, 0.0, mode="standby"))
    if not steps:
        raise r.fail("demand", "missing: at least one [[demand]] (the demand at t = 0)")
    return tuple(steps)


def _engine(r: TomlReader, e: dict[str, Any]) -> tuple[float, float, tuple[EngineStep, ...]]:
    r.only(e, "engine.", ("speed_rpm", "throttle_pct", "steps"))
    rpm = r.number(e, "speed_rpm", "engine.", 0.0, 16383.75, 2400.0)
    throttle = r.number(e, "throttle_pct", "engine.", 0.0, 100.0, 25.0)
    out, last = [], throttle
    for i, s in enumerate(r.array(e, "steps", "engine.")):
        w = f"engine.steps[{i}]."
        r.only(s, w, ("t_s", "speed_rpm", "throttle_pct", "ramp_rpm_s"))
        last = r.number(s, "throttle_pct", w, 0.0, 100.0, last)
        speed = r.number(s, "speed_rpm", w, 0.0, 16383.75)
        out.append(EngineStep(r.number(s, "t_s", w, 0.0), speed, last, r.number(s, "ramp_rpm_s", w, 0.0, 65535.0, 0.0)))
    return rpm, throttle, tuple(out)


def _events(r: TomlReader, data: dict[str, Any]) -> tuple[tuple[RequestEvent, ...], tuple[FaultEvent, ...]]:
    requests = []
    for i, q in enumerate(r.array(data, "requests")):
        w = f"requests[{i}]."
        r.only(q, w, ("t_s", "request"))
        request = r.choice(q, "request", w, ("AUTOFIND", "CLEAR_DTC", "RESET_STATS"))
        requests.append(RequestEvent(r.number(q, "t_s", w, 0.0), int(DemandRequest[request])))
    faults = []
    for i, f in enumerate(r.array(data, "faults")):
        w = f"faults[{i}]."
        r.only(f, w, ("t_s", "fault", "action", "mode", "param", "duration_s"))
        action = r.choice(f, "action", w, FaultAction, "INJECT")
        fault = r.choice(f, "fault", w, FaultId, "NONE" if action is FaultAction.CLEAR_ALL else None)
        mode = r.choice(f, "mode", w, FaultMode, "VALUE")
        param = r.number(f, "param", w, -327.68, 327.67, 0.0)
        duration = r.number(f, "duration_s", w, 0.0, 65.535, 0.0)
        faults.append(FaultEvent(r.number(f, "t_s", w, 0.0), int(fault), int(action), int(mode), param, duration))
    return tuple(requests), tuple(faults)


def _stalls(r: TomlReader, data: dict[str, Any]) -> tuple[StallEvent, ...]:
    out = []
    for i, x in enumerate(r.array(data, "stalls")):
        w = f"stalls[{i}]."
        r.only(x, w, ("t_s", "node", "duration_s"))
        node = r.choice(x, "node", w, STALL_NODES)
        out.append(StallEvent(r.number(x, "t_s", w, 0.0), node, r.number(x, "duration_s", w, 0.0, 3600.0)))
    return tuple(out)


def _bounds(
    r: TomlReader, data: dict[str, Any], faults: tuple[FaultEvent, ...]
) -> tuple[tuple[DtcBound, ...], tuple[SafeStateBound, ...]]:
    first_fault = next((f.t_s for f in faults if f.action == FaultAction.INJECT), None)

    def after(table: dict[str, Any], w: str) -> float:
        if "after_s" not in table and first_fault is None:
            raise r.fail(w + "after_s", "missing: no fault to count from (give after_s, scenario time)")
        return r.number(table, "after_s", w, 0.0, math.inf, first_fault)

    dtcs = []
    for i, d in enumerate(r.array(data, "dtc")):
        w = f"dtc[{i}]."
        r.only(d, w, ("dtc", "after_s", "within_s", "not_before_s"))
        dtc = r.choice(d, "dtc", w, DtcIndex)
        hi = r.number(d, "within_s", w, 0.0)
        dtcs.append(DtcBound(int(dtc), after(d, w), r.number(d, "not_before_s", w, 0.0, hi, 0.0), hi))
    safe = []
    for i, s in enumerate(r.array(data, "safe_state")):
        w = f"safe_state[{i}]."
        r.only(s, w, ("reaction", "after_s", "within_s", "open_within_s"))
        reaction = r.choice(s, "reaction", w, ("DRIVE_OPEN", "DEENERGISE", "BOOST_LIMIT"))
        safe.append(
            SafeStateBound(
                int(Reaction[reaction]),
                after(s, w),
                r.number(s, "within_s", w, 0.0),
                r.number(s, "open_within_s", w, 0.0, math.inf, math.inf),
            )
        )
    return tuple(dtcs), tuple(safe)


def _figures(r: TomlReader, data: dict[str, Any], judge: str | None) -> tuple[FigureBound, ...]:
    out = []
    for i, f in enumerate(r.array(data, "figures")):
        w = f"figures[{i}]."
        r.only(f, w, ("name", "unit", "lo", "hi"))
        if judge is None:
            raise r.fail(w.rstrip("."), f"figure bounds need a judge (judge = one of {', '.join(JUDGES)})")
        name = r.choice(f, "name", w, JUDGE_FIGURES[judge])
        lo, hi = r.number(f, "lo", w, default=-math.inf), r.number(f, "hi", w, default=math.inf)
        if lo > hi:
            raise r.fail(w + "hi", f"{hi:g} is below lo {lo:g}")
        out.append(FigureBound(name, r.text(f, "unit", w, ""), lo, hi))
    return tuple(out)


def _xfails(r: TomlReader, data: dict[str, Any]) -> tuple[XFail, ...]:
    out = []
    for i, x in enumerate(r.array(data, "xfail")):
        w = f"xfail[{i}]."
        r.only(x, w, ("figure", "measured", "step", "seeds"))
        step = r.number(x, "step", w, 0, 10_000, 0)
        seeds = x.get("seeds")
        if seeds is not None and not (isinstance(seeds, list) and all(type(s) is int for s in seeds)):
            raise r.fail(w + "seeds", f"must be a list of integers, got {seeds!r}")
        out.append(XFail(r.text(x, "figure", w), r.text(x, "measured", w), int(step), tuple(seeds) if seeds else None))
    return tuple(out)


def _file(r: TomlReader, data: dict[str, Any], key: str, base: Path) -> str | None:
    if key not in data:
        return None
    path = Path(r.text(data, key, ""))
    path = path if path.is_absolute() else base / path
    if not path.is_file():
        raise r.fail(key, f"no such file {path}")
    return str(path)


def _controller(r: TomlReader, data: dict[str, Any], actuator: str) -> tuple[str | None, Any]:
    controller = None
    if "controller" in data:
        controller = r.choice(data, "controller", "", sorted(CONTROLLER_PARAMS))
    cls = CONTROLLER_PARAMS[controller or DEFAULT_CONTROLLER[actuator]]
    if "controller_params" not in data:
        return controller, None
    return controller, r.build(cls, r.table(data, "controller_params"), "controller_params.")


def _ecu(r: TomlReader, data: dict[str, Any]) -> dict[str, Any]:
    table = r.table(data, "ecu")
    hints = params.field_types(EcuConfig)
    own = {"actuator", "controller", "controller_params", "calibration", "autofind_at_start"}
    r.only(table, "ecu.", [f.name for f in dataclasses.fields(EcuConfig) if f.name not in own])
    return {k: r.value(EcuConfig, k, hints[k], v, "ecu." + k) for k, v in table.items()}


def _build(r: TomlReader, data: dict[str, Any], path: Path) -> Scenario:
    r.only(data, "", _TOP_KEYS)
    actuator = r.choice(data, "actuator", "", ACTUATORS, "electric")
    controller, controller_params = _controller(r, data, actuator)
    unit_file, calibration_file = _file(r, data, "unit", path.parent), _file(r, data, "calibration", path.parent)
    if unit_file is not None and params.load_unit(unit_file)[1] != actuator:
        raise r.fail("unit", f"{unit_file} describes a {params.load_unit(unit_file)[1]} unit, not {actuator}")
    bench: dict[str, Any] = {}
    if "end_stops" in data:
        bench["calibration"] = r.choice(data, "end_stops", "", CALIBRATIONS)
    if "start_pct" in data:
        bench["start_pct"] = r.number(data, "start_pct", "", 0.0, 100.0)
    if r.flag(data, "fault_injection", "", False):
        bench["fault_injection"] = True
    seed = data.get("seed")
    if seed is not None and type(seed) is not int:
        raise r.fail("seed", f"must be an integer, got {seed!r}")
    rpm, throttle, engine_steps = _engine(r, r.table(data, "engine"))
    requests, faults = _events(r, data)
    dtc_bounds, safe_bounds = _bounds(r, data, faults)
    judge = r.choice(data, "judge", "", sorted(JUDGES)) if "judge" in data else None
    reference = r.text(data, "reference", "") if "reference" in data else None
    if reference is not None and reference.endswith(".toml") and not Path(reference).is_absolute():
        reference = str(path.parent / reference)
    spec = _step_spec(r, data["spec"], "spec.") if "spec" in data else None
    fields = dict(
        name=r.text(data, "name", "", path.stem),
        description=r.text(data, "description", "", ""),
        steps=_demand(r, r.array(data, "demand")),
        duration_s=r.number(data, "duration_s", "", 0.0, 3600.0),
        actuator=actuator,
        controller=controller,
        controller_params=controller_params,
        engine_rpm=rpm,
        throttle_pct=throttle,
        spec=spec,
        paper_figure=r.text(data, "paper_figure", "", ""),
        engine_steps=engine_steps,
        ecu=_ecu(r, data),
        bench=bench,
        xfail=_xfails(r, data),
        figures=_figures(r, data, judge),
        judge=JUDGES[judge] if judge is not None else None,
        reference=reference,
        faults=faults,
        requests=requests,
        dtc_bounds=dtc_bounds,
        safe_bounds=safe_bounds,
        seed=seed,
        unit_file=unit_file,
        calibration_file=calibration_file,
        source=str(path),
        stalls=_stalls(r, data),
    )
    fields["fault_case"] = fault_case(r, data, fields, judge)
    try:
        return Scenario(**fields)
    except ConfigError as err:  # the scenario's own checks: steps in order, a spec that can fail, ...
        message = str(err).split(": ", 1)[-1]
        words = (("expected failure", "xfail"), ("duration", "duration_s"), ("step", "demand"), ("judge", "figures"))
        key = next((k for word, k in words if word in message), "spec")
        raise r.fail(key, message) from None


def load(path: Path | str) -> Scenario:
    """The scenario in the file ``path``; a :class:`~dbc.errors.ConfigError` (one line) if it is not one."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{path}: cannot read: {err.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not UTF-8 text") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None
    return _build(TomlReader(str(path), text), data, path)
