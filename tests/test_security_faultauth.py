"""HIL_FaultInject with a key: its separate authenticator HIL_FaultAuth, in simulated time and sans-IO.

With a key the vehicle side follows every HIL_FaultInject with a
HIL_FaultAuth (link, freshness low bits, 40-bit CMAC: dbc/secoc.py) and the
emulator acts on a request only when the next frame on HIL_FaultAuth
verifies for it (dbc/secauth.py).  A third node on the bus forges requests
without an authenticator, with one made with the wrong key, and replays a
recorded genuine pair; each is refused and counted, and the fault never
becomes active.
"""

from __future__ import annotations

import can
import pytest

from dbc.codec import Codec, Receiver, default_codec
from dbc.e2e import E2EStatus
from dbc.errors import ConfigError
from dbc.rxstats import RxStats
from dbc.secauth import PairedReceiver, authenticators, secoc_for
from dbc.secoc import AUTHENTICATOR_MAC_BYTES, FUTURE_MS, PAIR_S, PAST_MS, SecOc
from ecu.diagnostics import DtcId
from emulator.faults import FaultId
from harness.nodes import wiring
from harness.nodes.vehicle import AUTH_SLOT
from harness.sim import SimBench

CODEC = default_codec()
KEY = bytes(range(16))
OTHER_KEY = bytes(range(1, 17))
INJECT_ID = CODEC.frame_id("HIL_FaultInject")
AUTH_ID = CODEC.frame_id("HIL_FaultAuth")
OFFSET = {"Fault_Action": 1, "Fault_Id": int(FaultId.SENSOR_OFFSET), "Fault_Mode": 0, "Fault_Param": 0.5,
          "Fault_Duration": 0}  # fmt: skip


def _pair(secoc: SecOc, values: dict[str, float], counter: int, now_ms: int) -> tuple[bytes, bytes]:
    """A HIL_FaultInject frame and its HIL_FaultAuth as a sender with ``secoc`` sends them at ``now_ms``."""
    _, inject = CODEC.encode("HIL_FaultInject", values, counter)
    _, slot = CODEC.encode("HIL_FaultAuth", AUTH_SLOT, counter)
    sent = secoc.protect(INJECT_ID, inject, now_ms)
    return bytes(sent), bytes(secoc.protect(AUTH_ID, slot, now_ms))


def _send(bus: can.BusABC, fid: int, data: bytes) -> None:
    bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))


def _fault_status(bench: SimBench) -> dict[str, float]:
    _, fs = bench.trace.message("HIL_FaultStatus")
    return {name: float(values[-1]) for name, values in fs.items()}


# --- the layout -----------------------------------------------------------------------------------------


def test_the_dbc_names_hil_faultauth_the_authenticator_of_hil_faultinject() -> None:
    (auth,) = authenticators(CODEC)
    assert (auth.name, auth.frame_id, auth.authentic_name, auth.authentic_id) == (
        "HIL_FaultAuth", AUTH_ID, "HIL_FaultInject", INJECT_ID
    )  # fmt: skip
    assert auth.authentic_data_id == CODEC.spec("HIL_FaultInject").data_id and auth.authentic_length == 8
    assert CODEC.cycle_time_s("HIL_FaultAuth") is None  # an event message, as the request it follows


def test_the_authenticator_the_sender_fills_in_decodes_as_the_dbc_lays_it_out() -> None:
    tx = secoc_for(CODEC, KEY)
    inject, auth = _pair(tx, OFFSET, 9, 5_000 + 300)
    decoded = CODEC.decode(AUTH_ID, auth)
    assert decoded.status is E2EStatus.OK  # the CRC was computed again over what SecOC wrote
    sig = decoded.signals
    assert sig["FaultAuth_Link"] == 9 == inject[1] & 0x0F
    assert sig["FaultAuth_Freshness"] == 5_300 % 256
    mac = tx.mac(CODEC.spec("HIL_FaultInject").data_id, inject, 5_300)[:AUTHENTICATOR_MAC_BYTES]
    assert sig["FaultAuth_Mac"] == int.from_bytes(mac, "little")
    assert inject == CODEC.encode("HIL_FaultInject", OFFSET, 9)[1]  # the request itself goes as it is


