"""A fault matrix row's scenario file: its ``[fault_case]`` table, checked, made a :class:`FaultCase`.

A row of the fault matrix (``scenarios/fault-*.toml``) is a scenario file with a ``[fault_case]``
table, read into a :class:`~harness.experiments.faultcases.FaultCase`::

    [fault_case]
    row = 9                         # its place in `wgbench faults`
    name = "feedback lost"
    family = "comms"                # electrical | mechanical | comms | host
    dtc = "FEEDBACK_TIMEOUT"        # confirmed (leave it out: none may be, for a host stall)
    reaction = "DRIVE_OPEN"         # NONE | BOOST_LIMIT | DRIVE_OPEN | DEENERGISE
    within = "feedback"             # the bound, by name, or within_s = 0.023 (seconds)
    not_before = "feedback_lost"    # the lower bound, by name, or not_before_s = 0.019
    bound_from = "inject"           # inject | out_of_range (a drift) | tracking (a vacuum loss)
    can_open = true                 # the valve can still open (false: jammed, or a vacuum valve)

Such a file holds 60 % from t = 0 (and may step once at 0.5 s), injects its one fault (``[[faults]]``)
or stalls its one node (``[[stalls]]``) at 0.5 s, and runs ``duration_s``; its ``judge =
"fault_matrix"`` reports the row's checks as figures (1: met), and the file bounds every one of them
``lo = 1.0, hi = 1.0`` -- the checks :func:`~harness.experiments.faultcases.check_names` gives the row,
no more (``latency_s`` may be bounded too), no fewer.  The bounds' names are computed from the ECU's
:class:`~ecu.diagnostics.DiagnosticLimits` (:data:`~harness.experiments.faultcases.WITHIN_S`,
:data:`~harness.experiments.faultcases.NOT_BEFORE_S`: ``electrical`` the sensor debounce plus 10
periods, not before 9 ms; ``feedback`` the feedback timeout plus 3 frames; ...), and ``stall`` from the
row's own stall (not before its length, within two periods of its end: the ECU's watchdog confirms at
its first step after it).  A name keeps a row's bound where the ECU's limits put it; seconds fix it.
A row with a ``dtc`` needs both bounds, one without may give neither.

Errors are one line, ``FILE:LINE: KEY: what is wrong``, as everywhere in
:mod:`harness.experiments.scenario_file`, which calls :func:`fault_case`.
"""

from __future__ import annotations

from typing import Any

from dbc.values import DtcIndex, FaultAction, FaultId, FaultMode
from ecu.monitors import Reaction
from harness.experiments import faultcases as fc
from harness.experiments.faultcases import FaultCase
from harness.experiments.spec import FaultEvent, StallEvent, Step
from harness.experiments.toml_reader import TomlReader

__all__ = ["fault_case"]

# what a fault matrix row's file may say: `wgbench faults` runs the row on the bench's defaults otherwise
_ROW_KEYS = (
    "name", "description", "paper_figure", "actuator", "duration_s", "demand", "faults", "stalls",
    "fault_injection", "judge", "figures", "fault_case",
)  # fmt: skip
_CASE_KEYS = (
    "row", "name", "family", "dtc", "reaction", "within", "within_s", "not_before", "not_before_s", "bound_from",
    "can_open",
)  # fmt: skip


def _case_bound(
    r: TomlReader, t: dict[str, Any], key: str, names: dict[str, float], stall_s: float | None, which: int
) -> float | None:
    """``[fault_case]``'s ``key`` (a name of ``names``, or ``stall``) or ``key_s`` (seconds); None: neither."""
    w = "fault_case."
    given = [k for k in (key, key + "_s") if k in t]
    if len(given) == 2:
        raise r.fail(w + key + "_s", f"give {key} (a bound's name) or {key}_s (seconds), not both")
    if not given:
        return None
    if given[0] == key + "_s":
        return r.number(t, key + "_s", w, 0.0, 3600.0)
    name = r.choice(t, key, w, [*names, fc.STALL_BOUND])
    if name != fc.STALL_BOUND:
        return names[name]
    if stall_s is None:
        raise r.fail(w + key, f"{fc.STALL_BOUND!r} bounds a row that stalls a node ([[stalls]]); this one does not")
    return fc.stall_bounds(stall_s)[which]


def _timeline(r: TomlReader, fields: dict[str, Any]) -> None:
    """One fault injected or one node stalled at the injection time; 60 % held, one step at most then."""
    faults: tuple[FaultEvent, ...] = fields["faults"]
    stalls: tuple[StallEvent, ...] = fields["stalls"]
    at = f"{fc.T_INJECT_S:g} s"
    if len(faults) + len(stalls) != 1:
        what = f"a fault matrix row injects one fault ([[faults]]) or stalls one node ([[stalls]]), at {at}"
        raise r.fail("faults" if faults else "stalls" if stalls else "fault_case", what)
    if faults and (faults[0].t_s != fc.T_INJECT_S or faults[0].action != FaultAction.INJECT):
        raise r.fail("faults[0]", f"a fault matrix row injects its fault at {at}")
    if stalls and stalls[0].t_s != fc.T_INJECT_S:
        raise r.fail("stalls[0].t_s", f"a fault matrix row stalls its node at {at}")
    steps: tuple[Step, ...] = fields["steps"]
    for i, step in enumerate(steps):
        wanted = ("position", 0.0, fc.START_PCT) if i == 0 else ("position", fc.T_INJECT_S, step.demand_pct)
        if i > 1 or (step.mode, step.t_s, step.demand_pct) != wanted:
            holds = f"a fault matrix row holds {fc.START_PCT:g} % from t = 0 (and may step once at {at})"
            raise r.fail(f"demand[{i}]", holds)
        if step.spec is not None:
            raise r.fail(f"demand[{i}].spec", "a fault matrix row judges its checks, not its steps")


