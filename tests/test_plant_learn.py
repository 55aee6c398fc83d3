"""The ECU learns its motor (ecu.plantlearn) and redesigns its controller for it (ecu.adapt).

Judged on the emulator's truth: the learned model against the unit's own parameters, and the
scenarios' steps on HIL_Truth.  The units differ from the one the shipped calibration was designed on.
"""

from __future__ import annotations

import multiprocessing
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ecu.adapt import adapt
from ecu.app import EcuApp, EcuConfig, Mode
from ecu.ident import Model, finish_fit, fit_results, fit_steps, run_steps, simulate_friction
from ecu.plantlearn import PULSES, PlantLearnParams
from emulator.unit import Unit
from harness.experiments.learn import learn_plant, with_plant
from harness.experiments.verify import draw_population, run_seed, verify_unit
from harness.nodes import params


def _truth(unit: Unit) -> tuple[float, float, float, float, float]:
    """The unit's K (ECU position-% per s per % PWM), T, dead time as the ECU sees it, Coulomb and
    static friction (% PWM), in the ECU's coordinates (the end-of-line calibration maps the stops to
    0-100 %, which scales K; the frictions are drives and keep their scale)."""
    e = unit.electric
    span = (unit.theta_closed - unit.theta_open) / 100.0
    # the ECU's command reaches the emulator one 1 ms sample after it is computed
    return -e.K_motor / span, e.T_motor, e.L_motor + 0.001, e.friction_coulomb_pct, e.friction_static_pct


@pytest.fixture(scope="module")
def slow_heavy() -> Unit:
    return params.load_unit(params.shipped("electric-slow-heavy.toml"))[0]


def test_the_ecu_learns_a_unit_far_from_its_calibration(slow_heavy: Unit) -> None:
    """K 13 (calibration 20.4), T 36 ms (25.7), dead time 26 ms (20), friction x2: measured on seeds
    1 / 2 / 3 K within 0.7 / 3.2 / 0.7 %, T within 0.2 / 6.9 / 1.2 %, dead time within 0.6 ms, static
    friction within 0.6 %; asserted within 4 %, 10 %, 2 ms and 1 %.  (0.9 % and 1.3 % at worst when
    the fit started at the record's first sample; on seed 2 the dead time's cost is flat between 26
    and 27 ms, and K and T follow the whole sample it picks.)"""
    K, T, L, fc, fs = _truth(slow_heavy)
    result = learn_plant(slow_heavy, None, seed=2)
    m = result.model
    assert m is not None, result.reason
    assert abs(m.K_motor / K - 1.0) < 0.04, (m.K_motor, K)
    assert abs(m.T_motor / T - 1.0) < 0.10, (m.T_motor, T)
    assert abs(m.L_motor - L) < 0.002, (m.L_motor, L)
    assert abs(m.friction_coulomb_pct - fc) < 0.5, (m.friction_coulomb_pct, fc)
    assert m.fit_ident_pct > 95.0
    assert abs(m.friction_static_pct - fs) < 1.0, (m.friction_static_pct, fs)
    assert 1.0 < result.duration_s < 6.0


def test_a_unit_whose_static_friction_cannot_hold_it_against_its_spring_is_learned_too() -> None:
    """Units 158 and 187 of population seed 0: static friction 1.25 % PWM, below the return spring's
    3.2 %, so the valve is held by the balancing duty alone.  The fit once started its model at the
    record's first sample with the motor idle (50 %) through the dead time before it, which on such a
    unit moves the model's valve where the real one was held: it then took K 12-18 % and T 28-32 %
    high, Coulomb friction twice the truth, and the friction feed-forward drove the loop into a limit
    cycle (small steps overshooting 8.5 %).  It starts 0.15 s into the record now, at rest.
    Measured now: K within 0.3 %, T within 0.1 %, dead time within 0.2 ms, Coulomb friction within
    0.02 % PWM; asserted within 3 %, 10 %, 1 ms, 0.2 %."""
    pop = draw_population(200, 0)
    for i in (158, 187):
        K, T, L, fc, _ = _truth(pop[i])
        m = learn_plant(pop[i], None, seed=run_seed(0, i)).model
        assert m is not None
        assert abs(m.K_motor / K - 1.0) < 0.03, (i, m.K_motor, K)
        assert abs(m.T_motor / T - 1.0) < 0.10, (i, m.T_motor, T)
        assert abs(m.L_motor - L) < 0.001, (i, m.L_motor, L)
        assert abs(m.friction_coulomb_pct - fc) < 0.2, (i, m.friction_coulomb_pct, fc)


