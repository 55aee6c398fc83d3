"""Shared test configuration.

Async tests run in **simulated time** by default: the bench's pytest plugin
(:mod:`harness.experiments.pytest_plugin`, loaded by ``-p`` in pyproject's
``addopts``, with ``wgbench_simtime = all``) builds their loop with
:class:`harness.runtime.clock.SimEventLoop`, so ``await asyncio.sleep(1)`` or
``bench.run_for(1)`` costs CPU, not wall time, and is deterministic.  Tests
marked ``realtime`` get the real-time loop of the bench instead
(:func:`harness.runtime.rtclock.new_realtime_loop`: wall clock, microsecond
timers).  The plugin also enables the compiled hot-path modules before any
test module imports the bench.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest

from dbc.errors import BusSetupError
from harness import native
from harness.buses import factory as buses
from harness.buses.simbus import SimBus

# the bench's small matrices, and two test workers on two cores: one BLAS thread (harness.native), here and in
# every process a test starts
native.single_threaded_blas()

pytest_plugins = ["pytester"]  # the plugin's own tests run throwaway projects

TOOLS = Path(__file__).resolve().parents[1] / "tools"


def load_tool(name: str) -> ModuleType:
    """The script ``tools/NAME.py`` as a module (the generators and the build tool are not a package)."""
    spec = importlib.util.spec_from_file_location(f"_tool_{name}", TOOLS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(autouse=True)
def no_leaked_sim_buses() -> Iterator[None]:
    """No in-process bus outlives the test that opened it."""
    yield
    leaked = {name: len(peers) for name, peers in SimBus._channels.items() if peers}
    SimBus._channels.clear()
    assert not leaked, f"in-process buses left open: {leaked}"


@pytest.fixture
def loopback_multicast() -> None:
    """Skip, with the reason, unless udp_multicast's test group routes via ``lo`` (the namespace of .ci/run)."""
    if os.environ.get("WGBENCH_NO_NETNS"):
        pytest.skip("WGBENCH_NO_NETNS is set: no loopback-only network namespace for udp_multicast")
    try:
        buses.check_multicast(buses.TEST_GROUP)
    except BusSetupError as err:
        pytest.skip(f"udp_multicast needs a loopback-only network namespace: {err}")


# Tests that open udp_multicast buses (fixed ports, one group) or start node processes on them run
# on one pytest-xdist worker, one after the other (``--dist loadgroup``); the rest spread over all.
# BUS_MODULES are the modules that have such tests (tests/test_layers.py checks the list); of those,
# a test is on the bus worker when it asks for the loopback_multicast fixture (directly or through
# another fixture) or is marked multiproc or realtime, and every test of WHOLE_BUS_MODULES is (they
# open sockets or time the real-time loop in their own ways); their other tests, in simulated time,
# spread over all workers with the rest.
BUS_MODULES = frozenset(
    {
        "test_contract.py",
        "test_outputs.py",
        "test_plant_learn_multiproc.py",
        "test_pytest_plugin.py",
        "test_realtime_multiproc.py",
        "test_realtime_units.py",
        "test_results.py",
        "test_scenario_files.py",
        "test_security_multiproc.py",
        "test_send.py",
        "test_soak.py",
        "test_total_multiproc.py",
        "test_udpbus.py",
        "test_udpwire.py",
        "test_uds_multiproc.py",
    }
)


WHOLE_BUS_MODULES = frozenset({"test_realtime_units.py", "test_udpbus.py", "test_udpwire.py"})


def on_the_bus_worker(item: pytest.Item) -> bool:
    """Whether ``item`` runs in the xdist group "bus" (see above)."""
    name = item.path.name
    if name not in BUS_MODULES:
        return False
    if name in WHOLE_BUS_MODULES:
        return True
    if "loopback_multicast" in getattr(item, "fixturenames", ()):
        return True
    return any(item.get_closest_marker(mark) is not None for mark in ("multiproc", "realtime"))


def pytest_configure(config: pytest.Config) -> None:
    # pytest-xdist registers its marker; without it (``-p no:xdist``, to debug one test) the
    # strict markers would refuse the group marker below
    config.addinivalue_line("markers", "xdist_group(name): tests that run on one xdist worker")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if on_the_bus_worker(item):
            item.add_marker(pytest.mark.xdist_group("bus"))
