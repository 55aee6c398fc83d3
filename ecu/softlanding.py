"""Soft-landing and tightening of the electric wastegate (paper, "Complementary
Electric Wastegate Features"; the behaviour of fig. 13).

Pure and clock-free: what the position controller asks here each sample is
a function of its own estimate (position ``x2`` %, speed ``x1`` %/s, 100 % =
closed, speed positive = closing) and of the demand.  PWM convention of the
electric actuator: 50 % is idle, ``u = PWM - 50`` below zero closes.

**Closed demand.**  A demand of fully closed (``closed_demand_pct`` and
above) is not a position set point but "put the valve on its seat": the
seat moves with the turbine-housing temperature and the learned stop has a
tolerance, so a set point at the learned stop would either stop short of a
seat that moved in (a leaking wastegate) or wind the integrator up against
one that moved out.  The valve is therefore driven onto the seat in phases:

* ``APPROACH``: full closing drive (``approach_drive_pct`` from idle), the
  fastest close a boost build-up can get; the integrator is frozen.
* ``LANDING``: from where soft-landing (below) first acts until the seat:
  the position loop aims at the learned stop.  It stays LANDING if the
  valve sticks short of the seat (soft-landing lets go of a valve that is
  not moving, for the loop to push it free): there is no second approach.
  Meanwhile the controller learns the opening force the valve is driven
  against: moving slowly, the closing drive balances it plus the Coulomb
  friction plus what keeps the speed.
* ``SEATED``: the estimate within ``seat_band_pct`` of the learned stop for
  ``seat_samples`` in a row, latched while closed is demanded.  The
  integral is set to hold the learnt opening force (at rest the valve would
  accept anything within static friction, so the loop itself cannot tell);
  the holding value is the loop on the learned stop, with no speed term (the
  observer's model knows no seat), bounded to idle +- ``hold_limit_pct``;
  its integral only grows, and only when the valve lifts off by more than
  ``lift_band_pct`` (pressed on the seat it does not move, so nothing
  undoes the tightening, and noise cannot ratchet it).  **Tightening** adds
  ``tighten_pct`` (the paper's 5 %) of closing PWM beyond that holding
  value, so that the valve presses on its seat and seals.  Soft-landing no
  longer limits: in fig. 13 the PWM steps from the 40 % limit to 35 % when
  tightening starts.

**Soft-landing** protects the gear train from crashing into the hard stops:
near a stop and moving toward it, the PWM is limited to idle
+- ``duty_limit_pct`` (the paper's 40-60 %).  "Moving" is the measured
speed (the observer's carries the unmodelled forces as a bias at rest).
"Near" includes a look-ahead of ``lookahead_s`` times the speed: a command
acts only after the motor's dead time (19 ms) and the motor's own damping
takes about one time constant (25 ms) to remove most of the speed, so at
full speed (~800 %/s) the limit starts some 40 % of travel before the
stop, at creep speed only ``band_pct`` before it.  It acts only when the
reference lies in the band at that stop: a step to 85 % is braked by the
position loop itself, and limiting its braking would make it overshoot.

Why the limit lands softly: with 10 % drive the valve creeps at most at
K_motor * (10 - friction) = ~170 %/s, and the position loop, aiming at the
stop, brakes within the same limit: 32-34 %/s at the seat on the bench at
2400 rpm, against 765-863 %/s when the approach drive meets the seat.  With
the return spring and full-load exhaust force together above 10 % the
limited drive can stall short of the seat; the loop then pushes it on in
steps (soft-landing releases a valve at rest).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from dbc.errors import ConfigError


class SeatPhase(enum.IntEnum):
    """Where a closed demand is in its sequence."""

    OFF = 0  # no closed demand: plain position control
    APPROACH = 1
    LANDING = 2
    SEATED = 3


@dataclass(frozen=True)
class SoftLandingParams:
    """Soft-landing near the end stops (positions in % of travel, PWM in %)."""

    band_pct: float = 5.0  # distance from a stop within which it acts (at rest)
    duty_limit_pct: float = 10.0  # |PWM - 50| limit inside the band: 40-60 %
    lookahead_s: float = 0.044  # dead time + motor time constant
    speed_min_pct_s: float = 5.0  # slower than this is "at rest", not "moving toward"

    def __post_init__(self) -> None:
        if not 0.0 < self.band_pct < 50.0:
            raise ConfigError("soft-landing: band_pct must be in (0, 50)")
        if not 0.0 < self.duty_limit_pct < 50.0:
            raise ConfigError("soft-landing: duty_limit_pct must be in (0, 50)")
        if self.lookahead_s < 0.0 or self.speed_min_pct_s < 0.0:
            raise ConfigError("soft-landing: lookahead_s and speed_min_pct_s must be >= 0")


@dataclass(frozen=True)
class TighteningParams:
    """Closed-demand handling and tightening (positions in %, PWM in %, speeds in %/s)."""

    closed_demand_pct: float = 99.5  # a demand at or above this means "fully closed"
    tighten_pct: float = 5.0  # extra closing PWM beyond the holding value (paper: 5 %)
    approach_drive_pct: float = 50.0  # closing drive of the approach, from idle
    seat_band_pct: float = 0.5  # within this of the learned stop for seat_samples in a row: seated
    seat_samples: int = 10
    hold_limit_pct: float = 20.0  # the holding value is bounded to idle +- this (anti-windup)
    lift_band_pct: float = 0.1  # seated, the valve counts as lifted off beyond this (5 sigma of noise)

    def __post_init__(self) -> None:
        if not 90.0 <= self.closed_demand_pct <= 100.0:
            raise ConfigError("tightening: closed_demand_pct must be in [90, 100]")
        if not 0.0 <= self.tighten_pct <= 20.0:
            raise ConfigError("tightening: tighten_pct must be in [0, 20]")
        if not 0.0 < self.approach_drive_pct <= 50.0 or not 0.0 < self.hold_limit_pct <= 50.0:
            raise ConfigError("tightening: approach_drive_pct and hold_limit_pct must be in (0, 50]")
        if self.seat_band_pct <= 0.0 or self.seat_samples < 1 or self.lift_band_pct < 0.0:
            raise ConfigError("tightening: need seat_band_pct > 0, seat_samples >= 1 and lift_band_pct >= 0")


def landing_stop(p: SoftLandingParams, x2: float, x1: float, v_meas: float, ref: float) -> int:
    """Which stop soft-landing acts at: +1 closed (100 %), -1 open (0 %), 0 none.

    ``x2``/``x1``: estimated position % and speed %/s (positive closing), the
    speed for the look-ahead (timely); ``v_meas``: the measured speed %/s
    for "moving toward it" (the estimate carries the unmodelled forces as a
    bias at rest); ``ref``: the position the loop is heading for.  A valve
    stuck near the stop is not moving toward it: the loop may push it free.
    """
    edge = 100.0 - p.band_pct
    if ref >= edge and v_meas > p.speed_min_pct_s and x2 + max(x1, 0.0) * p.lookahead_s >= edge:
        return 1
    edge = p.band_pct
    if ref <= edge and v_meas < -p.speed_min_pct_s and x2 + min(x1, 0.0) * p.lookahead_s <= edge:
        return -1
    return 0


class ClosedDemand:
    """The phase of a closed demand (see the module docstring); one :meth:`update` per sample."""

    def __init__(self, params: TighteningParams) -> None:
        self.p = params
        self.phase = SeatPhase.OFF
        self._in_band = 0

    def update(self, demand_pct: float, x2: float, landing: bool) -> SeatPhase:
        """Advance the phase with this sample's demand and position estimate %; ``landing``: soft-landing acts.

        Seated is decided on the position alone: while the valve is driven into
        its stop the observer's speed is no guide (its model knows no stop).
        """
        p = self.p
        if demand_pct < p.closed_demand_pct:
            self.reset()
            return self.phase
        if self.phase is not SeatPhase.SEATED:
            self._in_band = self._in_band + 1 if x2 >= 100.0 - p.seat_band_pct else 0
            if self._in_band >= p.seat_samples:
                self.phase = SeatPhase.SEATED
            elif landing or self.phase is SeatPhase.LANDING:
                # landing once begun goes on, also while the valve sticks short of the seat
                # (soft-landing lets go then, for the loop to push it free): no second approach
                self.phase = SeatPhase.LANDING
            else:
                self.phase = SeatPhase.APPROACH
        return self.phase

    def reset(self) -> None:
        """Forget the sequence (no closed demand, or a controller restart)."""
        self.phase = SeatPhase.OFF
        self._in_band = 0
