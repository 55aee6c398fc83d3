"""Soft-landing and tightening on the bench (fig. 13): impact speed, the 40-60 % band, the seal.

Figures: ``wgbench run fig13`` (``fig13-nosl``, ``fig13-notight``) prints and judges the impact
speed at the seat, the PWM band while landing and the seal force; the tests assert through that
judge, and sample the ECU itself where the bus cannot tell (is soft-landing acting?).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ecu.app import EcuConfig
from ecu.electric import ElectricControllerParams
from ecu.softlanding import SeatPhase
from emulator.electric import ElectricParams
from harness.experiments.scenarios import SOFT_LANDING_BAND, ScenarioResult, run_scenario
from harness.sim import SimBench

SEEDS = (1, 2, 3)
SEAL_N = ElectricParams().seal_threshold_n
DUTY_BAND = SOFT_LANDING_BAND  # the paper's soft-landing band


@pytest.mark.parametrize("seed", SEEDS)
def test_soft_landing_cuts_the_impact_speed_of_a_full_travel_close(seed: int) -> None:
    soft, hard = run_scenario("fig13", seed=seed), run_scenario("fig13-nosl", seed=seed)
    assert soft.passed and hard.passed, (soft.checks, hard.checks)
    with_sl, without = soft.figure("impact_speed_pct_s"), hard.figure("impact_speed_pct_s")
    print(f"unit {seed}: impact {with_sl:.0f} %/s with soft-landing, {without:.0f} %/s without")
    assert without >= 5.0 * with_sl
    assert with_sl <= 60.0
    # and the PWM stayed in the band from the approach's end to the seat, for at least 30 ms
    assert DUTY_BAND[0] <= soft.figure("landing_pwm_min_pct") <= soft.figure("landing_pwm_max_pct") <= DUTY_BAND[1]
    assert soft.figure("landing_time_s") >= 0.03


@pytest.mark.asyncio
@pytest.mark.parametrize(("start", "end"), [(20.0, 100.0), (80.0, 0.0)])
async def test_pwm_stays_in_the_band_while_soft_landing_acts(start: float, end: float) -> None:
    """Sampled every 1 ms on the ECU: whenever soft-landing acts, the command is within 40-60 %."""
    async with SimBench(seed=2, start_pct=start) as bench:
        bench.demand(start)
        await bench.run_for(0.3)
        bench.demand(end)
        ctl = bench.ecu.app.controller
        active = []
        for _ in range(800):
            await bench.run_for(0.001)
            if ctl.landing:
                active.append(bench.ecu.app.duty_pct)
    duty = np.array(active)
    assert duty.size >= 30  # it did act, for at least 30 ms
    assert DUTY_BAND[0] - 1e-9 <= duty.min() and duty.max() <= DUTY_BAND[1] + 1e-9
    assert np.any(np.isclose(duty, DUTY_BAND[0] if end > start else DUTY_BAND[1]))  # and limited


def _settled(result: ScenarioResult, signal: str) -> float:
    _, y = result.trace.window(signal, result.t0 + 2.0, result.t0 + 2.5)
    assert y.size > 10
    return float(np.mean(y))


@pytest.mark.parametrize("seed", SEEDS)
def test_tightening_seals_and_without_it_the_valve_does_not(seed: int) -> None:
    tight = run_scenario("fig13", seed=seed)
    loose = run_scenario("fig13-notight", seed=seed)
    assert tight.passed and loose.passed, (tight.checks, loose.checks)
    seal_t, seal_l = tight.figure("seal_force_n"), loose.figure("seal_force_n")
    duty_t, duty_l = _settled(tight, "Command_Duty"), _settled(loose, "Command_Duty")
    print(
        f"unit {seed}: seal {seal_t:.0f} N at {duty_t:.2f} % with tightening, {seal_l:.0f} N at {duty_l:.2f} % without"
    )
    assert seal_t > SEAL_N and tight.figure("sealed") == 1.0
    assert seal_l < SEAL_N and loose.figure("sealed") == 0.0
    # tightening closes harder than holding: the PWM further from idle (below 50 % closes)
    assert duty_l - duty_t >= 3.0


@pytest.mark.asyncio
async def test_tightening_is_five_percent_beyond_the_holding_value() -> None:
    async with SimBench(seed=1, start_pct=20.0) as bench:
        bench.demand(20.0)
        await bench.run_for(0.5)
        bench.demand(100.0)
        await bench.run_for(2.0)
        ctl = bench.ecu.app.controller
        assert ctl.phase is SeatPhase.SEATED
        _, duty = bench.trace.window("Command_Duty", bench.now - 0.5, bench.now)
        assert np.std(duty) < 0.1  # settled
        # the holding value moves by the proportional part on the sensor noise: 0.1 % PWM
        np.testing.assert_allclose(duty, ctl.hold_pct - 5.0, atol=0.1)
        # and the holding value is what holds the valve: within the static friction of the
        # opening forces on the seat (exhaust at 2400 rpm / 25 % throttle and return spring)
        act = bench.emulator.actuator
        p = act.p
        opening = p.exhaust_pct_at_full_load * act.load_pct / 100.0 + p.return_spring_closed_pct
        assert abs((50.0 - ctl.hold_pct) - opening) <= p.friction_static_pct


@pytest.mark.asyncio
async def test_without_the_closed_sequence_a_closed_demand_is_a_plain_set_point() -> None:
    params = replace(ElectricControllerParams(), tightening=None, soft_landing=None)
    async with SimBench(seed=1, start_pct=20.0, ecu_config=EcuConfig(controller_params=params)) as bench:
        bench.demand(20.0)
        await bench.run_for(0.5)
        bench.demand(100.0)
        await bench.run_for(1.5)
        assert bench.ecu.app.controller.phase is SeatPhase.OFF
        _, y = bench.trace.window("Truth_Position", bench.now - 0.2, bench.now)
        assert float(np.mean(y)) == pytest.approx(100.0, abs=0.5)
