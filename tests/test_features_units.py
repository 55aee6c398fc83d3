"""The electric wastegate features as pure modules: CUSUM (eq. 14), auto-find,
the eq. (13) filter, soft-landing and the closed-demand phases."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from scipy import signal

from dbc.errors import ConfigError
from ecu.autofind import AutoFind, AutoFindParams, Cusum, LearnState
from ecu.pulsation import PulsationFilter, PulsationParams, f_cutoff
from ecu.softlanding import ClosedDemand, SeatPhase, SoftLandingParams, TighteningParams, landing_stop
from emulator.electric import ElectricActuator
from emulator.engine import Engine
from emulator.sensor import PositionSensor
from emulator.unit import draw_unit

# --- CUSUM, eq. (14) -----------------------------------------------------------------


def test_cusum_is_eq14_with_the_previous_sample() -> None:
    c = Cusum(threshold=3.0)
    r = [True, True, False, True, True, True, True, True]
    expected_T = [0, 1, 2, 1, 2, 3, 4, 5]  # T[k] = max(0, T[k-1] + r[k-1]), T[0] = 0
    confirmed = []
    for at_rest, T in zip(r, expected_T, strict=True):
        confirmed.append(c.update(at_rest))
        assert c.T == T
    assert confirmed == [T > 3 for T in expected_T]


def test_cusum_never_goes_below_zero_and_motion_never_confirms() -> None:
    c = Cusum(threshold=5.0)
    for _ in range(1000):
        assert not c.update(False)
        assert c.T == 0.0


def test_cusum_confirms_through_sparse_outliers() -> None:
    # at rest with 30 % of the derivative samples above threshold (noise): T grows 0.4 per sample
    rng = random.Random(3)
    c = Cusum(threshold=50.0)
    n = next(k for k in range(1, 1000) if c.update(rng.random() > 0.3))
    assert 100 <= n <= 200


# --- auto-find against the plant model --------------------------------------------


def _find(seed: int, rpm: float = 0.0, throttle: float = 0.0, jammed: bool = False, **kw: float) -> AutoFind:
    """Auto-find on one unit, ECU and plant at 1 ms, the command acting one sample later as on the bench."""
    unit = draw_unit(seed)
    act = ElectricActuator(unit.electric, unit.theta_open, unit.theta_closed)
    act.jammed = jammed
    sensor = PositionSensor(unit.sensor, random.Random(seed))
    engine = Engine(speed_rpm=rpm, throttle_pct=throttle)
    filt = PulsationFilter()
    af = AutoFind(0.0, AutoFindParams(**kw))
    duty: float | None = None
    for k in range(1, 12_000):
        t = k * 1e-3
        engine.step(1e-3)
        act.set_engine(engine.load_pct, engine.pulsation_hz)
        if duty is not None:
            act.command(t, duty)
        act.advance_to(t)
        filt.tune_from_engine(rpm, 0.0)
        duty = af.step(t, filt.step(sensor.read(act.sensed_theta())))
        if af.finished:
            break
    return af


@pytest.mark.parametrize(("rpm", "throttle"), [(0.0, 0.0), (2400.0, 25.0), (3000.0, 60.0)])
def test_autofind_learns_both_stops_of_spread_units(rpm: float, throttle: float) -> None:
    for seed in range(1, 6):
        af = _find(seed, rpm, throttle)
        assert af.state is LearnState.DONE, af.reason
        unit = draw_unit(seed)
        v_closed, v_open = unit.stop_voltages()
        span = v_open - v_closed
        assert af.v_closed is not None and af.v_open is not None
        assert abs(af.v_closed - v_closed) / span * 100.0 <= 0.1  # % of travel
        assert abs(af.v_open - v_open) / span * 100.0 <= 0.1
        assert af.duration_s <= 4.0


def test_autofind_on_a_jammed_valve_fails_with_a_reason_instead_of_hanging() -> None:
    af = _find(1, jammed=True)
    assert af.state is LearnState.FAILED
    assert "implausible" in af.reason
    assert af.duration_s < 1.0


def test_autofind_times_out_when_no_stop_is_ever_confirmed() -> None:
    # a derivative threshold below the sensor noise: "at rest" is never seen, so it must give up
    af = _find(1, deriv_threshold_pct_s=0.01, sweep_timeout_s=1.0)
    assert af.state is LearnState.FAILED and "within 1 s of the SWEEP_CLOSE sweep" in af.reason
    assert af.duration_s == pytest.approx(1.0, abs=0.01)


def test_autofind_refuses_stops_closer_than_plausible() -> None:
    # unit 3's stops lie 98.5 % of nominal travel apart (sensor voltages): below a 99 % minimum
    af = _find(3, min_span_pct=99.0)
    assert af.state is LearnState.FAILED and "apart" in af.reason


def test_autofind_parameters_are_checked() -> None:
    with pytest.raises(ConfigError):
        AutoFindParams(v_creep_pct_s=10.0, deriv_threshold_pct_s=10.0)  # creep indistinguishable from rest
    with pytest.raises(ConfigError):
        AutoFindParams(drive_confirm_pct=25.0)  # above the creep limit
    with pytest.raises(ConfigError):
        AutoFindParams(cusum_T=0.5)


# --- the eq. (13) filter ------------------------------------------------------------


def test_cutoff_is_eq13_within_the_table() -> None:
    p = PulsationParams()
    assert f_cutoff(p, 2400.0) == pytest.approx(2 * (2400.0 - 1500.0) / 60.0)  # 30 Hz
    assert f_cutoff(p, 3000.0) == pytest.approx(50.0)
    assert f_cutoff(p, 800.0) == p.f_min_hz  # idle: below the margin, the lowest cut-off
    assert f_cutoff(p, 12000.0) == p.f_max_hz


@pytest.mark.parametrize("rpm", [2400.0, 3000.0])
def test_filter_attenuates_the_pulsation_and_keeps_dc(rpm: float) -> None:
    p = PulsationParams()
    filt = PulsationFilter(p)
    filt.tune(f_cutoff(p, rpm))
    (b0, b1, b2, a1, a2) = filt.coefficients()[0]
    f_p = p.n_v * rpm / 60.0
    _, h = signal.freqz([b0, b1, b2], [1.0, a1, a2], worN=[0.0, f_p], fs=1000.0)
    assert abs(h[0]) == pytest.approx(1.0, abs=1e-12)  # a position is not scaled
    assert 20 * math.log10(abs(h[1])) <= -14.0
    assert filt.tau_s < 0.006  # the lag the controller must predict over


def test_filter_is_scipy_sosfilt() -> None:
    filt = PulsationFilter()
    filt.tune(37.0)
    rng = np.random.default_rng(7)
    x = 2.5 + 0.1 * rng.standard_normal(3000)
    y = np.array([filt.step(v) for v in x])
    sos = np.array([[b0, b1, b2, 1.0, a1, a2] for b0, b1, b2, a1, a2 in filt.coefficients()])
    ref, _ = signal.sosfilt(sos, x, zi=signal.sosfilt_zi(sos) * x[0])
    np.testing.assert_allclose(y, ref, atol=1e-12)


def test_filter_retunes_bumplessly_at_rest() -> None:
    filt = PulsationFilter()
    filt.tune(30.0)
    for _ in range(500):
        filt.step(3.0)
    filt.tune(50.0)
    assert filt.step(3.0) == pytest.approx(3.0, abs=1e-12)


def test_filter_falls_back_when_the_engine_speed_is_stale_and_bypasses_a_stopped_engine() -> None:
    p = PulsationParams()
    filt = PulsationFilter(p)
    filt.tune_from_engine(None, None)
    assert filt.cutoff_hz == p.f_fallback_hz
    filt.tune_from_engine(3000.0, 0.01)
    assert filt.cutoff_hz == pytest.approx(50.0)
    filt.tune_from_engine(3000.0, p.stale_s + 0.001)
    assert filt.cutoff_hz == p.f_fallback_hz
    filt.tune_from_engine(0.0, 0.0)
    assert not filt.active and filt.step(1.234) == 1.234


def test_filter_parameters_are_checked() -> None:
    with pytest.raises(ConfigError):
        PulsationParams(f_max_hz=480.0)  # beyond 0.9 Nyquist
    with pytest.raises(ConfigError):
        PulsationParams(kind="bessel")
    with pytest.raises(ConfigError):
        PulsationParams(f_fallback_hz=5.0)


# --- soft-landing and the closed-demand phases -------------------------------------------

SL = SoftLandingParams()


@pytest.mark.parametrize(
    ("x2", "x1", "v", "ref", "expected"),
    [
        (96.0, 50.0, 50.0, 100.0, 1),  # in the band, moving toward the closed stop
        (96.0, 50.0, 50.0, 90.0, 0),  # heading for 90 %: the loop brakes by itself
        (96.0, -50.0, -50.0, 100.0, 0),  # moving away
        (96.0, 30.0, 0.0, 100.0, 0),  # stuck (measured speed 0): not moving toward it
        (60.0, 900.0, 900.0, 100.0, 1),  # far, but fast: the look-ahead catches it
        (60.0, 100.0, 100.0, 100.0, 0),
        (100.0 - SL.band_pct, 10.0, 10.0, 100.0, 1),  # the band's edge
        (4.0, -50.0, -50.0, 0.0, -1),  # the open stop
        (SL.band_pct, -10.0, -10.0, 0.0, -1),
        (50.0, 0.0, 0.0, 50.0, 0),  # inactive mid-travel
    ],
)
def test_landing_stop_sweep(x2: float, x1: float, v: float, ref: float, expected: int) -> None:
    assert landing_stop(SL, x2, x1, v, ref) == expected


def test_closed_demand_phases() -> None:
    p = TighteningParams()
    cd = ClosedDemand(p)
    assert cd.update(50.0, 40.0, landing=False) is SeatPhase.OFF
    assert cd.update(100.0, 40.0, landing=False) is SeatPhase.APPROACH
    assert cd.update(100.0, 80.0, landing=True) is SeatPhase.LANDING
    assert cd.update(100.0, 97.0, landing=False) is SeatPhase.LANDING  # no second approach
    for _ in range(p.seat_samples - 1):
        assert cd.update(100.0, 99.8, landing=True) is SeatPhase.LANDING
    assert cd.update(100.0, 99.8, landing=True) is SeatPhase.SEATED
    assert cd.update(100.0, 98.0, landing=False) is SeatPhase.SEATED  # latched while closed is demanded
    assert cd.update(99.0, 98.0, landing=False) is SeatPhase.OFF


def test_feature_parameters_are_checked() -> None:
    with pytest.raises(ConfigError):
        SoftLandingParams(duty_limit_pct=0.0)
    with pytest.raises(ConfigError):
        TighteningParams(tighten_pct=-1.0)
    with pytest.raises(ConfigError):
        TighteningParams(closed_demand_pct=80.0)
