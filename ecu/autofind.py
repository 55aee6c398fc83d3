"""Auto-find of the end positions with a CUSUM stop detector, eq. (14).

With the position controller off, the actuator sweeps toward closed, then
toward open; at each end a CUSUM on "position derivative below threshold"
confirms the stop (paper, "Auto-Find End Positions of Wastegate"):

    T[k] = max(0, T[k-1] + r[k-1]),  T[0] = 0                       (14)

r = +1 when |dx/dt| is below ``deriv_threshold_pct_s``, r = -1 when above;
the stop is confirmed when T exceeds the CUSUM threshold ``cusum_T``, and
two conditions make the confirmation that of a stop rather than of a
stall: the sweep is pushing with at least ``drive_confirm_pct`` (more than
full-load exhaust force, return spring and static friction together, so
nothing but a stop can hold the valve), and the means of the two halves of
the last ``press_s`` agree within ``still_pct`` (no slow creep; the flap's
flutter averages out).  The learned stop is the mean sensor voltage over
that window, stored as the voltage that maps to 100 % (closed) or 0 % (open).

Pure and clock-free: :meth:`AutoFind.step` takes the time and the sensor
voltage of one sample (pulsation-filtered by the caller, eq. 13) and returns
the PWM duty; positions are in % of nominal travel (100 = closed) under
the nominal sensor characteristic, speeds in %/s.

Sweep strategy.  The paper sweeps slowly all the way (upper stop after
3.5 s, lower after 6.5 s in fig. 11).  The stops can only lie within a few
% of nominal (unit spread 1.5 % of travel, sensor offset 0.75 %, 1 sigma),
so here the sweep *cruises* at ``v_cruise_pct_s`` through the middle of the
travel and *creeps* at ``v_creep_pct_s`` only within ``creep_zone_pct`` of
the nominal stop, entered early by a look-ahead of ``lookahead_s`` times the
speed (dead time, motor time constant and the speed window: the distance
the valve needs to slow down).  The impact speed is that of the creep, as
with the paper's slow sweep, in well under half the time.  The valve
follows a reference advancing at the sweep speed (feed-forward of the
nominal gain and friction, P and I on the position error), so the speed
does not depend on the unit's gain and friction or on exhaust force and
return spring, a stall is pushed free without a jolt, a helping force is
braked, and on the stop the reference, at most ``lead_max_pct`` ahead,
pushes the valve with up to ``drive_max_creep_pct`` while T builds up.

Derivative: the voltage difference over ``deriv_window_s`` (20 ms): over one
sample the sensor noise would be ~55 %/s, over 20 ms it is ~3 %/s, well
below the 10 %/s threshold, while the 30 %/s creep stays well above it.

Failure is a result, never a hang: no confirmation within
``sweep_timeout_s`` of a sweep, a stop further than ``max_stop_error_pct``
from nominal (a jammed valve confirms at once wherever it sticks), or stops
closer together than ``min_span_pct`` end in ``LearnState.FAILED`` with a
reason; the caller keeps its previous calibration.
"""

from __future__ import annotations

import itertools
from collections import deque
from dataclasses import dataclass

from dbc import values
from dbc.errors import ConfigError

LearnState = values.LearnState  # ECU_Learn.Learn_State, from the DBC (dbc/values.py)


