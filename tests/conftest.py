"""Shared test configuration.

Async tests run in **simulated time** by default: pytest-asyncio builds their
loop with :class:`harness.runtime.clock.SimEventLoop`, so ``await asyncio.sleep(1)``
or ``bench.run_for(1)`` costs CPU, not wall time, and is deterministic.
Tests marked ``realtime`` get the real-time loop of the bench instead
(:func:`harness.runtime.rtclock.new_realtime_loop`: wall clock, microsecond timers).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from typing import Any

import pytest

from dbc.errors import BusSetupError
from harness.buses import factory as buses
from harness.buses.simbus import SimBus
from harness.runtime.clock import SimEventLoop
from harness.runtime.rtclock import new_realtime_loop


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
