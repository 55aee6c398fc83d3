"""Shared test configuration.

Async tests run in **simulated time** by default: pytest-asyncio builds their
loop with :class:`harness.runtime.clock.SimEventLoop`, so ``await asyncio.sleep(1)``
or ``bench.run_for(1)`` costs CPU, not wall time, and is deterministic.
Tests marked ``realtime`` get the real-time loop of the bench instead
(:func:`harness.runtime.rtclock.new_realtime_loop`: wall clock, microsecond timers).

The compiled hot-path modules are enabled first of all, before any test
module imports the bench (pure Python when unbuilt, stale or ``WGBENCH_PURE=1``).
"""

from __future__ import annotations

from harness import native

native.activate()

import os  # noqa: E402
from collections.abc import Iterator, Mapping  # noqa: E402
from typing import Any  # noqa: E402

import pytest  # noqa: E402

from dbc.errors import BusSetupError  # noqa: E402
from harness.buses import factory as buses  # noqa: E402
from harness.buses.simbus import SimBus  # noqa: E402
from harness.runtime.clock import SimEventLoop  # noqa: E402
from harness.runtime.rtclock import new_realtime_loop  # noqa: E402


def pytest_asyncio_loop_factories(config: pytest.Config, item: pytest.Item) -> Mapping[str, Any]:
    if item.get_closest_marker("realtime") is not None:
        return {"realtime": new_realtime_loop}
    return {"sim": SimEventLoop}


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
