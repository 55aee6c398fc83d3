"""Sweeps: spec loading and its errors, case expansion and seeds, Dask against one worker, interrupt and
resume, the fault matrix as a sweep, one case re-run."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from dbc.errors import BenchError, ConfigError
from harness.cli import main
from harness.experiments import sweep, sweeptable
from harness.experiments.faultmatrix import CASES, run_case
from harness.experiments.sweepcase import _unit
from harness.experiments.sweepcase import run_case as run_sweep_case

ROOT = Path(__file__).resolve().parent.parent
# the tests that run sweeps on Dask or write their tables (Parquet): with the optional extra only
needs_sweep_extra = pytest.mark.skipif(
    any(importlib.util.find_spec(m) is None for m in ("distributed", "pandas", "pyarrow")),
    reason="the optional extra wastegate-bench[sweep]",
)


def _spec(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


SMALL = """
seed = 7
[factors]
scenario = ["fig14"]
population = 2
engine_rpm = [2400.0, 3000.0]
"""


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("seeed = 1\n[factors]\nscenario = ['fig14']\n", ["seeed", "unknown key"]),
        ("method = 'sobol'\n[factors]\nscenario = ['fig14']\n", ["method", "'sobol'"]),
        ("method = 'lhs'\n[factors]\nscenario = ['fig14']\n", ["cases", "lhs needs"]),
        ("[factors]\nscenario = ['fig14']\nrpm = [1.0]\n", ["factors.rpm", "unknown factor"]),
        ("[factors]\nscenario = ['fig14']\nfault = 'all'\n", ["exactly one of scenario or fault"]),
        ("[factors]\nfault = ['valve stuck']\n", ["factors.fault", "'valve stuck' is not a fault matrix case"]),
        ("[factors]\nscenario = ['fig14']\nengine_rpm = ['fast']\n", ["factors.engine_rpm", "a number"]),
        ("[factors]\nscenario = ['fig14']\npopulation = 0\n", ["factors.population", ">= 1"]),
        ("[factors]\nscenario = ['fig14']\n'electric.K_motor' = {uniform = [1.0]}\n", ["factors.electric.K_motor"]),
        ("[factors\n", ["not TOML"]),
        ("[factors]\nscenario = ['fig14']\nramp_to_rpm = 3000.0\n", ["ramp needs both"]),
        ("[factors]\nfault = 'all'\nengine_rpm = [3000.0]\n", ["operating point", "a scenario's"]),
        ("[factors]\nscenario = ['fig14']\nramp_to_rpm = 9000.0\nramp_rpm_s = 100.0\n", ["ramp_to_rpm", "0..6500"]),
        ("[factors]\nscenario = ['fig14']\nthrottle_pct = {uniform = [20.0, 120.0]}\n", ["throttle_pct", "0..100"]),
    ],
)
def test_bad_specs_name_the_file_and_the_key(tmp_path: Path, text: str, words: list[str]) -> None:
    path = _spec(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        sweep.load_spec(path)
    assert str(err.value).startswith(f"{path}: ")
    for w in words:
        assert w in str(err.value)


def test_a_grid_is_every_combination_and_a_range_needs_levels(tmp_path: Path) -> None:
    spec = sweep.load_spec(_spec(tmp_path, SMALL + "'electric.K_motor' = {scale = [0.8, 1.2], levels = 3}\n"))
    cases = sweep.cases(spec)
    assert len(cases) == 1 * 2 * 2 * 3
    assert sorted({c["electric.K_motor"] for c in cases}) == pytest.approx([16.0, 20.0, 24.0])
    assert len({c["seed"] for c in cases}) == len(cases)  # a seed per case, from the spec's seed
    assert [c["seed"] for c in cases] == [sweep.case_seed(7, i) for i in range(len(cases))]
    no_levels = sweep.load_spec(_spec(tmp_path, SMALL + "'electric.K_motor' = {scale = [0.8, 1.2]}\n", "n.toml"))
    with pytest.raises(ConfigError, match="levels = N"):
        sweep.cases(no_levels)


def test_latin_hypercube_and_monte_carlo_are_seeded_and_within_their_ranges(tmp_path: Path) -> None:
    text = "method = '{m}'\ncases = 20\nseed = {s}\n[factors]\nscenario = ['fig14', 'fig15']\n"
    text += "'electric.L_motor' = {{uniform = [0.015, 0.025]}}\nengine_rpm = [2400.0, 3000.0]\n"
    for method in ("lhs", "monte-carlo"):
        a = sweep.cases(sweep.load_spec(_spec(tmp_path, text.format(m=method, s=1), "a.toml")))
        b = sweep.cases(sweep.load_spec(_spec(tmp_path, text.format(m=method, s=1), "b.toml")))
        c = sweep.cases(sweep.load_spec(_spec(tmp_path, text.format(m=method, s=2), "c.toml")))
        assert a == b and a != c
        assert all(0.015 <= x["electric.L_motor"] <= 0.025 for x in a)
        assert {x["scenario"] for x in a} == {"fig14", "fig15"}
    lhs = sweep.cases(sweep.load_spec(_spec(tmp_path, text.format(m="lhs", s=1), "d.toml")))
    strata = sorted(int((x["electric.L_motor"] - 0.015) / 0.010 * 20) for x in lhs)
    assert strata == list(range(20))  # a Latin hypercube: one draw in each twentieth of the range


def test_a_ramp_factor_ramps_the_engine_from_the_start_of_the_scenario(tmp_path: Path) -> None:
    import can

    from dbc import default_codec
    from harness.experiments.scenarios import get, run_scenario
    from harness.experiments.spec import EngineStep

    text = "seed = 3\n[factors]\nscenario = ['fig14']\nunit_seed = [1]\nramp_to_rpm = 3600.0\nramp_rpm_s = [1000.0]\n"
    (case,) = sweep.cases(sweep.load_spec(_spec(tmp_path, text)))
    row = run_sweep_case(case, record=str(tmp_path / "ramp.log"))
    codec, speeds = default_codec(), []
    for msg in can.LogReader(str(tmp_path / "ramp.log")):
        if msg.arbitration_id == codec.frame_id("ENG_Status"):
            speeds.append((msg.timestamp, codec.decode(msg.arbitration_id, msg.data).signals["Engine_Speed"]))
    at = {round(t, 2): v for t, v in speeds}
    # as the emulator broadcast it: 2400 rpm at the start, then 1000 rpm/s, and 3600 from 1.2 s on
    assert at[0.0] == pytest.approx(2400.0, abs=1.0)
    assert at[0.6] == pytest.approx(3000.0, abs=15.0)
    assert all(v == pytest.approx(3600.0, abs=1.0) for t, v in speeds if t > 1.3)
    ramp = EngineStep(0.0, 3600.0, get("fig14").throttle_pct, 1000.0)
    ref = run_scenario(replace(get("fig14"), engine_steps=(ramp,)), seed=case["seed"], unit=_unit(case, None))
    assert row["step1.settling_s"] == pytest.approx(ref.steps[0].metrics.settling_time_s)
    assert row["passed"] is ref.passed


def test_the_case_is_the_unit_the_factors_say(tmp_path: Path) -> None:
    from harness.experiments.verify import draw_population

    spec = sweep.load_spec(_spec(tmp_path, SMALL + "'electric.friction_static_pct' = [4.0]\n"))
    case = sweep.cases(spec)[3]
    row = run_sweep_case(case)
    assert row["population"] == 1 and row["engine_rpm"] == 3000.0
    assert set(row) >= {"step1.overshoot_pct", "step1.settling_s.pass", "passed", "run_s"}
    # the same run as the scenario on that unit, with that seed and operating point
    from harness.experiments.scenarios import get, run_scenario

    unit = _unit(case, None)
    assert unit.electric.friction_static_pct == 4.0
    assert unit.electric.K_motor == draw_population(2, 0)[1].electric.K_motor
    ref = run_scenario(replace(get("fig14"), engine_rpm=3000.0), seed=case["seed"], unit=unit)
    assert row["step1.settling_s"] == pytest.approx(ref.steps[0].metrics.settling_time_s)
    assert row["passed"] is ref.passed


@needs_sweep_extra
def test_two_dask_workers_give_the_table_of_one_worker(tmp_path: Path) -> None:
    spec = sweep.load_spec(_spec(tmp_path, SMALL))
    one = sweep.run(spec, tmp_path / "one", workers=1)
    two = sweep.run(spec, tmp_path / "two", workers=2)  # a LocalCluster on 127.0.0.1
    assert [r["index"] for r in two] == [0, 1, 2, 3]
    assert sweeptable.same_table(one, two)
    assert not sweeptable.same_table(one, [*two[:3], {**two[3], "passed": not two[3]["passed"]}])
    parquet, csv = sweeptable.write_tables(two, tmp_path / "two")
    import pandas as pd

    back = pd.read_parquet(parquet)
    assert list(back["index"]) == [0, 1, 2, 3] and list(back["passed"]) == [r["passed"] for r in two]
    assert csv.read_text().splitlines()[0].startswith("index,seed,scenario,population,engine_rpm,")
    for r in one:  # a failing case keeps its log
        assert ("log" in r) == (not r["passed"])
        if not r["passed"]:
            assert Path(r["log"]).stat().st_size > 0


def test_the_local_cluster_forks_its_workers_on_linux() -> None:
    config = sweep.local_cluster_config()
    expected = "fork" if sys.platform.startswith("linux") else "spawn"
    assert config["distributed.worker.multiprocessing-method"] == expected == sweep.local_start_method()


@needs_sweep_extra
def test_the_benchmark_runs_both_in_new_processes_and_compares_their_tables(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = _spec(tmp_path, SMALL)
    assert main(["sweep", str(spec), "--benchmark", "--workers", "2", "--repeat", "1", "--out", str(tmp_path)]) == 0
    line, ceiling = capsys.readouterr().out.strip().splitlines()[-2:]
    assert line.startswith("4 cases, best of 1 (median): 1 worker ") and line.endswith("tables identical: True")
    one = float(line.split(": 1 worker ")[1].split(" s ")[0])
    two = float(line.split("(Dask LocalCluster) ")[1].split(" s ")[0])
    assert 0.0 < one < 120.0 and 0.0 < two < 120.0  # gross bounds: the wall times are the benchmark's figures
    assert ceiling.startswith("host ceiling: 2 plain processes at once, no Dask, 1/2 of the cases each: ")
    assert 0.0 < float(ceiling.split("each: ")[1].split(" s ")[0]) < 120.0
    assert sweeptable.same_table(
        sweeptable.journal_rows(tmp_path / "workers-1"), sweeptable.journal_rows(tmp_path / "workers-2")
    )
    # the ceiling's two processes ran every case once between them: cases 0 and 2, and 1 and 3
    halves = [sweeptable.journal_rows(tmp_path / f"split-{part}") for part in (0, 1)]
    assert [[int(r["index"]) for r in half] for half in halves] == [[0, 2], [1, 3]]
    merged = sorted(halves[0] + halves[1], key=lambda r: int(r["index"]))
    assert sweeptable.same_table(sweeptable.journal_rows(tmp_path / "workers-1"), merged)
    (tmp_path / "bad.toml").write_text("[factors]\nscenario = ['no-such-scenario']\n")
    with pytest.raises(BenchError, match="the 1-worker run failed"):
        sweeptable.benchmark(tmp_path / "bad.toml", tmp_path, 2, repeat=1)


@needs_sweep_extra
def test_an_interrupted_sweep_resumes_to_the_same_table(tmp_path: Path) -> None:
    spec_path = _spec(tmp_path, "seed = 2\n[factors]\nscenario = ['fig14']\nunit_seed = [1, 2, 3, 4, 5, 6, 7, 8]\n")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "harness.cli", "sweep", str(spec_path), "--out", str(out), "--workers", "1", "-q"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    journal = out / "cases.jsonl"
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.exists() and len(journal.read_text().splitlines()) >= 3:  # the head line and two rows
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted:" in err and "--resume" in err and "Traceback" not in err
    kept = len(journal.read_text().splitlines()) - 1
    assert 2 <= kept < 8
    assert (out / "sweep.parquet").exists()  # the finished rows as tables already
    with pytest.raises(ConfigError, match="--resume"):
        sweep.run(sweep.load_spec(spec_path), out, workers=1)
    resumed = sweep.run(sweep.load_spec(spec_path), out, workers=1, resume=True)
    fresh = sweep.run(sweep.load_spec(spec_path), tmp_path / "fresh", workers=1)
    assert len(resumed) == 8 and sweeptable.same_table(resumed, fresh)
    spec_path.write_text(spec_path.read_text().replace("seed = 2", "seed = 3"))
    with pytest.raises(ConfigError, match="another spec"):
        sweep.run(sweep.load_spec(spec_path), out, workers=1, resume=True)


def test_the_fault_matrix_as_a_sweep_is_wgbench_faults_for_that_unit(tmp_path: Path) -> None:
    names = [CASES[0].name, CASES[-1].name]
    text = f"[factors]\nfault = {json.dumps(names)}\nunit_seed = [1, 2]\n"
    rows = sweep.run(sweep.load_spec(_spec(tmp_path, text)), tmp_path / "out", workers=1)
    assert [(r["fault"], r["unit_seed"]) for r in rows] == [(names[0], 1), (names[0], 2), (names[1], 1), (names[1], 2)]
    for r in rows:
        if r["unit_seed"] == 1:
            ref = run_case(next(c for c in CASES if c.name == r["fault"]), seed=1)
            assert r["passed"] == ref.passed
            assert r["detected_s"] == pytest.approx(ref.detected_s, nan_ok=True)
            assert {k[: -len(".pass")]: v for k, v in r.items() if k.endswith(".pass")} == ref.checks


@needs_sweep_extra
def test_cli_summary_exit_code_and_one_case_rerun(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = "[factors]\nscenario = ['fig14']\nunit_seed = [1]\n'electric.friction_static_pct' = [2.5, 12.0]\n"
    text += "'electric.friction_coulomb_pct' = [1.5]\n"
    spec = _spec(tmp_path, text)
    out = tmp_path / "out"
    code = main(["sweep", str(spec), "--out", str(out), "--workers", "1", "-q", "--heatmap", "unit_seed", "scenario"])
    text_out = capsys.readouterr().out
    assert code == 3  # a static friction of 12 % PWM leaves the valve short: the spec fails
    assert "cases passed: 1/2 (50.0 %)" in text_out
    assert f"re-run: wgbench sweep {spec} --case 1 --plot" in text_out
    assert (out / "sweep-heatmap.png").stat().st_size > 0 and (out / "sweep-metrics.png").stat().st_size > 0
    code = main(["sweep", str(spec), "--case", "1", "--plot", str(tmp_path / "c1.png"), "--json"])
    row = json.loads(capsys.readouterr().out)
    assert code == 3 and row["index"] == 1 and row["passed"] is False
    assert (tmp_path / "c1.png").stat().st_size > 0
    assert main(["sweep", str(spec), "--case", "5"]) == 1
    assert "the spec has cases 0..1" in capsys.readouterr().err


def test_shipped_sweep_specs_load() -> None:
    population = sweep.load_spec(ROOT / "params" / "sweep-population.toml")
    assert len(sweep.cases(population)) == 200
    faults = sweep.load_spec(ROOT / "params" / "sweep-faults.toml")
    assert len(sweep.cases(faults)) == 20 * len(CASES)


def test_summary_bins_a_continuous_factor_and_lists_every_named_level() -> None:
    rows = [
        {"index": i, "seed": 0, "fault": f"fault {i % 17}", "electric.K_motor": 14.0 + 0.5 * i, "passed": i % 3 != 0}
        for i in range(34)
    ]
    text = sweeptable.summary(rows, "s.toml", Path("out"))
    assert "cases passed: 22/34 (64.7 %)" in text
    fault_line = next(line for line in text.splitlines() if line.startswith("  fault:"))
    assert fault_line.count("%") == 17  # a named factor: every level
    k_line = next(line for line in text.splitlines() if line.startswith("  electric.K_motor:"))
    assert k_line.count("%") == 4  # a continuous one: by quarter of its range


def test_a_scaled_factor_multiplies_the_base_units_value(tmp_path: Path) -> None:
    heavy = ROOT / "params" / "electric-slow-heavy.toml"
    from harness.nodes.params import load_unit

    base = load_unit(heavy)[0]
    text = f"unit = '{heavy}'\n[factors]\nscenario = ['fig14']\n"
    text += "'electric.T_motor' = {scale = [0.5, 1.5], levels = 2}\ntheta_closed = {scale = [1.0, 1.0], levels = 1}\n"
    cases = sweep.cases(sweep.load_spec(_spec(tmp_path, text)))
    assert [c["electric.T_motor"] for c in cases] == pytest.approx(
        [0.5 * base.electric.T_motor, 1.5 * base.electric.T_motor]
    )
    assert cases[0]["theta_closed"] == pytest.approx(base.theta_closed)


@pytest.mark.parametrize(("n", "workers"), [(200, 2), (7, 2), (1, 1), (1000, 8)])
def test_tasks_are_guided_long_first_single_cases_last(n: int, workers: int) -> None:
    sizes = sweep.chunk_sizes(n, workers)
    assert sum(sizes) == n
    assert sizes == sorted(sizes, reverse=True)
    assert max(sizes) <= sweep.CHUNK_MAX and sizes[-1] == 1
    assert sizes.count(1) >= min(n, sweep.CHUNKS_PER_WORKER * workers) // 2  # the tail is single cases
