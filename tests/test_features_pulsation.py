"""The eq. (13) pulsation filter on the bench: PWM ripple with and without, the fig. 14 spec with it,
retuning from ENG_Status, and the fallbacks.

Ripple method: Command_Duty (one WG_Command per 1 ms) over a steady window after the step has
settled (1.0-2.5 s after it), Welch spectrum with 0.5 s Hann segments, power within +-4 Hz of
the pulsation frequency n_v N_e / 60 (:func:`harness.analysis.metrics.ripple_rms`).  Figures:
``wgbench run pulsation2400`` prints and judges the ripple with the filter and its reduction in dB
against the same unit with the filter off (the scenario's reference run); the tests assert through it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ecu.app import EcuApp, EcuConfig
from ecu.pulsation import PulsationParams, f_cutoff
from harness.analysis.metrics import ripple_rms
from harness.experiments.scenarios import FIG14_SPEC, ScenarioResult, run_scenario
from harness.sim import SimBench

P = PulsationParams()


def _ripple(result: ScenarioResult, rpm: float) -> float:
    t, duty = result.trace.window("Command_Duty", result.t0 + 1.5, result.t0 + 3.0)
    return ripple_rms(t, duty, P.n_v * rpm / 60.0)


@pytest.mark.parametrize("rpm", [2400.0, 3000.0])
@pytest.mark.parametrize("seed", [1, 2])
def test_filter_cuts_the_pwm_ripple_by_10_db_and_keeps_the_fig14_spec(rpm: float, seed: int) -> None:
    on = run_scenario(f"pulsation{int(rpm)}", seed=seed)
    assert on.passed, on.checks
    off = on.reference
    assert off is not None and off.scenario.name == f"pulsation{int(rpm)}-off" and off.passed, off
    r_on, r_off = on.figure("ripple_pct"), on.figure("ripple_off_pct")
    db = on.figure("ripple_reduction_db")
    assert (r_on, r_off) == (_ripple(on, rpm), _ripple(off, rpm))
    assert db == pytest.approx(20.0 * math.log10(r_off / r_on))
    m = on.steps[0].metrics
    print(
        f"{int(rpm)} rpm unit {seed}: ripple {r_off:.2f} -> {r_on:.2f} % PWM rms ({db:.1f} dB);"
        f" with the filter overshoot {m.overshoot_pct:.2f} %, settling {m.settling_time_s:.3f} s,"
        f" steady-state error {m.steady_state_error_pct:.3f} %"
    )
    assert db >= 10.0
    assert m.meets(FIG14_SPEC)
    assert r_off > 1.0  # the flutter is really there to be filtered: ~5 % PWM rms unfiltered
    _, flag_on = on.trace.signal("Status_PulsationFilter")
    _, flag_off = off.trace.signal("Status_PulsationFilter")
    assert flag_on.min() == 1 and flag_off.max() == 0


@pytest.mark.asyncio
async def test_filter_retunes_with_the_engine_speed_and_steps_aside_when_it_stops() -> None:
    async with SimBench(seed=1, start_pct=50.0) as bench:
        bench.demand(50.0)
        await bench.run_for(0.3)
        filt = bench.ecu.app.pulsation
        assert filt is not None and filt.cutoff_hz == pytest.approx(f_cutoff(P, 2400.0))
        bench.engine(3000.0, 25.0, ramp_rpm_s=1000.0)
        await bench.run_for(0.3)
        assert filt.cutoff_hz == pytest.approx(f_cutoff(P, 2700.0), abs=P.f_step_hz)  # on the way
        await bench.run_for(0.5)
        assert filt.cutoff_hz == pytest.approx(f_cutoff(P, 3000.0))
        bench.engine(0.0, 0.0)
        await bench.run_for(0.1)
        assert not filt.active
        await bench.run_for(0.05)
        _, flag = bench.trace.signal("Status_PulsationFilter")
        assert flag[-1] == 0


def test_pulsation_ramp_scenario_holds_the_position_while_retuning() -> None:
    result = run_scenario("pulsation-ramp", seed=1)
    # from the start of the ramp (the first 0.5 s settle the start-up) to the next step
    _, y = result.trace.window("Truth_Position", result.t0 + 0.5, result.t0 + 2.5)
    assert np.max(np.abs(y - 50.0)) <= 0.5


def test_without_engine_speed_the_filter_falls_back_to_its_lowest_cutoff() -> None:
    app = EcuApp(EcuConfig())
    app.on_demand(0.0, 1, 50.0, 0, 50.0)
    for k in range(50):
        app.on_feedback(k * 1e-3, 2.5)
        app.step(k * 1e-3)
    assert app.pulsation is not None and app.pulsation.cutoff_hz == P.f_fallback_hz
    app.on_engine(0.05, 3000.0, 30.0)
    app.on_feedback(0.051, 2.5)
    app.step(0.051)
    assert app.pulsation.cutoff_hz == pytest.approx(f_cutoff(P, 3000.0))
    t_stale = 0.05 + P.stale_s + 0.01  # ten ENG_Status periods without one: stale
    # the ECU samples every 1 ms meanwhile (a step that came only now would be its own stall, which is
    # not held against its inputs)
    for k in range(52, round(t_stale * 1e3) + 1):
        app.on_feedback(k * 1e-3, 2.5)
        app.step(k * 1e-3)
    assert app.pulsation.cutoff_hz == P.f_fallback_hz
    assert app.pulsation_active


def test_the_filter_belongs_to_the_electric_wastegate_only() -> None:
    assert EcuApp(EcuConfig(actuator="vacuum")).pulsation is None
    assert EcuApp(EcuConfig(pulsation=None)).pulsation is None
