"""Step metrics and the model fit of eq. (2) on responses with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbc.errors import ConfigError
from harness.analysis.metrics import StepSpec, model_fit, step_metrics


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
