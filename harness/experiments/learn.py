"""The ECU learns its motor on a unit, as at the end of the line, and keeps the model.

:func:`learn_plant` runs one bench with the engine off (the exhaust force and
the flutter would bias the fit), sends Demand_Request PLANT_LEARN on WG_Demand
like any tester, lets the ECU play its pulses and fit eq. (1)
(:mod:`ecu.plantlearn`), and reads back what the ECU keeps in its
non-volatile memory: the model, or why it refused one.  :func:`with_plant`
puts that memory into a configuration, which is how the ECU starts next
time: designed for the model it learned.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from dbc.values import DemandRequest
from ecu.app import EcuConfig
from ecu.ident import Model
from emulator.unit import Unit
from harness.nodes.params import ecu_default
from harness.sim import SimBench, run_in_sim_time

SETTLE_S = 0.1  # the first feedback frames and the ECU's start before the request
LEARN_TIMEOUT_S = 10.0  # hold, pulses and fit take about 2.4 s of bench time


@dataclass(frozen=True)
class LearnResult:
    """What one plant learning left in the ECU."""

    model: Model | None
    reason: str  # why there is no model ("" if there is one)
    duration_s: float  # bench time from the request to the end


def learn_plant(unit: Unit | None, config: EcuConfig | None = None, seed: int | None = 1) -> LearnResult:
    """Demand_Request PLANT_LEARN on ``unit`` (or unit ``seed``); the model the ECU learned."""

    async def main() -> LearnResult:
        async with SimBench(
            seed=seed, unit=unit, ecu_config=config, start_pct=50.0, engine_rpm=0.0, throttle_pct=0.0
        ) as bench:
            await bench.run_for(SETTLE_S)
            t0 = bench.now
            bench.vehicle.send_request(int(DemandRequest.PLANT_LEARN))
            app = bench.ecu.app
            await bench.run_for(0.01)
            while app.plant_learning and bench.now - t0 < LEARN_TIMEOUT_S:
                await bench.run_for(0.05)
            if app.plant_learning:
                return LearnResult(None, f"no result within {LEARN_TIMEOUT_S:g} s", bench.now - t0)
            return LearnResult(app.plant, app.plant_reason, bench.now - t0)

    return run_in_sim_time(main)


def with_plant(config: EcuConfig | None, model: Model | None, actuator: str = "electric") -> EcuConfig:
    """``config`` (the shipped calibration if None) with ``model`` in its non-volatile memory."""
    return replace(config or ecu_default(actuator), plant=model)
