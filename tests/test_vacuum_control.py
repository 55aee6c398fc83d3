"""The vacuum wastegate's control model and laws, pure: eq. (6), (7), (19), (20) and the direction-aware law."""

from __future__ import annotations

import numpy as np
import pytest

from dbc.errors import ConfigError
from ecu import vacuum
from ecu.app import SAFE_OPEN_DUTY_PCT, EcuApp, EcuConfig
from ecu.direction_aware import DirectionAwareController, DirectionAwareParams, Phase
from ecu.lambda_pi import LambdaPIController, LambdaPIParams
from ecu.registry import CONTROLLERS, DEFAULT_CONTROLLER, make_controller

FMAP = vacuum.StaticMap(vacuum.C1, vacuum.C2)


class TestStaticMap:
    """Eq. (6): dead zones, line, inverse; swept over 0, both edges, the limits and beyond."""

    DUTIES = (-10.0, 0.0, FMAP.c_wg_min, 50.0, FMAP.c_wg_max, 100.0, 120.0)

    def test_dead_zones_and_line(self) -> None:
        for u in self.DUTIES:
            x = FMAP.f_wg(u)
            assert 0.0 <= x <= 100.0
            if u <= FMAP.c_wg_min:
                assert x == pytest.approx(0.0, abs=1e-12)
            elif u >= FMAP.c_wg_max:
                assert x == pytest.approx(100.0, abs=1e-12)
            else:
                assert x == pytest.approx(vacuum.C1 * u + vacuum.C2)

    def test_inverse(self) -> None:
        for x in (0.0, 1.0, 25.0, 50.0, 99.0, 100.0):
            assert FMAP.f_wg(FMAP.f_wg_inv(x)) == pytest.approx(x)
        assert FMAP.f_wg_inv(-5.0) == pytest.approx(FMAP.c_wg_min)
        assert FMAP.f_wg_inv(150.0) == pytest.approx(FMAP.c_wg_max)

    def test_the_map_must_be_invertible(self) -> None:
        for c1 in (0.0, -1.0):
            with pytest.raises(ConfigError):
                vacuum.StaticMap(c1, 0.0)


def test_eq7_simulation_is_the_first_order_recursion() -> None:
    rng = np.random.default_rng(5)
    u = rng.uniform(0.0, 100.0, 300)
    T, dt = 0.16, 0.001
    a = np.exp(-dt / T)
    y, ref = 20.0, []
    for uk in u:
        ref.append(y)
        y = a * y + (1.0 - a) * FMAP.f_wg(uk)
    np.testing.assert_allclose(vacuum.simulate_eq7(u, dt, T, FMAP, y0=20.0), ref, atol=1e-9)


def test_fits_recover_a_known_model() -> None:
    """The identification routines on data from eq. (6)/(7) itself give back its parameters."""
    rng = np.random.default_rng(6)
    true = vacuum.StaticMap(1.5, -30.0)
    u = np.concatenate([np.linspace(0, 100, 2000), np.linspace(100, 0, 2000)])
    fitted = vacuum.fit_static_map(u, true.f_wg_array(u) + rng.normal(0.0, 0.3, u.size))
    assert fitted.c1 == pytest.approx(1.5, rel=0.01) and fitted.c2 == pytest.approx(-30.0, abs=0.5)
    steps = np.repeat([30.0, 60.0, 40.0, 75.0, 25.0], 800)
    y = vacuum.simulate_eq7(steps, 0.001, 0.12, true, y0=true.f_wg(30.0))
    assert vacuum.fit_time_constant(steps, y, 0.001, true) == pytest.approx(0.12, rel=0.01)
    # a hysteresis of +-3 % duty shows as half-width 3
    up = np.linspace(0, 100, 2000)
    assert vacuum.hysteresis_half_width(up, true.f_wg_array(up - 3.0), up, true.f_wg_array(up + 3.0)) == (
        pytest.approx(3.0, abs=0.05)
    )


