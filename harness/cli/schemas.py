"""The JSON Schemas (draft 2020-12) of the ``--json`` documents, one per command; docs/json.md explains them.

``wgbench schema COMMAND`` prints one.  Each document is an object with
``schema`` = ``wgbench.<command>`` and ``schema_version`` = 1 and the keys
listed as required here (more may be added within a version).
"""

from __future__ import annotations

from typing import Any

NUM: dict[str, Any] = {"type": "number"}
NUM_OR_NULL: dict[str, Any] = {"type": ["number", "null"]}  # null: not finite (never reached, unbounded)
INT: dict[str, Any] = {"type": "integer"}
STR: dict[str, Any] = {"type": "string"}
STR_OR_NULL: dict[str, Any] = {"type": ["string", "null"]}
BOOL: dict[str, Any] = {"type": "boolean"}
COUNTS: dict[str, Any] = {"type": "object", "additionalProperties": INT}


def obj(properties: dict[str, Any], *, optional: tuple[str, ...] = ()) -> dict[str, Any]:
    """An object with every property of ``properties`` required but ``optional``."""
    return {
        "type": "object",
        "properties": properties,
        "required": [k for k in properties if k not in optional],
    }


def array(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items}


def envelope(command: str, properties: dict[str, Any]) -> dict[str, Any]:
    """A command's document: the shared head, then its own keys."""
    schema = obj({"schema": {"const": f"wgbench.{command}"}, "schema_version": {"const": 1}, **properties})
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "$id": f"wgbench.{command}/1", **schema}


