"""What authenticated frames (``--key``, dbc/secoc.py) cost: per frame, in bus load, and on the simulated-time bench.

    python tools/secoc_cost.py [--frames N] [--seconds S]

Prints the time to protect and to verify one WG_Command (AES-128-CMAC, one
cipher object copied per frame), a forged frame's verification (every
candidate freshness tried), sending and checking a fault request's separate
authenticator (HIL_FaultAuth), the bus load with and without the MACs, and the
real-time factor of the simulated-time bench with and without a key.  A
benchmark, not a test: run it on an idle machine.
"""

from __future__ import annotations

import argparse
import time

from harness import native

native.activate()

from dbc.codec import default_codec  # noqa: E402
from dbc.secauth import secoc_for  # noqa: E402
from dbc.secoc import TRIES_PER_POLL, SecOc  # noqa: E402
from harness.analysis.busload import bus_load  # noqa: E402
from harness.runtime.clock import SimEventLoop  # noqa: E402
from harness.sim import SimBench  # noqa: E402

KEY = bytes(range(16))


def per_frame(n: int) -> tuple[float, float, float]:
    codec = default_codec()
    fid, pdu = codec.encode("WG_Command", {"Command_Mode": 1, "Command_Duty": 42.0}, 0)
    tx, rx = SecOc(KEY, codec.secured()), SecOc(KEY, codec.secured())
    frames = []
    t0 = time.perf_counter()
    for i in range(n):
        frames.append(tx.protect(fid, pdu, 1000 + i))
    t_protect = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    for i, frame in enumerate(frames):
        rx.budget = TRIES_PER_POLL  # renewed before each poll, as the bus port does
        assert rx.verify(fid, frame, 1000 + i) is not None
    t_verify = (time.perf_counter() - t0) / n
    forged = pdu + b"\0\0\0\0"
    t0 = time.perf_counter()
    for i in range(n // 10):
        rx.budget = 10**9  # the worst case, without the per-poll bound
        rx.verify(fid, forged, 1000 + n + i)
    t_forged = (time.perf_counter() - t0) / (n // 10)
    return t_protect, t_verify, t_forged


def per_request(n: int) -> tuple[float, float]:
    """Sending a HIL_FaultInject and its HIL_FaultAuth (SecOC's part), and checking the authenticator."""
    codec = default_codec()
    values = {"Fault_Action": 1, "Fault_Id": 5, "Fault_Mode": 0, "Fault_Param": 0.5, "Fault_Duration": 0}
    inject_id, auth_id = codec.frame_id("HIL_FaultInject"), codec.frame_id("HIL_FaultAuth")
    slot = codec.encode("HIL_FaultAuth", {"FaultAuth_Link": 0, "FaultAuth_Freshness": 0, "FaultAuth_Mac": 0}, 0)[1]
    tx, rx = secoc_for(codec, KEY), secoc_for(codec, KEY)
    pairs = []
    t0 = time.perf_counter()
    for i in range(n):
        pdu = codec.encode("HIL_FaultInject", values, i & 0x0F)[1]
        pairs.append((tx.protect(inject_id, pdu, 1000 + i), tx.protect(auth_id, slot, 1000 + i)))
    t_send = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    for i, (pdu, auth) in enumerate(pairs):
        rx.budget = 1
        assert rx.check_authenticator(auth_id, auth, bytes(pdu), 1000 + i)
    return t_send, (time.perf_counter() - t0) / n


def bench_rtf(seconds: float, key: bytes | None) -> float:
    async def run() -> float:
        async with SimBench(seed=1, key=key) as bench:
            bench.engine(2400, 25)
            bench.demand(60.0)
            t0 = time.perf_counter()
            await bench.run_for(seconds)
            return seconds / (time.perf_counter() - t0)

    loop = SimEventLoop()
    try:
        return loop.run_until_complete(run())
    finally:
        loop.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20000)
    parser.add_argument("--seconds", type=float, default=5.0)
    args = parser.parse_args()
    t_p, t_v, t_f = per_frame(args.frames)
    print(
        f"protect {t_p * 1e6:.2f} us, verify {t_v * 1e6:.2f} us per frame; a forged frame once the genuine "
        f"sender is silent (every freshness of the window tried) {t_f * 1e6:.0f} us"
    )
    t_send, t_check = per_request(args.frames)
    print(
        f"a fault request with its authenticator: encoding both and SecOC {t_send * 1e6:.2f} us, "
        f"checking the authenticator {t_check * 1e6:.2f} us (one MAC each)"
    )
    off, on = bus_load(), bus_load(secoc=True)
    print(
        f"bus load {off.nominal_pct:.1f} % -> {on.nominal_pct:.1f} % nominal, "
        f"{off.worst_pct:.1f} % -> {on.worst_pct:.1f} % worst case"
    )
    plain, keyed = bench_rtf(args.seconds, None), bench_rtf(args.seconds, KEY)
    print(f"simulated-time bench: {plain:.1f}x real time without a key, {keyed:.1f}x with ({native.status()})")


if __name__ == "__main__":
    main()