def test_an_authenticator_verifies_once_for_its_frame_only_and_not_from_another_key() -> None:
    tx, rx = secoc_for(CODEC, KEY), secoc_for(CODEC, KEY)
    inject, auth = _pair(tx, OFFSET, 2, 1_000)
    _, other = CODEC.encode("HIL_FaultInject", {**OFFSET, "Fault_Param": -0.5}, 2)
    assert not rx.check_authenticator(AUTH_ID, auth, other, 1_001)  # the same link, other bytes: the MAC
    assert rx.check_authenticator(AUTH_ID, auth, inject, 1_001)
    assert not rx.check_authenticator(AUTH_ID, auth, inject, 1_001)  # the same freshness again: a replay
    _, forged = _pair(secoc_for(CODEC, OTHER_KEY), OFFSET, 3, 1_002)
    inject3, _ = _pair(tx, OFFSET, 3, 1_002)
    assert not rx.check_authenticator(AUTH_ID, forged, inject3, 1_002)
    inject4, auth4 = _pair(tx, OFFSET, 4, 1_010)
    assert not rx.check_authenticator(AUTH_ID, auth4, inject3, 1_010)  # linked to counter 4, not 3
    assert rx.tries == 3  # one MAC a frame; the link and the freshness are checked before any
    assert rx.check_authenticator(AUTH_ID, auth4, inject4, 1_010)


@pytest.mark.parametrize(
    ("delay_ms", "ok"),
    [(0, True), (PAST_MS, True), (PAST_MS + 1, False), (255, False), (256, False), (-FUTURE_MS, True),
     (-FUTURE_MS - 1, False)],
)  # fmt: skip
def test_the_freshness_window_of_an_authenticator(delay_ms: int, ok: bool) -> None:
    # 8 low bits cover the 254 values of the window: a frame held back 255 or 256 ms reads as one sent
    # within the window (its low bits are those of a recent millisecond), so its MAC, made for the older
    # value, does not verify
    rx = secoc_for(CODEC, KEY)
    inject, auth = _pair(secoc_for(CODEC, KEY), OFFSET, 0, 10_000)
    assert rx.check_authenticator(AUTH_ID, auth, inject, 10_000 + delay_ms) is ok


# --- the pairing rule -------------------------------------------------------------------------------------


class _Rx:
    """A PairedReceiver over HIL_FaultInject and HIL_FaultAuth, polled as a bus port polls it."""

    def __init__(self) -> None:
        self.secoc = secoc_for(CODEC, KEY)
        self.stats = RxStats()
        self.rx = PairedReceiver(Receiver(CODEC, ("HIL_FaultInject", "HIL_FaultAuth"), secoc=self.secoc),
                                 self.secoc, self.stats)  # fmt: skip

    def poll(self, t: float, *frames: tuple[int, bytes]) -> list[E2EStatus]:
        self.rx.now = t
        self.rx.now_ms = int(t * 1000.0 + 1e-6)
        return [self.rx.decode(fid, data).status for fid, data in frames]

    @property
    def unauthenticated(self) -> int:
        return self.stats.counters("HIL_FaultInject").auth_failed


OK, MAC = E2EStatus.OK, E2EStatus.WRONG_MAC


def test_a_request_and_its_authenticator_in_one_poll_or_in_the_next() -> None:
    tx, r = secoc_for(CODEC, KEY), _Rx()
    inject, auth = _pair(tx, OFFSET, 0, 1000)
    assert r.poll(1.0, (INJECT_ID, inject), (AUTH_ID, auth)) == [OK, OK]
    inject, auth = _pair(tx, OFFSET, 1, 1010)
    assert r.poll(1.01, (INJECT_ID, inject)) == [OK]
    assert r.poll(1.011, (AUTH_ID, auth)) == [OK]
    assert r.unauthenticated == 0 and r.rx.unauthenticated == 0


def test_a_receiver_held_up_still_pairs_the_frames_it_finds_queued() -> None:
    tx, r = secoc_for(CODEC, KEY), _Rx()
    inject, auth = _pair(tx, OFFSET, 0, 1000)
    assert r.poll(1.0, (INJECT_ID, inject)) == [OK]
    # the receiver stalled 150 ms between the two frames (both were queued): the first poll after it reads it
    assert r.poll(1.0 + 0.15, (AUTH_ID, auth)) == [OK]
    assert r.unauthenticated == 0


