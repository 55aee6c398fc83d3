"""The DBC contract: round trips, the fast codec against cantools, CRC and E2E."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cantools
import crc
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc import DBC_PATH, Codec, E2EStatus, EncodeError, Receiver, crc8_j1850, default_codec, e2e_crc
from dbc.e2e import SequenceCheck, protect

CODEC = default_codec()
REFERENCE = Codec(fast=False)  # cantools for every message: the reference
NAMES = sorted(CODEC.specs)


def _physical(spec_name: str) -> st.SearchStrategy[dict[str, float]]:
    """Physical values on the signal's raw grid, anywhere in its DBC range."""
    msg = CODEC.spec(spec_name).message
    fields = {}
    for sig in msg.signals:
        if sig.name in (CODEC.spec(spec_name).crc_signal, CODEC.spec(spec_name).counter_signal):
            continue
        scale, offset = sig.conversion.scale, sig.conversion.offset
        lo = math.ceil((sig.minimum - offset) / scale - 1e-9)
        hi = math.floor((sig.maximum - offset) / scale + 1e-9)
        fields[sig.name] = st.integers(lo, hi).map(lambda r, s=scale, o=offset: r * s + o)
    return st.fixed_dictionaries(fields)


@st.composite
def message_and_values(draw: st.DrawFn) -> tuple[str, dict[str, float], int]:
    name = draw(st.sampled_from(NAMES))
    return name, draw(_physical(name)), draw(st.integers(0, 15))


def test_database_is_the_whole_catalogue() -> None:
    db = cantools.database.load_file(str(DBC_PATH))
    names = {m.name for m in db.messages}
    assert {
        "ENG_Status",
        "WG_Demand",
        "WG_Command",
        "WG_Feedback",
        "ECU_Status",
        "HIL_FaultInject",
        "HIL_Truth",
    } <= names
    assert {n.name for n in db.nodes} == {"ECU", "ACT", "ENG", "HIL", "TESTER"}
    for m in db.messages:
        assert not m.is_extended_frame and m.frame_id < 0x800 and m.length <= 8
    assert db.get_message_by_name("WG_Command").cycle_time == 1
    assert db.get_message_by_name("WG_Feedback").cycle_time == 1
    for name in ("ENG_Status", "WG_Demand", "ECU_Status"):
        assert db.get_message_by_name(name).cycle_time == 10
    assert db.dbc.attributes["Baudrate"].value == 500000
    # position feedback at <= 5 mV resolution
    assert db.get_message_by_name("WG_Feedback").get_signal_by_name("Feedback_SensorVoltage").scale <= 0.005
    # every enum has a value table
    status = db.get_message_by_name("ECU_Status").get_signal_by_name("Status_Mode")
    assert status.choices and status.choices[3] == "POSITION_CONTROL"


def test_every_message_is_e2e_protected_with_a_distinct_data_id() -> None:
    data_ids = [s.data_id for s in CODEC.specs.values()]
    assert len(set(data_ids)) == len(data_ids)
    for spec in CODEC.specs.values():
        sig = {s.name: s for s in spec.message.signals}
        assert (sig[spec.crc_signal].start, sig[spec.crc_signal].length) == (0, 8)
        assert (sig[spec.counter_signal].start, sig[spec.counter_signal].length) == (8, 4)


