"""The electric controller's model, LQR design and Kalman observer (eq. 3-12)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from dbc.errors import ConfigError
from ecu import lqr
from ecu.electric import ElectricController, ElectricControllerParams
from ecu.model import continuous_model, zoh
from ecu.observer import FilterpyKalman, ScalarKalman

P = ElectricControllerParams()


def test_position_is_the_integral_of_speed() -> None:
    """Eq. (3) with A's second row [1 0] (the printed [0 1] would not integrate speed)."""
    A, B, C = continuous_model(P.K_motor, P.T_motor)
    np.testing.assert_array_equal(A[1], [1.0, 0.0])
    assert A[0, 0] == pytest.approx(-1.0 / P.T_motor)
    assert B[0, 0] == pytest.approx(P.K_motor / P.T_motor) and B[1, 0] == 0.0
    np.testing.assert_array_equal(C, [[0.0, 1.0]])
    # a pole at s = 0 (the integrator) and one at -1/T_motor
    np.testing.assert_allclose(sorted(np.linalg.eigvals(A).real), [-1.0 / P.T_motor, 0.0], atol=1e-12)


@pytest.mark.parametrize("Ts", [1e-4, 1e-3, 1e-2])
@pytest.mark.parametrize(("K", "T"), [(-20.0, 0.025), (15.0, 0.05), (-3.0, 0.2)])
def test_zoh_by_expm_equals_cont2discrete(Ts: float, K: float, T: float) -> None:
    A, B, C = continuous_model(K, T)
    F, G = zoh(A, B, Ts)
    Fd, Gd, *_ = scipy.signal.cont2discrete((A, B, C, np.zeros((1, 1))), Ts, method="zoh")
    np.testing.assert_allclose(F, Fd, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(G, Gd, rtol=1e-12, atol=1e-14)


def test_zoh_rejects_a_non_positive_sample_time() -> None:
    A, B, _ = continuous_model(-20.0, 0.025)
    with pytest.raises(ConfigError):
        zoh(A, B, 0.0)


@pytest.mark.parametrize("qi", [0.0, P.qi])
def test_riccati_residual_and_stable_closed_loop(qi: float) -> None:
    A, B, _ = continuous_model(P.K_motor, P.T_motor)
    d = lqr.design(A, B, P.q1, P.q2, qi, P.r)
    assert d.riccati_residual() < 1e-8 * max(1.0, float(np.max(np.abs(d.P))))
    np.testing.assert_allclose(d.P, d.P.T, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(d.P) > 0)
    # L = B' P R^-1 (eq. 10) and the continuous closed loop is stable
    np.testing.assert_allclose(d.L, d.B.T @ d.P / P.r, rtol=1e-12)
    assert np.all(np.linalg.eigvals(d.A - d.B @ d.L).real < 0)
    # the sampled closed loop at 1 kHz: poles inside the unit circle
    F, G = zoh(d.A, d.B, P.Ts)
    poles = np.linalg.eigvals(F - G @ d.L)
    assert np.all(np.abs(poles) < 1.0)


def test_static_gain_is_one_with_l0_equal_l2() -> None:
    """Eq. (12): u = l2 (r - x2) - l1 x1 gives position = r at rest, without integral action."""
    A, B, _ = continuous_model(P.K_motor, P.T_motor)
    d = lqr.design(A, B, P.q1, P.q2)
    Acl = A - B @ d.L
    Bcl = B * d.l2
    x_ss = -np.linalg.solve(Acl, Bcl)  # response to r = 1
    np.testing.assert_allclose(x_ss.ravel(), [0.0, 1.0], atol=1e-12)


def _observer_pair() -> tuple[FilterpyKalman, ScalarKalman]:
    A, B, C = continuous_model(P.K_motor, P.T_motor)
    F, G = zoh(A, B, P.Ts)
    Qn = np.diag([P.kf_q_speed, P.kf_q_pos])
    x0 = np.array([0.0, 40.0])
    P0 = np.diag([1e4, 1.0])
    return FilterpyKalman(F, G, C, Qn, P.kf_r, x0, P0), ScalarKalman(F, G, C, Qn, P.kf_r, x0, P0)


def test_scalar_kalman_equals_filterpy() -> None:
    ref, fast = _observer_pair()
    rng = np.random.default_rng(3)
    for k in range(3000):
        u = 10.0 * np.sin(k / 50.0) + rng.normal(0, 2)
        z = 40.0 + 5 * np.sin(k / 80.0) + rng.normal(0, 0.05)
        np.testing.assert_allclose(fast.update(z), ref.update(z), rtol=1e-9, atol=1e-9)
        fast.predict(u)
        ref.predict(u)
    np.testing.assert_allclose(
        [fast.p11, fast.p12, fast.p22], [ref.kf.P[0, 0], ref.kf.P[0, 1], ref.kf.P[1, 1]], rtol=1e-9
    )


def test_observer_converges_to_the_true_state() -> None:
    """Simulate eq. (4) exactly; from a wrong start the estimate locks on to speed and position."""
    A, B, _ = continuous_model(P.K_motor, P.T_motor)
    F, G = zoh(A, B, P.Ts)
    _, obs = _observer_pair()  # starts at 40 %, speed 0
    rng = np.random.default_rng(11)
    x = np.array([0.0, 55.0])
    errs = []
    for k in range(2000):
        u = 8.0 * np.sign(np.sin(k / 120.0))
        z = x[1] + rng.normal(0.0, 0.04)
        x1, x2 = obs.update(z)
        errs.append((x1 - x[0], x2 - x[1]))
        obs.predict(u)
        x = F @ x + G.ravel() * u
    e = np.array(errs[-500:])
    assert np.abs(e[:, 1]).max() < 0.2  # position within 0.2 % (measurement noise 0.04 % 1-sigma)
    # speed: no bias; the rms error stays below 8 % of the speed this input reaches (8 % PWM * |K|).
    # The filter is tuned to track fast (large speed process noise), so speed is noisy (~10 %/s rms)
    top = 8.0 * abs(P.K_motor)
    assert abs(e[:, 0].mean()) < 0.01 * top
    assert np.sqrt(np.mean(e[:, 0] ** 2)) < 0.08 * top


def test_controller_observer_choice_gives_the_same_output() -> None:
    a = ElectricController(ElectricControllerParams(observer="scalar"))
    b = ElectricController(ElectricControllerParams(observer="filterpy"))
    for ctl in (a, b):
        ctl.reset(30.0)
    for k in range(500):
        meas = 30.0 + 0.05 * k
        assert a.step(meas, 60.0) == pytest.approx(b.step(meas, 60.0), rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("bad", [dict(observer="nope"), dict(duty_min=60.0), dict(delay_steps=-1)])
def test_bad_controller_parameters_are_refused(bad: dict[str, object]) -> None:
    with pytest.raises(ConfigError):
        ElectricControllerParams(**bad)  # type: ignore[arg-type]


def test_pwm_is_50_plus_u_and_saturates() -> None:
    ctl = ElectricController()
    ctl.reset(20.0)
    duty = ctl.step(20.0, 20.0)
    assert duty == pytest.approx(50.0, abs=0.5)  # at the demand: no torque but friction feed-forward
    ctl.reset(20.0)
    assert ctl.step(20.0, 95.0) == 0.0  # far below the demand: full closing drive, clamped at 0 %
    ctl.reset(95.0)
    assert ctl.step(95.0, 5.0) == 100.0  # full opening drive


@pytest.mark.parametrize("gate", [None, 100.0])
def test_the_integral_waits_while_the_valve_moves_faster_than_its_speed_gate(gate: float | None) -> None:
    """Within the band, the integral grows at rest; with the gate, not while the valve moves at 200 %/s."""
    ctl = ElectricController(ElectricControllerParams(integral_band_pct=5.0, integral_speed_max_pct_s=gate))
    ctl.reset(40.0)
    for k in range(100):  # moving at 200 %/s, 3 % short of a demand moving along with it
        ctl.step(40.0 + 0.2 * k, 43.0 + 0.2 * k)
        if k == 49:
            before = ctl.xi  # the speed window full, the observer caught up
    assert ctl.v_meas == pytest.approx(200.0)
    moving = ctl.xi - before
    for _ in range(50):  # at rest 3 % short of the demand
        ctl.step(60.0, 63.0)
    resting = ctl.xi - before - moving
    if gate is None:
        assert moving > 0.1  # 50 ms of a ~3 % error: ~0.15 %*s
    else:
        assert moving == 0.0
    assert resting > 0.05  # at rest it integrates either way


@pytest.mark.parametrize("gain", [1.0, 3.0])
def test_a_stuck_valve_winds_the_integral_at_the_stall_rate(gain: float) -> None:
    """At rest short of the demand, the integral runs at its normal rate until the stall time has
    passed, then at ``stall_integral_gain`` times it."""
    p = ElectricControllerParams(integral_band_pct=5.0, stall_time_s=0.05, stall_integral_gain=gain)
    ctl = ElectricController(p)
    ctl.reset(40.0)
    xi = []
    for _ in range(100):  # at rest 2 % short of the demand; the stall time passes at sample 50
        ctl.step(40.0, 42.0)
        xi.append(ctl.xi)
    assert ctl._rest_samples == 100
    before, stalled = (xi[39] - xi[19]) / 20, (xi[99] - xi[59]) / 40  # %*s per sample
    e_lag = 42.0 - ctl.x2  # the error the integral sees (the estimate, not the reading)
    assert before == pytest.approx(e_lag * p.Ts, rel=0.1)
    assert stalled == pytest.approx(gain * e_lag * p.Ts, rel=0.02)


@pytest.mark.parametrize("cut", [0.0, 0.5])
def test_on_breaking_away_the_integral_gives_back_its_share_of_what_it_gained_stuck(cut: float) -> None:
    p = ElectricControllerParams(integral_band_pct=5.0, stall_time_s=0.05, stall_integral_gain=3.0, breakaway_cut=cut)
    ctl = ElectricController(p)
    ctl.reset(40.0)
    for _ in range(50):  # the stall time: stuck from here
        ctl.step(40.0, 42.0)
    at_stall = ctl.xi
    for _ in range(100):
        ctl.step(40.0, 42.0)
    stuck = ctl.xi
    assert stuck - at_stall > 0.01
    ctl.step(40.5, 42.0)  # it moves: 0.5 % in a sample is far above the rest speed
    gained_now = ctl.xi - stuck  # this sample's own integration, at the normal rate (no longer stuck)
    assert abs(gained_now - cut * -(stuck - at_stall)) < 2.0 * 2.0 * p.Ts
    assert ctl.xi == pytest.approx(stuck - cut * (stuck - at_stall), abs=2.0 * 2.0 * p.Ts)
