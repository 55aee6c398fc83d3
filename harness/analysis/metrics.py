"""Step-response metrics and the model fit of eq. (2).

Conventions (stated because every tool differs):

* rise time: from 10 % to 90 % of the step, first crossings;
* overshoot: largest excursion beyond the final demand, % of the step size;
* settling time: from the step until the response last enters and then
  stays inside a band of +-2 % of the step size around the demand;
* steady-state error: mean |demand - response| over the last ``tail_s``
  seconds of the window, in % position;
* first reach: from the step until the response first reaches (or passes)
  the demand (the paper's "reaches the set reference the first time");
* IAE: integral of |demand - response| dt over the window (trapezoidal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dbc.errors import ConfigError
from harness.analysis.trace import Array


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step response."""

    start_pct: float
    end_pct: float
    rise_time_s: float
    overshoot_pct: float
    settling_time_s: float
    steady_state_error_pct: float
    iae: float
    first_reach_s: float = math.inf  # inf: never reached

    def meets(self, spec: StepSpec) -> bool:
        """Whether these metrics satisfy ``spec``."""
        return all(lo <= value <= hi for _, value, lo, hi in spec.limits(self))


@dataclass(frozen=True)
class StepSpec:
    """Acceptance limits for a step (the fig. 14/15 spec by default)."""

    overshoot_pct: float = 5.0
    settling_s: float = 0.3
    steady_state_error_pct: float = 0.5
    band_frac: float = 0.02
    first_reach_s: float = math.inf  # inf: not bounded

    def limits(self, m: StepMetrics) -> list[tuple[str, float, float, float]]:
        """(figure, value, lower, upper bound) of each figure this spec bounds, on the metrics ``m``."""
        rows = [
            ("overshoot_pct", m.overshoot_pct, -math.inf, self.overshoot_pct),
            ("settling_s", m.settling_time_s, -math.inf, self.settling_s),
            ("steady_state_error_pct", m.steady_state_error_pct, -math.inf, self.steady_state_error_pct),
        ]
        if math.isfinite(self.first_reach_s):
            rows.append(("first_reach_s", m.first_reach_s, -math.inf, self.first_reach_s))
        return rows


def step_metrics(
    t: Array,
    y: Array,
    t_step: float,
    start: float,
    end: float,
    t_end: float,
    band_frac: float = 0.02,
    tail_s: float = 0.1,
) -> StepMetrics:
    """Metrics of the response ``y(t)`` to a step start -> end at ``t_step``, judged until ``t_end``."""
    if end == start:
        raise ConfigError("step metrics need a step (start != end)")
    m = (t >= t_step) & (t < t_end)
    tt, yy = t[m] - t_step, y[m]
    if tt.size < 3:
        raise ConfigError("step metrics: fewer than 3 samples in the window")
    size = end - start
    frac = (yy - start) / size  # 0 before, 1 at the demand, > 1 overshoot
    rise = _first_crossing(tt, frac, 0.9) - _first_crossing(tt, frac, 0.1)
    overshoot = max(0.0, float(np.max(frac)) - 1.0) * 100.0
    outside = np.abs(frac - 1.0) > band_frac
    if not outside.any():
        settling = 0.0
    else:
        last = int(np.nonzero(outside)[0][-1])
        settling = float(tt[last + 1]) if last + 1 < tt.size else math.inf
    err = np.abs(end - yy)
    tail = tt >= tt[-1] - tail_s
    sse = float(np.mean(err[tail]))
    iae = float(np.trapezoid(err, tt))
    first = _first_crossing(tt, frac, 1.0)
    return StepMetrics(start, end, rise, overshoot, settling, sse, iae, first)


def _first_crossing(t: Array, frac: Array, level: float) -> float:
    idx = np.nonzero(frac >= level)[0]
    return float(t[idx[0]]) if idx.size else math.inf


def ripple_rms(t: Array, y: Array, f_hz: float, fs_hz: float = 1000.0, half_width_hz: float = 4.0) -> float:
    """RMS of the component of ``y(t)`` at ``f_hz``, from a Welch spectrum (for the PWM ripple of eq. 13).

    ``y`` is resampled onto a uniform ``fs_hz`` grid (WG_Command comes every
    1 ms, so this is a copy in simulated time), its mean removed, and
    ``scipy.signal.welch`` with 0.5 s Hann segments (2 Hz bins), 50 %
    overlap, gives the power spectral density; its integral over
    ``f_hz`` +- ``half_width_hz`` is the ripple power, the square root its RMS.
    """
    from scipy import signal

    if t.size < 2 or t[-1] - t[0] < 0.5:
        raise ConfigError("ripple: need at least 0.5 s of samples")
    grid = np.arange(t[0], t[-1], 1.0 / fs_hz)
    u = np.interp(grid, t, y)
    nperseg = min(round(0.5 * fs_hz), u.size)
    f, pxx = signal.welch(u - u.mean(), fs=fs_hz, window="hann", nperseg=nperseg, noverlap=nperseg // 2)
    band = (f >= f_hz - half_width_hz) & (f <= f_hz + half_width_hz)
    return math.sqrt(float(np.trapezoid(pxx[band], f[band])))
