"""The dither that frees a valve static friction holds short of its demand (ecu.stiction).

The rule on its own, then in the controller, then judged on the emulator's truth: a unit with
twice the nominal static friction, after the ECU has learned it, on the small steps of the spec.
"""

from __future__ import annotations

import itertools

import pytest

from ecu import adapt
from ecu.electric import ElectricController, ElectricControllerParams
from ecu.stiction import StictionDither
from harness.experiments.verify import draw_population, verify_unit


def _dither(amplitude: float = 2.0) -> StictionDither:
    return StictionDither(amplitude, period_samples=8, rest_samples=30, on_pct=0.15, off_pct=0.05, max_pct=2.0)


def test_it_waits_for_the_rest_time_then_plays_a_square_wave_of_its_period() -> None:
    d = _dither()
    assert [d.step(rest, 0.5, 40.0) for rest in range(30)] == [0.0] * 30
    wave = [d.step(30 + k, 0.5, 40.0) for k in range(16)]
    assert wave == [2.0] * 4 + [-2.0] * 4 + [2.0] * 4 + [-2.0] * 4
    assert d.active


@pytest.mark.parametrize("error", [0.15, -0.1, 2.0, -2.5, 0.0])
def test_it_does_not_start_within_its_on_band_or_beyond_its_largest_error(error: float) -> None:
    d = _dither()
    assert [d.step(100, error, 40.0) for _ in range(20)] == [0.0] * 20
    assert not d.active


def test_it_stops_within_its_off_band_and_when_the_demand_moves_on() -> None:
    d = _dither()
    assert d.step(100, -0.6, 40.0) == 2.0
    assert d.step(0, -0.2, 40.0) != 0.0  # moving now (rest 0), still outside the off band: on
    assert d.step(0, -0.04, 40.0) == 0.0 and not d.active
    assert d.step(100, 0.6, 40.0) == 2.0
    assert d.step(0, 0.6, 40.2) == 0.0 and not d.active  # a new demand, the valve moving: the loop's step
    assert _dither(0.0).step(100, 0.6, 40.0) == 0.0  # no amplitude: never on


def test_the_controller_dithers_a_valve_stuck_short_of_its_demand() -> None:
    """The duty of a valve held 0.5 % short of its demand alternates by twice the amplitude once it
    has been at rest for the rest time; without a dither it does not."""
    for amplitude in (0.0, 3.0):
        ctl = ElectricController(ElectricControllerParams(dither_pct=amplitude, integral_band_pct=0.0))
        ctl.reset(40.0)
        duties = [ctl.step(40.0, 40.5) for _ in range(80)]
        steps = [b - a for a, b in itertools.pairwise(duties[40:])]
        jumps = [s for s in steps if abs(s) > 1.0]
        if amplitude:
            assert ctl.dither.active
            assert len(jumps) >= 8 and all(abs(abs(s) - 2 * amplitude) < 0.5 for s in jumps), jumps
        else:
            assert not jumps


@pytest.mark.parametrize("share", [adapt.DITHER_SHARE, 0.0])
def test_a_unit_with_twice_the_static_friction_settles_its_small_steps_with_the_dither(
    share: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Unit 16 of population seed 2 (static friction 5.35 % PWM, Coulomb 3.21 %): learned, then the
    spec scenarios, judged on HIL_Truth.  Without the dither the valve sticks 0.4 % short of 30 %
    on the step back, breaks away 0.3 s later and overshoots: the step never settles.  With it,
    every step meets the spec."""
    monkeypatch.setattr(adapt, "DITHER_SHARE", share)
    unit = draw_population(17, 2)[16]
    verdict = verify_unit(16, unit, None, 2, learn=True)
    assert verdict.plant is not None and (verdict.plant.friction_static_pct > 4.0)
    small_back = next(s for s in verdict.steps if s.scenario == "small3000" and s.t_s == 1.0)
    if share:
        assert verdict.passed, [(s.scenario, s.t_s, s.metrics) for s in verdict.steps]
    else:
        assert not small_back.checks["settling"], small_back.metrics