CHECK = obj(
    {
        "name": STR,
        "value": NUM_OR_NULL,
        "unit": STR,
        "lo": NUM_OR_NULL,
        "hi": NUM_OR_NULL,
        "verdict": {"enum": ["PASS", "FAIL", "XFAIL", "XPASS"]},
        "xfail": STR,
    }
)
STEP = obj(
    {
        "t_s": NUM,
        "start_pct": NUM,
        "end_pct": NUM,
        "rise_time_s": NUM_OR_NULL,
        "overshoot_pct": NUM_OR_NULL,
        "settling_time_s": NUM_OR_NULL,
        "steady_state_error_pct": NUM_OR_NULL,
        "first_reach_s": NUM_OR_NULL,
        "iae": NUM_OR_NULL,
        "checks": array(CHECK),
    }
)
RUN = envelope(
    "run",
    {
        "scenario": obj({"name": STR, "description": STR, "actuator": STR, "paper_figure": STR}),
        "seed": {"type": ["integer", "null"]},
        "passed": BOOL,
        "verdicts": obj({"PASS": INT, "FAIL": INT, "XFAIL": INT, "XPASS": INT}),
        "spec": {
            "oneOf": [
                {"type": "null"},
                obj(
                    {
                        "overshoot_pct": NUM,
                        "settling_s": NUM,
                        "band_frac": NUM,
                        "steady_state_error_pct": NUM,
                        "first_reach_s": NUM_OR_NULL,
                    }
                ),
            ]
        },
        "steps": array(STEP),
        "figures": array(CHECK),
        "log": STR_OR_NULL,
        "plot": STR_OR_NULL,
    },
)
FAULT_CASE = obj(
    {
        "name": STR,
        "family": {"enum": ["electrical", "mechanical", "comms"]},
        "actuator": STR,
        "fault": STR,
        "expected_dtc": STR_OR_NULL,
        "reaction": STR,
        "injected_s": NUM_OR_NULL,
        "detected_ms": NUM_OR_NULL,
        "safe_ms": NUM_OR_NULL,
        "open_ms": NUM_OR_NULL,
        "latency_ms": NUM_OR_NULL,
        "min_ms": NUM,
        "bound_ms": NUM,
        "checks": {"type": "object", "additionalProperties": BOOL},
        "passed": BOOL,
    }
)
FAULTS = envelope(
    "faults",
    {"seed": INT, "passed": BOOL, "cases": array(FAULT_CASE), "summary": obj({"cases": INT, "passed": INT})},
)
_MODEL_KEYS = ("K_motor", "T_motor", "L_motor", "u0_pct", "friction_coulomb_pct")
IDENTIFY = envelope(
    "identify",
    {
        "source": obj({"kind": {"enum": ["bench", "log"]}}),
        "model": obj(dict.fromkeys(_MODEL_KEYS, NUM)),
        "std": obj({"K_motor": NUM, "T_motor": NUM, "L_motor": NUM, "friction_coulomb_pct": NUM}),
        "fit": obj({"ident_pct": NUM, "valid_pct": NUM_OR_NULL}),
        "samples": INT,
        "model_file": STR_OR_NULL,
    },
)
FUZZ_PART = obj(
    {
        "frames": INT,
        "ticks": INT,
        "kinds": COUNTS,
        "accepted": INT,
        "rejected": INT,
        "exceptions": INT,
        "first_exception": STR_OR_NULL,
        "foreign": INT,
        "first_foreign": STR_OR_NULL,
    }
)
FUZZ = envelope(
    "fuzz",
    {
        "seed": INT,
        "passed": BOOL,
        "robustness": FUZZ_PART,
        "integrity": FUZZ_PART,
        "wire": obj(
            {
                "datagrams": INT,
                "kinds": COUNTS,
                "frames": INT,
                "refused": INT,
                "fd_dropped": INT,
                "ill_typed_frames": INT,
                "messages": INT,
                "node_counted": COUNTS,
                "not_recorded": INT,
                "exceptions": INT,
                "first_exception": STR_OR_NULL,
            }
        ),
    },
)
BUSLOAD = envelope(
    "busload",
    {
        "bitrate": INT,
        "nominal_pct": NUM,
        "worst_pct": NUM,
        "frames_per_s": NUM,
        "messages": array(
            obj(
                {
                    "name": STR,
                    "frame_id": INT,
                    "length": INT,
                    "cycle_s": NUM_OR_NULL,
                    "nominal_bps": NUM,
                    "worst_bps": NUM,
                }
            )
        ),
    },
)
_LOOP = obj({"ticks": NUM, "p50_ms": NUM, "p99_ms": NUM, "max_ms": NUM, "late_pct": NUM})
_PROCESS = obj({"loop": _LOOP, "cpu_pct": NUM})
_LATENCY = obj({"p50_ms": NUM_OR_NULL, "p99_ms": NUM_OR_NULL, "max_ms": NUM_OR_NULL, "pairs": INT})
PERF = envelope(
    "perf",
    {
        "mode": {"enum": ["sim", "realtime", "floor", "peer", "startup"]},
        # mode sim
        "sim": {
            "oneOf": [
                {"type": "null"},
                obj(
                    {
                        "seconds": NUM,
                        "interface": STR,
                        "hot_path": STR,
                        "frames_per_run": INT,
                        "wall_s": array(NUM),
                        "best_wall_s": NUM,
                        "median_wall_s": NUM,
                        "realtime_factor_best": NUM,
                        "realtime_factor_median": NUM,
                        "us_per_period_best": NUM,
                    }
                ),
            ]
        },
        # mode realtime: one entry per run
        "realtime": {
            "oneOf": [
                {"type": "null"},
                array(
                    obj(
                        {
                            "seconds": NUM,
                            "bus": STR,
                            "processes": {"type": "object", "additionalProperties": _PROCESS},
                            "cpu_pct_self": NUM,
                            "frames_lost": NUM,
                            "cmd_to_feedback": _LATENCY,
                            "feedback_to_command": _LATENCY,
                            "steal_s": NUM_OR_NULL,
                            "load": NUM_OR_NULL,
                        }
                    )
                ),
            ]
        },
        # mode floor: per stage
        "floor": {
            "oneOf": [
                {"type": "null"},
                {
                    "type": "object",
                    "additionalProperties": obj({"cpu_pct": NUM, "ticks": INT, "sent": INT, "polled_own_echoes": INT}),
                },
            ]
        },
        # mode peer: the bench beside python-control's bare loop (harness.perf.peer)
        "peer": {
            "oneOf": [
                {"type": "null"},
                obj(
                    {
                        "seconds": NUM,
                        "bench_wall_s": array(NUM),
                        "peer_wall_s": array(NUM),
                        "bench_realtime_factor_best": NUM,
                        "peer_realtime_factor_best": NUM,
                        "ratio": NUM,
                        "peer_final_position_pct": NUM,
                    }
                ),
            ]
        },
        # mode startup: best wall time of each command (harness.perf.startup)
        "startup": {
            "oneOf": [
                {"type": "null"},
                obj(
                    {
                        "repeat": INT,
                        "interpreter_s": NUM,
                        "commands_s": {"type": "object", "additionalProperties": NUM},
                        "slowest": STR,
                        "slowest_s": NUM,
                    }
                ),
            ]
        },
    },
)

REPORT = envelope("report", {"report": STR, "runs": array({k: v for k, v in RUN.items() if k[0] != "$"})})

SCHEMAS: dict[str, dict[str, Any]] = {
    "run": RUN,
    "report": REPORT,
    "faults": FAULTS,
    "identify": IDENTIFY,
    "fuzz": FUZZ,
    "busload": BUSLOAD,
    "perf": PERF,
}
