"""The bench's pytest plugin in a throwaway project: nothing there but test files that import the package.

Each project runs with ``-p harness.experiments.pytest_plugin`` (what the
``pytest11`` entry point loads once the package is installed; that it is
declared is checked against pyproject.toml).
"""

from __future__ import annotations

import re
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = "harness.experiments.pytest_plugin"
README = ROOT / "README.md"


INI = "[pytest]\nasyncio_default_fixture_loop_scope = function\n"


def _run(pytester: pytest.Pytester, *args: str, ini: str = "") -> pytest.RunResult:
    pytester.makeini(INI + ini)
    # in a child process: numpy's extension modules cannot be imported again in one process, as
    # pytester's in-process runs would
    return pytester.runpytest_subprocess("-p", PLUGIN, "-p", "no:cacheprovider", *args)


def _junit(path: Path) -> ET.Element:
    root = ET.parse(path).getroot()
    return root if root.tag == "testsuite" else root.find("testsuite")  # type: ignore[return-value]


def test_the_entry_point_is_declared() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["entry-points"]["pytest11"] == {PLUGIN: PLUGIN}  # named as the module: loaded once


def test_the_readme_scenario_passes_and_writes_junit(pytester: pytest.Pytester) -> None:
    (example,) = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    pytester.makepyfile(test_hil=example)
    result = _run(pytester, "--junitxml=results.xml")
    result.assert_outcomes(passed=1)
    suite = _junit(pytester.path / "results.xml")
    assert (suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("1", "0", "0")
    (case,) = suite.iter("testcase")
    assert case.get("name") == "test_closing_step_then_sensor_short"
    assert float(case.get("time", "inf")) < 60  # 2 s of bench time; a gross bound


def test_a_scenario_that_misses_its_spec_fails_in_junit(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(
        test_tight="""
        import pytest
        from harness.analysis.metrics import step_metrics

        @pytest.mark.asyncio
        @pytest.mark.bench(seed=2)
        async def test_step(sim_bench):
            sim_bench.demand(80.0)
            await sim_bench.run_for(0.2)
            sim_bench.demand(30.0)
            await sim_bench.run_for(0.05)  # far too short to settle
            t, y = sim_bench.trace.signal("Truth_Position")
            m = step_metrics(t, y, 0.2, 80.0, 30.0, 0.25)
            assert m.settling_time_s <= 0.3
        """
    )
    result = _run(pytester, "--junitxml=results.xml")
    result.assert_outcomes(failed=1)
    suite = _junit(pytester.path / "results.xml")
    assert suite.get("failures") == "1"
    assert next(suite.iter("failure")).get("message", "").startswith("assert")


_LOOPS = """
import asyncio
import pytest
from harness.runtime.clock import SimEventLoop

@pytest.mark.asyncio
@pytest.mark.simtime
async def test_marked():
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    await asyncio.sleep(3600.0)  # an hour of bench time, no wall time
    assert isinstance(loop, SimEventLoop) and loop.time() - t0 == pytest.approx(3600.0)

@pytest.mark.asyncio
async def test_unmarked():
    print("loop:", type(asyncio.get_running_loop()).__name__)

@pytest.mark.asyncio
@pytest.mark.realtime
async def test_realtime():
    assert not isinstance(asyncio.get_running_loop(), SimEventLoop)
"""


@pytest.mark.parametrize(("setting", "unmarked"), [(None, "_UnixSelectorEventLoop"), ("all", "SimEventLoop")])
def test_which_tests_run_in_simulated_time(pytester: pytest.Pytester, setting: str | None, unmarked: str) -> None:
    pytester.makepyfile(test_loops=_LOOPS)
    result = _run(pytester, "-s", ini=f"wgbench_simtime = {setting}\n" if setting else "")
    result.assert_outcomes(passed=3)
    result.stdout.fnmatch_lines([f"*loop: {unmarked}*"])


def test_a_bad_simtime_setting_is_one_usage_error(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_x="def test_x(): pass\n")
    result = _run(pytester, ini="wgbench_simtime = sometimes\n")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*wgbench_simtime must be 'marked' or 'all', not 'sometimes'*"])


def test_the_realtime_bench_on_the_named_bus(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(
        test_rt="""
        import pytest

        def test_bus(wgbench_bus):
            assert wgbench_bus == "virtual:wgbench-plugin-test"

        @pytest.mark.asyncio
        @pytest.mark.bench(seed=3)
        async def test_rt(realtime_bench):
            realtime_bench.engine(2400, 25)
            realtime_bench.demand(70.0)
            await realtime_bench.run_for(1.0)
            _, mode = realtime_bench.trace.signal("Status_Mode")
            _, truth = realtime_bench.trace.signal("Truth_Position")
            assert len(mode) >= 20 and len(truth) >= 20  # 10 ms frames from ECU and emulator: gross bounds
        """
    )
    result = _run(pytester, "--wgbench-bus", "virtual:wgbench-plugin-test")
    result.assert_outcomes(passed=2)


def test_mark_bench_takes_keywords_only(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(
        test_bad="""
        import pytest

        @pytest.mark.asyncio
        @pytest.mark.bench(3)
        async def test_x(sim_bench):
            pass
        """
    )
    result = _run(pytester)
    assert result.ret != 0
    result.stdout.fnmatch_lines(["*mark.bench takes keyword arguments only*"])


@pytest.mark.multiproc
def test_the_realtime_bench_with_node_processes(pytester: pytest.Pytester, loopback_multicast: None) -> None:
    """``--wgbench-nodes processes``: emulator and ECU as ``wgbench`` processes on udp_multicast."""
    pytester.makepyfile(
        test_rt="""
        import pytest

        @pytest.mark.asyncio
        @pytest.mark.bench(seed=3)
        async def test_rt(realtime_bench):
            realtime_bench.demand(70.0)
            await realtime_bench.run_for(1.0)
            _, mode = realtime_bench.trace.signal("Status_Mode")
            assert len(mode) >= 20
        """
    )
    from harness.buses.factory import TEST_GROUP

    bus = f"udp_multicast:{TEST_GROUP},port=43392"
    _run(pytester, "--wgbench-bus", bus, "--wgbench-nodes", "processes").assert_outcomes(passed=1)


@pytest.mark.asyncio
@pytest.mark.realtime
async def test_a_realtime_bench_on_an_empty_bus_says_so() -> None:
    from dbc.errors import BenchTimeoutError, ConfigError
    from harness.realtime.bench import RealtimeBench

    with pytest.raises(BenchTimeoutError, match=r"no ECU_Status or HIL_Truth on virtual:wgbench-nobody within 0.3 s"):
        async with RealtimeBench("virtual:wgbench-nobody", nodes="external", ready_timeout_s=0.3):
            pass
    with pytest.raises(ConfigError, match="nodes must be one of local, processes, external"):
        RealtimeBench(None, nodes="remote")
