"""``wgbench sweep SPEC.toml``: many simulated-time runs, one row each, on Dask or in this process.

A spec file declares factors and their levels or distributions and one
seed; :func:`cases` expands it into cases -- a full grid, a Latin hypercube
(``scipy.stats.qmc``) or Monte Carlo with ``cases`` draws -- each with its own
seed derived from the spec's (so a case is the same whatever runs it, and in
whatever order).  Each case is one bench run (:func:`harness.experiments.
sweepcase.run_case`).  :func:`run` gives them to a Dask ``LocalCluster``
(one single-threaded worker process per core, bound to 127.0.0.1), to an
existing cluster (``scheduler="tcp://HOST:PORT"``) or, with one worker, runs
them here without Dask; rows are kept in case order, so the table is the
same row for row whatever the number of workers.

Finished rows are appended to ``OUT/cases.jsonl`` as they come: Ctrl-C
stops the sweep cleanly with them kept, and ``resume=True`` continues it.
A failing case runs once more, recording its frames (``OUT/failed/case-N.log``,
the bench is deterministic: the same run), and the summary prints the one
command that re-runs exactly that case with a plot.

The spec (TOML)::

    seed = 0
    method = "grid"                     # "grid", "lhs" or "monte-carlo" (with cases = N)
    calibration = "my-cal.toml"         # optional: the ECU's calibration (default: its own)
    unit = "my-unit.toml"               # optional: the base unit (default: the nominal one)
    spread = "my-spread.toml"           # optional: the population's [spread] (default: verify's)
    population_seed = 0

    [factors]
    scenario = ["fig14", "fig15"]       # catalogue scenarios -- or fault = "all" / a list of fault cases
    population = 50                     # units 0..49 drawn from the spread -- or unit_seed = [1, 2, 3]
    engine_rpm = [2400.0, 3000.0]       # operating point (also throttle_pct)
    ramp_to_rpm = 3600.0                # and a ramp from t = 0 to there, at ramp_rpm_s (both or none)
    ramp_rpm_s = [500.0, 2000.0]
    calibration = ["a.toml", "b.toml"]  # calibration candidates
    "electric.K_motor" = {uniform = [14.0, 26.0], levels = 3}   # any unit-file key; {scale = [lo, hi]}
                                        # multiplies the base unit's value; levels: grid points
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import signal
import threading
import tomllib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from dbc.errors import ConfigError
from harness.experiments.sweepcase import run_and_keep
from harness.experiments.sweepdask import CHUNK_MAX as CHUNK_MAX
from harness.experiments.sweepdask import CHUNKS_PER_WORKER as CHUNKS_PER_WORKER
from harness.experiments.sweepdask import chunk_sizes as chunk_sizes
from harness.experiments.sweepdask import dask_client, run_dask
from harness.experiments.sweepdask import local_cluster_config as local_cluster_config
from harness.experiments.sweepdask import local_start_method as local_start_method

METHODS = ("grid", "lhs", "monte-carlo")
# the operating point of a scenario case: where the engine starts, and a ramp it runs from t = 0
OPERATING = ("engine_rpm", "throttle_pct", "ramp_to_rpm", "ramp_rpm_s")
PLAIN = ("scenario", "fault", *OPERATING, "calibration", "unit_seed")
TOP = {"seed", "method", "cases", "calibration", "unit", "spread", "population_seed", "factors"}


@dataclass(frozen=True)
class Factor:
    """One factor: discrete ``levels``, or a uniform range (``lo``, ``hi``; ``scale``: relative to the unit)."""

    name: str
    levels: tuple[Any, ...] = ()
    lo: float = math.nan
    hi: float = math.nan
    scale: bool = False
    grid_levels: int = 0  # grid points of a range

    def grid(self, base: float) -> tuple[Any, ...]:
        if self.levels:
            return self.levels
        if self.grid_levels < 1:
            raise ConfigError(f"factor {self.name!r}: a grid needs levels = N for a range")
        n = self.grid_levels
        vals = [self.lo + (self.hi - self.lo) * i / (n - 1) if n > 1 else 0.5 * (self.lo + self.hi) for i in range(n)]
        return tuple(round(v * base if self.scale else v, 12) for v in vals)

    def at(self, q: float, base: float) -> Any:
        """The value at quantile ``q`` in [0, 1)."""
        if self.levels:
            return self.levels[min(int(q * len(self.levels)), len(self.levels) - 1)]
        v = self.lo + (self.hi - self.lo) * q
        return v * base if self.scale else v


@dataclass(frozen=True)
class SweepSpec:
    """A parsed spec file."""

    path: str
    seed: int = 0
    method: str = "grid"
    n_cases: int = 0
    factors: tuple[Factor, ...] = ()
    base: dict[str, Any] = field(default_factory=dict)  # unit, calibration, spread, population_seed

    @property
    def digest(self) -> str:
        """What identifies the spec's cases (a resumed sweep must be the same sweep)."""
        return hashlib.sha256(Path(self.path).read_bytes()).hexdigest()[:16]


