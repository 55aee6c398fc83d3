"""Direction-aware position controller of the vacuum wastegate (beyond the paper: its conclusion 5).

The paper's PI (eq. 19/20) treats the actuator as one first-order lag.  The
emulator, like the engine-bench unit of fig. 6, is not one:

1. a closing stroke has two phases: the EPC's main vent works only while the
   pressure error is large, so a closing duty step jumps most of the way in
   about 50 ms and then creeps on the bleed orifice (time constant near
   0.6 s); the PI's integral has to push the duty through that creep
   (fig. 17: first reach 0.8-1.2 s after the step);
2. the creep disappears while the duty is saturated at 100 % (the solenoid
   holds the main vent open): the valve then closes as fast as it opens;
3. opening (evacuation, helped by the exhaust flow) is fast, 0.15 s to 90 %
   open loop, and has no second phase;
4. the EPC has a play of about 2 % duty each way (fig. 3), which varies
   from unit to unit; f_wg (eq. 6) is wrong by a few % of position on any
   particular unit and operating point.

So the fast direction is always opening, and the law is built to finish
every move with an opening:

* **Closing pulse** (facts 1, 2): a closing step of more than
  ``pulse_min_pct`` drives 100 % duty until the position, extrapolated
  ``t_lead_s`` ahead with the speed estimate, reaches the demand plus
  ``land_close_pct``.  The lead covers the EPC dead time, the solenoid lag
  and the valve's lag behind the pressure.
* **Feed-forward through the inverse static map** f_wg^-1 during a hold of
  ``t_hold_s`` after each step, aimed on the closed side of the demand
  (``land_close_pct`` after a pulse, ``land_open_pct`` - more than f_wg's
  static error - after an opening step), with the play offset on the
  branch the step moved along (``play_comp`` of the identified half-width:
  the ramp identification overstates the play a little, and
  over-compensating a unit with less play would limit-cycle).
* **Trim PI** after the hold, handed over bumplessly: eq. (20)'s
  velocity form (no state grows under saturation), lambda-tuned per
  direction on c1 / (s T + 1), with T = ``T_open_s`` when the error asks for
  opening and T = ``T_creep_s`` when it asks for closing.  Its error is
  low-passed below the exhaust pulsation (with gains that differ by sign,
  zero-mean flutter would integrate to an offset); its integral input is
  clipped to ``band_pct`` and held while the motion under way will carry the
  valve over the demand within ``t_pred_s`` (the lag would only turn the
  integral into overshoot).  An error that keeps one sign for
  ``t_persist_s`` moves the play offset to the other branch at once.
* **Closing re-pulse** (fact 1): left more than ``repulse_pct`` too open, a
  closing correction would creep, so it is made by another pulse, and the
  trim takes the observed static error so that the landing holds.

Everything is pure; ``step`` is called once per sample ``Ts``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from dbc.errors import ConfigError
from ecu import vacuum
from ecu.lambda_pi import SpeedEstimate


class Phase(enum.IntEnum):
    """What the controller is doing."""

    TRACK = 0
    PULSE_CLOSE = 1


@dataclass(frozen=True)
class DirectionAwareParams:
    """Design parameters; the model part is identified (ecu.vacuum), the rest is reasoned in the module docstring."""

    c1: float = vacuum.C1  # eq. (6)
    c2: float = vacuum.C2
    hyst_pct: float = vacuum.HYST_PCT  # identified play half-width, duty %
    play_comp: float = 0.6  # share of the identified play compensated: see the module docstring
    t_persist_s: float = 0.15  # an error of one sign this long asks the trim to reverse through the play
    e_persist_pct: float = 0.3  # ... if larger than this (sensor noise and flutter stay below)
    t_pred_s: float = 0.12  # the valve's lag behind the duty (EPC dead time, solenoid, evacuation)
    T_open_s: float = 0.08  # opening lag (evacuation + valve)
    T_creep_s: float = 0.6  # the bleed creep of the closing stroke
    lam_open: float = 1.0
    lam_close: float = 1.0
    pulse_min_pct: float = 2.0  # closing steps smaller than this get no pulse
    t_lead_s: float = 0.07  # pulse release lead: EPC dead time + solenoid lag + valve lag
    land_close_pct: float = 0.8  # a closing step aims this much past the demand
    land_open_pct: float = 8.0  # an opening step stops this much short: more than f_wg's static error
    t_hold_s: float = 0.2  # after a step the feed-forward alone acts this long: the pressure is on its way
    repulse_pct: float = 3.0  # tracking this far on the open side calls for another closing pulse
    band_pct: float = 6.0  # the integral is fed the error clipped to this
    trim_max_pct: float = 15.0  # the static map is wrong by less than this
    Ts: float = 0.001
    speed_tau_s: float = 0.005
    error_tau_s: float = 0.02  # trim's error filter: well below the exhaust pulsation (>= 27 Hz at idle)
    u_min: float = 0.0
    u_max: float = 100.0

    def __post_init__(self) -> None:
        taus = (self.T_open_s, self.T_creep_s, self.Ts, self.speed_tau_s, self.error_tau_s)
        if min(*taus, self.lam_open, self.lam_close) <= 0.0:
            raise ConfigError("direction-aware: time constants, lambdas and Ts must be > 0")
        if self.hyst_pct < 0.0 or not 0.0 <= self.play_comp <= 1.0:
            raise ConfigError("direction-aware: hyst_pct must be >= 0 and play_comp in [0, 1]")
        if min(self.pulse_min_pct, self.band_pct, self.trim_max_pct) <= 0.0:
            raise ConfigError("direction-aware: pulse_min_pct, band_pct and trim_max_pct must be > 0")
        if min(self.t_lead_s, self.land_close_pct, self.land_open_pct, self.t_hold_s) < 0.0:
            raise ConfigError("direction-aware: t_lead_s, land_close_pct, land_open_pct and t_hold_s must be >= 0")
        if not 0.0 <= self.u_min < self.u_max <= 100.0:
            raise ConfigError("direction-aware: need 0 <= u_min < u_max <= 100")
        vacuum.StaticMap(self.c1, self.c2)


class DirectionAwareController:
    """Closing pulse + inverse-map feed-forward with play compensation + direction-scheduled trim PI."""

    def __init__(self, params: DirectionAwareParams | None = None) -> None:
        self.p = p = params or DirectionAwareParams()
        self.fmap = vacuum.StaticMap(p.c1, p.c2)
        # lambda tuning per direction on the model c1 / (s T + 1): gain
        # 1 / (c1 lam), integral time T; per sample the integral adds k Ts / T e
        self._k_open = 1.0 / (p.c1 * p.lam_open)
        self._k_close = 1.0 / (p.c1 * p.lam_close)
        self._ki_open = self._k_open * p.Ts / p.T_open_s
        self._ki_close = self._k_close * p.Ts / p.T_creep_s
        self._hold_n = round(p.t_hold_s / p.Ts)
        self._persist_n = round(p.t_persist_s / p.Ts)
        self._persist = 0
        self._hold = 0  # samples left in which only the feed-forward acts
        self._e_prev: float | None = None
        self._e_f: float | None = None  # low-passed error
        self._de = 0.0  # its rate, %/s
        self._a_err = p.Ts / (p.error_tau_s + p.Ts)
        self._land = 0.0  # % more closed than the demand the feed-forward aims at meanwhile
        self._h = p.hyst_pct * p.play_comp
        self._speed = SpeedEstimate(p.Ts, p.speed_tau_s)
        self.phase = Phase.TRACK
        self.trim = 0.0  # duty % on top of the feed-forward
        self.u = self.fmap.f_wg_inv(50.0)
        self._dir = 0  # hysteresis branch of the present step: +1 duty rising, -1 falling, 0 unknown
        self._demand: float | None = None
        self.x1 = 0.0
        self.x2 = 0.0

    def reset(self, position_pct: float) -> None:
        """Start at a measured position, tracking, with no trim."""
        self._speed.reset(position_pct)
        self.phase = Phase.TRACK
        self.trim = 0.0
        self.u = self.fmap.f_wg_inv(position_pct)
        self._dir = 0
        self._hold = 0
        self._persist = 0
        self._e_prev = None
        self._e_f = None
        self._de = 0.0
        self._land = 0.0
        self._demand = None
        self.x1, self.x2 = 0.0, position_pct

    def step(self, measured_pct: float, demand_pct: float) -> float:
        """One sample: measured position in, EPC duty % out."""
        p = self.p
        x1 = self._speed.update(measured_pct)
        self.x1, self.x2 = x1, measured_pct
        if demand_pct != self._demand:
            if self._demand is not None:  # a step, not the first demand after a reset
                if demand_pct - measured_pct > p.pulse_min_pct:
                    self.phase = Phase.PULSE_CLOSE
                closing = demand_pct > measured_pct
                self._hold = self._hold_n
                self._land = p.land_close_pct if closing else p.land_open_pct
                self._dir = 1 if closing else -1
            self._demand = demand_pct
        if self.phase is Phase.PULSE_CLOSE:
            if measured_pct + x1 * p.t_lead_s < demand_pct + p.land_close_pct:
                self.u = p.u_max
                return self.u
            self.phase = Phase.TRACK
            self._hold = self._hold_n
            self._dir = -1  # the regulator comes down from the top
        # the trim sees the error below the exhaust pulsation (the flap's
        # flutter): with gains that differ by sign, zero-mean flutter would
        # otherwise integrate to an offset
        e_raw = demand_pct - measured_pct
        e = self._e_f = e_raw if self._e_f is None else self._e_f + self._a_err * (e_raw - self._e_f)
        opening = e < 0.0
        ff = self.fmap.f_wg_inv(demand_pct)
        if self._hold:
            # the step itself: feed-forward to a point on the closed side
            self._hold -= 1
            u_d = self.fmap.f_wg_inv(demand_pct + self._land) + self.trim
            if not self._hold:
                # bumpless hand-over: the landing offset becomes trim, which
                # the PI then takes off from the closed side
                self.trim = min(max(u_d - ff, -p.trim_max_pct), p.trim_max_pct)
                self._land = 0.0
                self._e_prev = e
                self._de = 0.0
        elif e > p.repulse_pct:
            # settled too open: f_wg is off here by about e.  The closing move
            # would creep, so it is made by a pulse, and the trim takes the
            # lesson so that the pulse's landing holds
            self.trim = min(max(self.trim + e / p.c1, -p.trim_max_pct), p.trim_max_pct)
            self.phase = Phase.PULSE_CLOSE
            self.u = p.u_max
            return self.u
        else:
            # the trim: eq. (20)'s velocity-form PI, in the direction's own
            # tuning, its integral fed with the error clipped to the band so
            # a large landing offset is taken off at a pace the lag can follow
            e_prev = e if self._e_prev is None else self._e_prev
            self._e_prev = e
            band = p.band_pct
            e_int = band if e > band else (-band if e < -band else e)
            # the error's rate, filtered once more: when the motion under way
            # will carry the valve over the demand within the lag, the
            # integral holds (it would only build an overshoot)
            self._de += self._a_err * ((e - e_prev) / p.Ts - self._de)
            if p.t_pred_s and (e + self._de * p.t_pred_s) * e < 0.0:
                e_int = 0.0
            if opening:
                self.trim += self._k_open * (e - e_prev) + self._ki_open * e_int
            else:
                self.trim += self._k_close * (e - e_prev) + self._ki_close * e_int
            self.trim = min(max(self.trim, -p.trim_max_pct), p.trim_max_pct)
            u_d = ff + self.trim
        if not self._hold:
            # an error that keeps asking for the other direction: cross the
            # play at once instead of integrating through it
            want = 1 if e > p.e_persist_pct else (-1 if e < -p.e_persist_pct else 0)
            if want and want != self._dir:
                self._persist += 1
                if self._persist >= self._persist_n:
                    self._dir, self._persist = want, 0
            else:
                self._persist = 0
        # inverse play on the branch the duty moves along: the regulator follows at once
        u = u_d + self._dir * self._h
        # clipped; nothing accumulates beyond the limit: the trim is bounded
        u = p.u_max if u > p.u_max else (p.u_min if u < p.u_min else u)
        self.u = u
        return u

    def hold_open_loop(self, duty_pct: float, measured_pct: float) -> None:
        """Track an externally chosen duty; closing the loop again starts from it."""
        self.u = min(max(duty_pct, self.p.u_min), self.p.u_max)
        self._dir = 0
        self.x1 = self._speed.update(measured_pct)
        self.x2 = measured_pct
        self._demand = None
        self._hold = 0
        self._e_prev = None
        self._e_f = None
        self.phase = Phase.TRACK
        self.trim = 0.0