@dataclass(frozen=True)
class AutoFindParams:
    """Thresholds and sweep of the auto-find (positions in % of nominal travel, speeds in %/s)."""

    deriv_threshold_pct_s: float = 10.0  # |dx/dt| below this: r = +1 ("not moving")
    cusum_T: float = 50.0  # CUSUM threshold: 50 samples (50 ms) more at rest than moving
    deriv_window_s: float = 0.02
    v_cruise_pct_s: float = 250.0
    v_creep_pct_s: float = 30.0
    creep_zone_pct: float = 8.0  # creep within this of the nominal stop: > 3 sigma of the spread
    lookahead_s: float = 0.06  # dead time 19 ms + motor time constant 25 ms + half the speed window
    K_motor: float = 20.0  # (%/s) per % PWM, nominal, for the feed-forward
    friction_pct: float = 1.5  # Coulomb friction feed-forward, % PWM
    kp_pos: float = 1.0  # % PWM per % behind the sweep reference (crossover ~20 rad/s, margin ~40 deg)
    ki_pos: float = 5.0  # % PWM per % s: the constant forces (exhaust, spring) in ~0.2 s
    lead_max_pct: float = 10.0  # the reference runs at most this far ahead of the valve
    drive_max_pct: float = 25.0  # largest |PWM - 50| of the cruise: room for full-load exhaust force
    drive_max_creep_pct: float = 20.0  # largest |PWM - 50| of the creep and on the stop
    # a stop is confirmed only while pushing this hard: more than full-load exhaust force (8 %),
    # return spring (3.5 %) and static friction (2.5 %) together
    drive_confirm_pct: float = 16.0
    press_s: float = 0.04  # ... for at least this long,
    still_pct: float = 0.1  # ... its two halves' means this close (the stop voltage is the mean then)
    arm_s: float = 0.1  # CUSUM starts this long after a sweep starts (the valve must get going)
    sweep_timeout_s: float = 3.0
    max_stop_error_pct: float = 15.0
    min_span_pct: float = 70.0
    v_open_nominal: float = 4.5  # V at nominal 0 % (fig. 10)
    v_closed_nominal: float = 0.5  # V at nominal 100 %
    Ts: float = 0.001

    def __post_init__(self) -> None:
        if self.deriv_threshold_pct_s <= 0.0 or self.cusum_T < 1.0:
            raise ConfigError("auto-find: need deriv_threshold_pct_s > 0 and cusum_T >= 1")
        if not 0.0 < self.v_creep_pct_s <= self.v_cruise_pct_s:
            raise ConfigError("auto-find: need 0 < v_creep_pct_s <= v_cruise_pct_s")
        if self.v_creep_pct_s <= 1.5 * self.deriv_threshold_pct_s:
            raise ConfigError("auto-find: the creep must be clearly faster than the derivative threshold")
        if not 0.0 < self.drive_confirm_pct <= self.drive_max_creep_pct <= self.drive_max_pct <= 50.0:
            raise ConfigError("auto-find: need 0 < drive_confirm_pct <= drive_max_creep_pct <= drive_max_pct <= 50")
        if self.K_motor <= 0.0 or self.kp_pos <= 0.0 or self.ki_pos < 0.0:
            raise ConfigError("auto-find: need K_motor > 0, kp_pos > 0 and ki_pos >= 0")
        if self.lead_max_pct <= 0.0:
            raise ConfigError("auto-find: need lead_max_pct > 0")
        if self.Ts <= 0.0 or self.deriv_window_s < self.Ts or self.sweep_timeout_s <= self.arm_s:
            raise ConfigError("auto-find: need Ts > 0, deriv_window_s >= Ts, sweep_timeout_s > arm_s")
        if not 0.0 < self.v_closed_nominal < self.v_open_nominal:
            raise ConfigError("auto-find: need 0 < v_closed_nominal < v_open_nominal")
        if not 0.0 < self.min_span_pct <= 100.0 or self.max_stop_error_pct <= 0.0:
            raise ConfigError("auto-find: need 0 < min_span_pct <= 100 and max_stop_error_pct > 0")


class Cusum:
    """Eq. (14) with r = +1 for a derivative below the threshold, -1 above."""

    def __init__(self, threshold: float) -> None:
        self.threshold = threshold
        self.T = 0.0
        self._r_prev = 0.0  # r[k-1]; T[0] = 0

    def update(self, at_rest: bool) -> bool:
        """Feed r[k]; returns whether T[k] exceeds the threshold (a confirmation)."""
        self.T = max(0.0, self.T + self._r_prev)
        self._r_prev = 1.0 if at_rest else -1.0
        return self.threshold < self.T

    def reset(self) -> None:
        self.T = 0.0
        self._r_prev = 0.0


