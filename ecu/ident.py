"""Fit of eq. (1) to a record of commands and positions, and its model fit by eq. (2).

The one identification of the bench: the ECU's own plant learning
(:mod:`ecu.plantlearn`) runs it on the pulses it played, ``wgbench identify``
(:mod:`harness.experiments.ident`) on a bench run or a user's log.

The model is eq. (1) with the Coulomb friction of the gear train and an input
offset (the PWM deviation that balances return spring and exhaust force),
simulated sample by sample from rest (:func:`ecu.plantsim.simulate_friction`,
the same ZOH as eq. 5).  K, T, friction and offset come from
``scipy.optimize.least_squares`` for each whole-sample dead time on a grid
around a linear fit's; the grid grows until its best is inside it, and the
parabola through the best and its neighbours places the dead time between
samples.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dbc.errors import ConfigError
from ecu.plantsim import simulate_friction as _simulate_friction

Array = NDArray[np.float64]

MAX_DELAY_STEPS = 60  # the dead-time grid never goes beyond 60 ms

FIT_METHOD = (
    "eq. (1) with Coulomb friction and an input offset, least squares (scipy least_squares) for each whole-sample "
    "dead time, the best refined by a parabola; 1-sigma from the Jacobian, s^2 (J^T J)^-1"
)


@dataclass(frozen=True)
class Model:
    """An identified model of eq. (1) (electric), in the ECU's position-% coordinates.

    ``*_std`` are 1-sigma uncertainties from the least-squares Jacobian at the
    optimum, cov = s^2 (J^T J)^-1 with s^2 the residual variance; residuals
    are correlated in time, so they understate the spread from unit to unit.
    The dead time is resolved to whole samples on a grid and refined by a
    parabola through the cost of its neighbours.
    """

    K_motor: float  # (%/s) per % PWM, negative: above 50 % opens
    T_motor: float  # s
    L_motor: float  # s, dead time
    u0_pct: float = 0.0  # PWM deviation that balances return spring and exhaust force
    friction_coulomb_pct: float = 0.0  # % PWM, from the fit's Coulomb friction term
    friction_static_pct: float = 0.0  # % PWM, measured by a breakaway test (0: not measured)
    K_motor_std: float = 0.0
    T_motor_std: float = 0.0
    L_motor_std: float = 0.0
    friction_coulomb_std: float = 0.0
    fit_ident_pct: float = 0.0  # eq. (2) on the identification data
    fit_valid_pct: float = 0.0  # eq. (2) on the validation data (0: none)
    samples: int = 0
    Ts: float = 0.001
    source: str = ""  # where the data came from (a seed, a log file)
    method: str = ""  # how the fit and its uncertainty were obtained


def model_fit(y: Array, y_hat: Array) -> float:
    """Eq. (2): fit = 100 (1 - ||y - y_hat|| / ||y - mean(y)||), in %."""
    y = np.asarray(y, dtype=float)
    y_hat = np.asarray(y_hat, dtype=float)
    if y.shape != y_hat.shape or y.size < 2:
        raise ConfigError("model fit needs two series of the same length >= 2")
    denom = float(np.linalg.norm(y - y.mean()))
    if denom == 0.0:
        raise ConfigError("model fit is undefined for a constant measurement")
    return 100.0 * (1.0 - float(np.linalg.norm(y - y_hat)) / denom)


def simulate(K: float, T: float, delay_steps: int, duty: Array, x0: float, u0: float = 0.0, ts: float = 0.001) -> Array:
    """Position of eq. (1) sampled every ``ts`` for the duty sequence (ZOH, eq. 5), starting at rest at x0.

    ``u0`` is an input offset: the model's input is ``duty - 50 - u0``.  The ZOH transfer function of
    eq. (3) in closed form, K (c1 z^-1 + c2 z^-2) / ((1 - z^-1)(1 - a z^-1)) with a = exp(-ts/T),
    c1 = ts - T (1 - a), c2 = T (1 - a)^2 - a c1: the same as :func:`ecu.model.zoh` to rounding
    (``tests/test_ident.py``), without a matrix exponential per cost evaluation.
    """
    import scipy.signal  # imported on use: an identification runs seldom, the import would cost every start

    a = math.exp(-ts / T)
    c1 = ts - T * (1.0 - a)
    c2 = T * (1.0 - a) ** 2 - a * c1
    u = np.concatenate([np.zeros(delay_steps), duty - 50.0 - u0])[: duty.size]
    y = scipy.signal.lfilter([0.0, K * c1, K * c2], [1.0, -(1.0 + a), a], u)
    return np.asarray(x0 + y, dtype=float)


def simulate_friction(
    K: float,
    T: float,
    fc: float,
    delay_steps: int,
    duty: Array,
    x0: float,
    u0: float = 0.0,
    ts: float = 0.001,
    fs: float = 0.0,
    start: int = 0,
) -> Array:
    """Eq. (1) with Coulomb friction ``fc`` and static friction ``max(fs, fc)`` (% PWM), every ``ts`` from
    rest at x0 at sample ``start`` (see :mod:`ecu.plantsim`)."""
    return np.asarray(_simulate_friction(K, T, fc, delay_steps, duty.tolist(), x0, u0, ts, fs, start), dtype=float)


def eq1_steps(
    duty: Array, pos: Array, delays: range = range(0, 31), ts: float = 0.001
) -> Generator[None, None, tuple[float, float, int, float]]:
    """:func:`fit_eq1` in steps, one candidate dead time per ``next``."""
    import scipy.optimize

    best: tuple[float, float, int, float, float] | None = None
    for d in delays:
        res = scipy.optimize.least_squares(
            lambda p, d=d: simulate(p[0], p[1], d, duty, pos[0], p[2], ts) - pos,
            x0=[-15.0, 0.03, 0.0],
            bounds=([-200.0, 1e-3, -20.0], [-0.1, 1.0, 20.0]),
        )
        cost = float(res.cost)
        if best is None or cost < best[4]:
            best = (float(res.x[0]), float(res.x[1]), d, float(res.x[2]), cost)
        yield
    if best is None:
        raise ValueError("fit_eq1 needs at least one candidate delay")
    return best[0], best[1], best[2], best[3]


def fit_eq1(
    duty: Array, pos: Array, delays: range = range(0, 31), ts: float = 0.001
) -> tuple[float, float, int, float]:
    """Least-squares K, T, u0 and the best whole-sample dead time of the linear eq. (1) for one record."""
    result: tuple[float, float, int, float] = run_steps(eq1_steps(duty, pos, delays, ts))
    return result


def check_record(duty: Array, pos: Array) -> None:
    """An identification needs as many commands as positions, at least 100 of each."""
    if duty.size != pos.size or duty.size < 100:
        raise ConfigError(f"identification needs >= 100 samples of command and position, got {duty.size}")


FitResults = dict[int, tuple[float, Array, Array]]  # dead time (samples) -> (cost, parameters, Jacobian)


def fit_steps(
    duty: Array, pos: Array, ts: float = 0.001, static_pct: float = 0.0, start: int = 0
) -> Generator[None, None, FitResults]:
    """The fit of :func:`fit_model` in steps: each ``next`` does one dead time's least squares.

    ``static_pct`` is the static friction where it was measured (a breakaway test: the ECU's plant
    learning), the drive that moves the shaft from rest; 0: as large as the Coulomb friction.
    ``start``: the model starts at rest at the record's sample ``start`` (where the valve is known
    to be at rest), driven by the commands recorded before it too; the fit compares from there.

    A controller spreads them over its samples (:mod:`ecu.plantlearn`); the
    generator's return value (``StopIteration.value``) is the tuple
    :func:`finish_fit` takes.
    """
    import scipy.optimize

    check_record(duty, pos)
    if not 0 <= start < pos.size // 2:
        raise ValueError(f"the fit's start {start} must be within the first half of the record")
    # the linear fit: a start and the dead time's neighbourhood
    K0, T0, d0, u00 = yield from eq1_steps(duty[start:], pos[start:], range(0, 31), ts)
    results: FitResults = {}
    x0, meas = pos[start], pos[start:]

    def fit_delay(d: int) -> None:
        res = scipy.optimize.least_squares(
            lambda p: simulate_friction(p[0], p[1], p[2], d, duty, x0, p[3], ts, static_pct, start)[start:] - meas,
            x0=[K0, T0, 1.0, u00],
            bounds=([-1000.0, 1e-3, 0.0, -20.0], [-0.1, 1.0, 20.0, 20.0]),
            x_scale=[10.0, 0.01, 1.0, 1.0],
            diff_step=3e-2,  # friction makes the cost piecewise smooth: finite differences over a span
        )
        results[d] = (float(res.cost), res.x, res.jac)

    for d in range(max(0, d0 - 2), d0 + 9):
        fit_delay(d)
        yield
    while True:  # the best dead time must have a neighbour on each side that is worse
        d_best = min(results, key=lambda d: results[d][0])
        if d_best + 1 not in results and d_best + 1 <= MAX_DELAY_STEPS:
            fit_delay(d_best + 1)
        elif d_best - 1 not in results and d_best >= 1:
            fit_delay(d_best - 1)
        else:
            break
        yield
    return results


def finish_fit(
    results: FitResults,
    duty: Array,
    pos: Array,
    ts: float = 0.001,
    source: str = "",
    valid: tuple[Array, Array] | None = None,
    static_pct: float = 0.0,
    start: int = 0,
) -> Model:
    """The model from the dead-time grid's least squares (:func:`fit_steps`, from ``start``), validated on
    ``valid``."""
    d_best = min(results, key=lambda d: results[d][0])
    cost, x, jac = results[d_best]
    K, T, fc, u0 = (float(v) for v in x)
    dof = max(1, pos.size - start - 4)
    s2 = 2.0 * cost / dof
    try:
        cov = s2 * np.linalg.inv(jac.T @ jac)
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        std = np.full(4, math.inf)
    # the dead time between whole samples: the vertex of the parabola through the costs around the best
    L_steps, L_std = float(d_best), 0.5
    if d_best - 1 in results and d_best + 1 in results:
        c_m, c_0, c_p = results[d_best - 1][0], cost, results[d_best + 1][0]
        curv = c_m - 2.0 * c_0 + c_p
        if curv > 0.0:
            L_steps = d_best - 0.5 * (c_p - c_m) / curv
            L_std = max(0.1, math.sqrt(s2 / curv))  # cost rises by s^2/2 one sigma away
    sim = simulate_friction(K, T, fc, d_best, duty, pos[start], u0, ts, static_pct, start)
    fit_id = model_fit(pos[start:], sim[start:])
    fit_va = 0.0
    if valid is not None:
        vd, vp = valid
        fit_va = model_fit(vp, simulate_friction(K, T, fc, d_best, vd, vp[0], u0, ts, static_pct))
    return Model(
        K_motor=K,
        T_motor=T,
        L_motor=L_steps * ts,
        u0_pct=u0,
        friction_coulomb_pct=fc,
        friction_static_pct=static_pct,
        K_motor_std=float(std[0]),
        T_motor_std=float(std[1]),
        L_motor_std=L_std * ts,
        friction_coulomb_std=float(std[2]),
        fit_ident_pct=fit_id,
        fit_valid_pct=fit_va,
        samples=int(pos.size - start),
        Ts=ts,
        source=source,
        method=FIT_METHOD,
    )


def run_steps(steps: Generator[None, None, Any]) -> Any:
    """Run a stepped computation to its end; its return value."""
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def fit_results(duty: Array, pos: Array, ts: float = 0.001, static_pct: float = 0.0, start: int = 0) -> FitResults:
    """:func:`fit_steps` run to its end, in one call (what a background worker runs)."""
    results: FitResults = run_steps(fit_steps(duty, pos, ts, static_pct, start))
    return results


def fit_model(
    duty: Array, pos: Array, source: str = "", valid: tuple[Array, Array] | None = None, ts: float = 0.001
) -> Model:
    """Fit eq. (1) with friction to one record (duty %, position % per ``ts``); validate on ``valid`` (eq. 2)."""
    return finish_fit(fit_results(duty, pos, ts), duty, pos, ts, source, valid)
