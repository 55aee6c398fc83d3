"""Lambda-tuned PI position controller of the vacuum wastegate, eq. (15)-(20).

Lambda tuning (eq. 15) asks for a closed loop of time constant
T_closed = lam * T_open; with the first-order model eq. (7) as the plant,
eq. (16) = eq. (17) gives the PI of eq. (18): gain 1 / (K lam), integral
time T_open = T_wg.  Eq. (19) takes the static gain K as g(f_wg(u_wg)), the
sensor voltage (fig. 10) at the position the static compensator eq. (6)
predicts for the present duty, which gain-schedules the loop: g falls from
4.5 V open to 0.5 V closed, so the gain is highest near closed, where the
plant is slowest.  g is strictly positive, so the gain never divides by zero.

Discrete form eq. (20), backward Euler in velocity form::

    v[k] = u[k-1] + (1 + Ts/T_wg) e[k] / (g lam) - e[k-1] / (g lam)
    u[k] = clip(v[k], u_min, u_max)

No state accumulates while u saturates (the next step starts from the
clipped u[k-1]), so the law cannot wind up.

Sign: more duty vents the actuator and closes the valve, so a positive
error (demand above the position, i.e. more closed) raises the duty.
"""

from __future__ import annotations

from dataclasses import dataclass

from dbc.errors import ConfigError
from ecu import vacuum


@dataclass(frozen=True)
class LambdaPIParams:
    """Design parameters: lam (eq. 15), the eq. (6)/(7) model, the sample time, g(.) of the sensor."""

    lam: float = 0.8
    T_wg: float = vacuum.T_WG_S  # s, eq. (7)
    c1: float = vacuum.C1  # % position per % duty, eq. (6)
    c2: float = vacuum.C2  # % position
    Ts: float = 0.001  # s
    v_open: float = 4.5  # V, g(0 %) of the sensor data sheet (fig. 10)
    v_closed: float = 0.5  # V, g(100 %)
    u_min: float = 0.0  # duty %
    u_max: float = 100.0
    speed_tau_s: float = 0.01  # filter of the reported speed estimate x1 (not part of the law)

    def __post_init__(self) -> None:
        if not self.lam > 0.0 or not self.T_wg > 0.0 or not self.Ts > 0.0:
            raise ConfigError("lambda PI: lam, T_wg and Ts must be > 0")
        if not 0.0 < self.v_closed < self.v_open:
            raise ConfigError("lambda PI: g(.) must be strictly positive and decreasing (0 < v_closed < v_open)")
        if not 0.0 <= self.u_min < self.u_max <= 100.0:
            raise ConfigError("lambda PI: need 0 <= u_min < u_max <= 100")
        if self.speed_tau_s <= 0.0:
            raise ConfigError("lambda PI: speed_tau_s must be > 0")
        vacuum.StaticMap(self.c1, self.c2)  # raises on a non-invertible map

    @property
    def fmap(self) -> vacuum.StaticMap:
        """The static compensator eq. (6) of this design."""
        return vacuum.StaticMap(self.c1, self.c2)


class SpeedEstimate:
    """Filtered difference of the measured position: the x1 (%/s) a controller reports."""

    def __init__(self, Ts: float, tau_s: float) -> None:
        self.a = Ts / (tau_s + Ts)
        self.inv_ts = 1.0 / Ts
        self.prev: float | None = None
        self.value = 0.0

    def reset(self, position_pct: float) -> None:
        self.prev = position_pct
        self.value = 0.0

    def update(self, position_pct: float) -> float:
        if self.prev is not None:
            self.value += self.a * ((position_pct - self.prev) * self.inv_ts - self.value)
        self.prev = position_pct
        return self.value


class LambdaPIController:
    """Eq. (20) with the gain schedule of eq. (19)."""

    def __init__(self, params: LambdaPIParams | None = None) -> None:
        self.p = p = params or LambdaPIParams()
        self.fmap = p.fmap
        self._b = 1.0 + p.Ts / p.T_wg
        self._dv = p.v_closed - p.v_open
        self._speed = SpeedEstimate(p.Ts, p.speed_tau_s)
        self.u = self.fmap.f_wg_inv(50.0)
        self._e_prev: float | None = None
        self.saturated = False
        self.x1 = 0.0
        self.x2 = 0.0

    def g(self, position_pct: float) -> float:
        """Sensor voltage at ``position_pct`` (fig. 10), V; strictly positive on 0..100 %."""
        return self.p.v_open + self._dv * position_pct / 100.0

    def gain(self, u_wg: float) -> float:
        """The proportional gain 1 / (g(f_wg(u_wg)) lam) of eq. (19), % duty per % position."""
        return 1.0 / (self.g(self.fmap.f_wg(u_wg)) * self.p.lam)

    def reset(self, position_pct: float) -> None:
        """Start bumpless at a measured position: the duty the static map says holds it."""
        self.u = self.fmap.f_wg_inv(position_pct)
        self._e_prev = None
        self.saturated = False
        self._speed.reset(position_pct)
        self.x1, self.x2 = 0.0, position_pct

    def step(self, measured_pct: float, demand_pct: float) -> float:
        """One sample: measured position in, EPC duty % out."""
        p = self.p
        e = demand_pct - measured_pct
        e_prev = e if self._e_prev is None else self._e_prev
        k = self.gain(self.u)
        v = self.u + k * self._b * e - k * e_prev
        u = p.u_max if v > p.u_max else (p.u_min if v < p.u_min else v)
        self.saturated = u != v
        self.u = u
        self._e_prev = e
        self.x1 = self._speed.update(measured_pct)
        self.x2 = measured_pct
        return u

    def hold_open_loop(self, duty_pct: float, measured_pct: float) -> None:
        """Track an externally chosen duty so that closing the loop again is bumpless."""
        self.u = min(max(duty_pct, self.p.u_min), self.p.u_max)
        self._e_prev = None
        self.x1 = self._speed.update(measured_pct)
        self.x2 = measured_pct