def test_the_breakaway_test_measures_static_friction_and_balance() -> None:
    """Static friction from the duties where the valve breaks away each way: within 0.9 % PWM of the
    truth on 40 population units (rms 0.35 %); asserted on two of them within 1 %."""
    for i, unit in enumerate(draw_population(2, 0)):
        _, _, _, _, fs = _truth(unit)
        m = learn_plant(unit, None, seed=run_seed(0, i)).model
        assert m is not None
        assert abs(m.friction_static_pct - fs) < 1.0, (i, m.friction_static_pct, fs)


def test_the_learned_model_redesigns_the_controller() -> None:
    model = Model(K_motor=-13.04, T_motor=0.0352, L_motor=0.0271, friction_coulomb_pct=3.06)
    app = EcuApp(with_plant(None, model))
    p = app.controller.p
    assert (p.K_motor, p.T_motor, p.delay_steps, p.friction_ff_pct) == (-13.0, 0.0352, 27, 3.1)
    assert p.soft_landing is not None and p.soft_landing.lookahead_s == 0.062
    assert (app.autofind_params.K_motor, app.autofind_params.friction_pct) == (13.0, 3.1)
    # what the design does not take from the plant stays the calibration's
    shipped = params.ecu_default("electric").controller_params
    kept = ("qi", "ref_wn", "stall_integral_gain", "breakaway_cut", "q1", "q2", "kf_q_speed", "kf_r")
    assert all(getattr(p, k) == getattr(shipped, k) for k in kept)
    # no static friction measured (not the ECU's breakaway test): no dither, no balance fed forward
    assert (p.dither_pct, p.load_ff_pct) == (shipped.dither_pct, shipped.load_ff_pct) == (0.0, 0.0)
    assert app.plant is model
    # and without a learned model the ECU runs its calibration as flashed
    assert EcuApp(params.ecu_default("electric")).controller.p == shipped


def test_a_measured_static_friction_sets_the_dither_and_the_balance() -> None:
    model = Model(K_motor=-13.04, T_motor=0.0352, L_motor=0.0271, friction_coulomb_pct=3.06, friction_static_pct=5.1)
    model = replace(model, u0_pct=-3.17)
    p = EcuApp(with_plant(None, model)).controller.p
    assert (p.dither_pct, p.load_ff_pct, p.friction_ff_pct) == (4.1, -3.2, 3.1)  # 0.8 of the static friction


def test_adapt_is_the_rule_of_the_shipped_design() -> None:
    """wgbench design and the ECU's on-line redesign share one rule: the shipped calibration is
    adapt() of the reference model."""
    ref = params.load_model(params.shipped("reference-model.toml"))
    cal = params.ecu_default("electric")
    adapted, af = adapt(cal.controller_params, cal.autofind, ref)
    assert adapted == cal.controller_params and af == cal.autofind


