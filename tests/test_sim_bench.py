"""The simulated-time bench end to end: scenarios of the paper's fig. 14/15/16."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from harness.analysis.metrics import step_metrics
from harness.experiments.scenarios import FIG14_SPEC, run_scenario
from harness.runtime.clock import in_simulated_time
from harness.sim import SimBench


@pytest.mark.asyncio
async def test_async_tests_run_in_simulated_time() -> None:
    assert in_simulated_time()
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    await asyncio.sleep(3600.0)  # an hour of bench time, no wall time
    assert loop.time() - t0 == pytest.approx(3600.0, abs=1e-9)


@pytest.mark.asyncio
async def test_bench_follows_a_step_through_dbc_frames_only() -> None:
    async with SimBench(seed=1, start_pct=80.0) as bench:
        bench.demand(80.0)
        await bench.run_for(0.5)
        bench.demand(25.0)
        await bench.run_for(1.0)
        t, y = bench.trace.signal("Truth_Position")
        m = step_metrics(t, y, 0.5, 80.0, 25.0, 1.5)
        assert m.meets(FIG14_SPEC), m
        # the ECU saw feedback every period and lost none of it
        fb = bench.nodes["ecu"].port.stats.counters("WG_Feedback")
        assert fb.ok == pytest.approx(1500, abs=2)
        assert fb.errors == 0 and fb.lost == 0


@pytest.mark.parametrize("name", ["fig14", "fig15"])
@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_paper_steps_meet_the_spec(name: str, seed: int) -> None:
    """Fig. 14 (80 -> 25 %) and fig. 15 (20 -> 75 %) at 2400 rpm, 25 % throttle, on five units."""
    result = run_scenario(name, seed=seed)
    (step,) = result.steps
    m = step.metrics
    assert m.overshoot_pct <= 5.0
    assert m.settling_time_s <= 0.3
    assert m.steady_state_error_pct <= 0.5
    assert step.passed


def test_fig16_sequence_every_step_meets_the_spec() -> None:
    result = run_scenario("fig16", seed=1)
    assert len(result.steps) == 6
    for step in result.steps:
        assert step.passed, step.metrics


def test_same_seed_same_log_bytes(tmp_path) -> None:
    logs = []
    for i in range(2):
        path = tmp_path / f"run{i}.log"
        run_scenario("fig14", seed=7, record=path)
        logs.append(path.read_bytes())
    assert len(logs[0]) > 10_000
    assert logs[0] == logs[1]
    other = tmp_path / "other.log"
    run_scenario("fig14", seed=8, record=other)
    assert other.read_bytes() != logs[0]  # the seed matters: another unit, other noise


def test_truth_and_ecu_estimate_agree_at_rest() -> None:
    result = run_scenario("fig14", seed=2)
    _, y_true = result.trace.window("Truth_Position", 1.2, 1.5)
    _, y_est = result.trace.window("Status_Position", 1.2, 1.5)
    assert y_true.size > 20 and y_est.size > 20
    # EOL calibration: the ECU's position equals the truth to within sensor noise and ADC steps
    np.testing.assert_allclose(np.mean(y_est), np.mean(y_true), atol=0.15)
