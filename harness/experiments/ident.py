"""Identification of eq. (1) from square PWM pulses, and its model fit by eq. (2).

The paper identifies K_motor and T_motor by feeding square pulses (a step is
useless on an integrating plant) and validates on other data with the
normalised fit of eq. (2) (fig. 1: 89.88 %).  Here the pulses are played
through the bench like any other demand (WG_Demand in OPEN_LOOP mode), the
position is what the ECU would see (WG_Feedback voltage through the unit's
calibration), and the model is simulated by the same ZOH discretisation the
controller uses (eq. 5).  K and T come from ``scipy.optimize.least_squares``
on the identification pulses, the dead time from a grid over whole samples.

Eq. (1) says 50 % PWM is no torque; a unit with a return spring is not
balanced at 50 %: left at 50 % it drifts to its open stop.  So, as on a
rig, the pulses are played around the duty that holds the valve (read off
a short closed-loop hold at mid travel), and the fit also estimates the
input offset ``u0`` (the PWM deviation that balances spring and exhaust
force) and reports it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize
import scipy.signal

from ecu.model import Array, continuous_model, zoh
from harness.analysis.metrics import model_fit
from harness.sim import SimBench, run_in_sim_time

TS = 0.001

# (duration s, duty deviation %): pulses of both signs around the holding duty, as in fig. 1
IDENT_PULSES: tuple[tuple[float, float], ...] = (
    (0.20, 0.0), (0.06, 18.0), (0.20, 0.0), (0.06, -18.0), (0.15, 0.0), (0.04, 24.0), (0.20, 0.0),
    (0.04, -24.0), (0.20, 0.0), (0.08, 12.0), (0.15, 0.0), (0.08, -12.0), (0.20, 0.0),
)  # fmt: skip
VALID_PULSES: tuple[tuple[float, float], ...] = (
    (0.20, 0.0), (0.05, -15.0), (0.10, 0.0), (0.05, 15.0), (0.20, 0.0), (0.10, 9.0), (0.15, 0.0),
    (0.10, -9.0), (0.20, 0.0), (0.03, 30.0), (0.20, 0.0), (0.03, -30.0), (0.20, 0.0),
)  # fmt: skip


@dataclass(frozen=True)
class Identified:
    """Eq. (1) parameters in the ECU's coordinates (K < 0: PWM above 50 % opens)."""

    K_motor: float
    T_motor: float
    L_motor: float
    u0_pct: float  # PWM deviation that balances the return spring (and exhaust force)
    fit_ident_pct: float
    fit_valid_pct: float


def simulate(K: float, T: float, delay_steps: int, duty: Array, x0: float, u0: float = 0.0) -> Array:
    """Position of eq. (1) sampled every TS for the duty sequence (ZOH, eq. 5), starting at rest at x0.

    ``u0`` is an input offset: the model's input is ``duty - 50 - u0``.
    """
    A, B, C = continuous_model(K, T)
    F, G = zoh(A, B, TS)
    b, a = scipy.signal.ss2tf(F, G, C, np.zeros((1, 1)))
    u = np.concatenate([np.zeros(delay_steps), duty - 50.0 - u0])[: duty.size]
    return x0 + scipy.signal.lfilter(b[0], a, u)


def fit_eq1(duty: Array, pos: Array, delays: range = range(0, 31)) -> tuple[float, float, int, float]:
    """Least-squares K, T, u0 and the best whole-sample dead time for one record."""
    best: tuple[float, float, int, float, float] | None = None
    for d in delays:
        res = scipy.optimize.least_squares(
            lambda p, d=d: simulate(p[0], p[1], d, duty, pos[0], p[2]) - pos,
            x0=[-15.0, 0.03, 0.0],
            bounds=([-200.0, 1e-3, -20.0], [-0.1, 1.0, 20.0]),
        )
        cost = float(res.cost)
        if best is None or cost < best[4]:
            best = (float(res.x[0]), float(res.x[1]), d, float(res.x[2]), cost)
    if best is None:
        raise ValueError("fit_eq1 needs at least one candidate delay")
    return best[0], best[1], best[2], best[3]


async def holding_duty(bench: SimBench, position_pct: float = 50.0) -> float:
    """The duty % that holds the valve at ``position_pct`` (closed loop, read off the commands)."""
    bench.demand(position_pct)
    await bench.run_for(0.6)
    t, duty = bench.trace.signal("Command_Duty")
    return float(np.mean(duty[t >= bench.now - 0.2]))


async def record(bench: SimBench, pulses: tuple[tuple[float, float], ...], hold_pct: float) -> tuple[Array, Array]:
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


def identify(seed: int | None = 1, engine_rpm: float = 0.0, throttle_pct: float = 0.0) -> Identified:
    """Identify eq. (1) on unit ``seed`` and validate it on other pulses (eq. 2).

    By default with the engine off, as on an actuator test rig: the exhaust
    force depends on position and load, a bias eq. (1) has no term for.  The
    identified gain is an *effective* one: Coulomb friction takes a fixed
    share of every pulse, so it comes out below the motor's.
    """

    async def main() -> tuple[tuple[Array, Array], tuple[Array, Array]]:
        async with SimBench(seed=seed, start_pct=50.0, engine_rpm=engine_rpm, throttle_pct=throttle_pct) as bench:
            hold = await holding_duty(bench)
            ident = await record(bench, IDENT_PULSES, hold)
            await holding_duty(bench)  # back to mid travel, same operating point
            valid = await record(bench, VALID_PULSES, hold)
            return ident, valid

    (d_id, y_id), (d_va, y_va) = run_in_sim_time(main)
    K, T, delay, u0 = fit_eq1(d_id, y_id)
    fit_id = model_fit(y_id, simulate(K, T, delay, d_id, y_id[0], u0))
    fit_va = model_fit(y_va, simulate(K, T, delay, d_va, y_va[0], u0))
    return Identified(K, T, delay * TS, u0, fit_id, fit_va)
