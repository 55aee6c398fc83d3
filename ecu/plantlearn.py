"""The ECU learns its motor: eq. (1) identified from a breakaway test and square pulses it plays itself.

A production ECU cannot be told each unit's gain, time constant, dead time
and friction; across a spread of units (K and T x0.7-1.3, friction
x0.5-2.5, dead time 15-25 ms) the one shipped design misses the fig. 14/15
settling bound or the small steps' on about four units in ten.  So, asked
for it (Demand_Request PLANT_LEARN, or the bench's end-of-line run), the
ECU runs the paper's identification (fig. 1) on its own actuator, as on a
rig, with the position controller of its calibration holding the valve in
between:

1. **Hold** at ``hold_pct`` (closed loop) for ``hold_s``.
2. **Breakaway test**, each way: from the duty that holds the valve, the
   duty ramps at ``ramp_pct_s`` until the valve has moved ``break_move_pct``;
   a closed-loop hold of ``rehold_s`` follows each.  The two duties where it
   broke away are the edges of the static friction band: half their
   difference is the static friction, their midpoint the duty that balances
   return spring and exhaust force.  (The ramp goes on through the dead time
   before the movement shows, so the band reads wider by the ramp rate times
   that lag: about 0.15 % PWM at 5 %/s.)
3. **Pulses**: open loop, the square pulses :data:`PULSES` around the
   balancing duty; every sample's commanded duty and measured position (the
   raw sensor, not the pulsation filter's output: the filter's lag is not the
   motor's) are recorded.
4. **Fit**: eq. (1) with Coulomb friction and an input offset, the static
   friction the breakaway test measured (:func:`ecu.ident.fit_steps`), one
   dead time's least squares per sample, while the valve is held in closed
   loop where the pulses left it.  The model starts at rest ``fit_from_s``
   into the record, within the first rest at the balancing duty: the closed
   loop before can leave a low-friction unit moving, and a model started at
   the record's first sample then explains that movement with a gain and a
   time constant 20-30 % too high.  Without the breakaway test the fit takes
   static friction as large as Coulomb friction, and on units whose static
   friction is well above it the hold between the pulses, which it cannot
   explain, pulls T low and the dead time high.
5. The model is accepted if it is plausible (its eq. (2) fit at least
   ``min_fit_pct``, each parameter within its range); the ECU then redesigns
   its observer, LQR and friction feed-forward for it (:mod:`ecu.adapt`) and
   keeps it (its non-volatile memory: ``EcuConfig.plant`` on the next start).
   A refused or interrupted learning keeps the previous design and says why.

Pure and clock-free: :meth:`PlantLearn.command` takes the time, the measured
position and the position controller, and gives the duty.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Generator
from dataclasses import dataclass
from typing import Any

import numpy as np

from dbc.errors import ConfigError
from ecu.ident import FitResults, Model, finish_fit, fit_results, fit_steps

# (duration s, duty deviation %): pulses of both signs around a duty that holds the valve, as in fig. 1
PULSES: tuple[tuple[float, float], ...] = (
    (0.20, 0.0), (0.06, 18.0), (0.20, 0.0), (0.06, -18.0), (0.15, 0.0), (0.04, 24.0), (0.20, 0.0),
    (0.04, -24.0), (0.20, 0.0), (0.08, 12.0), (0.15, 0.0), (0.08, -12.0), (0.20, 0.0),
)  # fmt: skip


@dataclass(frozen=True)
class PlantLearnParams:
    """The learning experiment and what a plausible result is."""

    hold_pct: float = 50.0  # mid travel: room for the pulses both ways
    hold_s: float = 0.6  # the first closed-loop hold
    rehold_s: float = 0.3  # the closed-loop holds after each breakaway test
    ramp_pct_s: float = 5.0  # breakaway test: the duty ramps away from the holding duty this fast ...
    break_move_pct: float = 0.3  # ... until the valve has moved this far (> 7 sigma of the sensor's noise)
    break_max_pct: float = 20.0  # ... or fails beyond this deviation
    pulses: tuple[tuple[float, float], ...] = PULSES
    # the fit starts here in the pulses' record, the valve at rest at the balancing duty: the closed
    # loop before may have left it moving (a low-friction unit hunting under a design for another)
    fit_from_s: float = 0.15
    min_fit_pct: float = 80.0  # eq. (2) on the learning pulses
    K_min: float = -200.0  # (%/s) per % PWM (negative: above 50 % opens)
    K_max: float = -2.0
    T_min_s: float = 0.003
    T_max_s: float = 0.2
    L_max_s: float = 0.06
    Ts: float = 0.001

    def __post_init__(self) -> None:
        if not 10.0 <= self.hold_pct <= 90.0 or self.hold_s <= 0.0 or self.rehold_s <= 0.0:
            raise ConfigError("plant learning: need 10 <= hold_pct <= 90 and hold times > 0")
        if self.ramp_pct_s <= 0.0 or self.break_move_pct <= 0.0 or self.break_max_pct <= 0.0:
            raise ConfigError("plant learning: the breakaway test needs a ramp, a movement and a limit > 0")
        if not self.pulses or any(d <= 0.0 or abs(v) > 45.0 for d, v in self.pulses):
            raise ConfigError("plant learning: pulses need durations > 0 and |deviation| <= 45 % PWM")
        if not (self.K_min < self.K_max < 0.0 and 0.0 < self.T_min_s < self.T_max_s and self.L_max_s > 0.0):
            raise ConfigError("plant learning: need K_min < K_max < 0, 0 < T_min_s < T_max_s and L_max_s > 0")
        first_rest = self.pulses[0][0] if self.pulses and self.pulses[0][1] == 0.0 else 0.0
        if not 0.0 <= self.fit_from_s <= first_rest:
            raise ConfigError("plant learning: fit_from_s must lie within the pulses' first rest (deviation 0)")
        if not 0.0 <= self.min_fit_pct <= 100.0 or self.Ts <= 0.0:
            raise ConfigError("plant learning: need 0 <= min_fit_pct <= 100 and Ts > 0")


class Phase(enum.IntEnum):
    HOLD = 0
    BREAK_OPEN = 1  # duty ramping up (opening) from the holding duty until the valve moves
    REHOLD_1 = 2
    BREAK_CLOSE = 3  # ... and down (closing)
    REHOLD_2 = 4
    PULSES = 5
    FIT = 6
    DONE = 7
    FAILED = 8


CLOSED_LOOP = frozenset({Phase.HOLD, Phase.REHOLD_1, Phase.REHOLD_2, Phase.FIT})


# runs fn(*args) in the background; what it gives back has done() and result() (concurrent.futures)
FitRunner = Callable[..., Any]


class PlantLearn:
    """One run of the plant learning; :meth:`command` (or :meth:`step`) once per sample.

    The fit runs in steps of one dead time per sample (deterministic: simulated time), or, given a
    ``runner`` (the real-time ECU's background worker), all at once beside the control loop, taken
    up on the first sample after it is done.
    """

    def __init__(self, t0: float, params: PlantLearnParams | None = None, runner: FitRunner | None = None) -> None:
        self.p = p = params or PlantLearnParams()
        self.t0 = t0
        self.phase = Phase.HOLD
        self._t_phase = t0
        self.reason = ""
        self.model: Model | None = None
        self.break_open_pct = 50.0  # duty at which the valve broke away opening / closing (once measured)
        self.break_close_pct = 50.0
        self.static_pct = 0.0  # static friction from the breakaway test, % PWM
        self.balance_pct = 50.0  # the duty that balances spring and exhaust force (midway between the two)
        self._ramp_start_pos = 0.0
        self._ramp_from = 50.0
        # the pulses' duty deviation, sample by sample
        self._deviation = [dev for duration, dev in p.pulses for _ in range(max(1, round(duration / p.Ts)))]
        self._k = 0  # sample index within the pulses
        self._duty: list[float] = []
        self._pos: list[float] = []
        self._fit: Generator[None, None, FitResults] | None = None
        self._runner = runner
        self._future: Any = None
        self._fit_start = 0  # the fit's first sample in the record
        self._duty_arr: Any = None
        self._pos_arr: Any = None
        self.t_end: float | None = None
        self._target = p.hold_pct  # where the controller holds the valve

    @property
    def finished(self) -> bool:
        return self.phase >= Phase.DONE

    @property
    def closed_loop(self) -> bool:
        """Whether the position controller holds the valve this sample (the holds and the fit)."""
        return self.phase in CLOSED_LOOP

    def command(self, ctl: Any, t: float, raw_pct: float, position_pct: float) -> float:
        """This sample's duty, with ``ctl`` (the position controller) holding the valve in the closed-loop
        phases: ``raw_pct`` is the unfiltered measurement the learning uses, ``position_pct`` what the
        controller is fed."""
        was_closed = self.closed_loop
        duty = ctl.step(position_pct, self._target) if was_closed else 50.0
        out = self.step(t, raw_pct, duty)
        if self.closed_loop and not was_closed:  # back to closed loop: mid travel, or where the pulses left it
            self._target = position_pct if self.phase is Phase.FIT else self.p.hold_pct
            ctl.reset(position_pct)
            out = ctl.step(position_pct, self._target)
        elif not self.closed_loop:
            ctl.hold_open_loop(out, position_pct)
        return out

    def _enter(self, phase: Phase, t: float) -> None:
        self.phase = phase
        self._t_phase = t

    def step(self, t: float, position_pct: float, duty_pct: float) -> float:
        """One sample: the measured position and the duty the controller would command.

        Returns the duty to command: the controller's in the closed-loop phases,
        the experiment's in open loop.
        """
        p = self.p
        elapsed = t - self._t_phase
        phase = self.phase
        if phase is Phase.HOLD:
            if elapsed < p.hold_s:
                return duty_pct
            self._start_ramp(Phase.BREAK_OPEN, t, position_pct, duty_pct)
            phase = self.phase
        elif phase in (Phase.REHOLD_1, Phase.REHOLD_2):
            if elapsed < p.rehold_s:
                return duty_pct
            if phase is Phase.REHOLD_1:
                self._start_ramp(Phase.BREAK_CLOSE, t, position_pct, duty_pct)
            else:
                self._enter(Phase.PULSES, t)
            phase = self.phase
        if phase in (Phase.BREAK_OPEN, Phase.BREAK_CLOSE):
            return self._ramp(t, position_pct, duty_pct)
        if phase is Phase.PULSES:
            if self._k >= len(self._deviation):
                self._start_fit(t)
                return duty_pct
            duty = min(100.0, max(0.0, round(2.0 * (self.balance_pct + self._deviation[self._k])) / 2.0))
            self._duty.append(duty)
            self._pos.append(position_pct)
            self._k += 1
            return duty
        if phase is Phase.FIT:
            self._fit_step(t)
        return duty_pct

    def _start_ramp(self, phase: Phase, t: float, position_pct: float, duty_pct: float) -> None:
        # from the duty that holds the valve now (it is at rest within its static band there): the duty
        # where it breaks away is then the edge of that band, wherever in it the hold had left it
        self._enter(phase, t)
        self._ramp_start_pos = position_pct
        self._ramp_from = duty_pct

    def _ramp(self, t: float, position_pct: float, duty_pct: float) -> float:
        """The breakaway test: the duty ramps away from the holding duty until the valve moves."""
        p = self.p
        sign = 1.0 if self.phase is Phase.BREAK_OPEN else -1.0
        dev = p.ramp_pct_s * (t - self._t_phase)
        duty = self._ramp_from + sign * dev
        if abs(position_pct - self._ramp_start_pos) < p.break_move_pct:
            if dev > p.break_max_pct:
                self._fail(t, f"the valve did not break away within {p.break_max_pct:g} % PWM of its holding duty")
                return duty_pct
            return duty
        if self.phase is Phase.BREAK_OPEN:
            self.break_open_pct = duty
            self._enter(Phase.REHOLD_1, t)
        else:
            self.break_close_pct = duty
            self._enter(Phase.REHOLD_2, t)
            self.static_pct = max(0.0, 0.5 * (self.break_open_pct - duty))
            self.balance_pct = 0.5 * (self.break_open_pct + duty)
        return duty_pct

    def _start_fit(self, t: float) -> None:
        self._enter(Phase.FIT, t)
        self._duty_arr = np.asarray(self._duty, dtype=float)
        self._pos_arr = np.asarray(self._pos, dtype=float)
        duty, pos, ts, static = self._duty_arr, self._pos_arr, self.p.Ts, self.static_pct
        start = self._fit_start = round(self.p.fit_from_s / ts)
        if self._runner is not None:
            self._future = self._runner(fit_results, duty, pos, ts, static, start)
        else:
            self._fit = fit_steps(duty, pos, ts, static, start)

    def _fit_step(self, t: float) -> None:
        if self._future is not None:
            if not self._future.done():
                return
            future, self._future = self._future, None
            try:
                results = future.result()
            except Exception as exc:  # the worker's failure, whatever it is, ends this learning only
                self._fail(t, f"the fit failed in the background: {type(exc).__name__}: {exc}")
                return
            self._accept(t, results)
            return
        if self._fit is None:
            return
        try:
            next(self._fit)
        except StopIteration as done:
            self._fit = None
            self._accept(t, done.value)
        except (ConfigError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            self._fit = None
            self._fail(t, f"the fit failed: {exc}")

    def _accept(self, t: float, results: Any) -> None:
        p = self.p
        model = finish_fit(
            results,
            self._duty_arr,
            self._pos_arr,
            p.Ts,
            source="ECU plant learning: breakaway test, open-loop pulses",
            static_pct=self.static_pct,
            start=self._fit_start,
        )
        checks = (
            (model.fit_ident_pct >= p.min_fit_pct, f"fit {model.fit_ident_pct:.1f} % < {p.min_fit_pct:g} %"),
            (p.K_min <= model.K_motor <= p.K_max, f"K_motor {model.K_motor:.2f} outside [{p.K_min:g}, {p.K_max:g}]"),
            (p.T_min_s <= model.T_motor <= p.T_max_s, f"T_motor {model.T_motor * 1e3:.1f} ms outside range"),
            (0.0 <= model.L_motor <= p.L_max_s, f"dead time {model.L_motor * 1e3:.1f} ms outside range"),
        )
        for ok, why in checks:
            if not ok:
                self._fail(t, f"implausible model: {why}")
                return
        self.model = model
        self.phase = Phase.DONE
        self.t_end = t

    def _fail(self, t: float, reason: str) -> None:
        self.phase = Phase.FAILED
        self.reason = reason
        self.t_end = t

    def abort(self, t: float, reason: str) -> None:
        """End an unfinished learn (a fault, feedback lost, a request to stop)."""
        if not self.finished:
            self._fit = None
            self._future = None  # a background fit still running is left to finish unread
            self._fail(t, reason)

    @property
    def duration_s(self) -> float:
        return 0.0 if self.t_end is None else self.t_end - self.t0
