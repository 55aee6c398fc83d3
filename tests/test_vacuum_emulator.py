"""The vacuum actuator model reproduces the paper's qualitative facts (section 4, figs. 3-6)."""

from __future__ import annotations

import random
from dataclasses import replace

import numpy as np
import pytest

from dbc.errors import ConfigError
from emulator.engine import Engine
from emulator.registry import make_actuator
from emulator.unit import draw_unit
from emulator.vacuum import VacuumActuator, VacuumParams

DT = 0.001
FIG17_POINT = (2400.0, 30.0)  # rpm, throttle %


def drive(
    duty: np.ndarray,
    theta0: float = 50.0,
    point: tuple[float, float] = FIG17_POINT,
    params: VacuumParams | None = None,
) -> dict[str, np.ndarray]:
    """Feed one duty per 1 ms; actuator pressure, position and tank pressure after each."""
    act = VacuumActuator(params or VacuumParams(), theta0=theta0)
    eng = Engine(speed_rpm=point[0], throttle_pct=point[1])
    out = np.empty((duty.size, 3))
    for k, u in enumerate(duty):
        act.command(k * DT, float(u))
        act.set_engine(eng.load_pct, eng.pulsation_hz)
        act.advance_to((k + 1) * DT)
        out[k] = act.actuator_kpa, act.position_pct, act.tank_kpa
    return {"p": out[:, 0], "x": out[:, 1], "tank": out[:, 2]}


def step_times(x: np.ndarray, k_step: int, levels: tuple[float, ...]) -> list[float]:
    """Time (s) from the step at sample ``k_step`` until ``x`` first covers each fraction of its final change."""
    x0, x1 = x[k_step - 1], x[-1]
    frac = (x[k_step:] - x0) / (x1 - x0)
    return [float(np.argmax(frac >= lv)) * DT for lv in levels]


def test_hysteresis_in_duty_to_pressure_but_not_pressure_to_position() -> None:
    """Figs. 3 and 4: the slow ramp up and down; the hysteresis is in the EPC, not the diaphragm."""
    n = 30_000  # 30 s each way: slow against every time constant but the bleed creep
    duty = np.concatenate([np.linspace(0.0, 100.0, n), np.linspace(100.0, 0.0, n)])
    r = drive(duty, theta0=0.0)
    up, down = slice(0, n), slice(n, 2 * n)
    mid = np.linspace(30.0, 75.0, 10)  # duties inside both dead-zone edges
    p_up = np.interp(mid, duty[up], r["p"][up])
    p_down = np.interp(mid, duty[down][::-1], r["p"][down][::-1])
    # duty -> pressure: the down ramp sits clearly higher (play of 2 x 2 % duty ~ 3.6 kPa)
    assert np.all(p_down - p_up > 3.0), p_down - p_up
    # pressure -> position: one curve both ways, within the 0.4 % friction band and the valve lag
    levels = np.linspace(45.0, 85.0, 9)
    x_up = np.interp(levels, r["p"][up], r["x"][up])
    x_down = np.interp(levels, r["p"][down][::-1], r["x"][down][::-1])
    np.testing.assert_allclose(x_up, x_down, atol=1.5)
    # and the combination (fig. 5): duty -> position has the EPC's hysteresis, several % of travel
    x_up_d = np.interp(mid, duty[up], r["x"][up])
    x_down_d = np.interp(mid, duty[down][::-1], r["x"][down][::-1])
    assert np.all(x_down_d - x_up_d > 5.0)


def test_pressure_to_position_is_near_linear_between_dead_zones() -> None:
    """Fig. 4: a straight line fits pressure -> position inside the stroke to within 1 %."""
    n = 30_000
    duty = np.linspace(0.0, 100.0, n)
    r = drive(duty, theta0=0.0)
    inside = (r["x"] > 5.0) & (r["x"] < 95.0)
    fit = np.polyfit(r["p"][inside], r["x"][inside], 1)
    resid = r["x"][inside] - np.polyval(fit, r["p"][inside])
    assert np.max(np.abs(resid)) < 1.0
    # dead zones at both ends (fig. 5): fully open at low duty, fully closed at high duty
    assert r["x"][duty < 10.0].max() < 0.5
    assert r["x"][duty > 97.0].min() == 100.0


