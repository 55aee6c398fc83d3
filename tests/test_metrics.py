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
