"""The peer benchmark: the simulated-time bench beside python-control's bare loop of the same plant.

What a user who only wanted a simulation would write with python-control
(the optional benchmark dependency ``control``: ``pip install
'wastegate-bench[bench]'``): eq. (1) of the paper at the ECU's 1 kHz
(K_motor 20 %/s per % PWM, T_motor 25 ms, the 19 ms dead time as a delay
line of whole samples), exact zero-order-hold discretisation, under a plain
state feedback with the PWM saturated to 0..100 %, as one discrete ``nlsys``
simulated by ``input_output_response``; no CAN, no observer, no monitors,
no recording.  The demand is the bench benchmark's (80 % and 25 %
alternating every 0.5 s), for the same seconds.  The bench side is
:func:`harness.perf.sim.sim_run`: the three nodes, every frame on the
python-can bus with E2E, the 10 kHz plant, the Kalman observer and LQR,
the monitors, the recording.

The two alternate, run for run, so that a busy host slows both alike; the
best of each is compared (:func:`peer_perf`).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from dbc.errors import ConfigError
from harness.perf.sim import sim_run

K_MOTOR = 20.0  # %/s per % PWM
T_MOTOR = 0.025  # s
DELAY_SAMPLES = 19  # 19 ms at 1 kHz
PERIOD_S = 0.001
GAIN_POSITION = 0.8  # % PWM per % position error
GAIN_SPEED = 0.01  # % PWM per %/s


def peer_system() -> Any:
    """The closed loop as one discrete python-control ``nlsys``: states position, speed, the delay line."""
    try:
        import control
    except ImportError:
        raise ConfigError(
            "the peer benchmark needs python-control: pip install 'wastegate-bench[bench]' (or pip install control)"
        ) from None
    a = math.exp(-PERIOD_S / T_MOTOR)
    b_speed = (1.0 - a) * K_MOTOR
    # position gains the speed's ZOH integral over the period
    b_pos = K_MOTOR * (PERIOD_S - T_MOTOR * (1.0 - a))
    c_pos = T_MOTOR * (1.0 - a)

    def update(t: float, x: np.ndarray, u: np.ndarray, params: dict[str, Any]) -> np.ndarray:
        theta, omega = x[0], x[1]
        duty = 50.0 - (GAIN_POSITION * (u[0] - theta) - GAIN_SPEED * omega)
        drive = 50.0 - min(100.0, max(0.0, duty))  # the PWM deviation that closes, as the emulator has it
        delayed = x[2]  # the drive DELAY_SAMPLES periods ago
        out = np.empty_like(x)
        out[0] = theta + c_pos * omega + b_pos * delayed
        out[1] = a * omega + b_speed * delayed
        out[2:-1] = x[3:]
        out[-1] = drive
        return out

    n = 2 + DELAY_SAMPLES
    return control.nlsys(update, None, inputs=1, outputs=n, states=n, dt=PERIOD_S, name="wastegate-peer")


def demand_profile(seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """Time and demand of the peer run: 80 % and 25 % alternating every 0.5 s, as the bench benchmark."""
    t = np.arange(round(seconds / PERIOD_S)) * PERIOD_S
    return t, np.where((t // 0.5) % 2 == 0, 80.0, 25.0)


def peer_run(seconds: float) -> tuple[float, float]:
    """One peer run of ``seconds``: (wall s, final position %)."""
    system = peer_system()  # first: without python-control it is one clear error
    import control

    t, r = demand_profile(seconds)
    x0 = np.zeros(system.nstates)
    x0[0] = 80.0
    start = time.perf_counter()
    response = control.input_output_response(system, t, r, X0=x0)
    wall = time.perf_counter() - start
    return wall, float(response.states[0, -1])


def peer_perf(seconds: float, repeat: int) -> dict[str, Any]:
    """Bench and peer, alternating ``repeat`` times: their best real-time factors and the ratio."""
    bench_walls: list[float] = []
    peer_walls: list[float] = []
    final = math.nan
    peer_run(min(seconds, 0.5))  # python-control's first call imports and sets up more
    for _ in range(max(1, repeat)):
        wall, _frames = sim_run(seconds)
        bench_walls.append(wall)
        wall, final = peer_run(seconds)
        peer_walls.append(wall)
    bench, peer = seconds / min(bench_walls), seconds / min(peer_walls)
    return {
        "seconds": seconds,
        "bench_wall_s": bench_walls,
        "peer_wall_s": peer_walls,
        "bench_realtime_factor_best": bench,
        "peer_realtime_factor_best": peer,
        "ratio": bench / peer,
        "peer_final_position_pct": final,
    }


def print_peer_perf(seconds: float, repeat: int) -> None:
    """Print :func:`peer_perf`."""
    from harness import native

    r = peer_perf(seconds, repeat)
    print(f"{seconds:g} s of bench time, best of {len(r['bench_wall_s'])} alternating runs each")
    print(f"bench (hot path: {native.status()}): {r['bench_realtime_factor_best']:.1f}x real time")
    print(
        f"python-control bare loop (nlsys, 1 kHz, state feedback, no CAN): {r['peer_realtime_factor_best']:.1f}x "
        f"real time (ends at {r['peer_final_position_pct']:.2f} %)"
    )
    print(f"ratio bench / python-control: {r['ratio']:.2f}")
