"""Electric wastegate position controller: Kalman observer + LQR, eq. (3)-(12).

One call of :meth:`ElectricController.step` per sample: measured position in,
PWM duty out.  The controller is pure: no clock, no bus; the sample time is a
parameter.

PWM = 50 % + u, saturated to [duty_min, duty_max].  The optional integral
state is frozen while the output saturates in the direction that would wind
it further (conditional integration), so saturation cannot wind it up.

Complementary features (paper, "Complementary Electric Wastegate
Features"): soft-landing near the end stops and tightening on a closed
demand (:mod:`ecu.softlanding`), both on by default and switched off by
setting their parameters to ``None``; and the pulsation filter's lag
(:mod:`ecu.pulsation`): the caller hands in the filtered position and the
filter's group delay ``tau`` (:meth:`ElectricController.set_measurement_lag`).

Below its cut-off the low-pass acts as a delay of ``tau`` (2.8-4.7 ms), so the
filtered position is z_f[k] ~ x2[k - d], d = round(tau / Ts).  The observer
is run in that lagged time: its model input is the command of ``delay_steps
+ d`` samples ago, which keeps it consistent with what it measures, and its
estimate is x[k - d].  The control law acts on x[k], predicted from it over
the d samples with the model and the commands already sent, a Smith
predictor over the filter's lag.  Two simpler ways fall short: feeding the
lagged position as if it were current (fig. 14 on five units: 1.6-4.7 %
overshoot against 0.0 % with the prediction; 15-19 % behind a 25 Hz
Butterworth), and
correcting it to z_f + tau * x1 before the update, which with this
observer's high speed gain (k1 ~ 216 1/s) makes its error dynamics unstable
for tau above ~3 ms.  Whatever limits the output, the observer predicts
with the PWM actually commanded.

Two more departures from the plain design, both because the observer's
model knows neither exhaust force nor return spring, which it then carries
as a bias of its speed estimate: the integral and the friction feed-forward
act on the error of the lagged estimate (the prediction to now adds bias
times lag, an offset the integral would keep), and the model's input
includes the load the integral holds (``load_in_model``).  And where static
friction and those forces hold the valve short of the demand for
``stall_time_s``, the integral works within ``stall_band_pct`` rather than
``integral_band_pct`` (the proportional part alone cannot move it), at
``stall_integral_gain`` times the rate: the friction the population spreads
over (static friction x0.5-2.5 of the nominal unit's) is met that much
sooner; and when the valve breaks away, the integral gives back
``breakaway_cut`` of what it gained while stuck, the excess of static over
Coulomb friction that would otherwise carry the valve past the demand.  With
``integral_speed_max_pct_s`` set, the integral works only while the measured
speed is below it: a valve still approaching the demand does not wind it up
(on small steps that winding was overshoot).

Static friction can still hold a valve at rest short of the demand; with
``dither_pct`` set (the plant learning sets it from the static friction it
measured, :mod:`ecu.adapt`), a dither frees it (:mod:`ecu.stiction`).  And
``load_ff_pct``, the duty that balanced the valve there (the return spring),
is fed forward: it is the part of the holding duty that a valve at rest
inside its friction band cannot teach the integral.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from dbc.errors import ConfigError
from ecu import lqr
from ecu.model import continuous_model, zoh
from ecu.observer import OBSERVERS, Observer
from ecu.softlanding import ClosedDemand, SeatPhase, SoftLandingParams, TighteningParams, landing_stop
from ecu.stiction import StictionDither

# longest measurement lag the controller predicts over, samples (the pulsation
# filter's lowest cut-off, 20 Hz, is ~11 ms)
MAX_LAG_STEPS = 40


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
    integral_band_pct: float = 3.0  # integrate only this close to the demand ...
    stall_band_pct: float = 10.0  # ... or this close, once the valve has stuck for stall_time_s
    stall_time_s: float = 0.05  # longer than dead time + speed window + acceleration
    integral_speed_max_pct_s: float | None = None  # integrate only while the measured speed is below this
    stall_integral_gain: float = 1.0  # the integral's rate, times this, while the valve is stuck
    breakaway_cut: float = 0.0  # share of what the integral gained while stuck that it gives back on breaking away
    rest_speed_pct_s: float = 5.0  # measured speed below this: at rest
    speed_window_s: float = 0.02  # measured speed: position difference over this window
    load_in_model: bool = True  # the observer's model input includes the load the integral holds
    friction_ff_pct: float = 1.5  # Coulomb friction feed-forward, % PWM toward the demand (breakaway test)
    friction_ff_band_pct: float = 0.3  # the feed-forward ramps in over this error, so noise cannot chatter it
    load_ff_pct: float = 0.0  # the duty deviation that balances the return spring (plant learning), % PWM
    # at rest short of the demand for dither_rest_s: a square dither of dither_pct (% PWM, 0: none)
    # (ecu.stiction: on beyond dither_on_pct and below dither_max_pct, off within dither_off_pct)
    dither_pct: float = 0.0
    dither_period_s: float = 0.008
    dither_rest_s: float = 0.03
    dither_on_pct: float = 0.15
    dither_off_pct: float = 0.05
    dither_max_pct: float = 2.0  # a larger error is the loop's to remove, not friction's
    delay_steps: int = 19  # the paper's 19 ms dead time, known to the observer
    duty_min: float = 0.0
    duty_max: float = 100.0
    observer: str = "scalar"
    # reference trajectory (2-DOF): the demand shaped by a critically damped second order of
    # this natural frequency, speed capped at ref_speed_max_pct_s, with speed and acceleration
    # fed forward through the model; None: the demand steps straight into the LQR (eq. 12)
    ref_wn: float | None = None
    ref_speed_max_pct_s: float = 600.0
    soft_landing: SoftLandingParams | None = field(default_factory=SoftLandingParams)
    tightening: TighteningParams | None = field(default_factory=TighteningParams)

    def __post_init__(self) -> None:
        if self.observer not in OBSERVERS:
            raise ConfigError(f"unknown observer {self.observer!r}; choose from {sorted(OBSERVERS)}")
        if not 0.0 <= self.duty_min < 50.0 < self.duty_max <= 100.0:
            raise ConfigError("duty limits must satisfy 0 <= duty_min < 50 < duty_max <= 100")
        if self.delay_steps < 0:
            raise ConfigError("delay_steps must be >= 0")
        if self.speed_window_s < self.Ts or self.stall_time_s < 0.0 or self.stall_band_pct < self.integral_band_pct:
            raise ConfigError("need speed_window_s >= Ts, stall_time_s >= 0, stall_band_pct >= integral_band_pct")


class ElectricController:
    """Observer + LQR (+ integral) position controller of the electric actuator."""

    def __init__(self, params: ElectricControllerParams | None = None) -> None:
        self.p = p = params or ElectricControllerParams()
        A, B, self.C = continuous_model(p.K_motor, p.T_motor)
        self.design = lqr.design(A, B, p.q1, p.q2, p.qi, p.r)
        self.F, self.G = zoh(A, B, p.Ts)
        self._f11, self._f12, self._g1 = float(self.F[0, 0]), float(self.F[0, 1]), float(self.G[0, 0])
        self._f21, self._f22, self._g2 = float(self.F[1, 0]), float(self.F[1, 1]), float(self.G[1, 0])
        self.l1, self.l2, self.li = self.design.l1, self.design.l2, self.design.li
        self.observer: Observer | None = None
        self._u_hist = self._new_history()
        self.xi = 0.0  # integral of (r - x2), %*s
        self.u = 0.0
        self.x1 = 0.0
        self.x2 = 0.0
        self.tau_s = 0.0  # lag of the measurement (pulsation filter group delay), s
        self._d = 0  # ... in samples
        # measured speed (position difference over a window): unlike the observer's speed,
        # which carries the unmodelled forces (exhaust, spring) as a bias, it is ~0 at rest
        self._z_hist: deque[float] = deque(maxlen=max(1, round(p.speed_window_s / p.Ts)) + 1)
        self.v_meas = 0.0
        self._rest_samples = 0
        self._xi_stuck = 0.0
        self._stall_samples = max(1, round(p.stall_time_s / p.Ts))
        self.dither = StictionDither(
            p.dither_pct,
            round(p.dither_period_s / p.Ts),
            round(p.dither_rest_s / p.Ts),
            p.dither_on_pct,
            p.dither_off_pct,
            p.dither_max_pct,
        )
        self.closed = ClosedDemand(p.tightening) if p.tightening is not None else None
        self.phase = SeatPhase.OFF
        self.landing = 0  # stop soft-landing acts at: +1 closed, -1 open, 0 none
        self.hold_pct = 50.0  # holding value on the seat, PWM % (tightening acts beyond it)
        self._f_open: float | None = None  # opening force met by the last landing, % PWM
        # reference trajectory: position and speed now; the positions and speeds it had, newest
        # last (the feedback compares the valve with where the trajectory was one dead time ago,
        # since the feed-forward sent then acts now)
        self.r_pct = 0.0
        self.r_speed = 0.0
        self._r_hist: deque[tuple[float, float]] = deque(maxlen=p.delay_steps + 1)

    def reset(self, position_pct: float) -> None:
        """(Re)start the observer at a measured position, speed zero, integral cleared."""
        p = self.p
        x0 = np.array([0.0, position_pct])
        P0 = np.diag([1e4, p.kf_r])
        Qn = np.diag([p.kf_q_speed, p.kf_q_pos])
        self.observer = OBSERVERS[p.observer](self.F, self.G, self.C, Qn, p.kf_r, x0, P0)
        self._u_hist = self._new_history()
        self._z_hist.clear()
        self.v_meas = 0.0
        self._rest_samples = 0
        self._xi_stuck = 0.0
        self.dither.reset()
        self.xi = 0.0
        self.u = 0.0
        self.x1, self.x2 = 0.0, position_pct
        if self.closed is not None:
            self.closed.reset()
        self.phase = SeatPhase.OFF
        self.landing = 0
        self._f_open = None
        self._restart_trajectory(position_pct)

    def _restart_trajectory(self, position_pct: float) -> None:
        """The reference trajectory starts again at rest at ``position_pct``."""
        self.r_pct, self.r_speed = position_pct, 0.0
        self._r_hist.clear()

    def _trajectory(self, demand_pct: float) -> tuple[float, float, float]:
        """Advance the reference one sample; (position, speed) one dead time ago, feed-forward now."""
        p = self.p
        wn = p.ref_wn
        assert wn is not None
        vmax = p.ref_speed_max_pct_s
        v_target = 0.5 * wn * (demand_pct - self.r_pct)
        v_target = vmax if v_target > vmax else (-vmax if v_target < -vmax else v_target)
        a = 2.0 * wn * (v_target - self.r_speed)
        self.r_pct += p.Ts * (self.r_speed + 0.5 * p.Ts * a)
        self.r_speed += p.Ts * a
        hist = self._r_hist
        hist.append((self.r_pct, self.r_speed))
        r_then, v_then = hist[0]
        u_ff = (self.r_speed + p.T_motor * a) / p.K_motor
        return r_then, v_then, u_ff

    def _new_history(self) -> deque[float]:
        # commands sent, newest last: the dead time plus the longest measurement lag
        n = self.p.delay_steps + MAX_LAG_STEPS + 1
        return deque([0.0] * n, maxlen=n)

    def set_measurement_lag(self, tau_s: float) -> None:
        """The measured position lags the valve by ``tau_s`` (a low-pass in front of the controller)."""
        if tau_s != self.tau_s:
            self.tau_s = tau_s
            self._d = min(max(round(tau_s / self.p.Ts), 0), MAX_LAG_STEPS)

    def _now(self, x1: float, x2: float) -> tuple[float, float]:
        """The state now from the observer's estimate of d samples ago (the commands in between known)."""
        hist = self._u_hist
        f11, f12, g1 = self._f11, self._f12, self._g1
        f21, f22, g2 = self._f21, self._f22, self._g2
        w = (self.li * self.xi if self.p.load_in_model else 0.0) - self.p.load_ff_pct
        m = self.p.delay_steps + self._d
        for j in range(self._d):
            u = hist[-(m - j)] + w  # the command acting on the motor d - j samples ago, plus the load
            x1, x2 = f11 * x1 + f12 * x2 + g1 * u, f21 * x1 + f22 * x2 + g2 * u
        return x1, x2

    def step(self, measured_pct: float, demand_pct: float) -> float:
        """One sample: measured position in, PWM duty % out."""
        obs = self.observer
        if obs is None:
            self.reset(measured_pct)
            obs = self.observer
            assert obs is not None  # for the type checker: reset() sets it
        x1, x2_lag = obs.update(measured_pct)
        x2 = x2_lag
        if self._d and self.phase is not SeatPhase.SEATED:
            x1, x2 = self._now(x1, x2_lag)
        self.x1, self.x2 = x1, x2
        p = self.p
        zh = self._z_hist
        zh.append(measured_pct)
        v = self.v_meas = (zh[-1] - zh[0]) / ((len(zh) - 1) * p.Ts) if len(zh) > 1 else 0.0
        if -p.rest_speed_pct_s < v < p.rest_speed_pct_s:
            self._rest_samples += 1
            if self._rest_samples == self._stall_samples:
                self._xi_stuck = self.xi  # stuck from here: what the integral holds now
        else:
            if self._rest_samples >= self._stall_samples and p.breakaway_cut:
                # broken away: it took static friction to move it, Coulomb friction keeps it moving,
                # and the difference, held on in the integral, would carry it past the demand
                self.xi -= p.breakaway_cut * (self.xi - self._xi_stuck)
            self._rest_samples = 0
        ref, u_lo, u_hi = demand_pct, p.duty_min - 50.0, p.duty_max - 50.0
        phase = SeatPhase.OFF
        landing = 0
        tp: TighteningParams | None = None
        if self.closed is not None and demand_pct >= self.closed.p.closed_demand_pct:
            tp = self.closed.p
            ref = 100.0  # the learned closed stop
            sl = p.soft_landing
            landing = landing_stop(sl, x2, x1, v, ref) if sl is not None else 0
            was = self.phase
            phase = self.closed.update(demand_pct, x2, landing == 1)
            if phase is SeatPhase.LANDING and v > p.rest_speed_pct_s:
                self._learn_opening_force(v)
            elif phase is SeatPhase.SEATED and was is not SeatPhase.SEATED and self._f_open is not None:
                # on the seat the integral holds what the landing was driving against
                self.xi = self._f_open / self.li
        else:
            if self.closed is not None:
                self.closed.reset()
                self._f_open = None
            sl = p.soft_landing
            if sl is not None and not sl.band_pct < ref < 100.0 - sl.band_pct:
                landing = landing_stop(sl, x2, x1, v, ref)
        self.phase, self.landing = phase, landing
        v_ref, u_ff = 0.0, 0.0
        if p.ref_wn is not None:
            if tp is None:
                ref, v_ref, u_ff = self._trajectory(ref)
            else:  # onto the seat: tightening's own phases
                self._restart_trajectory(x2)
        e = ref - x2
        # The integral and the friction feed-forward see the error of the estimate consistent
        # with the measurement (d samples back): at rest the prediction to now carries the
        # observer's speed bias times the lag, and integrating that would leave it as an offset.
        e_lag = ref - x2_lag
        if tp is not None and phase is SeatPhase.APPROACH:
            # drive onto the seat at full speed; the integrator must not see this error
            return self._output(obs, -tp.approach_drive_pct, u_lo, u_hi, e_lag, integrate=False)
        u = self.l2 * e - self.l1 * (x1 - v_ref) - self.li * self.xi + u_ff + p.load_ff_pct
        dither = 0.0
        if p.dither_pct and tp is None and not landing:
            dither = self.dither.step(self._rest_samples, e_lag, demand_pct)
        elif self.dither.active:
            self.dither.reset()  # near a stop or onto the seat: soft-landing and tightening act alone
        if p.friction_ff_pct:
            # the friction to overcome acts against the motion the error asks
            # for; ramped, not sign(e), so sensor noise at rest cannot toggle it
            ramp = e_lag / p.friction_ff_band_pct + v_ref / p.rest_speed_pct_s
            ramp = 1.0 if ramp > 1.0 else (-1.0 if ramp < -1.0 else ramp)
            u += ramp * p.friction_ff_pct * (1.0 if self.l2 > 0.0 else -1.0)
        if tp is not None and phase is SeatPhase.SEATED:
            # the holding value: on the seat the valve is at rest and the net force on it zero,
            # whatever the observer's model (which knows no seat) would make of the command; so
            # the hold acts on the error of the estimate consistent with the measurement, and
            # without a speed term.  Bounded (the seat can take an error the loop cannot remove),
            # then tightening beyond it.
            u = self.l2 * e_lag - self.li * self.xi
            lim = tp.hold_limit_pct
            hold = min(max(u, -lim), lim)
            self.hold_pct = 50.0 + hold
            self.landing = 0  # on the seat soft-landing no longer limits: tightening goes beyond
            # one-sided: it learns the force that lifts the valve off its seat, but a valve pressed
            # on the seat must not unwind it; beyond a dead band, or it would ratchet up on noise
            if e_lag > tp.lift_band_pct:
                self._integrate(e_lag, 0 if hold == u else (1 if u > lim else -1), p.integral_band_pct)
            return self._output(obs, hold - tp.tighten_pct, u_lo, u_hi, e_lag, integrate=False, seated=True)
        if landing and p.soft_landing is not None:
            lim = p.soft_landing.duty_limit_pct
            u_lo, u_hi = max(u_lo, -lim), min(u_hi, lim)
        u += dither
        return self._output(obs, u, u_lo, u_hi, e_lag, integrate=True)

    def _output(
        self, obs: Observer, u: float, u_lo: float, u_hi: float, e: float, integrate: bool, seated: bool = False
    ) -> float:
        """Saturate, integrate (conditionally), tell the observer, return the duty %."""
        p = self.p
        if u > u_hi:
            sat = 1
            u = u_hi
        elif u < u_lo:
            sat = -1
            u = u_lo
        else:
            sat = 0
        if integrate:
            # near the demand; or stuck short of it (static friction and the opening forces can
            # hold the valve where the proportional part alone cannot move it: integrate until
            # it does)
            stuck = self._rest_samples >= self._stall_samples
            vmax = p.integral_speed_max_pct_s
            if vmax is None or -vmax < self.v_meas < vmax:
                if stuck:
                    self._integrate(e, sat, p.stall_band_pct, p.stall_integral_gain)
                else:
                    self._integrate(e, sat, p.integral_band_pct)
        self.u = u
        self._predict(obs, u, seated)
        return 50.0 + u

    def _learn_opening_force(self, v: float) -> None:
        # Moving slowly onto the seat, the closing drive balances the opening forces (exhaust,
        # return spring) plus the Coulomb friction plus what keeps the speed: the opening force
        # is the drive less the other two, averaged over ~20 ms.  At rest on the seat the
        # integral's holding value must equal it, whatever static friction would tolerate.
        p = self.p
        drive = -self._u_hist[-1 - p.delay_steps]  # closing drive acting on the motor now
        f = drive - p.friction_ff_pct - v / abs(p.K_motor)
        self._f_open = f if self._f_open is None else self._f_open + 0.05 * (f - self._f_open)

    def _integrate(self, e: float, sat: int, band: float, gain: float = 1.0) -> None:
        # within the band, and unless saturated where the error would drive it further
        d_xi = gain * e * self.p.Ts
        if -band <= e <= band and (sat == 0 or (sat > 0) != (-self.li * d_xi > 0)):
            self.xi += d_xi

    def _predict(self, obs: Observer, u: float, seated: bool = False) -> None:
        hist = self._u_hist
        hist.append(u)
        if seated:
            obs.predict(0.0)  # on the seat: no net force, the valve stays
            return
        # the observer lives d samples back: the command acting then was sent delay + d samples ago
        w = (self.li * self.xi if self.p.load_in_model else 0.0) - self.p.load_ff_pct
        obs.predict(hist[-1 - self.p.delay_steps - self._d] + w)

    def hold_open_loop(self, duty_pct: float, measured_pct: float) -> None:
        """Track an externally chosen duty (open loop) so the observer stays right."""
        obs = self.observer
        if obs is None:
            self.reset(measured_pct)
            obs = self.observer
            assert obs is not None  # for the type checker: reset() sets it
        x1, x2 = obs.update(measured_pct)
        self.x1, self.x2 = self._now(x1, x2) if self._d else (x1, x2)
        self.u = duty_pct - 50.0
        self._restart_trajectory(self.x2)  # closed loop resumes from here
        self._predict(obs, self.u)