def test_closing_is_slower_than_opening() -> None:
    """Fig. 6: between the same two duties, closing takes far longer than opening."""
    k = 1000
    closing = drive(np.r_[np.full(k, 40.0), np.full(3000, 65.0)], theta0=30.0)["x"]
    opening = drive(np.r_[np.full(k, 65.0), np.full(3000, 40.0)], theta0=65.0)["x"]
    t50_c, t90_c = step_times(closing, k, (0.5, 0.9))
    (t90_o,) = step_times(opening, k, (0.9,))
    assert t90_c > 3.0 * t90_o, (t90_c, t90_o)
    assert t90_o < 0.2
    # closing: a fast initial jump, then the slow creep
    assert t50_c < 0.15 and t90_c > 0.5, (t50_c, t90_c)


def test_the_slow_closing_phase_disappears_at_100_percent_duty() -> None:
    """Fig. 6 at 30 s: both duties end fully closed; only the saturated one gets there fast."""
    k = 1000
    partial = drive(np.r_[np.full(k, 30.0), np.full(3000, 92.0)], theta0=10.0)["x"]
    full = drive(np.r_[np.full(k, 30.0), np.full(3000, 100.0)], theta0=10.0)["x"]
    assert partial[-1] == pytest.approx(100.0) and full[-1] == pytest.approx(100.0)
    (t98_partial,) = step_times(partial, k, (0.98,))
    (t98_full,) = step_times(full, k, (0.98,))
    assert t98_full < 0.15, t98_full
    assert t98_partial > 4.0 * t98_full, (t98_partial, t98_full)


def test_exhaust_load_slows_closing_and_pushes_open() -> None:
    """Section 7: closing works against the exhaust flow; the flow also holds the valve more open."""
    k = 1000
    duty = np.r_[np.full(k, 40.0), np.full(2000, 65.0)]
    idle = drive(duty, theta0=30.0, point=(800.0, 0.0))["x"]
    loaded = drive(duty, theta0=30.0, point=(3000.0, 60.0))["x"]
    assert loaded[-1] < idle[-1] - 1.0  # more open under load at the same duty
    (t50_idle,) = step_times(idle, k, (0.5,))
    (t50_loaded,) = step_times(loaded, k, (0.5,))
    assert t50_loaded > t50_idle


def test_spring_closes_at_zero_pressure_difference_and_seals() -> None:
    r = drive(np.full(2000, 100.0), theta0=50.0)
    act = VacuumActuator(VacuumParams(), theta0=100.0)
    act.command(0.0, 100.0)
    act.advance_to(0.5)
    assert r["p"][-1] == pytest.approx(100.0, abs=0.1)  # ambient is the most the actuator can apply
    assert r["x"][-1] == 100.0
    assert act.in_contact == 2 and act.sealed and act.seat_force_n > 20.0


def test_de_energised_epc_applies_vacuum_and_opens() -> None:
    """Duty is the solenoid's on-time: no output stage means no venting, full vacuum, open (limits boost)."""
    act = VacuumActuator(VacuumParams(), theta0=80.0)
    act.command(0.0, 80.0, energised=False)
    act.advance_to(1.0)
    assert act.applied_duty_pct == 0.0
    assert act.position_pct == 0.0 and act.in_contact == 1


def test_transients_cost_tank_vacuum_that_the_pump_restores_and_a_leak_hook() -> None:
    p = VacuumParams()
    r = drive(np.r_[np.full(500, 100.0), np.full(500, 0.0), np.full(15_000, 0.0)], theta0=100.0)
    assert r["tank"][999] > p.pump_kpa + 1.0  # an evacuation moved air into the tank
    assert r["tank"][-1] == pytest.approx(p.pump_kpa, abs=0.2)  # the camshaft pump restored it
    act = VacuumActuator(p, theta0=50.0)
    act.leak_rate = 5.0  # kPa/s at the nominal tank vacuum
    act.advance_to(30.0)
    # pump and leak balance: tank - pump = tau_pump * leak * (p_amb - tank) / (p_amb - pump)
    expect = p.pump_kpa + p.tau_pump_s * 5.0 * 85.0 / (85.0 + p.tau_pump_s * 5.0)
    assert act.tank_kpa == pytest.approx(expect, abs=0.3)


