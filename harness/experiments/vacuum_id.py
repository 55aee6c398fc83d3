"""Identification of the vacuum wastegate's control model, eq. (6)/(7), on the bench, with its fit (eq. 2).

The paper's experiments, played open loop through WG_Demand (OPEN_LOOP mode)
in simulated time, the position as the ECU measures it (sensor voltage
through the unit's calibration):

* f_wg (eq. 6, figs. 3-5): slow duty ramps 0 -> 100 -> 0 % at three
  operating points, one line fitted through all of them, both hysteresis
  branches at once (:func:`ecu.vacuum.fit_static_map`);
* T_wg (eq. 7, fig. 6): a sequence of duty steps, opening and closing, one of
  them to 100 %, at the fig. 17 operating point;
* the fit of eq. (2) on a different step sequence (fig. 7).

``python -m harness.experiments.vacuum_id [seed]`` prints the result.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbc.errors import ConfigError
from ecu import vacuum
from ecu.ident import model_fit
from emulator.unit import Unit
from harness.experiments.ident import LogSignals, log_segments, open_loop_response
from harness.sim import SimBench, run_in_sim_time

Array = vacuum.Array

TS = 0.001  # s, one feedback frame per sample
RAMP_POINTS: tuple[tuple[float, float], ...] = ((2000.0, 20.0), (2400.0, 30.0), (3000.0, 25.0))  # rpm, throttle %
STEP_POINT = (2400.0, 30.0)
DUTY_LSB = 0.5  # Demand_Duty resolution in the DBC

# (hold s, duty %): fig. 6 style, long enough holds for the slow closing phase
IDENT_STEPS: tuple[tuple[float, float], ...] = (
    (2.0, 30.0),
    (2.5, 60.0),
    (2.5, 40.0),
    (2.5, 75.0),
    (2.5, 100.0),
    (2.5, 50.0),
    (2.5, 20.0),
    (2.5, 65.0),
    (2.5, 35.0),
)
VALID_STEPS: tuple[tuple[float, float], ...] = (
    (2.0, 45.0),
    (2.5, 70.0),
    (2.5, 25.0),
    (2.5, 55.0),
    (2.5, 100.0),
    (2.5, 40.0),
    (2.5, 80.0),
    (2.5, 30.0),
)


@dataclass(frozen=True)
class VacuumIdentified:
    """Eq. (6)/(7) parameters and how well they fit (eq. 2), %."""

    fmap: vacuum.StaticMap
    hyst_pct: float  # half-width of the duty hysteresis, duty %
    T_wg: float  # s
    fit_ramps_pct: float  # eq. (6) alone on the ramps
    fit_ident_pct: float  # eq. (7) on the identification steps
    fit_valid_pct: float  # eq. (7) on the validation steps


def to_model(r: VacuumIdentified, source: str = "") -> vacuum.VacuumModel:
    """What a model file keeps of an identification."""
    return vacuum.VacuumModel(
        c1=r.fmap.c1,
        c2=r.fmap.c2,
        hyst_pct=r.hyst_pct,
        T_wg=r.T_wg,
        fit_ramps_pct=r.fit_ramps_pct,
        fit_ident_pct=r.fit_ident_pct,
        fit_valid_pct=r.fit_valid_pct,
        source=source,
    )


def ramp(ramp_s: float, hold_s: float = 1.0) -> tuple[tuple[float, float], ...]:
    """0 -> 100 -> 0 % duty in DBC-resolution steps, ``ramp_s`` each way, after ``hold_s`` at 0 %."""
    n = round(100.0 / DUTY_LSB)
    dwell = ramp_s / n
    up = [(dwell, k * DUTY_LSB) for k in range(1, n + 1)]
    down = [(dwell, (n - k) * DUTY_LSB) for k in range(1, n + 1)]
    return ((hold_s, 0.0), *up, *down)


async def record(bench: SimBench, segments: tuple[tuple[float, float], ...]) -> tuple[Array, Array]:
    """Play ``segments`` (hold s, duty %) open loop; (duty, measured position) per 1 ms feedback frame."""
    t0 = bench.now
    for hold_s, duty in segments:
        bench.open_loop(duty)
        await bench.run_for(hold_s)
    return open_loop_response(bench, t0)


async def _ramp_record(
    seed: int | None, rpm: float, throttle: float, ramp_s: float, unit: Unit | None = None
) -> tuple[Array, Array]:
    async with SimBench(
        actuator="vacuum", seed=seed, unit=unit, engine_rpm=rpm, throttle_pct=throttle, start_pct=0.0
    ) as bench:
        return await record(bench, ramp(ramp_s))


async def _steps_record(seed: int | None, unit: Unit | None = None) -> tuple[tuple[Array, Array], tuple[Array, Array]]:
    rpm, throttle = STEP_POINT
    async with SimBench(
        actuator="vacuum", seed=seed, unit=unit, engine_rpm=rpm, throttle_pct=throttle, start_pct=30.0
    ) as bench:
        ident = await record(bench, IDENT_STEPS)
        valid = await record(bench, VALID_STEPS)
    return ident, valid


def record_ramps(
    seed: int | None = None,
    ramp_s: float = 40.0,
    points: tuple[tuple[float, float], ...] = RAMP_POINTS,
    unit: Unit | None = None,
) -> list[tuple[Array, Array]]:
    """(duty, position) per 1 ms of each ramp experiment, one per operating point."""
    out = []
    for rpm, thr in points:

        async def one(rpm: float = rpm, thr: float = thr) -> tuple[Array, Array]:
            return await _ramp_record(seed, rpm, thr, ramp_s, unit)

        out.append(run_in_sim_time(one))
    return out


def identify(
    seed: int | None = None,
    ramp_s: float = 40.0,
    points: tuple[tuple[float, float], ...] = RAMP_POINTS,
    unit: Unit | None = None,
) -> VacuumIdentified:
    """Identify eq. (6)/(7) on unit ``seed`` (``None``: the nominal unit), or on ``unit``, and validate it
    (eq. 2)."""
    ramps = record_ramps(seed, ramp_s, points, unit)
    ident, valid = run_in_sim_time(lambda: _steps_record(seed, unit))
    return fit(ramps, ident, valid)


def fit(
    ramps: list[tuple[Array, Array]], steps: tuple[Array, Array], valid: tuple[Array, Array] | None = None
) -> VacuumIdentified:
    """Eq. (6) and the hysteresis from duty ramps (up, then down), eq. (7) from ``steps``, each a (duty %,
    position %) record per 1 ms; eq. (2) on ``valid`` steps (0 without)."""
    u_all = np.concatenate([u for u, _ in ramps])
    y_all = np.concatenate([y for _, y in ramps])
    fmap = vacuum.fit_static_map(u_all, y_all)
    halves = []
    for u, y in ramps:
        top = int(np.argmax(u))  # the turn from up to down
        halves.append(vacuum.hysteresis_half_width(u[:top], y[:top], u[top:], y[top:]))
    u_id, y_id = steps
    T_wg = vacuum.fit_time_constant(u_id, y_id, TS, fmap)
    fit_va = 0.0
    if valid is not None:
        u_va, y_va = valid
        fit_va = model_fit(y_va, vacuum.simulate_eq7(u_va, TS, T_wg, fmap, float(y_va[0])))
    return VacuumIdentified(
        fmap,
        float(np.mean(halves)),
        T_wg,
        model_fit(y_all, fmap.f_wg_array(u_all)),
        model_fit(y_id, vacuum.simulate_eq7(u_id, TS, T_wg, fmap, float(y_id[0]))),
        fit_va,
    )


def is_ramp(duty: Array) -> bool:
    """A duty record that sweeps at least half the range up and back in small steps (<= 2 % at a time)."""
    top = int(np.argmax(duty))
    small = bool(np.max(np.abs(np.diff(duty)), initial=0.0) <= 2.0)
    return small and 0 < top < duty.size - 1 and float(duty[top] - min(duty[0], duty[-1])) >= 50.0


def identify_log(
    path: Path | str,
    signals: LogSignals | None = None,
    *,
    dbc: Path | None = None,
    windows: list[tuple[float, float]] | None = None,
) -> VacuumIdentified:
    """Eq. (6)/(7) from a user's log: its segments (``windows``, or the OPEN_LOOP runs of ECU_Status) that
    are duty ramps give the static map and the hysteresis, the first other one T_wg, a second validates."""
    segments = log_segments(path, signals, dbc=dbc, windows=windows)
    ramps = [seg for seg in segments if is_ramp(seg[0])]
    steps = [seg for seg in segments if not is_ramp(seg[0])]
    if not ramps or not steps:
        raise ConfigError(
            f"{path}: a vacuum identification needs a duty ramp up and down (eq. 6: small steps over at least"
            f" half the range) and a run of duty steps (eq. 7); found {len(ramps)} ramp(s), {len(steps)} other"
            " segment(s) (choose them with --window and --valid-window)"
        )
    return fit(ramps, steps[0], steps[1] if len(steps) > 1 else None)


def main(argv: list[str] | None = None) -> int:
    """Print the identified eq. (6)/(7) and its fit."""
    args = sys.argv[1:] if argv is None else argv
    seed = int(args[0]) if args else None
    r = identify(seed)
    m = r.fmap
    points = ", ".join(f"{rpm:.0f} rpm/{thr:.0f} %" for rpm, thr in RAMP_POINTS)
    print(f"vacuum unit {'nominal' if seed is None else seed}: ramps at {points}")
    print(f"f_wg (eq. 6): c1 = {m.c1:.4f} %/%, c2 = {m.c2:.3f} %", end=", ")
    print(f"c_wg,min = {m.c_wg_min:.2f} %, c_wg,max = {m.c_wg_max:.2f} %")
    print(f"duty hysteresis half-width = {r.hyst_pct:.2f} %")
    print(f"T_wg (eq. 7) = {r.T_wg * 1e3:.1f} ms")
    print(
        f"model fit (eq. 2): f_wg on the ramps {r.fit_ramps_pct:.2f} %, eq. (7) identification steps"
        f" {r.fit_ident_pct:.2f} %, validation steps {r.fit_valid_pct:.2f} %"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
