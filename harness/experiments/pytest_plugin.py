"""The bench's pytest plugin (entry point ``pytest11``): HIL-style tests in any repository.

Installed with the package, it gives a test suite

* **simulated time** for async tests: pytest-asyncio builds their loop with
  :class:`~harness.runtime.clock.SimEventLoop`, so ``await bench.run_for(10)``
  costs CPU, not wall time, and is deterministic.  Which tests: those marked
  ``simtime`` or using the ``sim_bench`` fixture; every async test with the
  ini option ``wgbench_simtime = all``.  Tests marked ``realtime`` (or using
  ``realtime_bench``) get the bench's wall-clock loop
  (:func:`~harness.runtime.rtclock.new_realtime_loop`); other async tests
  keep asyncio's own loop;
* **fixtures**: ``sim_bench``, an entered :class:`~harness.sim.SimBench`;
  ``realtime_bench``, an entered :class:`~harness.realtime.bench.RealtimeBench`
  on the bus ``--wgbench-bus`` names, its emulator and ECU as
  ``--wgbench-nodes`` says; ``wgbench_bus``, that bus spec.  Their keyword
  arguments come from the marker ``@pytest.mark.bench(seed=3, fault_injection=True, ...)``;
* **markers**: ``simtime``, ``realtime``, ``bench(**kwargs)``.

Both fixtures are async: the test is ``async def`` and marked
``@pytest.mark.asyncio`` (pytest-asyncio's strict mode).  A ``conftest.py``
implementing ``pytest_asyncio_loop_factories`` itself overrides the choice of
loop (it is a first-result hook and conftest files are asked first).

The compiled hot path is enabled when the plugin loads, before any test
module imports the bench (pure Python when unbuilt, stale or ``WGBENCH_PURE=1``).
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Callable, Mapping
from typing import TYPE_CHECKING, Any

import pytest

from harness import native

try:
    import pytest_asyncio
except ImportError:  # the fixtures then say what to install
    pytest_asyncio = None  # type: ignore[assignment]

if TYPE_CHECKING:
    from harness.realtime.bench import RealtimeBench
    from harness.sim import SimBench

native.activate()

SIM_FIXTURES = frozenset({"sim_bench"})
REALTIME_FIXTURES = frozenset({"realtime_bench"})
DEFAULT_BUS = "virtual:wgbench-pytest"


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("wgbench", "wastegate-bench")
    group.addoption(
        "--wgbench-bus",
        metavar="INTERFACE:CHANNEL",
        default=None,
        help=f"python-can bus of the realtime_bench fixture (default {DEFAULT_BUS}; e.g. socketcan:vcan0, "
        "udp_multicast:239.74.71.1)",
    )
    group.addoption(
        "--wgbench-nodes",
        choices=("local", "processes", "external"),
        default="local",
        help="realtime_bench's emulator and ECU: local (this process), processes (wgbench emulator/ecu), "
        "external (already on the bus); default local",
    )
    group.addoption(
        "--wgbench-allow-lan-multicast",
        action="store_true",
        help="udp_multicast: allow a group routed via a real network interface",
    )
    parser.addini(
        "wgbench_simtime",
        "async tests on the simulated-time loop: 'marked' (marked simtime or using sim_bench) or 'all'",
        default="marked",
    )


def pytest_configure(config: pytest.Config) -> None:
    for line in (
        "simtime: the async test runs on the bench's simulated-time loop",
        "realtime: the async test runs on the bench's wall-clock loop instead of simulated time",
        "bench(**kwargs): keyword arguments of the sim_bench / realtime_bench fixture (SimBench, RealtimeBench)",
    ):
        config.addinivalue_line("markers", line)
    if config.getini("wgbench_simtime") not in ("marked", "all"):
        raise pytest.UsageError(f"wgbench_simtime must be 'marked' or 'all', not {config.getini('wgbench_simtime')!r}")


def loop_factory(config: pytest.Config, item: pytest.Item) -> tuple[str, Callable[[], asyncio.AbstractEventLoop]]:
    """The loop ``item`` runs on, with its name: ``sim``, ``realtime`` or ``asyncio``."""
    fixtures = set(getattr(item, "fixturenames", ()))
    if item.get_closest_marker("realtime") is not None or fixtures & REALTIME_FIXTURES:
        from harness.runtime.rtclock import new_realtime_loop

        return "realtime", new_realtime_loop
    if (
        config.getini("wgbench_simtime") == "all"
        or item.get_closest_marker("simtime") is not None
        or fixtures & SIM_FIXTURES
    ):
        from harness.runtime.clock import SimEventLoop

        return "sim", SimEventLoop
    return "asyncio", asyncio.new_event_loop


@pytest.hookimpl(optionalhook=True)  # pytest-asyncio's hook: not there without it
def pytest_asyncio_loop_factories(config: pytest.Config, item: pytest.Item) -> Mapping[str, Any]:
    name, factory = loop_factory(config, item)
    return {name: factory}


def _bench_kwargs(request: pytest.FixtureRequest) -> dict[str, Any]:
    marker = request.node.get_closest_marker("bench")
    if marker is None:
        return {}
    if marker.args:
        raise pytest.UsageError(f"{request.node.nodeid}: mark.bench takes keyword arguments only")
    return dict(marker.kwargs)


@pytest.fixture
def wgbench_bus(request: pytest.FixtureRequest) -> str:
    """The bus spec of ``--wgbench-bus`` (default :data:`DEFAULT_BUS`)."""
    return str(request.config.getoption("wgbench_bus") or DEFAULT_BUS)


async def _sim_bench(request: pytest.FixtureRequest) -> AsyncIterator[SimBench]:
    """An entered :class:`~harness.sim.SimBench` (keyword arguments from ``@pytest.mark.bench``)."""
    from harness.sim import SimBench

    async with SimBench(**_bench_kwargs(request)) as bench:
        yield bench


async def _realtime_bench(request: pytest.FixtureRequest, wgbench_bus: str) -> AsyncIterator[RealtimeBench]:
    """An entered :class:`~harness.realtime.bench.RealtimeBench` on ``--wgbench-bus`` (keyword arguments
    from ``@pytest.mark.bench``; ``--wgbench-nodes`` gives ``nodes``)."""
    from harness.realtime.bench import RealtimeBench

    kwargs: dict[str, Any] = {
        "nodes": request.config.getoption("wgbench_nodes"),
        "allow_lan_multicast": request.config.getoption("wgbench_allow_lan_multicast"),
    }
    kwargs.update(_bench_kwargs(request))
    async with RealtimeBench(wgbench_bus, **kwargs) as bench:
        yield bench


if pytest_asyncio is not None:
    sim_bench = pytest_asyncio.fixture(_sim_bench, name="sim_bench")
    realtime_bench = pytest_asyncio.fixture(_realtime_bench, name="realtime_bench")
else:

    @pytest.fixture(name="sim_bench")
    def _no_sim_bench() -> None:
        pytest.fail("the sim_bench fixture needs pytest-asyncio: pip install 'wastegate-bench[test]'", pytrace=False)

    @pytest.fixture(name="realtime_bench")
    def _no_realtime_bench() -> None:
        pytest.fail(
            "the realtime_bench fixture needs pytest-asyncio: pip install 'wastegate-bench[test]'", pytrace=False
        )
