"""Re-identification of eq. (6)/(7) on the bench against the constants the ECU ships with (ecu.vacuum)."""

from __future__ import annotations

import pytest

from ecu import vacuum
from harness.vacuum_id import identify


@pytest.fixture(scope="module")
def identified():
    # the shipped constants come from 40 s ramps; 20 s ramps are the same experiment at half the cost,
    # a little more up-ramp lag (more apparent hysteresis, a flatter line)
    return identify(None, ramp_s=20.0)


def test_static_compensator_eq6(identified) -> None:
    m = identified.fmap
    assert m.c1 == pytest.approx(vacuum.C1, rel=0.04)
    assert m.c2 == pytest.approx(vacuum.C2, abs=1.5)
    assert m.c_wg_min == pytest.approx(vacuum.IDENTIFIED.c_wg_min, abs=1.5)
    assert m.c_wg_max == pytest.approx(vacuum.IDENTIFIED.c_wg_max, abs=2.0)


def test_time_constant_eq7_and_hysteresis(identified) -> None:
    assert identified.T_wg == pytest.approx(vacuum.T_WG_S, rel=0.1)
    assert identified.hyst_pct == pytest.approx(vacuum.HYST_PCT, abs=1.0)


def test_model_fit_eq2_is_like_the_papers(identified) -> None:
    """Paper, fig. 7: 83.71 % on validation data, low because of the nonlinearities."""
    assert 80.0 < identified.fit_valid_pct < 95.0
    assert 80.0 < identified.fit_ident_pct < 95.0
    assert identified.fit_ramps_pct > 85.0
