"""Step metrics and the model fit of eq. (2) on responses with known answers."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from dbc.errors import ConfigError
from ecu.ident import model_fit
from harness.analysis.metrics import StepSpec, ripple_rms, step_metrics


def test_first_order_step_has_textbook_metrics() -> None:
    tau = 0.05
    t = np.arange(0.0, 1.0, 1e-4)
    y = 20.0 + 55.0 * (1.0 - np.exp(-t / tau))
    m = step_metrics(t, y, 0.0, 20.0, 75.0, 1.0)
    assert m.rise_time_s == pytest.approx(tau * math.log(9.0), abs=2e-4)  # 10 -> 90 %
    assert m.settling_time_s == pytest.approx(tau * math.log(50.0), abs=2e-4)  # 2 % band
    assert m.overshoot_pct == 0.0
    assert m.steady_state_error_pct < 1e-6
    assert m.iae == pytest.approx(55.0 * tau, rel=1e-3)


def test_second_order_overshoot_matches_the_damping() -> None:
    zeta, wn = 0.5, 30.0
    t = np.arange(0.0, 2.0, 1e-4)
    wd = wn * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)
    resp = 1 - np.exp(-zeta * wn * t) * np.sin(wd * t + phi) / math.sqrt(1 - zeta**2)
    y = 80.0 - 55.0 * resp  # a downward step 80 -> 25
    m = step_metrics(t, y, 0.0, 80.0, 25.0, 2.0)
    assert m.overshoot_pct == pytest.approx(100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), abs=0.01)
    assert not m.meets(StepSpec())  # 16 % overshoot


def test_never_settling_reports_infinity() -> None:
    t = np.arange(0.0, 1.0, 1e-3)
    y = 50.0 + 10.0 * np.sin(40 * t)
    m = step_metrics(t, y, 0.0, 20.0, 50.0, 1.0)
    assert math.isinf(m.settling_time_s)
    assert not m.meets(StepSpec())


def test_step_metrics_refuse_nonsense() -> None:
    t = np.arange(0.0, 1.0, 1e-3)
    with pytest.raises(ConfigError):
        step_metrics(t, t, 0.0, 10.0, 10.0, 1.0)
    with pytest.raises(ConfigError):
        step_metrics(t, t, 5.0, 10.0, 20.0, 6.0)


def test_model_fit_eq2() -> None:
    rng = np.random.default_rng(2)
    y = np.sin(np.linspace(0, 10, 500))
    assert model_fit(y, y) == 100.0
    assert model_fit(y, np.full_like(y, y.mean())) == pytest.approx(0.0, abs=1e-12)
    noisy = y + rng.normal(0, 0.1, y.size)
    expected = 100 * (1 - np.linalg.norm(y - noisy) / np.linalg.norm(y - y.mean()))
    assert model_fit(y, noisy) == pytest.approx(expected)
    assert 80.0 < model_fit(y, noisy) < 95.0
    with pytest.raises(ConfigError):
        model_fit(np.ones(10), np.ones(10))


def test_the_settling_band_is_two_percent_not_five() -> None:
    """tau = 90 ms: inside 5 % of the step after 3 tau = 0.27 s, inside 2 % only after 3.9 tau = 0.35 s;
    the fig. 14 spec (0.3 s) fails it, as it would pass it with a 5 % band."""
    tau = 0.09
    t = np.arange(0.0, 1.5, 1e-3)
    y = 80.0 - 55.0 * (1.0 - np.exp(-t / tau))
    m = step_metrics(t, y, 0.0, 80.0, 25.0, 1.5)
    assert StepSpec().band_frac == 0.02
    assert m.settling_time_s == pytest.approx(tau * math.log(50.0), abs=1e-3)
    assert not m.meets(StepSpec())
    assert [name for name, value, lo, hi in StepSpec().limits(m) if not lo <= value <= hi] == ["settling_s"]
    m5 = step_metrics(t, y, 0.0, 80.0, 25.0, 1.5, band_frac=0.05)
    assert m5.settling_time_s == pytest.approx(tau * math.log(20.0), abs=1e-3)
    assert m5.meets(StepSpec(band_frac=0.05))


def test_first_reach_is_the_first_time_at_the_demand() -> None:
    zeta, wn = 0.5, 30.0
    t = np.arange(0.0, 2.0, 1e-4)
    wd = wn * math.sqrt(1 - zeta**2)
    resp = 1 - np.exp(-zeta * wn * t) * np.sin(wd * t + math.acos(zeta)) / math.sqrt(1 - zeta**2)
    m = step_metrics(t, 20.0 + 55.0 * resp, 0.0, 20.0, 75.0, 2.0)
    # the underdamped response first crosses 1 where sin(wd t + phi) = 0: t = (pi - phi) / wd
    assert m.first_reach_s == pytest.approx((math.pi - math.acos(zeta)) / wd, abs=2e-4)
    assert not m.meets(StepSpec(overshoot_pct=20.0, settling_s=1.0, first_reach_s=0.05))
    assert m.meets(StepSpec(overshoot_pct=20.0, settling_s=1.0, first_reach_s=0.1))
    # a first-order response never reaches it
    never = step_metrics(t, 20.0 + 55.0 * (1.0 - np.exp(-t / 0.1)), 0.0, 20.0, 75.0, 2.0)
    assert math.isinf(never.first_reach_s)


def test_the_spec_names_its_rows_and_the_metrics_keep_the_step() -> None:
    m = step_metrics(np.arange(0.0, 1.0, 1e-3), np.full(1000, 75.0), 0.0, 20.0, 75.0, 1.0)
    assert (m.start_pct, m.end_pct) == (20.0, 75.0)
    assert [row[0] for row in StepSpec().limits(m)] == ["overshoot_pct", "settling_s", "steady_state_error_pct"]
    rows = StepSpec(first_reach_s=0.5).limits(m)
    assert [row[0] for row in rows][-1] == "first_reach_s" and rows[-1][1:] == (0.0, -math.inf, 0.5)
    with pytest.raises(ConfigError, match=r"^step metrics need a step \(start != end\)$"):
        step_metrics(np.arange(5.0), np.arange(5.0), 0.0, 1.0, 1.0, 5.0)
    with pytest.raises(ConfigError, match=r"^step metrics: fewer than 3 samples in the window$"):
        step_metrics(np.arange(5.0), np.arange(5.0), 3.0, 0.0, 1.0, 5.0)
    assert step_metrics(np.arange(5.0), np.ones(5), 2.0, 0.0, 1.0, 5.0).settling_time_s == 0.0  # 3 are enough
    # on the bounds is within them
    exact = replace(m, overshoot_pct=5.0, settling_time_s=0.3, steady_state_error_pct=0.5)
    assert exact.meets(StepSpec())


def test_times_are_from_the_step() -> None:
    t = np.arange(0.0, 10.0)
    y = np.array([0, 0, 0, 1, 4, 4, 4, 4, 4, 4], dtype=float)
    m = step_metrics(t, y, 2.0, 0.0, 4.0, 10.0, band_frac=0.25)
    assert (m.rise_time_s, m.settling_time_s, m.first_reach_s) == (1.0, 2.0, 2.0)


def test_window_band_edge_and_tail_are_as_documented() -> None:
    """Integer times and values, so that every comparison is exact."""
    t = np.arange(0.0, 10.0)
    # the window ends before t_end: a wild sample at t_end is not judged
    y = np.array([0, 4, 4, 4, 4, 4, 4, 4, 4, 40], dtype=float)
    m = step_metrics(t, y, 0.0, 0.0, 4.0, 9.0, band_frac=0.25, tail_s=2.0)
    assert m.overshoot_pct == 0.0 and m.settling_time_s == 1.0
    # exactly on the band's edge is inside it
    y = np.array([0, 3, 5, 3, 5, 3, 5, 3, 5, 3], dtype=float)
    assert step_metrics(t, y, 0.0, 0.0, 4.0, 10.0, band_frac=0.25).settling_time_s == 1.0
    # leaving the band on the second-to-last sample: settled at the last one, not never
    y = np.array([0, 4, 4, 4, 4, 4, 4, 4, 0, 4], dtype=float)
    assert step_metrics(t, y, 0.0, 0.0, 4.0, 10.0, band_frac=0.25).settling_time_s == 9.0
    # the tail is the last tail_s seconds, both ends included: samples at 7, 8 and 9 s
    y = np.array([0, 4, 4, 4, 4, 4, 1, 4, 4, 1], dtype=float)
    assert step_metrics(t, y, 0.0, 0.0, 4.0, 10.0, tail_s=2.0).steady_state_error_pct == pytest.approx(1.0)
    y = np.array([0, 4, 4, 4, 4, 4, 4, 1, 4, 4], dtype=float)
    assert step_metrics(t, y, 0.0, 0.0, 4.0, 10.0, tail_s=2.0).steady_state_error_pct == pytest.approx(1.0)
    # reaching the level exactly counts as reaching it
    y = np.array([0, 2, 4, 4, 4, 4, 4, 4, 4, 4], dtype=float)
    m = step_metrics(t, y, 0.0, 0.0, 4.0, 10.0)
    assert m.first_reach_s == 2.0 and m.rise_time_s == 1.0  # 10 % at 1 s (2 >= 0.4), 90 % at 2 s


def test_model_fit_needs_two_samples_and_a_varying_measurement() -> None:
    assert model_fit(np.array([0.0, 1.0]), np.array([0.0, 1.0])) == 100.0
    with pytest.raises(ConfigError, match=r"^model fit needs two series of the same length >= 2$"):
        model_fit(np.array([1.0]), np.array([1.0]))
    with pytest.raises(ConfigError, match="same length"):
        model_fit(np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.0]))
    with pytest.raises(ConfigError, match=r"^model fit is undefined for a constant measurement$"):
        model_fit(np.ones(5), np.ones(5))


def test_ripple_rms_is_the_rms_of_the_component_at_the_frequency() -> None:
    """A sine of amplitude A has an RMS of A / sqrt(2); a component 63 Hz away does not count, nor the mean."""
    t = np.arange(0.0, 2.0, 1e-3)
    y = 50.0 + 3.0 * np.sin(2 * np.pi * 100.0 * t) + 1.0 * np.sin(2 * np.pi * 37.0 * t)
    assert ripple_rms(t, y, 100.0) == pytest.approx(3.0 / math.sqrt(2.0), rel=0.02)
    assert ripple_rms(t, y, 37.0) == pytest.approx(1.0 / math.sqrt(2.0), rel=0.02)
    assert ripple_rms(t, y, 200.0) < 0.01
    # a frame every 2 ms is resampled (linearly) onto the 1 kHz grid: 37 Hz comes through within 5 %
    assert ripple_rms(t[::2], y[::2], 37.0) == pytest.approx(1.0 / math.sqrt(2.0), rel=0.05)
    with pytest.raises(ConfigError, match=r"^ripple: need at least 0\.5 s of samples$"):
        ripple_rms(t[:400], y[:400], 100.0)
    # exactly 0.5 s is enough (times k / 1000 are exact at 0 and 0.5)
    half = np.arange(501) / 1000.0
    assert ripple_rms(half, 3.0 * np.sin(2 * np.pi * 100.0 * half), 100.0) == pytest.approx(2.12, rel=0.05)
