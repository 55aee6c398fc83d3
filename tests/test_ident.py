"""Identification of eq. (1) from square pulses and its model fit (eq. 2), as in the paper's fig. 1."""

from __future__ import annotations

import numpy as np
import pytest

from ecu.ident import simulate
from ecu.model import continuous_model, zoh
from emulator.unit import draw_unit
from harness.experiments.ident import TS, identify


def test_simulate_equals_the_state_space_recursion() -> None:
    rng = np.random.default_rng(4)
    duty = 50.0 + rng.uniform(-10, 10, 400)
    A, B, _ = continuous_model(-20.0, 0.025)
    F, G = zoh(A, B, TS)
    x = np.array([0.0, 30.0])
    ref = []
    u = np.concatenate([np.zeros(7), duty - 50.0])
    for k in range(duty.size):
        ref.append(x[1])
        x = F @ x + G[:, 0] * u[k]
    np.testing.assert_allclose(simulate(-20.0, 0.025, 7, duty, 30.0), ref, atol=1e-9)


@pytest.mark.parametrize("seed", [1, 3])
def test_identified_model_fits_like_the_papers(seed: int) -> None:
    r = identify(seed)
    assert r.K_motor < 0
    # the unit's own motor gain (drawn 20 +- 5 %; the harness knows it, the identification does not):
    # within 10 % (measured: 18.27 against 18.01 on unit 1, 18.33 against 19.14 on unit 3)
    true_k = draw_unit(seed).electric.K_motor
    assert -r.K_motor == pytest.approx(true_k, rel=0.10)
    # dead time and time constant trade off in the fit; their sum is the lag: 19 ms + 25 ms in the unit
    assert 0.030 < r.L_motor + r.T_motor < 0.060
    # the return spring (3-3.5 % PWM) and friction: the valve is held about 4 % below 50 % with the engine off
    assert -6.0 < r.u0_pct < -2.0
    # paper, fig. 1: 89.88 % on validation data; this unit has stiction and a spring eq. (1) does not know
    assert r.fit_ident_pct > 90.0
    assert r.fit_valid_pct > 80.0