def test_the_stepped_fit_is_the_fit() -> None:
    """The ECU spreads the fit over its samples, one dead time per step: the same model as in one go."""
    rng = np.random.default_rng(3)
    duty = np.concatenate([np.full(round(d / 0.001), 47.0 + dev) for d, dev in PULSES])  # as the ECU plays them
    pos = simulate_friction(-18.0, 0.03, 2.0, 22, duty, 50.0, -3.0, 0.001, 3.5) + rng.normal(0.0, 0.04, duty.size)
    steps = fit_steps(duty, pos, 0.001, 3.5)
    n = 0
    while True:
        try:
            next(steps)
            n += 1
        except StopIteration as done:
            stepped = finish_fit(done.value, duty, pos, 0.001, static_pct=3.5)
            break
    whole = finish_fit(run_steps(fit_steps(duty, pos, 0.001, 3.5)), duty, pos, 0.001, static_pct=3.5)
    assert stepped == whole and n >= 12
    assert abs(stepped.K_motor / -18.0 - 1.0) < 0.03 and abs(stepped.L_motor - 0.022) < 0.0015


def test_an_implausible_model_is_refused_and_the_calibration_stays(slow_heavy: Unit) -> None:
    cfg = replace(params.ecu_default("electric"), plant_learn=PlantLearnParams(K_max=-15.0))
    result = learn_plant(slow_heavy, cfg, seed=2)
    assert result.model is None
    assert "implausible model: K_motor" in result.reason


def _samples(app: EcuApp, t: float, n: int, feedback: bool = True) -> float:
    """``n`` 1 ms samples of the ECU from ``t`` (mid-travel feedback, or none); the time after them."""
    for _ in range(n):
        if feedback:
            app.on_feedback(t, 2.5)
        app.step(t)
        t += 0.001
    return t


def test_a_lost_feedback_ends_the_learning_without_a_model() -> None:
    app = EcuApp(params.ecu_default("electric"))
    t = _samples(app, 0.0, 50)
    assert app.request_plant_learn()
    t = _samples(app, t, 100)
    assert app.plant_learning and app.mode is Mode.AUTOFIND
    t = _samples(app, t, 40, feedback=False)  # no feedback: the 20 ms timeout
    assert not app.plant_learning and app.plant is None
    assert "feedback lost" in app.plant_reason and app.mode is Mode.SAFE_STATE


def test_the_vacuum_ecu_does_not_learn_a_motor() -> None:
    app = EcuApp(EcuConfig(actuator="vacuum"))
    assert not app.request_plant_learn()
    app.on_demand(0.0, 0, 0.0, 4, 50.0)  # Demand_Request PLANT_LEARN from the bus
    assert not app.plant_learning


@pytest.mark.parametrize("index", [1, 2, 10])
def test_learning_brings_units_into_spec(index: int) -> None:
    """Units of the population that miss the spec on the shipped calibration and meet it once the ECU
    has learned them (population seed 0; the verdicts are on the emulator's truth)."""
    unit = draw_population(index + 1, 0)[index]
    without = verify_unit(index, unit, None, 0, learn=False)
    learned = verify_unit(index, unit, None, 0, learn=True)
    assert not without.passed
    assert learned.passed and learned.plant is not None


def test_learning_is_judged_too() -> None:
    """A unit the learned ECU still fails (unit 111 of population seed 0: static friction 4.4 % PWM,
    K 25.8; its small step back settles in 0.36 s): with learning the verdict can be a failure, and
    it is."""
    unit = draw_population(112, 0)[111]
    verdict = verify_unit(111, unit, None, 0, learn=True)
    assert verdict.plant is not None and not verdict.passed


def test_calibration_files_carry_the_learning_parameters(tmp_path: Path) -> None:
    cfg = replace(params.ecu_default("electric"), plant_learn=PlantLearnParams(ramp_pct_s=4.0))
    path = params.dump_calibration(cfg, tmp_path / "c.toml")
    back = params.load_calibration(path)
    assert back.plant_learn == cfg.plant_learn and back.plant is None


