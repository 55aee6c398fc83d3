"""The electric actuator, sensor, engine and unit models on their own (no bus)."""

from __future__ import annotations

import random
from dataclasses import replace

import numpy as np
import pytest

from dbc.errors import ConfigError
from emulator.electric import ElectricActuator, ElectricParams
from emulator.engine import Engine
from emulator.sensor import PositionSensor, SensorParams, g, g_inv
from emulator.unit import draw_unit

P = ElectricParams()
# the bare motor and gear train: no return spring, for the tests of eq. (1) and friction
BARE = replace(P, return_spring_open_pct=0.0, return_spring_closed_pct=0.0)


def _run(act: ElectricActuator, duty: float, seconds: float, step: float = 1e-3) -> None:
    t = act.t
    act.command(t, duty)
    n = round(seconds / step)
    for k in range(1, n + 1):
        act.advance_to(t + k * step)


def test_command_acts_after_the_dead_time() -> None:
    act = ElectricActuator(P, theta0=50.0)
    act.command(0.0, 50.0)
    act.advance_to(0.010)
    act.command(0.010, 30.0)
    act.advance_to(0.010 + P.L_motor - 1e-4)
    assert act.applied_duty_pct == 50.0
    act.advance_to(0.010 + P.L_motor + 1e-4)
    assert act.applied_duty_pct == 30.0


def test_static_friction_holds_below_breakaway() -> None:
    act = ElectricActuator(BARE, theta0=50.0)
    _run(act, 50.0 - 0.8 * P.friction_static_pct, 0.5)  # no load: exhaust force zero
    assert act.theta == 50.0 and act.omega == 0.0
    _run(act, 50.0 - 1.5 * P.friction_static_pct, 0.1)
    assert act.theta > 50.0  # below 50 % duty closes


def test_steady_speed_is_eq1_gain_times_drive_less_friction() -> None:
    act = ElectricActuator(BARE, theta0=20.0)
    drive = 20.0
    _run(act, 50.0 - drive, 0.02 + 8 * P.T_motor)  # dead time + 8 time constants
    expected = P.K_motor * (drive - P.friction_coulomb_pct)
    assert act.omega == pytest.approx(expected, rel=1e-3)


def test_end_stop_records_impact_and_seat_force() -> None:
    act = ElectricActuator(P, theta0=60.0)
    _run(act, 0.0, 0.3)  # full closing drive into the closed stop
    assert act.in_contact == 2
    assert act.impact_speed > 500.0  # %/s: it hit hard
    assert act.theta - act.theta_closed < 0.05  # stiff stop: tiny penetration
    assert act.seat_force_n > P.seal_threshold_n and act.sealed
    _run(act, 50.0, 0.3)  # release: no drive, no pressing force
    assert act.seat_force_n < P.seal_threshold_n


def test_exhaust_force_pushes_a_released_valve_open() -> None:
    act = ElectricActuator(P, theta0=90.0)
    act.set_engine(load_pct=100.0, pulsation_hz=80.0)
    act.command(0.0, 50.0, energised=False)
    for k in range(1, 2001):
        act.advance_to(k * 1e-3)
    assert act.theta < 1.0  # at (or on) the open stop
    assert act.in_contact == 1


def test_return_spring_opens_a_released_valve_with_the_engine_off() -> None:
    act = ElectricActuator(P, theta0=80.0)
    act.command(0.0, 50.0, energised=False)
    for k in range(1, 3001):
        act.advance_to(k * 1e-3)
    assert act.theta < 1.0 and act.in_contact == 1  # fail-safe open
    bare = ElectricActuator(BARE, theta0=80.0)
    bare.command(0.0, 50.0, energised=False)
    bare.advance_to(1.0)
    assert bare.theta == 80.0  # without the spring static friction holds it


def test_integration_does_not_depend_on_the_call_period() -> None:
    """The plant integrates at 10 kHz inside advance_to: 1 ms calls and 0.25 ms calls agree."""
    a, b = ElectricActuator(P, theta0=30.0), ElectricActuator(P, theta0=30.0)
    for act in (a, b):
        act.set_engine(40.0, 80.0)
    for k in range(400):
        duty = 35.0 if (k // 100) % 2 == 0 else 62.0
        a.command(k * 1e-3, duty)
        b.command(k * 1e-3, duty)
        a.advance_to((k + 1) * 1e-3)
        for j in range(1, 5):
            b.advance_to(k * 1e-3 + j * 0.25e-3)
    # both are first-order accurate in the substep (0.1 ms vs 0.083 ms): agree to 0.01 %
    assert a.theta == pytest.approx(b.theta, abs=0.01)
    assert a.omega == pytest.approx(b.omega, abs=1.0)


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ConfigError):
        ElectricParams(dt_internal_s=1e-3)  # slower than 10 kHz
    with pytest.raises(ConfigError):
        ElectricParams(friction_coulomb_pct=5.0, friction_static_pct=1.0)
    with pytest.raises(ConfigError):
        ElectricActuator(P, theta_open=0.0, theta_closed=20.0)


def test_sensor_is_positive_decreasing_quantised_and_seeded() -> None:
    p = SensorParams()
    pos = np.linspace(-5, 105, 221)
    v = np.array([g(x, p) for x in pos])
    assert np.all(v > 0) and np.all(np.diff(v) < 0)
    assert g(0.0, p) == pytest.approx(4.5) and g(100.0, p) == pytest.approx(0.5)
    assert g_inv(g(37.5, p), p) == pytest.approx(37.5)
    lsb = 5.0 / 4095
    s1, s2 = PositionSensor(p, random.Random(5)), PositionSensor(p, random.Random(5))
    reads = [s1.read(50.0) for _ in range(2000)]
    assert reads == [s2.read(50.0) for _ in range(2000)]
    codes = np.array(reads) / lsb
    np.testing.assert_allclose(codes, np.round(codes), atol=1e-9)
    assert np.std(reads) == pytest.approx(p.noise_v, rel=0.15)
    assert np.mean(reads) == pytest.approx(g(50.0, p), abs=lsb)


def test_units_spread_by_seed() -> None:
    nominal = draw_unit(None)
    assert (nominal.theta_open, nominal.theta_closed) == (0.0, 100.0)
    a, b = draw_unit(1), draw_unit(1)
    assert a == b
    units = [draw_unit(s) for s in range(1, 21)]
    opens = np.array([u.theta_open for u in units])
    assert 0.5 < opens.std() < 3.0  # the batch's 1.5 % sigma, roughly
    v_closed, v_open = units[0].stop_voltages()
    assert 0.2 < v_closed < v_open < 4.8


def test_engine_ramps_and_pulsation_frequency() -> None:
    eng = Engine(speed_rpm=2400.0, throttle_pct=25.0)
    assert eng.pulsation_hz == pytest.approx(80.0)  # n_v = 2 per rev: inline four
    eng.command(3000.0, 25.0, ramp_rpm_s=1000.0)
    for _ in range(300):
        eng.step(1e-3)
    assert eng.speed_rpm == pytest.approx(2700.0)
    for _ in range(400):
        eng.step(1e-3)
    assert eng.speed_rpm == 3000.0
    assert 0.0 < eng.load_pct < 100.0
    with pytest.raises(ConfigError):
        eng.command(-1.0, 25.0)
