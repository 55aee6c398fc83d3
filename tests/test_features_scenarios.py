"""The features' scenarios: fig. 16 with every feature on, the new scenarios runnable by name,
and plots in the paper's layout that are really drawn."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from harness.analysis.plot import plot_run
from harness.cli import main
from harness.experiments.scenarios import FIG14_SPEC, SCENARIOS, run_scenario

FEATURE_SCENARIOS = (
    "fig11",
    "fig13",
    "fig13-nosl",
    "fig13-notight",
    "pulsation2400",
    "pulsation2400-off",
    "pulsation3000",
    "pulsation3000-off",
    "pulsation-ramp",
)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_fig16_every_step_meets_the_fig14_spec_with_the_features_on(seed: int) -> None:
    result = run_scenario("fig16", seed=seed)
    assert len(result.steps) == 6
    for step in result.steps:
        m = step.metrics
        assert m.overshoot_pct <= FIG14_SPEC.overshoot_pct, m
        assert m.settling_time_s <= FIG14_SPEC.settling_s, m
        assert m.steady_state_error_pct <= FIG14_SPEC.steady_state_error_pct, m
    # the features were on: the pulsation filter tracked the engine speed throughout
    _, flag = result.trace.signal("Status_PulsationFilter")
    assert flag.size and flag.min() == 1
    worst = max(s.metrics.settling_time_s for s in result.steps)
    print(f"fig16 unit {seed}: worst settling {worst:.3f} s")


def test_the_feature_scenarios_are_registered() -> None:
    assert set(FEATURE_SCENARIOS) <= set(SCENARIOS)
    assert SCENARIOS["fig11"].bench["calibration"] == "autofind"
    assert SCENARIOS["pulsation2400-off"].ecu == {"pulsation": None}


def test_wgbench_runs_a_feature_scenario_and_plots_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "fig13.png"
    assert main(["run", "fig13", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "fig13" in out
    # it prints and judges its own figures: impact speed, the PWM band while landing, the seal force
    for figure in ("impact_speed_pct_s", "landing_pwm_min_pct", "landing_pwm_max_pct", "seal_force_n"):
        assert re.search(rf"^{figure} .* PASS$", out, re.MULTILINE), figure
    assert "verdict: PASS (6 PASS)" in out
    assert png.stat().st_size > 20_000


@pytest.mark.parametrize("name", FEATURE_SCENARIOS)
def test_every_feature_scenario_judges_figures_of_its_own_and_passes(name: str) -> None:
    result = run_scenario(name, seed=1)
    assert result.figures and result.passed, result.checks


@pytest.mark.parametrize("name", ["fig11", "fig13"])
def test_plot_is_drawn_not_blank(name: str, tmp_path: Path) -> None:
    import matplotlib.image

    result = run_scenario(name, seed=1)
    png = plot_run(result.trace, tmp_path / f"{name}.png", title=name)
    assert png.stat().st_size > 20_000
    img = matplotlib.image.imread(png)[..., :3]
    colours = np.unique((img * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) >= 50  # traces, reference, axes, anti-aliasing: a drawn figure
    white = np.all(img > 0.98, axis=-1).mean()
    assert 0.5 < white < 0.99  # mostly background, but not empty
    # both panels carry data: the PWM trace's colour (tab:purple) appears
    purple = np.array([148, 103, 189]) / 255.0
    assert np.any(np.all(np.abs(img - purple) < 0.03, axis=-1))
