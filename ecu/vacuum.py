"""Control model of the vacuum wastegate: static compensator eq. (6), first-order eq. (7), fit eq. (2).

f_wg(u_wg) maps EPC duty % to position % (100 = closed): 0 below c_wg,min,
the line c1 u_wg + c2 between, 100 above c_wg,max (eq. 6).  c_wg,min and
c_wg,max are where the line meets 0 % and 100 %, so f_wg is continuous and
can be inverted between them.  Eq. (7), G_vac,act(s) = f_wg(u_wg) / (s T_wg
+ 1), is simulated with the exact zero-order-hold step of the lag.

The identification is the paper's: f_wg from slow duty ramps up and down at
several operating points (figs. 3-5), fitted through both branches of the
hysteresis at once; T_wg from duty steps (fig. 6) by least squares on the
simulated eq. (7); the fit of eq. (2) on a separate validation sequence
(fig. 7).  The half-width of the duty hysteresis is measured on the ramps as
half the duty distance between the up and the down branch.

Everything here is pure: arrays in, parameters out.  Running the
experiments on the bench is :mod:`harness.experiments.vacuum_id`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dbc.errors import ConfigError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class StaticMap:
    """Eq. (6): c1 in % position per % duty, c2 in % position."""

    c1: float
    c2: float

    def __post_init__(self) -> None:
        if not self.c1 > 0.0 or not math.isfinite(self.c2):
            raise ConfigError("f_wg: c1 must be > 0 (more duty closes) and c2 finite")

    @property
    def c_wg_min(self) -> float:
        """Duty % below which the valve is fully open."""
        return -self.c2 / self.c1

    @property
    def c_wg_max(self) -> float:
        """Duty % above which the valve is fully closed."""
        return (100.0 - self.c2) / self.c1

    def f_wg(self, u_wg: float) -> float:
        """Static position % at duty ``u_wg`` %."""
        x = self.c1 * u_wg + self.c2
        return 0.0 if x < 0.0 else (100.0 if x > 100.0 else x)

    def f_wg_inv(self, position_pct: float) -> float:
        """Duty % whose static position is ``position_pct`` (clamped to the dead-zone edges)."""
        x = 0.0 if position_pct < 0.0 else (100.0 if position_pct > 100.0 else position_pct)
        return (x - self.c2) / self.c1

    def f_wg_array(self, u_wg: Array) -> Array:
        """:meth:`f_wg` on an array, shape preserved."""
        return np.clip(self.c1 * np.asarray(u_wg, dtype=float) + self.c2, 0.0, 100.0)


def simulate_eq7(u_wg: Array, dt_s: float, T_wg: float, fmap: StaticMap, y0: float | None = None) -> Array:
    """Eq. (7) driven by the duty sequence ``u_wg`` (shape (n,)), sampled every ``dt_s``; position %, shape (n,)."""
    if dt_s <= 0.0 or T_wg <= 0.0:
        raise ConfigError("eq. (7): dt_s and T_wg must be > 0")
    x = fmap.f_wg_array(u_wg)
    a = math.exp(-dt_s / T_wg)
    start = x[0] if y0 is None else y0
    # y[k+1] = a y[k] + (1 - a) x[k]: the lag held over one sample (ZOH)
    import scipy.signal  # imported on use: slow to import, needed only for identification

    y, _ = scipy.signal.lfilter([0.0, 1.0 - a], [1.0, -a], x, zi=[start])
    return np.asarray(y, dtype=float)


def fit_static_map(u_wg: Array, position_pct: Array) -> StaticMap:
    """Least-squares eq. (6) through ramp data (both hysteresis branches, all operating points)."""
    u = np.asarray(u_wg, dtype=float)
    y = np.asarray(position_pct, dtype=float)
    if u.shape != y.shape or u.size < 10:
        raise ConfigError("f_wg fit needs duty and position series of the same length >= 10")
    inside = (y > 5.0) & (y < 95.0)
    if inside.sum() < 5:
        raise ConfigError("f_wg fit: the ramps never cross the linear range")
    slope, icept = np.polyfit(u[inside], y[inside], 1)  # start: the line through the linear range

    def residual(c: Array) -> Array:
        return np.clip(c[0] * u + c[1], 0.0, 100.0) - y

    # the saturated model over all data places the dead-zone edges too;
    # soft-L1 keeps the hysteresis branches from dominating like outliers would
    import scipy.optimize  # imported on use: identification only

    sol = scipy.optimize.least_squares(residual, [slope, icept], loss="soft_l1", f_scale=2.0)
    return StaticMap(float(sol.x[0]), float(sol.x[1]))


def hysteresis_half_width(u_up: Array, y_up: Array, u_down: Array, y_down: Array) -> float:
    """Half the duty % between the up- and down-ramp branches, averaged over 10-90 % position."""
    levels = np.linspace(10.0, 90.0, 17)
    u_at_up = _duty_at(levels, np.asarray(u_up, float), np.asarray(y_up, float))
    u_at_down = _duty_at(levels, np.asarray(u_down, float), np.asarray(y_down, float))
    return float(np.mean(u_at_up - u_at_down) / 2.0)


def _duty_at(levels: Array, u: Array, y: Array) -> Array:
    # position along a ramp is monotone up to noise: sort by position and interpolate
    order = np.argsort(y, kind="stable")
    return np.interp(levels, y[order], u[order])


def fit_time_constant(u_wg: Array, position_pct: Array, dt_s: float, fmap: StaticMap) -> float:
    """T_wg (s) of eq. (7) minimising the squared error to the measured steps."""
    y = np.asarray(position_pct, dtype=float)

    def cost(log_t: float) -> float:
        y_hat = simulate_eq7(u_wg, dt_s, math.exp(log_t), fmap, y0=float(y[0]))
        return float(np.sum((y - y_hat) ** 2))

    import scipy.optimize

    sol = scipy.optimize.minimize_scalar(cost, bounds=(math.log(0.005), math.log(5.0)), method="bounded")
    return float(math.exp(sol.x))


# Identified on the emulator's nominal unit by :func:`harness.experiments.vacuum_id.identify`
# (``python -m harness.experiments.vacuum_id``): ramps 0 -> 100 -> 0 % duty over 40 s each way
# at 2000 rpm / 20 %, 2400 rpm / 30 % and 3000 rpm / 25 % throttle for f_wg, the
# fig. 6 style duty-step sequence at 2400 rpm / 30 % for T_wg, rounded; eq. (2)
# fit 84.5 % on the validation steps (the paper's fig. 7: 83.71 %).
# tests/test_vacuum_identification.py re-identifies them.
C1 = 1.41  # % position per % duty
C2 = -24.2  # %: c_wg,min = 17.2 %, c_wg,max = 88.1 %
T_WG_S = 0.163  # s
HYST_PCT = 3.0  # duty %
IDENTIFIED = StaticMap(C1, C2)


@dataclass(frozen=True)
class VacuumModel:
    """An identified eq. (6)/(7) model as a model file holds it (``wgbench identify --actuator vacuum``)."""

    c1: float = C1  # % position per % duty, eq. (6)
    c2: float = C2  # % position
    hyst_pct: float = HYST_PCT  # half-width of the duty hysteresis, duty %
    T_wg: float = T_WG_S  # s, eq. (7)
    fit_ramps_pct: float = 0.0  # eq. (6) alone on the ramps (eq. 2)
    fit_ident_pct: float = 0.0  # eq. (7) on the identification steps
    fit_valid_pct: float = 0.0  # eq. (7) on the validation steps
    source: str = ""
