"""Identification of eq. (1) from square PWM pulses, and its model fit by eq. (2).

The paper identifies K_motor and T_motor by feeding square pulses (a step is
useless on an integrating plant) and validates on other data with the
normalised fit of eq. (2) (fig. 1: 89.88 %).  Here the pulses are played
through the bench like any other demand (WG_Demand in OPEN_LOOP mode), the
position is what the ECU would see (WG_Feedback voltage through the unit's
calibration), and the model is simulated by the same ZOH discretisation the
controller uses (eq. 5).  K and T come from ``scipy.optimize.least_squares``
on the identification pulses, the dead time from a grid over whole samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize
import scipy.signal

from ecu.model import Array, continuous_model, zoh
from harness.metrics import model_fit
from harness.sim import SimBench, run_in_sim_time

TS = 0.001

# (duration s, duty %): pulses of both signs around idle, as in fig. 1
IDENT_PULSES: tuple[tuple[float, float], ...] = (
    (0.20, 50.0),
    (0.06, 62.0),
    (0.20, 50.0),
    (0.06, 38.0),
    (0.15, 50.0),
    (0.04, 66.0),
    (0.20, 50.0),
    (0.04, 34.0),
    (0.20, 50.0),
    (0.08, 58.0),
    (0.15, 50.0),
    (0.08, 42.0),
    (0.20, 50.0),
)
VALID_PULSES: tuple[tuple[float, float], ...] = (
    (0.20, 50.0),
    (0.05, 40.0),
    (0.10, 50.0),
    (0.05, 60.0),
    (0.20, 50.0),
    (0.10, 56.0),
    (0.15, 50.0),
    (0.10, 44.0),
    (0.20, 50.0),
    (0.03, 70.0),
    (0.20, 50.0),
    (0.03, 30.0),
    (0.20, 50.0),
)


@dataclass(frozen=True)
class Identified:
    """Eq. (1) parameters in the ECU's coordinates (K < 0: PWM above 50 % opens)."""

    K_motor: float
    T_motor: float
    L_motor: float
    fit_ident_pct: float
    fit_valid_pct: float


def simulate(K: float, T: float, delay_steps: int, duty: Array, x0: float) -> Array:
    """Position of eq. (1) sampled every TS for the duty sequence (ZOH, eq. 5), starting at rest at x0."""
    A, B, C = continuous_model(K, T)
    F, G = zoh(A, B, TS)
    b, a = scipy.signal.ss2tf(F, G, C, np.zeros((1, 1)))
    u = np.concatenate([np.zeros(delay_steps), duty - 50.0])[: duty.size]
    return x0 + scipy.signal.lfilter(b[0], a, u)


def fit_eq1(duty: Array, pos: Array, delays: range = range(0, 31)) -> tuple[float, float, int]:
    """Least-squares K, T and the best whole-sample dead time for one record."""
    best: tuple[float, float, int, float] | None = None
    for d in delays:
        res = scipy.optimize.least_squares(
            lambda p, d=d: simulate(p[0], p[1], d, duty, pos[0]) - pos,
            x0=[-15.0, 0.03],
            bounds=([-200.0, 1e-3], [-0.1, 1.0]),
        )
        cost = float(res.cost)
        if best is None or cost < best[3]:
            best = (float(res.x[0]), float(res.x[1]), d, cost)
    assert best is not None  # delays is not empty
    return best[0], best[1], best[2]


async def record(bench: SimBench, pulses: tuple[tuple[float, float], ...]) -> tuple[Array, Array]:
    """Play ``pulses`` open loop; (duty, measured position) per 1 ms feedback frame."""
    t0 = bench.now
    for duration, duty in pulses:
        bench.open_loop(duty)
        await bench.run_for(duration)
    t_fb, volts = bench.trace.signal("Feedback_SensorVoltage")
    t_cmd, duty_cmd = bench.trace.signal("Command_Duty")
    keep = t_fb >= t0 + 0.05  # the ECU has switched to open loop
    cal = bench.ecu.app.calibration
    pos = np.array([cal.position(v) for v in volts[keep]])
    # the duty commanded at (or just before) each feedback sample
    idx = np.searchsorted(t_cmd, t_fb[keep], side="right") - 1
    return duty_cmd[np.clip(idx, 0, duty_cmd.size - 1)], pos


def identify(seed: int | None = 1, engine_rpm: float = 0.0, throttle_pct: float = 0.0) -> Identified:
    """Identify eq. (1) on unit ``seed`` and validate it on other pulses (eq. 2).

    By default with the engine off, as on an actuator test rig: exhaust
    back-pressure would add a constant opening force, a bias eq. (1) has no
    term for.  The identified gain is an *effective* one: Coulomb friction
    takes a fixed share of every pulse, so it comes out below the motor's.
    """

    async def main() -> tuple[tuple[Array, Array], tuple[Array, Array]]:
        async with SimBench(seed=seed, start_pct=50.0, engine_rpm=engine_rpm, throttle_pct=throttle_pct) as bench:
            ident = await record(bench, IDENT_PULSES)
            valid = await record(bench, VALID_PULSES)
            return ident, valid

    (d_id, y_id), (d_va, y_va) = run_in_sim_time(main)
    K, T, delay = fit_eq1(d_id, y_id)
    fit_id = model_fit(y_id, simulate(K, T, delay, d_id, y_id[0]))
    fit_va = model_fit(y_va, simulate(K, T, delay, d_va, y_va[0]))
    return Identified(K, T, delay * TS, fit_id, fit_va)
