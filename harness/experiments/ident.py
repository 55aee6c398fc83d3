"""Identification of eq. (1) from square PWM pulses, and its model fit by eq. (2).

The paper identifies K_motor and T_motor by feeding square pulses (a step is
useless on an integrating plant) and validates on other data with the
normalised fit of eq. (2) (fig. 1: 89.88 %).  Here the pulses are played
through the bench like any other demand (WG_Demand in OPEN_LOOP mode), the
position is what the ECU would see (WG_Feedback voltage through the unit's
calibration), and the model is simulated by the same ZOH discretisation the
controller uses (eq. 5).  K and T come from ``scipy.optimize.least_squares``
on the identification pulses, the dead time from a grid over whole samples:
:func:`ecu.ident.fit_model`, the fit the ECU's own plant learning runs
(:mod:`ecu.plantlearn`).

Eq. (1) says 50 % PWM is no torque; a unit with a return spring is not
balanced at 50 %: left at 50 % it drifts to its open stop.  So, as on a
rig, the pulses are played around the duty that holds the valve (read off
a short closed-loop hold at mid travel), and the fit also estimates the
input offset ``u0`` (the PWM deviation that balances spring and exhaust
force) and reports it.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np

from dbc.codec import DBC_PATH
from dbc.errors import ConfigError
from ecu.ident import fit_model  # simulate: the linear eq. (1), for the tests
from ecu.model import Array
from ecu.plantlearn import PULSES
from emulator.unit import Unit
from harness.buses.logformats import mf4_ready
from harness.nodes.params import Model
from harness.sim import SimBench, run_in_sim_time

TS = 0.001

# (duration s, duty deviation %): pulses of both signs around the holding duty, as in fig. 1
IDENT_PULSES = PULSES  # the ECU's own plant learning plays the same (ecu.plantlearn)
VALID_PULSES: tuple[tuple[float, float], ...] = (
    (0.20, 0.0), (0.05, -15.0), (0.10, 0.0), (0.05, 15.0), (0.20, 0.0), (0.10, 9.0), (0.15, 0.0),
    (0.10, -9.0), (0.20, 0.0), (0.03, 30.0), (0.20, 0.0), (0.03, -30.0), (0.20, 0.0),
)  # fmt: skip


# the result of an identification (also what a model file holds)
Identified = Model


async def holding_duty(bench: SimBench, position_pct: float = 50.0) -> float:
    """The duty % that holds the valve at ``position_pct`` (closed loop, read off the commands)."""
    bench.demand(position_pct)
    await bench.run_for(0.6)
    t, duty = bench.trace.signal("Command_Duty")
    return float(np.mean(duty[t >= bench.now - 0.2]))


async def record_pulses(
    bench: SimBench, pulses: tuple[tuple[float, float], ...], hold_pct: float
) -> tuple[Array, Array]:
    """Play ``pulses`` open loop around ``hold_pct``; (duty, measured position) per 1 ms feedback frame."""
    t0 = bench.now
    for duration, deviation in pulses:
        bench.open_loop(round(2.0 * (hold_pct + deviation)) / 2.0)  # Demand_Duty has 0.5 % steps
        await bench.run_for(duration)
    return open_loop_response(bench, t0)


def open_loop_response(bench: SimBench, t0: float) -> tuple[Array, Array]:
    """(duty, measured position) per 1 ms feedback frame since an open-loop run began at ``t0``."""
    t_fb, volts = bench.trace.signal("Feedback_SensorVoltage")
    t_cmd, duty_cmd = bench.trace.signal("Command_Duty")
    keep = t_fb >= t0 + 0.05  # the ECU has switched to open loop
    cal = bench.ecu.app.calibration
    pos = np.array([cal.position(v) for v in volts[keep]])
    # the duty commanded at (or just before) each feedback sample
    idx = np.searchsorted(t_cmd, t_fb[keep], side="right") - 1
    return duty_cmd[np.clip(idx, 0, duty_cmd.size - 1)], pos


def identify(
    seed: int | None = 1,
    engine_rpm: float = 0.0,
    throttle_pct: float = 0.0,
    *,
    unit: Unit | None = None,
    record: Path | str | None = None,
) -> Model:
    """Identify eq. (1) on unit ``seed`` (or ``unit``) and validate it on other pulses (eq. 2).

    By default with the engine off, as on an actuator test rig: the exhaust
    force depends on position and load, a bias eq. (1) has no term for.  The
    fit includes the Coulomb friction of the gear train, which otherwise
    takes a fixed share of every pulse and shows as a low gain.  ``record``
    writes every frame to a log that :func:`identify_log` reads back.
    """

    async def main() -> tuple[tuple[Array, Array], tuple[Array, Array]]:
        async with SimBench(
            seed=seed, unit=unit, start_pct=50.0, engine_rpm=engine_rpm, throttle_pct=throttle_pct, record=record
        ) as bench:
            hold = await holding_duty(bench)
            ident = await record_pulses(bench, IDENT_PULSES, hold)
            await holding_duty(bench)  # back to mid travel, same operating point
            valid = await record_pulses(bench, VALID_PULSES, hold)
            return ident, valid

    (d_id, y_id), (d_va, y_va) = run_in_sim_time(main)
    source = "bench, unit file" if unit is not None else f"bench, unit {seed}"
    return fit_model(d_id, y_id, source=f"{source}, open-loop square pulses, engine off", valid=(d_va, y_va))


# --- a user's own log -----------------------------------------------------------------------
OPEN_LOOP_MODE = 5  # ECU_Status.Status_Mode OPEN_LOOP
MIN_SEGMENT_S = 0.3


@dataclass(frozen=True)
class LogSignals:
    """Which signals of a log are the command and the position, and how they scale.

    The position is either a signal in % (``position``, 100 = closed; times
    ``position_scale`` plus ``position_offset``) or a sensor voltage
    (``voltage``) mapped by the stop voltages ``v_closed``/``v_open``.
    """

    command: str = "WG_Command.Command_Duty"
    position: str | None = None
    voltage: str | None = "WG_Feedback.Feedback_SensorVoltage"
    v_closed: float = 0.5
    v_open: float = 4.5
    command_scale: float = 1.0
    command_offset: float = 0.0
    position_scale: float = 1.0
    position_offset: float = 0.0
    mode: str | None = "ECU_Status.Status_Mode"  # segments: where it is OPEN_LOOP (None or absent: the window)


def _read_log(
    path: Path, dbc: Path | None, wanted: set[str], optional: str | None = None
) -> dict[str, tuple[list[float], list[float]]]:
    """(timestamps, values) of the ``Message.Signal`` names in ``wanted``, decoded from a python-can log."""
    try:
        db = cantools.database.load_file(str(dbc or DBC_PATH))
    except (OSError, cantools.database.UnsupportedDatabaseFormatError) as err:
        raise ConfigError(f"{dbc}: cannot load the DBC: {err}") from None
    if not isinstance(db, cantools.database.can.Database):
        raise ConfigError(f"{dbc}: not a CAN database")
    by_id: dict[int, tuple[Any, list[tuple[str, str]]]] = {}
    for name in wanted:
        msg_name, _, sig = name.partition(".")
        try:
            msg = db.get_message_by_name(msg_name)
        except KeyError:
            raise ConfigError(
                f"{path}: no message {msg_name!r} in the DBC (signals are named Message.Signal)"
            ) from None
        if sig not in [s.name for s in msg.signals]:
            raise ConfigError(f"{path}: message {msg_name} has no signal {sig!r}")
        by_id.setdefault(msg.frame_id, (msg, []))[1].append((name, sig))
    out: dict[str, tuple[list[float], list[float]]] = {n: ([], []) for n in wanted}
    mf4_ready(path)
    try:
        reader = can.LogReader(str(path))
    except (OSError, ValueError) as err:
        raise ConfigError(f"{path}: cannot read as a CAN log: {err}") from None
    # python-can's readers close their file (or database) on leaving a with block (their stop())
    with reader if hasattr(reader, "__exit__") else contextlib.nullcontext(reader):
        for m in reader:
            entry = by_id.get(m.arbitration_id)
            if entry is None or m.is_error_frame or m.is_remote_frame:
                continue
            msg, names = entry
            try:
                values = msg.decode(bytes(m.data), decode_choices=False)
            except Exception:  # a frame cantools cannot decode (short, corrupted): skipped
                continue
            for name, sig in names:
                out[name][0].append(float(m.timestamp))
                out[name][1].append(float(values[sig]))
    for name, (ts, _) in out.items():
        if not ts and name != optional:
            raise ConfigError(f"{path}: no frames of {name} in the log")
    return out


def log_segments(
    path: Path | str,
    signals: LogSignals | None = None,
    *,
    dbc: Path | None = None,
    windows: list[tuple[float, float]] | None = None,
) -> list[tuple[Array, Array]]:
    """(duty %, position %) on a TS grid for each segment of a log.

    Segments are ``windows`` (times as in the log), or else the runs where
    the mode signal says OPEN_LOOP (at least 0.3 s each), or else the whole log.
    """
    sig = signals or LogSignals()
    path = Path(path)
    pos_name = sig.position or sig.voltage
    if pos_name is None:
        raise ConfigError("identification from a log needs a position or a sensor-voltage signal")
    wanted = {sig.command, pos_name} | ({sig.mode} if sig.mode and windows is None else set())
    data = _read_log(path, dbc, wanted, optional=sig.mode)
    t_cmd = np.array(data[sig.command][0])
    u = sig.command_offset + sig.command_scale * np.array(data[sig.command][1])
    t_pos = np.array(data[pos_name][0])
    raw = np.array(data[pos_name][1])
    if sig.position is not None:
        pos = sig.position_offset + sig.position_scale * raw
    else:
        pos = 100.0 * (sig.v_open - raw) / (sig.v_open - sig.v_closed)
    if windows is None:
        windows = []
        if sig.mode and data.get(sig.mode, ([], []))[0]:
            t_m, mode = np.array(data[sig.mode][0]), np.array(data[sig.mode][1])
            ol = mode == OPEN_LOOP_MODE
            edges = np.flatnonzero(np.diff(np.concatenate([[0], ol.astype(int), [0]])))
            for a, b in zip(edges[::2], edges[1::2], strict=True):
                t0, t1 = float(t_m[a]) + 0.05, float(t_m[b - 1])  # the ECU has switched to open loop
                if t1 - t0 >= MIN_SEGMENT_S:
                    windows.append((t0, t1))
        if not windows:
            windows = [(float(t_pos[0]), float(t_pos[-1]))]
    out = []
    period = float(np.median(np.diff(t_pos))) if t_pos.size > 1 else TS
    for t0, t1 in windows:
        if abs(period - TS) < 0.1 * TS:  # sampled at TS already: its own timestamps
            keep = (t_pos >= t0) & (t_pos <= t1)
            grid, y = t_pos[keep], pos[keep]
        else:
            grid = np.arange(max(t0, t_pos[0]), min(t1, t_pos[-1]), TS)
            y = np.interp(grid, t_pos, pos)
        idx = np.searchsorted(t_cmd, grid, side="right") - 1  # the command in force at each sample
        if grid.size < 100 or (idx < 0).all():
            raise ConfigError(f"{path}: window {t0:.3f}..{t1:.3f} s holds fewer than 100 samples")
        out.append((u[np.clip(idx, 0, u.size - 1)], y))
    return out


def identify_log(
    path: Path | str,
    signals: LogSignals | None = None,
    *,
    dbc: Path | None = None,
    windows: list[tuple[float, float]] | None = None,
) -> Model:
    """Identify eq. (1) from a recorded log: the first segment fits, the second (if any) validates."""
    segments = log_segments(path, signals, dbc=dbc, windows=windows)
    (duty, pos), valid = segments[0], (segments[1] if len(segments) > 1 else None)
    return fit_model(duty, pos, source=f"log {Path(path).name}", valid=valid)