def test_a_request_without_its_authenticator_is_given_up_and_counted() -> None:
    tx, r = secoc_for(CODEC, KEY), _Rx()
    inject, auth = _pair(tx, OFFSET, 0, 1000)
    assert r.poll(1.0, (INJECT_ID, inject)) == [OK]
    r.poll(1.0 + PAIR_S + 0.001)  # a whole poll more than PAIR_S later, nothing on the authenticator's ID
    assert r.unauthenticated == 0
    r.poll(1.0 + PAIR_S + 0.002)  # ... is over: the request is given up
    assert r.unauthenticated == 1
    assert r.poll(1.0 + PAIR_S + 0.003, (AUTH_ID, auth)) == [MAC]  # it came too late: nothing waits for it
    assert r.unauthenticated == 1


def test_a_second_request_before_the_first_ones_authenticator_leaves_the_first_unauthenticated() -> None:
    tx, r = secoc_for(CODEC, KEY), _Rx()
    first, _ = _pair(tx, OFFSET, 0, 1000)
    second, auth2 = _pair(tx, {**OFFSET, "Fault_Action": 2}, 1, 1000)
    assert r.poll(1.0, (INJECT_ID, first), (INJECT_ID, second), (AUTH_ID, auth2)) == [OK, OK, OK]
    assert r.unauthenticated == 1


def test_the_next_authenticator_is_the_one_a_bad_one_uses_the_request_up() -> None:
    tx, r = secoc_for(CODEC, KEY), _Rx()
    inject, auth = _pair(tx, OFFSET, 0, 1000)
    _, forged = _pair(secoc_for(CODEC, OTHER_KEY), OFFSET, 0, 1000)
    assert r.poll(1.0, (INJECT_ID, inject), (AUTH_ID, forged), (AUTH_ID, auth)) == [OK, MAC, MAC]
    assert r.unauthenticated == 1
    assert r.poll(1.001, (AUTH_ID, auth[:7])) == [E2EStatus.WRONG_LENGTH]  # other lengths as without a key


# --- on the bench -----------------------------------------------------------------------------------------


@pytest.mark.asyncio
async def test_with_a_key_a_fault_request_is_authenticated_injected_and_seen() -> None:
    async with SimBench(seed=4, start_pct=50.0, fault_injection=True, key=KEY) as bench:
        bench.engine(2400, 25)
        bench.demand(50.0)
        await bench.run_for(0.3)
        bench.vehicle.inject(FaultId.SENSOR_SHORT_GND)
        await bench.run_for(0.5)
        assert bench.ecu.app.monitors.dtcs[DtcId.SENSOR_RANGE_LOW].confirmed
        assert bench.trace.signal("Truth_Position")[1][-1] < 5.0  # safe state: open
        fs = _fault_status(bench)
        assert fs["FaultStatus_Accepted"] == 1 and fs["FaultStatus_Refused"] == 0
        assert fs["FaultStatus_AuthFailed"] == 0
        # on the bus: the request, then its authenticator, in the same 10 ms tick of the vehicle side
        frames = [(t, fid) for t, fid, _ in bench.recorder.frames if fid in (INJECT_ID, AUTH_ID)]
        assert [fid for _, fid in frames] == [INJECT_ID, AUTH_ID] and frames[0][0] == frames[1][0]
        for c in bench.nodes["emulator"].port.stats.per_message.values():
            assert c.auth_failed == 0 and c.errors == 0


@pytest.mark.asyncio
async def test_without_a_key_no_authenticator_is_sent_and_a_bare_request_is_honoured() -> None:
    async with SimBench(seed=4, start_pct=50.0, fault_injection=True) as bench:
        bench.demand(50.0)
        await bench.run_for(0.1)
        bus = bench.open_bus()
        _send(bus, INJECT_ID, CODEC.encode("HIL_FaultInject", OFFSET, 0)[1])
        await bench.run_for(0.05)
        assert FaultId.SENSOR_OFFSET in bench.emulator.faults.active
        assert all(fid != AUTH_ID for _, fid, _ in bench.recorder.frames)


async def _keyed_bench_then(bench: SimBench) -> can.BusABC:
    bench.engine(2400, 25)
    bench.demand(50.0)
    await bench.run_for(0.3)
    return bench.open_bus()