class AutoFind:
    """One run of the end-stop auto-find; :meth:`step` once per sample until :attr:`finished`."""

    def __init__(self, t_start: float, params: AutoFindParams | None = None) -> None:
        self.p = p = params or AutoFindParams()
        self.t_start = t_start
        self.state = LearnState.SWEEP_CLOSE
        self.reason = ""
        self.v_closed: float | None = None
        self.v_open: float | None = None
        self.t_closed: float | None = None  # time of each confirmation, s since the start
        self.t_end: float | None = None
        self._v_per_pct = (p.v_open_nominal - p.v_closed_nominal) / 100.0
        self._window = max(1, round(p.deriv_window_s / p.Ts))
        self._press: deque[float] = deque(maxlen=max(1, round(p.press_s / p.Ts)))
        self._still_v = p.still_pct * self._v_per_pct
        self._hist: deque[float] = deque(maxlen=self._window + 1)
        self.cusum = Cusum(p.cusum_T)
        self.speed_pct_s = 0.0
        self.position_pct = 0.0
        self.duty_pct = 50.0
        self._t_last = t_start
        self._begin_sweep(t_start)

    def _begin_sweep(self, t: float) -> None:
        self._t_sweep = t
        self._creep = False
        self._xi = 0.0
        self._ref: float | None = None  # set from the first position of the sweep
        self._drive_prev = 0.0
        self._press.clear()
        self.cusum.reset()

    @property
    def finished(self) -> bool:
        """Done or failed: the caller takes over again."""
        return self.state in (LearnState.DONE, LearnState.FAILED)

    @property
    def duration_s(self) -> float:
        """Time from the start to the end (or to now, if still running, as of the last step)."""
        return (self.t_end if self.t_end is not None else self._t_last) - self.t_start

    def step(self, t: float, voltage_v: float) -> float:
        """One sample: the (pulsation-filtered) sensor voltage in, the PWM duty % out."""
        self._t_last = t
        if self.finished:
            return 50.0
        p = self.p
        x = (p.v_open_nominal - voltage_v) / self._v_per_pct  # nominal position %
        self.position_pct = x
        hist = self._hist
        hist.append(voltage_v)
        # speed from the voltage difference over the window; g decreases: closing lowers the voltage
        v = (hist[0] - hist[-1]) / ((len(hist) - 1) * p.Ts * self._v_per_pct) if len(hist) > 1 else 0.0
        self.speed_pct_s = v
        closing = self.state is LearnState.SWEEP_CLOSE
        direction = 1.0 if closing else -1.0
        v_dir = v * direction  # speed in the sweep direction
        if t - self._t_sweep > p.sweep_timeout_s:
            return self._fail(t, f"no stop confirmed within {p.sweep_timeout_s:g} s of the {self.state.name} sweep")
        # cruise, then creep from where the nominal stop's zone is within the look-ahead
        dist = (100.0 - x) if closing else x
        if not self._creep and dist - max(v_dir, 0.0) * p.lookahead_s <= p.creep_zone_pct:
            self._creep = True
        v_target = p.v_creep_pct_s if self._creep else p.v_cruise_pct_s
        if t - self._t_sweep >= p.arm_s:
            at_rest = -p.deriv_threshold_pct_s < v < p.deriv_threshold_pct_s
            # a stop, not a stall: at rest although pushed harder than any exhaust force can hold,
            # and still over the last press_s (not a slow creep onto the stop)
            press = self._press
            if self._drive_prev >= p.drive_confirm_pct:
                press.append(voltage_v)
            else:
                press.clear()
            if self.cusum.update(at_rest) and len(press) == press.maxlen and self._still(press):
                return self._confirm(t)
        drive = self._drive_prev = self._drive(x, direction, v_target)
        # PWM below 50 % closes
        self.duty_pct = 50.0 - direction * drive
        return self.duty_pct

    def _still(self, press: deque[float]) -> bool:
        # the means of the two halves of the window agree: no creep; a flutter of the flap
        # (zero mean over its period, which is shorter than a half) does not count as motion
        half = len(press) // 2
        first = sum(itertools.islice(press, 0, half)) / half
        second = sum(itertools.islice(press, half, None)) / (len(press) - half)
        return abs(first - second) <= self._still_v

    def _drive(self, x: float, direction: float, v_target: float) -> float:
        """Sweep regulation: |PWM - 50| toward the sweep direction for this sample (negative brakes).

        The valve follows a reference that advances at the target speed: feed-forward of the
        nominal gain and friction, plus P and I on the position error.  A valve held back by
        static friction or by a force growing toward the stop falls behind the reference and
        is pushed harder until it breaks away, and no harder once it has caught up; one that a
        force helps along runs ahead of it and is braked.  The reference runs at most
        ``lead_max_pct`` ahead, which bounds the push on the stop.
        """
        p = self.p
        ref = (x if self._ref is None else self._ref) + direction * v_target * p.Ts
        lead = (ref - x) * direction
        if lead > p.lead_max_pct:
            ref = x + direction * p.lead_max_pct
            lead = p.lead_max_pct
        self._ref = ref
        ff = v_target / p.K_motor + p.friction_pct
        drive_max = p.drive_max_creep_pct if self._creep else p.drive_max_pct
        drive = ff + p.kp_pos * lead + self._xi
        # anti-windup: no integration while the drive is at a limit and the error pushes further
        if not ((drive >= drive_max and lead > 0.0) or (drive <= -drive_max and lead < 0.0)):
            self._xi += p.ki_pos * lead * p.Ts
        return min(max(drive, -drive_max), drive_max)

    def _confirm(self, t: float) -> float:
        p = self.p
        v_stop = sum(self._press) / len(self._press)
        x_stop = (p.v_open_nominal - v_stop) / self._v_per_pct
        if self.state is LearnState.SWEEP_CLOSE:
            if abs(x_stop - 100.0) > p.max_stop_error_pct:
                return self._fail(t, f"closed stop confirmed at {x_stop:.1f} % of nominal travel: implausible")
            self.v_closed, self.t_closed = v_stop, t - self.t_start
            self.state = LearnState.SWEEP_OPEN
            self._begin_sweep(t)
            self.duty_pct = 50.0
            return self.duty_pct
        if abs(x_stop) > p.max_stop_error_pct:
            return self._fail(t, f"open stop confirmed at {x_stop:.1f} % of nominal travel: implausible")
        assert self.v_closed is not None  # for the type checker: set when the close sweep ended
        span = (v_stop - self.v_closed) / self._v_per_pct
        if span < p.min_span_pct:
            return self._fail(t, f"stops only {span:.1f} % of nominal travel apart: implausible")
        self.v_open = v_stop
        self.state = LearnState.DONE
        self.t_end = t
        self.duty_pct = 50.0
        return self.duty_pct

    def _fail(self, t: float, reason: str) -> float:
        self.state = LearnState.FAILED
        self.reason = reason
        self.t_end = t
        self.duty_pct = 50.0
        return self.duty_pct

    def abort(self, t: float, reason: str) -> None:
        """End the run as failed from outside (feedback lost, ...)."""
        if not self.finished:
            self._fail(t, reason)