class TestLambdaPI:
    """Eq. (19)/(20)."""

    LAMBDAS = (0.6, 0.8, 1.0, 1.5)

    @pytest.mark.parametrize("lam", LAMBDAS)
    def test_gain_schedule_is_eq19_and_never_divides_by_zero(self, lam: float) -> None:
        c = LambdaPIController(LambdaPIParams(lam=lam))
        for u in (0.0, FMAP.c_wg_min, 50.0, FMAP.c_wg_max, 100.0):
            g = 4.5 - 4.0 * FMAP.f_wg(u) / 100.0  # the sensor data sheet's g(.), fig. 10
            assert g >= 0.5
            assert c.gain(u) == pytest.approx(1.0 / (g * lam))

    def test_difference_equation_is_eq20(self) -> None:
        p = LambdaPIParams(lam=0.8)
        c = LambdaPIController(p)
        c.reset(30.0)
        u_prev, e_prev = c.u, None
        for y, r in ((30.0, 60.0), (35.0, 60.0), (42.0, 60.0), (50.0, 60.0)):
            e = r - y
            ep = e if e_prev is None else e_prev
            k = c.gain(u_prev)
            expect = u_prev + k * (1.0 + p.Ts / p.T_wg) * e - k * ep
            u_prev = c.step(y, r)
            assert u_prev == pytest.approx(min(max(expect, 0.0), 100.0))
            e_prev = e

    def test_bumpless_start_and_no_windup(self) -> None:
        c = LambdaPIController(LambdaPIParams(lam=0.6))
        c.reset(40.0)
        assert FMAP.f_wg(c.u) == pytest.approx(40.0)  # starts at the duty that holds the position
        for _ in range(5000):  # 5 s with the valve stuck far from the demand
            c.step(20.0, 90.0)
        assert c.u == 100.0 and c.saturated
        # velocity form: the first sample whose error turns leaves the limit at once
        assert c.step(95.0, 90.0) < 100.0

    def test_open_loop_tracking(self) -> None:
        c = LambdaPIController()
        c.reset(50.0)
        c.hold_open_loop(37.0, 20.0)
        assert c.u == 37.0 and c.x2 == 20.0


class TestDirectionAware:
    def test_closing_step_pulses_until_the_predicted_arrival(self) -> None:
        c = DirectionAwareController()
        c.reset(20.0)
        c.step(20.0, 20.0)
        assert c.step(20.0, 75.0) == 100.0 and c.phase is Phase.PULSE_CLOSE
        y, predicted = 20.0, []
        for _ in range(60):  # position rising at 500 %/s; the speed estimate follows
            y += 0.5
            u = c.step(y, 75.0)
            predicted.append(c.x2 + c.x1 * c.p.t_lead_s)
            if u < 100.0:
                break
        target = 75.0 + c.p.land_close_pct
        assert c.phase is Phase.TRACK and y < 75.0  # released ahead of the demand: the lead covers the lag
        assert predicted[-1] >= target > predicted[-2]
        # then the feed-forward on the falling branch (the regulator comes down from 100 %)
        assert u == pytest.approx(FMAP.f_wg_inv(target) - c.p.hyst_pct * c.p.play_comp)

    def test_small_and_opening_steps_do_not_pulse(self) -> None:
        c = DirectionAwareController()
        c.reset(50.0)
        c.step(50.0, 50.0)
        assert c.step(50.0, 51.0) < 100.0
        c.reset(80.0)
        c.step(80.0, 80.0)
        u = c.step(80.0, 30.0)
        # the opening step aims land_open_pct short of the demand, on the falling branch
        assert u == pytest.approx(FMAP.f_wg_inv(30.0 + c.p.land_open_pct) - c.p.hyst_pct * c.p.play_comp)

    def test_output_stays_in_limits_and_trim_bounded(self) -> None:
        rng = np.random.default_rng(9)
        c = DirectionAwareController()
        c.reset(50.0)
        for k in range(20_000):
            demand = float(rng.choice([0.0, 20.0, 50.0, 85.0, 100.0])) if k % 500 == 0 else c._demand
            u = c.step(float(rng.uniform(-5.0, 105.0)), demand if demand is not None else 50.0)
            assert 0.0 <= u <= 100.0
            assert abs(c.trim) <= c.p.trim_max_pct

    def test_parameters_are_checked(self) -> None:
        for bad in ({"play_comp": 1.5}, {"T_open_s": 0.0}, {"pulse_min_pct": 0.0}, {"land_open_pct": -1.0}):
            with pytest.raises(ConfigError):
                DirectionAwareParams(**bad)


def test_registry_and_per_actuator_safe_duty() -> None:
    assert DEFAULT_CONTROLLER["vacuum"] == "lambda-pi"
    assert {"lambda-pi", "direction-aware"} <= set(CONTROLLERS)
    assert isinstance(make_controller("lambda-pi"), LambdaPIController)
    assert isinstance(make_controller("direction-aware"), DirectionAwareController)
    # the safe state drives open: above 50 % for the motor, full vacuum (0 %) for the EPC
    assert SAFE_OPEN_DUTY_PCT == {"electric": 65.0, "vacuum": 0.0}
    assert EcuApp(EcuConfig(actuator="vacuum")).safe_open_duty_pct == 0.0
    assert EcuApp(EcuConfig(actuator="electric")).safe_open_duty_pct == 65.0
    assert EcuApp(EcuConfig(actuator="vacuum", safe_open_duty_pct=5.0)).safe_open_duty_pct == 5.0
    assert isinstance(EcuApp(EcuConfig(actuator="vacuum")).controller, LambdaPIController)


@pytest.mark.parametrize("lam", [0.0, -1.0])
def test_lambda_must_be_positive(lam: float) -> None:
    with pytest.raises(ConfigError):
        LambdaPIParams(lam=lam)