def _bounds(r: TomlReader, t: dict[str, Any], dtc: DtcIndex | None, stall_s: float | None) -> dict[str, float]:
    """The row's ``min_s`` and ``bound_s``: both for a row with a DTC, none for one without."""
    w = "fault_case."
    min_s = _case_bound(r, t, "not_before", fc.NOT_BEFORE_S, stall_s, 0)
    bound_s = _case_bound(r, t, "within", fc.WITHIN_S, stall_s, 1)
    if dtc is None:
        if min_s is not None or bound_s is not None:
            key = next(k for k in ("within", "within_s", "not_before", "not_before_s") if k in t)
            raise r.fail(w + key, "a row without a dtc confirms nothing: there is nothing to bound")
        return {}
    if min_s is None or bound_s is None:
        key = "within" if bound_s is None else "not_before"
        raise r.fail(w + key, f"missing (required with a dtc): a bound's name or {key}_s (seconds)")
    if min_s > bound_s:
        key = "not_before" if "not_before" in t else "not_before_s"
        raise r.fail(w + key, f"{min_s:g} s is after within {bound_s:g} s")
    return {"min_s": min_s, "bound_s": bound_s}


def _judged(r: TomlReader, case: FaultCase, judge: str | None, fields: dict[str, Any]) -> None:
    """The file's figures are the row's checks, each bounded to 1 (met); ``latency_s`` may be bounded too."""
    checks = [fc.figure_name(c) for c in fc.check_names(case)]
    figures = {f.name: f for f in fields["figures"]}
    missing = [c for c in checks if c not in figures]
    extra = [n for n in figures if n not in checks and n != "latency_s"]
    loose = [c for c in checks if c in figures and figures[c].lo != 1.0]
    if judge != "fault_matrix":
        what = f"judge = 'fault_matrix' judges it, not {judge!r}"
    elif missing:
        what = f"{missing[0]} is missing"
    elif extra:
        what = f"{extra[0]} is not one of this row's checks"
    elif loose:
        what = f"{loose[0]} needs lo = 1.0"
    else:
        return
    rows = f"a fault matrix row bounds its checks ({', '.join(checks)}; each lo = 1.0, hi = 1.0)"
    raise r.fail("judge" if judge != "fault_matrix" else "figures", f"{rows}: {what}")


def fault_case(r: TomlReader, data: dict[str, Any], fields: dict[str, Any], judge: str | None) -> FaultCase | None:
    """The fault matrix row a file is: its ``[fault_case]`` with the fault or stall, the demand and the
    duration of ``fields`` (the scenario's, as read); None for a file without ``[fault_case]``."""
    if "fault_case" not in data:
        if judge == "fault_matrix":
            raise r.fail("judge", "'fault_matrix' judges a fault matrix row: the file needs a [fault_case]")
        return None
    t, w = r.table(data, "fault_case"), "fault_case."
    r.only(t, w, _CASE_KEYS)
    for key in sorted(set(data) - set(_ROW_KEYS)):
        allowed = ", ".join(k for k in _ROW_KEYS if k != "fault_case")
        raise r.fail(key, f"a fault matrix row cannot set it (it runs on the bench's defaults); it may set {allowed}")
    if not data.get("fault_injection", False):
        raise r.fail("fault_injection", "missing: a fault matrix row runs with fault injection on (= true)")
    row = t.get("row")
    if type(row) is not int or row < 1:
        raise r.fail(w + "row", "missing (required)" if row is None else f"must be a whole number >= 1, got {row!r}")
    _timeline(r, fields)
    faults: tuple[FaultEvent, ...] = fields["faults"]
    stalls: tuple[StallEvent, ...] = fields["stalls"]
    later: tuple[Step, ...] = fields["steps"][1:]
    dtc = r.choice(t, "dtc", w, DtcIndex) if "dtc" in t else None
    case = FaultCase(
        name=r.text(t, "name", w),
        fault=FaultId(faults[0].fault) if faults else FaultId.NONE,
        family=r.choice(t, "family", w, fc.FAMILIES),
        expected=dtc,
        reaction=r.choice(t, "reaction", w, Reaction),
        mode=FaultMode(faults[0].mode) if faults else FaultMode.VALUE,
        param=faults[0].param if faults else stalls[0].duration_s,
        step_to_pct=later[0].demand_pct if later else None,
        can_open=r.flag(t, "can_open", w, True),
        actuator=fields["actuator"],
        bound_from=r.choice(t, "bound_from", w, fc.BOUND_FROM, "inject"),
        run_s=fields["duration_s"] - fc.T_INJECT_S,
        duration_s=faults[0].duration_s if faults else 0.0,
        stall=stalls[0].node if stalls else None,
        row=row,
        **_bounds(r, t, dtc, stalls[0].duration_s if stalls else None),
    )
    _judged(r, case, judge, fields)
    return case