def test_fault_hooks_stuck_epc_and_jammed_valve() -> None:
    act = VacuumActuator(VacuumParams(), theta0=20.0)
    act.epc_stuck = 100.0  # the EPC vents whatever it is told
    act.command(0.0, 0.0)
    act.advance_to(0.5)
    assert act.applied_duty_pct == 100.0 and act.position_pct == 100.0
    act = VacuumActuator(VacuumParams(), theta0=40.0)
    act.jammed = True
    act.command(0.0, 100.0)
    act.advance_to(0.5)
    assert act.position_pct == pytest.approx(40.0) and act.actuator_kpa > 99.0  # pressure moves, valve not


def test_rests_in_equilibrium_at_theta0_under_the_first_operating_point() -> None:
    eng = Engine(speed_rpm=FIG17_POINT[0], throttle_pct=FIG17_POINT[1])
    act = VacuumActuator(VacuumParams(), theta0=40.0)
    act.set_engine(eng.load_pct, eng.pulsation_hz)
    duty = act.applied_duty_pct
    for k in range(500):
        act.command(k * DT, duty)
        act.set_engine(eng.load_pct, eng.pulsation_hz)
        act.advance_to((k + 1) * DT)
    assert act.position_pct == pytest.approx(40.0, abs=0.5)


def test_sensor_sees_flutter_the_truth_does_not() -> None:
    eng = Engine(speed_rpm=FIG17_POINT[0], throttle_pct=FIG17_POINT[1])
    act = VacuumActuator(VacuumParams(), theta0=50.0)
    seen = []
    for k in range(200):
        act.set_engine(eng.load_pct, eng.pulsation_hz)
        act.advance_to((k + 1) * DT)
        seen.append(act.sensed_theta() - act.theta)
    amp = VacuumParams().flutter_pct_at_full_load * eng.load_pct / 100.0
    assert max(np.abs(seen)) == pytest.approx(amp, rel=0.1)


def test_registry_and_unit_spread() -> None:
    u1, u1_again, u2 = draw_unit(1), draw_unit(1), draw_unit(2)
    assert u1.vacuum == u1_again.vacuum and u1.vacuum != u2.vacuum
    assert draw_unit(None).vacuum == VacuumParams()
    # the vacuum spread has its own stream: the electric unit is the one it always was
    rng = random.Random("unit-1")
    stops = (rng.gauss(0.0, 1.5), 100.0 + rng.gauss(0.0, 1.5))
    rng.gauss(0.0, 0.03)
    assert (u1.theta_open, u1.theta_closed) == stops
    assert u1.electric.K_motor == pytest.approx(20.0 * (1.0 + rng.gauss(0.0, 0.05)))
    act = make_actuator("vacuum", u1, theta0=None)
    assert isinstance(act, VacuumActuator)
    assert (act.theta_open, act.theta_closed) == (u1.theta_open, u1.theta_closed)
    for name in ("theta", "position_pct", "speed_pct_s", "applied_duty_pct", "in_contact", "impact_speed"):
        assert hasattr(act, name)
    for name in ("seat_force_n", "sealed", "current_a", "winding_c", "actuator_kpa", "tank_kpa", "leak_rate"):
        assert hasattr(act, name)


@pytest.mark.parametrize(
    "bad",
    [
        {"epc_u_lo_pct": 95.0, "epc_u_hi_pct": 5.0},
        {"tau_bleed_s": 0.0},
        {"dt_internal_s": 1e-3},
        {"span_kpa": 0.0},
        {"pump_kpa": 30.0},
        {"epc_hyst_pct": -1.0},
    ],
)
def test_parameters_are_checked(bad: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        replace(VacuumParams(), **bad)
    with pytest.raises(ConfigError):
        VacuumActuator(VacuumParams(), theta_open=0.0, theta_closed=40.0)