@settings(max_examples=600, deadline=None)
@given(message_and_values())
def test_round_trip_and_fast_codec_equals_cantools(case: tuple[str, dict[str, float], int]) -> None:
    name, values, counter = case
    fid, fast = CODEC.encode(name, values, counter)
    _, ref = REFERENCE.encode(name, values, counter)
    assert fast == ref
    # decoding with either path gives the values back
    for codec in (CODEC, REFERENCE):
        decoded = codec.decode(fid, fast)
        assert decoded.status is E2EStatus.OK and decoded.name == name and decoded.counter == counter
        for key, value in values.items():
            assert decoded.signals[key] == pytest.approx(value, abs=1e-9)
    # and the same as plain cantools' decode of the same bytes
    plain = CODEC.spec(name).message.decode(fast, decode_choices=False)
    assert CODEC.decode(fid, fast).signals == pytest.approx(plain)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_encode_rejects_non_finite(bad: float) -> None:
    with pytest.raises(EncodeError, match="Command_Duty"):
        CODEC.encode("WG_Command", {"Command_Mode": 1, "Command_Duty": bad}, 0)
    with pytest.raises(EncodeError, match="Command_Duty"):
        REFERENCE.encode("WG_Command", {"Command_Mode": 1, "Command_Duty": bad}, 0)


@pytest.mark.parametrize("codec", [CODEC, REFERENCE], ids=["fast", "cantools"])
def test_encode_rejects_out_of_range_missing_and_unknown(codec: Codec) -> None:
    with pytest.raises(EncodeError, match=r"outside \[0.0, 100.0\]"):
        codec.encode("WG_Command", {"Command_Mode": 1, "Command_Duty": 100.5}, 0)
    with pytest.raises(EncodeError, match="missing signal 'Command_Duty'"):
        codec.encode("WG_Command", {"Command_Mode": 1}, 0)
    with pytest.raises(EncodeError, match="unknown signals"):
        codec.encode("WG_Command", {"Command_Mode": 1, "Command_Duty": 5.0, "Command_Bogus": 1}, 0)
    with pytest.raises(KeyError, match="no message"):
        codec.encode("NoSuchMessage", {}, 0)
    # the limits themselves are accepted
    codec.encode("WG_Command", {"Command_Mode": 0, "Command_Duty": 0.0}, 0)
    codec.encode("WG_Command", {"Command_Mode": 1, "Command_Duty": 100.0}, 15)


# AUTOSAR SWS CRC Library, Crc_CalculateCRC8 (SAE J1850, init 0xFF, xor 0xFF) check values
AUTOSAR_VECTORS = [
    (bytes.fromhex("00000000"), 0x59),
    (bytes.fromhex("F20183"), 0x37),
    (bytes.fromhex("0FAA0055"), 0x79),
    (bytes.fromhex("00FF5511"), 0xB8),
    (bytes.fromhex("332255AABBCCDDEEFF"), 0xCB),
    (bytes.fromhex("926B55"), 0x8C),
    (bytes.fromhex("FFFFFFFF"), 0x74),
    (b"123456789", 0x4B),
]


@pytest.mark.parametrize(("data", "expected"), AUTOSAR_VECTORS)
def test_crc8_known_answers(data: bytes, expected: int) -> None:
    assert crc8_j1850(data) == expected


@given(st.binary(min_size=0, max_size=16))
def test_crc8_table_equals_the_crc_library(data: bytes) -> None:
    assert crc8_j1850(data) == crc.Calculator(crc.Crc8.SAEJ1850).checksum(data)


def test_e2e_crc_covers_the_data_id() -> None:
    payload = bytes([0, 0x12, 0x34, 0x56])
    assert e2e_crc(0x1100, payload) != e2e_crc(0x1200, payload)
    assert e2e_crc(0x1100, payload) == crc8_j1850(bytes([0x00, 0x11, 0x12, 0x34, 0x56]))


def _sample_frames() -> list[tuple[int, bytes]]:
    frames = []
    for name in NAMES:
        spec = CODEC.spec(name)
        values = {}
        for sig in spec.message.signals:
            if sig.name in (spec.crc_signal, spec.counter_signal):
                continue
            values[sig.name] = sig.minimum if sig.minimum is not None and sig.minimum > 0 else 0
        frames.append(CODEC.encode(name, values, 5))
    return frames


