"""Electric wastegate position controller: Kalman observer + LQR, eq. (3)-(12).

One call of :meth:`ElectricController.step` per sample: measured position in,
PWM duty out.  The controller is pure: no clock, no bus; the sample time is a
parameter.

PWM = 50 % + u, saturated to [duty_min, duty_max].  The optional integral
state is frozen while the output saturates in the direction that would wind
it further (conditional integration), so saturation cannot wind it up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbc.errors import ConfigError
from ecu import lqr
from ecu.model import continuous_model, zoh
from ecu.observer import OBSERVERS, DelayedInput, Observer


@dataclass(frozen=True)
class ElectricControllerParams:
    """Design parameters of the electric position controller.

    ``K_motor``/``T_motor`` are the identified model of eq. (1) in the
    position-% coordinates of eq. (3) (K negative: PWM above 50 % opens).
    The LQR weights follow the paper's reasoning (q2 >> q1: position
    matters, speed only damps).  The Kalman noise covariances are tuned by
    hand, as in the paper: Rn from the sensor noise and ADC step, Qn large on
    speed, which absorbs friction and exhaust force the model does not know.
    """

    K_motor: float = -20.0
    T_motor: float = 0.025
    Ts: float = 0.001
    q1: float = 0.002
    q2: float = 0.8
    qi: float = 100.0
    r: float = 1.0
    kf_q_speed: float = 400.0  # (%/s)^2 per sample
    kf_q_pos: float = 1e-4  # %^2 per sample
    kf_r: float = 0.003  # %^2: ~0.04 % sensor noise and 0.03 % ADC step
    integral_band_pct: float = 3.0  # integrate only this close to the demand
    friction_ff_pct: float = 1.5  # Coulomb friction feed-forward, % PWM toward the demand (breakaway test)
    friction_ff_band_pct: float = 0.3  # the feed-forward ramps in over this error, so noise cannot chatter it
    delay_steps: int = 19  # the paper's 19 ms dead time, known to the observer
    duty_min: float = 0.0
    duty_max: float = 100.0
    observer: str = "scalar"

    def __post_init__(self) -> None:
        if self.observer not in OBSERVERS:
            raise ConfigError(f"unknown observer {self.observer!r}; choose from {sorted(OBSERVERS)}")
        if not 0.0 <= self.duty_min < 50.0 < self.duty_max <= 100.0:
            raise ConfigError("duty limits must satisfy 0 <= duty_min < 50 < duty_max <= 100")
        if self.delay_steps < 0:
            raise ConfigError("delay_steps must be >= 0")


class ElectricController:
    """Observer + LQR (+ integral) position controller of the electric actuator."""

    def __init__(self, params: ElectricControllerParams | None = None) -> None:
        self.p = p = params or ElectricControllerParams()
        A, B, self.C = continuous_model(p.K_motor, p.T_motor)
        self.design = lqr.design(A, B, p.q1, p.q2, p.qi, p.r)
        self.F, self.G = zoh(A, B, p.Ts)
        self.l1, self.l2, self.li = self.design.l1, self.design.l2, self.design.li
        self.observer: Observer | None = None
        self._delay = DelayedInput(p.delay_steps)
        self.xi = 0.0  # integral of (r - x2), %*s
        self.u = 0.0
        self.x1 = 0.0
        self.x2 = 0.0

    def reset(self, position_pct: float) -> None:
        """(Re)start the observer at a measured position, speed zero, integral cleared."""
        p = self.p
        x0 = np.array([0.0, position_pct])
        P0 = np.diag([1e4, p.kf_r])
        Qn = np.diag([p.kf_q_speed, p.kf_q_pos])
        self.observer = OBSERVERS[p.observer](self.F, self.G, self.C, Qn, p.kf_r, x0, P0)
        self._delay = DelayedInput(p.delay_steps)
        self.xi = 0.0
        self.u = 0.0
        self.x1, self.x2 = 0.0, position_pct

    def step(self, measured_pct: float, demand_pct: float) -> float:
        """One sample: measured position in, PWM duty % out."""
        obs = self.observer
        if obs is None:
            self.reset(measured_pct)
            obs = self.observer
            assert obs is not None  # for the type checker: reset() sets it
        x1, x2 = obs.update(measured_pct)
        self.x1, self.x2 = x1, x2
        p = self.p
        e = demand_pct - x2
        u = self.l2 * e - self.l1 * x1 - self.li * self.xi
        if p.friction_ff_pct:
            # the friction to overcome acts against the motion the error asks
            # for; ramped, not sign(e), so sensor noise at rest cannot toggle it
            ramp = e / p.friction_ff_band_pct
            ramp = 1.0 if ramp > 1.0 else (-1.0 if ramp < -1.0 else ramp)
            u += ramp * p.friction_ff_pct * (1.0 if self.l2 > 0.0 else -1.0)
        u_lo, u_hi = p.duty_min - 50.0, p.duty_max - 50.0
        if u > u_hi:
            sat = 1
            u = u_hi
        elif u < u_lo:
            sat = -1
            u = u_lo
        else:
            sat = 0
        # integrate unless saturated and the error would drive it further
        d_xi = e * p.Ts
        near = -p.integral_band_pct <= e <= p.integral_band_pct
        if near and (sat == 0 or (sat > 0) != (-self.li * d_xi > 0)):
            self.xi += d_xi
        self.u = u
        obs.predict(self._delay.push(u))
        return 50.0 + u

    def hold_open_loop(self, duty_pct: float, measured_pct: float) -> None:
        """Track an externally chosen duty (open loop) so the observer stays right."""
        obs = self.observer
        if obs is None:
            self.reset(measured_pct)
            obs = self.observer
            assert obs is not None  # for the type checker: reset() sets it
        obs.update(measured_pct)
        self.u = duty_pct - 50.0
        obs.predict(self._delay.push(self.u))