def _fail(path: Path | str, key: str, what: str) -> ConfigError:
    return ConfigError(f"{path}: {key}: {what}")


def _factor(path: Path, name: str, value: Any, known_units: set[str]) -> Factor:
    if name not in (*PLAIN, "population") and name not in known_units:
        raise _fail(path, f"factors.{name}", "unknown factor; use scenario, fault, population, unit_seed, engine_rpm, "
                    "throttle_pct, ramp_to_rpm, ramp_rpm_s, calibration or a unit-file key such as "
                    "electric.K_motor")  # fmt: skip
    if name == "population":
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise _fail(path, "factors.population", f"must be a number of units >= 1, got {value!r}")
        return Factor(name, tuple(range(value)))
    if name == "fault" and value == "all":
        from harness.experiments.faultmatrix import CASES

        return Factor(name, tuple(c.name for c in CASES))
    if isinstance(value, str | int | float) and not isinstance(value, bool):
        value = [value]
    if isinstance(value, list):
        if not value:
            raise _fail(path, f"factors.{name}", "needs at least one level")
        numeric = name not in ("scenario", "fault", "calibration")
        for v in value:
            if numeric != (isinstance(v, int | float) and not isinstance(v, bool)):
                raise _fail(path, f"factors.{name}", f"level {v!r} must be {'a number' if numeric else 'a string'}")
        if name == "fault":
            from harness.experiments.faultmatrix import CASES

            names = [c.name for c in CASES]
            unknown = [v for v in value if v not in names]
            if unknown:
                raise _fail(path, "factors.fault", f"{unknown[0]!r} is not a fault matrix case ({', '.join(names)})")
        return Factor(name, tuple(value))
    if isinstance(value, dict) and name in known_units | set(OPERATING):
        kinds = [k for k in ("uniform", "scale") if k in value]
        extra = set(value) - {"uniform", "scale", "levels"}
        rng = value.get(kinds[0]) if len(kinds) == 1 else None
        ok = isinstance(rng, list) and len(rng) == 2 and all(isinstance(v, int | float) for v in rng)
        if extra or not ok or (kinds == ["scale"] and name not in known_units):
            raise _fail(path, f"factors.{name}", "a range is {uniform = [lo, hi]} or {scale = [lo, hi]}, levels = N")
        lo, hi = float(rng[0]), float(rng[1])  # type: ignore[index]
        levels = value.get("levels", 0)
        if not isinstance(levels, int) or levels < 0 or not lo <= hi:
            raise _fail(path, f"factors.{name}", "needs lo <= hi and levels a whole number")
        return Factor(name, (), lo, hi, kinds == ["scale"], levels)
    raise _fail(path, f"factors.{name}", f"levels are a list or a range table, got {value!r}")