@pytest.mark.parametrize(("fid", "data"), _sample_frames(), ids=NAMES)
def test_every_single_bit_flip_is_detected(fid: int, data: bytes) -> None:
    for bit in range(len(data) * 8):
        corrupted = bytearray(data)
        corrupted[bit // 8] ^= 1 << (bit % 8)
        assert CODEC.decode(fid, corrupted).status is E2EStatus.WRONG_CRC, f"bit {bit}"


def test_counter_supervision() -> None:
    rx = Receiver(CODEC, ("WG_Command",))

    def frame(counter: int) -> tuple[int, bytes]:
        return CODEC.encode("WG_Command", {"Command_Mode": 1, "Command_Duty": 50.0}, counter)

    assert rx.decode(*frame(14)).status is E2EStatus.OK  # first frame: accepted
    assert rx.decode(*frame(15)).status is E2EStatus.OK
    repeated = rx.decode(*frame(15))
    assert repeated.status is E2EStatus.REPEATED and repeated.signals == {}
    wrapped = rx.decode(*frame(0))  # 15 -> 0 wraps
    assert wrapped.status is E2EStatus.OK and wrapped.lost == 0
    gap = rx.decode(*frame(3))  # 1 and 2 lost: still accepted, counted
    assert gap.status is E2EStatus.OK and gap.lost == 2
    jump = rx.decode(*frame(10))
    assert jump.status is E2EStatus.WRONG_SEQUENCE
    assert rx.decode(*frame(11)).status is E2EStatus.OK  # re-synchronised


def test_decode_never_raises_on_bus_garbage() -> None:
    fid, data = CODEC.encode(
        "WG_Feedback",
        dict.fromkeys(
            [
                "Feedback_OverTemp",
                "Feedback_MotorFault",
                "Feedback_CommandTimeout",
                "Feedback_SupplyLow",
                "Feedback_SensorVoltage",
                "Feedback_MotorCurrent",
            ],
            0,
        )
        | {"Feedback_Temperature": 20},
        1,
    )
    assert CODEC.decode(fid, data[:-1]).status is E2EStatus.WRONG_LENGTH
    assert CODEC.decode(fid, data + b"\x00").status is E2EStatus.WRONG_LENGTH
    assert CODEC.decode(0x7FF, data).status is E2EStatus.UNKNOWN_ID
    assert CODEC.decode(fid, b"").status is E2EStatus.WRONG_LENGTH


def test_out_of_range_raw_value_with_valid_crc_is_rejected() -> None:
    # Command_Duty raw 0xFFFF = 655.35 %: a sender bug, CRC correct
    spec = CODEC.spec("WG_Command")
    payload = bytearray([0, 0x13, 0xFF, 0xFF])
    payload[0] = e2e_crc(spec.data_id, payload)
    for codec in (CODEC, REFERENCE):
        assert codec.decode(spec.frame_id, payload).status is E2EStatus.OUT_OF_RANGE


def test_sequence_check_max_delta_is_configurable() -> None:
    seq = SequenceCheck(max_delta=1)
    assert seq.check(0) == (E2EStatus.OK, 0)
    assert seq.check(2)[0] is E2EStatus.WRONG_SEQUENCE


@settings(max_examples=3000, deadline=None)
@given(st.sampled_from(NAMES), st.binary(min_size=0, max_size=9))
def test_receiver_judges_any_payload_as_the_codec_does(name: str, payload: bytes) -> None:
    """The receiver's inlined hot path agrees with Codec.decode on arbitrary bytes (and never raises)."""
    fid = CODEC.spec(name).frame_id
    stateless = CODEC.decode(fid, payload)
    reference = REFERENCE.decode(fid, payload)
    assert stateless.status is reference.status
    assert stateless.signals == pytest.approx(reference.signals)
    got = Receiver(CODEC, (name,)).decode(fid, payload)  # a fresh receiver: the first frame has no sequence
    assert got.status is stateless.status
    assert got.signals == stateless.signals


@settings(max_examples=3000, deadline=None)
@given(st.sampled_from(NAMES), st.binary(min_size=9, max_size=9), st.integers(0, 15))
def test_fast_decode_judges_any_protected_payload_as_cantools(name: str, raw: bytes, counter: int) -> None:
    """Payloads with a valid CRC: every raw field value, in and out of range, decodes as cantools does."""
    spec = CODEC.spec(name)
    payload = bytearray(raw[: spec.length])
    protect(spec.data_id, payload, counter)
    fast = CODEC.decode(spec.frame_id, payload)
    reference = REFERENCE.decode(spec.frame_id, payload)
    assert fast.status is reference.status
    assert fast.signals == pytest.approx(reference.signals, abs=1e-9)


def test_fast_decode_keeps_the_range_checks_a_raw_value_can_fail() -> None:
    spec = CODEC.spec("WG_Command")
    payload = bytearray(spec.length)
    payload[1] = 0x30  # Command_Mode raw 3, above its limit 1
    protect(spec.data_id, payload, 0)
    assert CODEC.decode(spec.frame_id, payload).status is E2EStatus.OUT_OF_RANGE


@pytest.mark.parametrize(("fid", "data"), _sample_frames(), ids=NAMES)
def test_every_double_bit_flip_is_detected(fid: int, data: bytes) -> None:
    """All C(n, 2) two-bit errors of each protected frame (up to 2016 per 8-byte frame) give WRONG_CRC.

    Whether a CRC detects an error depends on the error pattern only (the CRC
    is linear), so one frame per message covers every payload of its length.
    """
    nbits = len(data) * 8
    missed = []
    for a in range(nbits):
        for b in range(a + 1, nbits):
            corrupted = bytearray(data)
            corrupted[a // 8] ^= 1 << (a % 8)
            corrupted[b // 8] ^= 1 << (b % 8)
            if CODEC.decode(fid, corrupted).status is not E2EStatus.WRONG_CRC:
                missed.append((a, b))
    assert missed == []


def test_fast_decode_gives_the_value_types_of_cantools() -> None:
    """An integer scale and offset (Feedback_Temperature: 1, -40) decode to an int, as in cantools; also compiled."""
    for spec in CODEC.specs.values():
        raw = bytes((i * 37 + 11) & 0xFF for i in range(spec.length))
        assert spec.packer is not None
        fast = spec.packer.decode(raw)
        if fast is None:  # a field out of range: judged as cantools by the tests above
            continue
        plain = spec.message.decode(raw, decode_choices=False)
        assert {k: type(v) for k, v in fast.items()} == {k: type(v) for k, v in plain.items()}, spec.name  # type: ignore[union-attr]


def test_the_crc_table_is_the_bitwise_j1850_polynomial() -> None:
    """The byte-wise lookup table against the bit-by-bit division by 0x1D (MSB first)."""
    from dbc.e2e import _make_table

    def bitwise(byte: int) -> int:
        c = byte
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        return c

    assert _make_table() == tuple(bitwise(i) for i in range(256))


def test_protect_writes_only_the_counter_nibble_and_the_crc() -> None:
    payload = bytearray([0x00, 0xAF, 0x12, 0x34])
    protect(0x0123, payload, 4)
    assert payload[1] == 0xA4 and payload[2:] == bytearray([0x12, 0x34])  # the upper nibble is a signal's


def test_a_repeated_or_jumping_counter_loses_no_frames() -> None:
    """REPEATED and WRONG_SEQUENCE say nothing about lost frames: 0, as the first frame's."""
    seq = SequenceCheck(max_delta=3)
    assert seq.check(5) == (E2EStatus.OK, 0)
    assert seq.check(5) == (E2EStatus.REPEATED, 0)
    assert seq.check(12) == (E2EStatus.WRONG_SEQUENCE, 0)
    assert seq.check(15) == (E2EStatus.OK, 2)


@given(st.sampled_from(NAMES), st.binary(min_size=8, max_size=8), st.integers(0, 15))
@settings(max_examples=400, deadline=None)
def test_the_compiled_and_the_interpreted_ways_of_the_fast_codec_agree(name: str, raw: bytes, counter: int) -> None:
    # each way runs in one mode only (dbc.fastmath.NATIVE): here both are called directly, in either mode
    from dbc.e2e import e2e_crc_bytes

    spec = CODEC.spec(name)
    packer = spec.packer
    assert packer is not None
    payload = bytearray(raw[: spec.length])
    assert packer.decode_bytes(bytes(payload)) == packer.decode_word(payload)
    assert e2e_crc_bytes(spec.data_id, bytes(payload)) == e2e_crc(spec.data_id, payload)
    values = packer.decode_word(payload)
    if values is None or spec.length < 2:
        return
    app = {k: v for k, v in values.items() if k not in (spec.crc_signal, spec.counter_signal)}
    lo, hi = packer._pack(app, counter)
    reference = packer.encode(app, counter)
    protect(spec.data_id, reference, counter)
    assert packer.protect_packed(lo, hi, counter, spec.data_id) == reference
    assert packer.encode_e2e(app, counter, spec.data_id) == reference
    # the straight-line functions (the interpreted way): the same bytes and values
    gen_encode, gen_decode = _generated(name)
    assert gen_decode(payload) == values and [type(v) for v in gen_decode(payload).values()] == [
        type(v) for v in values.values()
    ]
    assert gen_encode(app, counter) == packer._payload(lo, hi)
    # ... and with E2E: protect()'s bytes, and the CRC checked as e2e_crc checks it
    e2e_encode, e2e_decode = _generated(name, spec.data_id)
    assert e2e_encode(app, counter) == reference
    assert e2e_decode(reference) == packer.decode_word(reference)
    wrong_crc = e2e_crc(spec.data_id, payload) != payload[0]
    assert e2e_decode(payload) == (E2EStatus.WRONG_CRC if wrong_crc else values)
    # the packer's own (straight-line interpreted, byte by byte compiled), for its Data ID and another
    assert packer.decode_e2e(payload, spec.data_id) == (E2EStatus.WRONG_CRC if wrong_crc else values)
    other_id = spec.data_id ^ 0x5A5A
    other_wrong = e2e_crc(other_id, payload) != payload[0]
    assert packer.decode_e2e(payload, other_id) == (E2EStatus.WRONG_CRC if other_wrong else values)


_GENERATED: dict[tuple[str, int | None], tuple[Any, Any]] = {}


def _generated(name: str, data_id: int | None = None) -> tuple[Any, Any]:
    from dbc.fastpack import generated, generated_e2e

    key = (name, data_id)
    if key not in _GENERATED:
        spec = CODEC.spec(name)
        make = generated(spec.message, spec.crc_signal, spec.counter_signal) if data_id is None else None
        _GENERATED[key] = make or generated_e2e(spec.message, spec.crc_signal, spec.counter_signal, data_id or 0)
    return _GENERATED[key]


@given(st.integers(0, 0xFFFF), st.binary(min_size=1, max_size=8))
@settings(max_examples=400, deadline=None)
def test_the_crc_of_a_payload_as_one_integer_is_e2e_crc(data_id: int, payload: bytes) -> None:
    from dbc.e2e import crc_of_word, crc_terms

    const, terms = crc_terms(data_id, len(payload))
    assert crc_of_word(const, terms, int.from_bytes(payload, "little")) == e2e_crc(data_id, payload)
    # byte 0 is not covered: the word with another byte 0 has the same CRC
    other = bytes([payload[0] ^ 0xA5]) + payload[1:]
    assert crc_of_word(const, terms, int.from_bytes(other, "little")) == e2e_crc(data_id, payload)


@pytest.mark.parametrize("name", NAMES)
def test_the_straight_line_and_the_table_driven_encoders_refuse_alike(name: str) -> None:
    """Missing, unknown, out-of-range and NaN values: the same EncodeError, word for word; and a decode
    whose raw value falls outside a field's limits is refused by both."""
    spec = CODEC.spec(name)
    packer = spec.packer
    assert packer is not None
    gen_encode, gen_decode = _generated(name)
    decoded = packer.decode_word(bytes(spec.length))
    good = {k: v for k, v in (decoded or {}).items() if k not in (spec.crc_signal, spec.counter_signal)}
    first = next(iter(good), None)
    cases: list[dict[str, Any]] = [{**good, "No_Such_Signal": 1.0}]
    if first is not None:
        cases += [{k: v for k, v in good.items() if k != first}, {**good, first: math.nan}, {**good, first: 1e12},
                  {**good, first: -1e12}]  # fmt: skip
    errors = []
    for values in cases:
        got = []
        for encode in (gen_encode, lambda v, c: packer._pack(v, c)):
            with pytest.raises(EncodeError) as err:
                encode(values, 3)
            got.append(str(err.value))
        errors.append(got)
    assert all(a == b for a, b in errors), errors
    for raw in (bytes([0xFF] * spec.length), bytes([0x80] * spec.length)):
        assert (gen_decode(raw) is None) == (packer.decode_word(raw) is None)
        assert gen_decode(raw) == packer.decode_word(raw)


def test_the_fast_codec_packs_a_counter_and_signals_anywhere_in_eight_bytes(tmp_path: Path) -> None:
    # the bench DBC keeps its counters in bits 8..11; a user's may not: a counter in the upper half, a
    # signal across bit 32, one in the top bits, each packed as cantools packs them
    from dbc.fastpack import FastPacker, generated_e2e

    dbc_text = (
        'VERSION ""\nBS_:\nBU_: A\n'
        "BO_ 256 M: 8 A\n"
        ' SG_ M_CRC : 0|8@1+ (1,0) [0|255] "" A\n'
        ' SG_ M_Wide : 24|16@1- (0.5,-3) [-16387|16380] "" A\n'
        ' SG_ M_Counter : 44|4@1+ (1,0) [0|15] "" A\n'
        ' SG_ M_Top : 56|8@1+ (1,0) [0|255] "" A\n'
    )
    path = tmp_path / "m.dbc"
    path.write_text(dbc_text)
    msg = cantools.database.load_file(str(path)).get_message_by_name("M")
    packer = FastPacker(msg, "M_CRC", "M_Counter")
    for wide, top, counter in ((-16387.0, 0, 0), (16380.0, 255, 15), (1.5, 170, 9), (-3.0, 1, 6)):
        values = {"M_Wide": wide, "M_Top": top}
        reference = msg.encode({**values, "M_CRC": 0, "M_Counter": counter}, strict=True)
        assert packer.encode(values, counter) == reference
        lo, hi = packer._pack(values, counter)
        assert (lo | hi << 32).to_bytes(8, "little") == reference
        assert (
            packer.decode_bytes(bytes(reference))
            == packer.decode_word(reference)
            == pytest.approx(msg.decode(reference, decode_choices=False))
        )
        # with E2E, straight-line: protect()'s bytes (its counter nibble in bits 8..11 too), checked back
        e2e_encode, e2e_decode = generated_e2e(msg, "M_CRC", "M_Counter", 0x0456)
        protected = bytearray(reference)
        protect(0x0456, protected, counter)
        assert e2e_encode(values, counter) == protected
        assert e2e_decode(bytes(protected)) == packer.decode_word(protected)
        assert e2e_decode(bytes([protected[0] ^ 1]) + bytes(protected[1:])) is E2EStatus.WRONG_CRC


def test_a_decoded_frame_is_the_named_tuple_its_class_builds() -> None:
    """make_decoded (the C helper's build when compiled) gives what Decoded(...) gives: the class, the
    fields, equality, hashing of the same values, and a GC-tracked tuple."""
    import gc

    from dbc.codec import Decoded, make_decoded

    signals = {"A": 1.5}
    got = make_decoded("WG_Feedback", signals, E2EStatus.OK, 7, 2)
    ref = Decoded("WG_Feedback", signals, E2EStatus.OK, 7, 2)
    assert type(got) is Decoded and got == ref and tuple(got) == tuple(ref)
    assert got.signals is signals and got.data == b"" and got._asdict() == ref._asdict()
    assert gc.is_tracked(got)
    assert hash(make_decoded(None, (), E2EStatus.OK, 1, 0)) == hash(Decoded(None, (), E2EStatus.OK, 1, 0))  # type: ignore[arg-type]


def test_the_c_tuple_maker_holds_new_references_and_refuses_what_is_no_tuple_subclass() -> None:
    import gc
    import importlib
    import sys

    from dbc.codec import _MAKE_TUPLE, Decoded
    from dbc.fastmath import NATIVE

    if _MAKE_TUPLE is None:
        assert not NATIVE  # built with the compiled modules: compiled, it is there
        pytest.skip("the C helper runs only with the compiled hot path (make setup)")
    marker = object()
    before = sys.getrefcount(marker)
    made = [_MAKE_TUPLE(Decoded, marker, marker, E2EStatus.OK, i, 0, b"") for i in range(30)]
    assert sys.getrefcount(marker) - before == 2 * 30
    assert made[3] == tuple.__new__(Decoded, (marker, marker, E2EStatus.OK, 3, 0, b""))
    del made
    gc.collect()
    assert sys.getrefcount(marker) == before
    helper = importlib.import_module("dbc._ctuple")
    for cls in (tuple, dict, 5):
        with pytest.raises(TypeError, match="tuple subclass"):
            helper.new(cls, 1)
    with pytest.raises(TypeError):
        helper.new()


def test_a_transmitters_frames_are_the_codecs_payloads_with_its_counters() -> None:
    """Interpreted, the transmitter calls each message's straight-line E2E encoder itself: the same
    frames as the codec's encode_payload, counters 0, 1, ... per message; a codec whose encode_payload
    is its own is still called."""
    from dbc.codec import Codec
    from dbc.fastmath import NATIVE
    from dbc.step import Transmitter

    names = ("WG_Command", "WG_Feedback")
    values = {name: _zero_values(name) for name in names}
    out = Transmitter(CODEC, names)
    for _ in range(18):
        for name in names:
            out.send(name, values[name])
    expected = [CODEC.encode_payload(name, values[name], i % 16) for i in range(18) for name in names]
    assert out.take() == expected

    if NATIVE:  # compiled, a codec of another class cannot be made (and the test runs again interpreted, below)

        class Refused(Codec):
            pass

        with pytest.raises(TypeError, match="cannot inherit from compiled"):
            Refused()
        return

    class Marked(Codec):
        def encode_payload(self, name: str, values: Any, counter: int) -> tuple[int, bytearray]:
            fid, payload = super().encode_payload(name, values, counter)
            return fid, payload + b"!"

    marked = Transmitter(Marked(), names)
    marked.send("WG_Command", values["WG_Command"])
    assert marked.take()[0][1].endswith(b"!")


def test_the_transmitter_test_interpreted_too() -> None:
    """The transmitter's test once more with ``WGBENCH_PURE=1``: its straight-line encoders are used there."""
    import os
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", __file__,
         "-k", "transmitters_frames"],
        capture_output=True, text=True, env={**os.environ, "WGBENCH_PURE": "1"}, timeout=300, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-2000:]
    assert "1 passed" in done.stdout


def _zero_values(name: str) -> dict[str, Any]:
    spec = CODEC.spec(name)
    assert spec.packer is not None
    decoded = spec.packer.decode_word(bytes(spec.length)) or {}
    return {k: v for k, v in decoded.items() if k not in (spec.crc_signal, spec.counter_signal)}