@pytest.mark.asyncio
@pytest.mark.parametrize("authenticator", ["none", "wrong key", "zeros"])
async def test_with_a_key_a_forged_request_is_refused_and_counted(authenticator: str) -> None:
    async with SimBench(seed=4, start_pct=50.0, fault_injection=True, key=KEY) as bench:
        bus = await _keyed_bench_then(bench)
        now_ms = int(bench.now * 1000.0)
        forger = secoc_for(CODEC, OTHER_KEY)
        inject, auth = _pair(forger, {**OFFSET, "Fault_Id": int(FaultId.SENSOR_SHORT_GND)}, 0, now_ms)
        _send(bus, INJECT_ID, inject)  # a valid CRC, the counter a new sender starts with
        if authenticator == "wrong key":
            _send(bus, AUTH_ID, auth)
        elif authenticator == "zeros":
            _send(bus, AUTH_ID, CODEC.encode("HIL_FaultAuth", {**AUTH_SLOT, "FaultAuth_Freshness": now_ms % 256}, 0)[1])
        await bench.run_for(0.35)  # past PAIR_S, and a HIL_FaultStatus after it
        assert not bench.emulator.faults.active and bench.emulator.faults.accepted == 0
        assert not bench.ecu.app.monitors.any_active  # nothing happened to the sensor
        stats = bench.nodes["emulator"].port.stats
        assert stats.counters("HIL_FaultInject").ok == 1  # it passed E2E ...
        assert stats.counters("HIL_FaultInject").auth_failed == 1  # ... and was refused unauthenticated
        assert stats.counters("HIL_FaultAuth").auth_failed == (0 if authenticator == "none" else 1)
        fs = _fault_status(bench)
        assert fs["FaultStatus_Refused"] == 1 and fs["FaultStatus_AuthFailed"] == 1
        # the genuine harness still injects afterwards
        bench.vehicle.inject(FaultId.SENSOR_OFFSET, param=0.5)
        await bench.run_for(0.05)
        assert FaultId.SENSOR_OFFSET in bench.emulator.faults.active


@pytest.mark.asyncio
@pytest.mark.parametrize("later_s", [0.2, 0.4])  # within the freshness window (and past EVENT_RESYNC_S), beyond it
async def test_with_a_key_a_replayed_request_and_authenticator_are_refused(later_s: float) -> None:
    async with SimBench(seed=4, start_pct=50.0, fault_injection=True, key=KEY) as bench:
        bus = await _keyed_bench_then(bench)
        bench.vehicle.inject(FaultId.SENSOR_OFFSET, param=0.5)
        await bench.run_for(0.05)
        assert FaultId.SENSOR_OFFSET in bench.emulator.faults.active
        recorded = [(fid, bytes(d)) for _, fid, d in bench.recorder.frames if fid in (INJECT_ID, AUTH_ID)]
        bench.vehicle.clear_faults()
        await bench.run_for(0.05)
        assert not bench.emulator.faults.active
        await bench.run_for(later_s - 0.1)
        for fid, data in recorded[:2]:  # the inject request and its authenticator, byte for byte
            _send(bus, fid, data)
        await bench.run_for(0.3)
        assert not bench.emulator.faults.active  # the replay did not inject it again
        stats = bench.nodes["emulator"].port.stats
        assert stats.counters("HIL_FaultInject").ok == 3  # the request replayed passed E2E (a new sequence)
        assert stats.counters("HIL_FaultInject").auth_failed == 1
        assert stats.counters("HIL_FaultAuth").auth_failed == 1
        fs = _fault_status(bench)
        assert fs["FaultStatus_Accepted"] == 2 and fs["FaultStatus_Refused"] == 1 and fs["FaultStatus_AuthFailed"] == 1


def test_a_steps_authentication_must_match_the_key() -> None:
    codec = Codec()
    bus = can.Bus(interface="virtual", channel="faultauth-mismatch")
    try:
        for step, key in (
            (wiring.vehicle_step(codec, authenticated=True), None),
            (wiring.vehicle_step(codec), KEY),
        ):
            with pytest.raises(ConfigError, match="authenticated"):
                wiring.port_for(step, bus, codec, key=key)
        port = wiring.port_for(wiring.vehicle_step(codec, authenticated=True), bus, codec, key=KEY)
        assert port.secoc is not None and set(port.secoc.authenticators) == {AUTH_ID}
    finally:
        bus.shutdown()