def _check_operating(path: Path, f: Factor) -> None:
    """An operating-point factor's levels or range within what the engine and HIL_EngineCmd take."""
    from emulator.engine import EngineParams

    rpm = EngineParams().max_rpm
    top = {"engine_rpm": rpm, "ramp_to_rpm": rpm, "throttle_pct": 100.0, "ramp_rpm_s": 65535.0}  # rpm/s: HIL_EngineCmd
    if f.name in top:
        values = [float(v) for v in f.levels] if f.levels else [f.lo, f.hi]
        if not all(0.0 <= v <= top[f.name] for v in values):
            raise _fail(path, f"factors.{f.name}", f"levels must be within 0..{top[f.name]:g}, got {values}")


def load_spec(path: Path | str) -> SweepSpec:
    """A spec file, every key checked (one line naming the file and the key on an error)."""
    from emulator.unit import draw_unit
    from harness.experiments.sweepcase import unit_keys

    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as err:
        raise ConfigError(f"{path}: cannot read: {err.strerror}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not TOML: {err}") from None
    for key in sorted(set(data) - TOP):
        raise _fail(path, key, f"unknown key; a spec knows {', '.join(sorted(TOP))}")
    method = data.get("method", "grid")
    if method not in METHODS:
        raise _fail(path, "method", f"{method!r} is not one of {', '.join(METHODS)}")
    seed, n = data.get("seed", 0), data.get("cases", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or not isinstance(n, int) or n < 0:
        raise _fail(path, "seed" if not isinstance(seed, int) else "cases", "must be a whole number")
    if method != "grid" and n < 1:
        raise _fail(path, "cases", f"{method} needs cases = N (>= 1)")
    raw = data.get("factors", {})
    if not isinstance(raw, dict) or not raw:
        raise _fail(path, "factors", "needs a [factors] table with at least one factor")
    known = unit_keys(draw_unit(None))
    factors = tuple(_factor(path, name, value, known) for name, value in raw.items())
    names = {f.name for f in factors}
    if ("scenario" in names) == ("fault" in names):
        raise _fail(path, "factors", "needs exactly one of scenario or fault")
    for f in factors:
        _check_operating(path, f)
    if "fault" in names and names & set(OPERATING):
        raise _fail(path, "factors", "the operating point (engine_rpm, throttle_pct, ramps) is a scenario's")
    if ("ramp_rpm_s" in names) != ("ramp_to_rpm" in names):
        raise _fail(path, "factors", "a ramp needs both ramp_to_rpm (where to) and ramp_rpm_s (how fast)")
    if {"population", "unit_seed"} <= names:
        raise _fail(path, "factors", "population and unit_seed both choose the unit: give one")
    base: dict[str, Any] = {}
    for key in ("calibration", "unit", "spread"):
        if key in data:
            if not isinstance(data[key], str):
                raise _fail(path, key, "must be a file name")
            base[key] = str((path.parent / data[key]).resolve()) if not Path(data[key]).is_absolute() else data[key]
    base["population_seed"] = int(data.get("population_seed", 0))
    for f in factors:  # calibration candidates: relative to the spec, like the base files
        if f.name == "calibration":
            levels = tuple(str((path.parent / v).resolve()) if not Path(v).is_absolute() else v for v in f.levels)
            factors = tuple(Factor(f.name, levels) if g is f else g for g in factors)
    return SweepSpec(str(path), seed, method, n, factors, base)


def case_seed(seed: int, index: int) -> int:
    """Case ``index``'s seed, from the spec's seed alone."""
    return int.from_bytes(hashlib.sha256(f"sweep-{seed}-{index}".encode()).digest()[:4], "little") % 2**31


def _base_value(name: str, unit_file: str | None) -> float:
    """What ``{scale = [lo, hi]}`` multiplies: the value of unit-file key ``name`` in the spec's base unit."""
    from emulator.unit import draw_unit
    from harness.nodes.params import load_unit

    unit = load_unit(unit_file)[0] if unit_file else draw_unit(None)
    section, _, key = name.partition(".")
    return float(getattr(getattr(unit, section), key) if key else getattr(unit, name))


def cases(spec: SweepSpec) -> list[dict[str, Any]]:
    """Every case of the spec, in order: the factors, ``index``, ``seed`` and the spec's base (``_spec``)."""
    names = [f.name for f in spec.factors]
    bases = [_base_value(f.name, spec.base.get("unit")) if f.scale else 1.0 for f in spec.factors]
    if spec.method == "grid":
        combos: Iterable[tuple[Any, ...]] = itertools.product(
            *(f.grid(b) for f, b in zip(spec.factors, bases, strict=True))
        )
    else:
        import numpy as np

        d = len(spec.factors)
        if spec.method == "lhs":
            from scipy.stats import qmc

            q = qmc.LatinHypercube(d=d, seed=spec.seed).random(spec.n_cases)
        else:
            q = np.random.default_rng(spec.seed).random((spec.n_cases, d))
        combos = (tuple(f.at(float(x), b) for f, b, x in zip(spec.factors, bases, row, strict=True)) for row in q)
    out = []
    for i, combo in enumerate(combos):
        case: dict[str, Any] = {"index": i, "seed": case_seed(spec.seed, i), **dict(zip(names, combo, strict=True))}
        case["_spec"] = spec.base
        out.append(case)
    return out


def run_local(todo: list[dict[str, Any]], out: Path, done: Callable[[dict[str, Any]], None]) -> None:
    """Here, one after the other; Ctrl-C stops after the running case (a second one at once)."""
    stop: list[int] = []
    previous = None

    def on_sigint(signum: int, frame: FrameType | None) -> None:
        if stop:
            raise KeyboardInterrupt
        stop.append(signum)

    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        for case in todo:
            done(run_and_keep(case, str(out)))
            if stop:
                raise KeyboardInterrupt
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def run(
    spec: SweepSpec,
    out: Path,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    resume: bool = False,
    progress: Callable[[int], None] | None = None,
    client: Any = None,
) -> list[dict[str, Any]]:
    """Run the spec's cases (those not yet in ``out`` with ``resume``); every row, in case order.

    On ``client`` (from :func:`dask_client`) when given, else on what ``workers`` and ``scheduler`` say.

    KeyboardInterrupt propagates after the finished rows are safe in ``OUT/cases.jsonl``.
    """
    all_cases = cases(spec)
    out.mkdir(parents=True, exist_ok=True)
    journal = out / "cases.jsonl"
    rows: dict[int, dict[str, Any]] = {}
    if journal.exists():
        if not resume:
            raise ConfigError(f"{journal} exists: --resume continues that sweep, or choose another --out")
        lines = journal.read_text().splitlines()
        head = json.loads(lines[0]) if lines else {}
        if head.get("spec") != spec.digest:
            raise ConfigError(f"{journal} is from another spec (or the spec changed): choose another --out")
        for line in lines[1:]:
            with_index = json.loads(line)
            rows[int(with_index["index"])] = with_index
    else:
        journal.write_text(json.dumps({"spec": spec.digest, "cases": len(all_cases)}) + "\n")
    if progress and rows:
        progress(len(rows))
    todo = [c for c in all_cases if c["index"] not in rows]
    with journal.open("a") as sink:

        def done(row: dict[str, Any]) -> None:
            rows[int(row["index"])] = row
            sink.write(json.dumps(row) + "\n")
            sink.flush()
            if progress:
                progress(1)

        if client is not None:
            run_dask(todo, out, done, client)
        elif workers <= 1 and scheduler is None:
            run_local(todo, out, done)
        else:
            with dask_client(workers, scheduler) as own:
                run_dask(todo, out, done, own)
    return [rows[i] for i in sorted(rows)]