def test_cli_run_learns_first(capsys: pytest.CaptureFixture[str]) -> None:
    from harness.cli import main

    assert main(["run", "fig15", "--unit", str(params.shipped("electric-slow-heavy.toml")), "--learn"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("plant learned in ") and "K_motor -1" in out and "verdict: PASS" in out


def test_cli_learn_is_refused_where_it_cannot_run(capsys: pytest.CaptureFixture[str]) -> None:
    from harness.cli import main

    assert main(["run", "fig18-l0.8", "--learn"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "only the electric ECU learns" in err[0], err


@pytest.mark.asyncio
async def test_a_tester_reads_the_learned_model_and_a_reset_keeps_it(slow_heavy: Unit) -> None:
    """DID 0x0130 over UDS (udsoncan): learning while it runs, then the model; an ECUReset keeps it."""
    from dbc.values import DemandRequest
    from harness.nodes.tester import SimTester
    from harness.sim import SimBench

    async with SimBench(seed=2, unit=slow_heavy, start_pct=50.0, engine_rpm=0.0, throttle_pct=0.0) as bench:
        await bench.run_for(0.1)
        tester = SimTester(bench.open_bus(), bench.run_for)

        def before(client: Any) -> Any:
            return client.read_data_by_identifier(0x0130).service_data.values[0x0130]

        assert (await tester.run(before))["state"] == 0
        bench.vehicle.send_request(int(DemandRequest.PLANT_LEARN))
        await bench.run_for(0.5)
        assert (await tester.run(before))["state"] == 1
        while bench.ecu.app.plant_learning:
            await bench.run_for(0.1)

        def after(client: Any) -> Any:
            got = client.read_data_by_identifier(0x0130).service_data.values[0x0130]
            client.ecu_reset(1)
            client.conn.sleep(0.05)
            return got, client.read_data_by_identifier(0x0130).service_data.values[0x0130]

        learned, after_reset = await tester.run(after)
        m = bench.ecu.app.plant
        assert bench.ecu.restarts == 1 and m is not None
    assert learned == after_reset and learned["state"] == 2
    assert learned["K_motor_abs"] == pytest.approx(abs(m.K_motor), abs=0.01)
    assert learned["L_motor_ms"] == pytest.approx(m.L_motor * 1e3, abs=0.01)
    assert learned["friction_static_pct"] == pytest.approx(m.friction_static_pct, abs=0.01)
    K, _, _, _, _ = _truth(slow_heavy)
    assert abs(learned["K_motor_abs"] / abs(K) - 1.0) < 0.03


def test_a_background_fit_is_taken_up_when_it_is_done(slow_heavy: Unit) -> None:
    """With a fit runner (the real-time ECU's), the learning hands the whole fit over and takes the
    result when it is done: the same model as the fit in steps.  Here the runner computes at once and
    the result is read on the next sample."""
    from concurrent.futures import Future

    from dbc.values import DemandRequest
    from harness.sim import SimBench, run_in_sim_time

    jobs: list[str] = []

    def inline(job: Any, *args: Any) -> Future[Any]:
        jobs.append(job.__name__)
        done: Future[Any] = Future()
        done.set_result(job(*args))
        return done

    async def main() -> Model | None:
        async with SimBench(seed=2, unit=slow_heavy, start_pct=50.0, engine_rpm=0.0, throttle_pct=0.0) as bench:
            bench.ecu.app.fit_runner = inline
            await bench.run_for(0.1)
            bench.vehicle.send_request(int(DemandRequest.PLANT_LEARN))
            await bench.run_for(0.01)
            while bench.ecu.app.plant_learning:
                await bench.run_for(0.05)
            return bench.ecu.app.plant

    handed = run_in_sim_time(main)
    assert jobs == ["fit_results"]
    assert handed is not None and handed == learn_plant(slow_heavy, None, seed=2).model


def test_the_background_worker_fits_like_the_ecu_and_leaves_nothing_behind() -> None:
    """The real-time ECU's worker (harness.realtime.process.background_runner: a spawned process) gives
    the fit's result to the last bit; no process or thread of it outlives the job (a thread left
    behind would deadlock a later fork, e.g. a Dask LocalCluster's)."""
    from harness.realtime.process import background_runner

    rng = np.random.default_rng(5)
    duty = np.concatenate([np.full(round(d / 0.001), 47.0 + dev) for d, dev in PULSES])
    pos = simulate_friction(-18.0, 0.03, 2.0, 22, duty, 50.0, -3.0, 0.001, 3.5) + rng.normal(0.0, 0.04, duty.size)
    threads = threading.active_count()
    future = background_runner()(fit_results, duty, pos, 0.001, 3.5)
    remote = future.result(timeout=120.0)
    local = fit_results(duty, pos, 0.001, 3.5)
    assert remote.keys() == local.keys()
    for d in local:
        assert remote[d][0] == local[d][0] and np.array_equal(remote[d][1], local[d][1])
    deadline = time.monotonic() + 10.0
    while (multiprocessing.active_children() or threading.active_count() > threads) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not multiprocessing.active_children() and threading.active_count() == threads


@pytest.mark.parametrize(
    "bad",
    [{"K_min": -1.0}, {"T_min_s": 0.5}, {"L_max_s": 0.0}, {"min_fit_pct": 120.0}, {"ramp_pct_s": 0.0},
     {"pulses": ((0.1, 50.0),)}, {"hold_pct": 95.0}],
)  # fmt: skip
def test_learning_parameters_out_of_range_are_one_clear_error(bad: dict[str, Any]) -> None:
    from dbc.errors import ConfigError

    with pytest.raises(ConfigError, match="plant learning: "):
        PlantLearnParams(**bad)


def test_a_learning_asked_for_in_a_safe_state_is_refused_not_left_waiting() -> None:
    app = EcuApp(params.ecu_default("electric"))
    t = _samples(app, _samples(app, 0.0, 50), 40, feedback=False)  # the feedback stops: safe state
    assert app.mode is Mode.SAFE_STATE
    assert app.request_plant_learn()
    app.step(t)
    assert not app.plant_learning and app.plant_reason.startswith("refused: the ECU is in a safe state")


def test_the_fit_starts_where_the_valve_is_at_rest() -> None:
    """A record whose first 60 ms still move (the valve coming off the closed-loop hold, 1.7 % in
    all): the fit from the sample where the valve is at rest recovers the unit (K within 1 %, T within
    3 %, the dead time to the sample; measured 0.01 %, 0.04 %); from the record's first sample the
    fit explains the movement with K 9 % low and T 23 % low (fit 98.5 % against 99.6 %)."""
    rng = np.random.default_rng(5)
    start = 150
    duty = np.concatenate([np.full(round(d / 0.001), 46.8 + dev) for d, dev in PULSES])
    pos = simulate_friction(-22.0, 0.02, 0.75, 24, duty, 50.0, -3.2, 0.001, 1.3, start)
    pos[:60] += np.linspace(1.7, 0.0, 60)
    pos = pos + rng.normal(0.0, 0.04, duty.size)
    m = finish_fit(fit_results(duty, pos, 0.001, 1.3, start), duty, pos, 0.001, static_pct=1.3, start=start)
    assert abs(m.K_motor / -22.0 - 1.0) < 0.01 and abs(m.T_motor / 0.02 - 1.0) < 0.03, m
    assert round(m.L_motor * 1e3) == 24 and m.samples == duty.size - start
    whole = finish_fit(fit_results(duty, pos, 0.001, 1.3), duty, pos, 0.001, static_pct=1.3)
    assert whole.fit_ident_pct < m.fit_ident_pct - 1.0, (whole, m)
    assert abs(whole.K_motor / -22.0 - 1.0) > 0.05 and abs(whole.T_motor / 0.02 - 1.0) > 0.15, whole
    with pytest.raises(ValueError, match="first half"):
        run_steps(fit_steps(duty, pos, 0.001, 1.3, duty.size // 2))
