"""Auto-find of the end stops on the bench (eq. 14, fig. 11): start-up, on request, and failing.

Figures: ``wgbench run fig11 --seed N`` prints and judges the learned stops' error in % of
travel against the unit's true stop voltages, and the time the find took; the tests assert
through that judge.
"""

from __future__ import annotations

import numpy as np
import pytest

from ecu.app import Calibration, Mode
from ecu.autofind import LearnState
from emulator.unit import draw_unit
from harness.experiments.scenarios import AUTOFIND_ACCURACY_PCT, AUTOFIND_TIME_S, run_scenario
from harness.sim import SimBench

SEEDS = (1, 2, 3, 4, 5, 6)
ACCURACY_PCT = AUTOFIND_ACCURACY_PCT  # of travel
PAPER_TIME_S = 6.5  # fig. 11: the lower stop found after about 6.5 s


def _errors_pct(bench_unit_voltages: tuple[float, float], cal_closed: float, cal_open: float) -> tuple[float, float]:
    v_closed, v_open = bench_unit_voltages
    span = v_open - v_closed
    return 100.0 * (cal_closed - v_closed) / span, 100.0 * (cal_open - v_open) / span


@pytest.mark.parametrize("seed", SEEDS)
def test_startup_autofind_learns_both_stops_of_each_unit(seed: int) -> None:
    result = run_scenario("fig11", seed=seed)
    _, state = result.trace.signal("Learn_State")
    _, v_closed = result.trace.signal("Learn_StopVoltageClosed")
    _, v_open = result.trace.signal("Learn_StopVoltageOpen")
    _, learned = result.trace.signal("Status_StopsLearned")
    # the judge's figures: the learned stops against this unit's truth (the harness drew the unit)
    assert result.unit == draw_unit(seed)
    err_closed, err_open = result.figure("stop_closed_error_pct"), result.figure("stop_open_error_pct")
    assert (err_closed, err_open) == _errors_pct(draw_unit(seed).stop_voltages(), v_closed[-1], v_open[-1])
    duration = result.figure("learning_time_s")
    print(f"unit {seed}: stops {err_closed:+.3f} / {err_open:+.3f} % of travel, found in {duration:.2f} s")
    # the sweeps in order (from the first sample on), then done; published on the bus
    seen = [int(s) for s in state[np.r_[True, np.diff(state) != 0]]]
    assert seen == [LearnState.SWEEP_CLOSE, LearnState.SWEEP_OPEN, LearnState.DONE]
    assert learned[-1] == 1
    assert abs(err_closed) <= ACCURACY_PCT and abs(err_open) <= ACCURACY_PCT
    assert AUTOFIND_TIME_S[0] < duration <= AUTOFIND_TIME_S[1] < PAPER_TIME_S  # well inside the paper's figure
    # afterwards the controller holds the demand: the fig. 14 spec on the step after the find
    assert result.t0 == pytest.approx(duration, abs=0.05)
    assert result.passed, result.checks
    assert len(result.verdicts("PASS")) == len(result.checks) == 7  # 3 step rows and 4 figures


@pytest.mark.parametrize("seed", [2, 4, 6])  # units 1, 3 and 5 are drawn closer to nominal: 0.7-1.9 %
def test_the_find_learns_what_the_nominal_calibration_gets_wrong(seed: int) -> None:
    """Against the unit's truth: the ECU's nominal calibration errs by more than twice the accuracy asked,
    the learned stops are within it, and the ECU ends up with the learned ones."""
    truth = draw_unit(seed).stop_voltages()
    nominal = Calibration()
    worst_nominal = max(abs(e) for e in _errors_pct(truth, nominal.v_closed, nominal.v_open))
    result = run_scenario("fig11", seed=seed)
    worst_learned = max(abs(result.figure(n)) for n in ("stop_closed_error_pct", "stop_open_error_pct"))
    assert worst_nominal > 2 * ACCURACY_PCT
    assert worst_learned <= ACCURACY_PCT < worst_nominal / 2


def test_impact_speed_of_the_find_is_that_of_a_slow_creep() -> None:
    result = run_scenario("fig11", seed=2)
    t, impact = result.trace.signal("TruthAux_ImpactSpeed")
    during = t < result.t0
    assert impact[during].max() <= 60.0  # %/s: the creep (30 %/s) plus what the stop's spread adds


@pytest.mark.asyncio
async def test_autofind_on_request_while_controlling_at_2400_rpm() -> None:
    async with SimBench(seed=3, calibration="nominal", start_pct=50.0) as bench:
        bench.demand(50.0)
        await bench.run_for(0.5)
        app = bench.ecu.app
        assert app.mode is Mode.POSITION_CONTROL and app.learn_state is LearnState.NOT_RUN
        bench.request_autofind()
        await bench.run_for(0.05)
        assert app.mode is Mode.AUTOFIND
        t_end = await bench.until_learned(6.0)
        assert app.learn_state is LearnState.DONE and app.calibration.source == "autofind"
        err = _errors_pct(bench.unit.stop_voltages(), app.calibration.v_closed, app.calibration.v_open)
        assert max(abs(e) for e in err) <= ACCURACY_PCT
        await bench.run_for(1.0)
        assert app.mode is Mode.POSITION_CONTROL
        _, y = bench.trace.window("Truth_Position", t_end + 0.8, t_end + 1.0)
        assert abs(float(np.mean(y)) - 50.0) <= 0.5


@pytest.mark.asyncio
async def test_a_failed_find_is_a_diagnostic_not_a_hang() -> None:
    async with SimBench(seed=1, calibration="autofind", start_pct=40.0, engine_rpm=0.0, throttle_pct=0.0) as bench:
        bench.emulator.actuator.jammed = True  # the valve cannot move: any "stop" is implausible
        bench.demand(50.0)
        await bench.until_learned(5.0)
        app = bench.ecu.app
        assert app.learn_state is LearnState.FAILED and app.learn_failed
        assert "implausible" in app.learn_reason
        assert app.calibration.source == "nominal"  # the previous calibration stays
        await bench.run_for(0.3)
        _, state = bench.trace.signal("Learn_State")
        _, learned = bench.trace.signal("Status_StopsLearned")
        assert state[-1] == LearnState.FAILED and learned[-1] == 0
        assert app.mode is not Mode.AUTOFIND
