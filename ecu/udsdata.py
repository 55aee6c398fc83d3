"""The data of the ECU's UDS server (:mod:`ecu.uds`): negative response codes, DIDs, freeze frames, the key.

Every data identifier the server reads (:data:`DIDS`) or writes
(:data:`WRITABLE`) with its encoding, the freeze-frame DIDs of a DTC
snapshot (:data:`SNAPSHOT_DIDS`) and the SecurityAccess key function
(:func:`key_for`).  Numbers are big-endian; the README's table
("Diagnostics over UDS") lists them with their scaling.
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Callable
from dataclasses import replace

from dbc.errors import ConfigError
from dbc.rxstats import RxStats
from dbc.step import LoopView
from ecu.app import EcuApp
from ecu.diagnostics import Snapshot
from ecu.electric import ElectricController

SOFTWARE_NUMBER = "WGBECU01"
SOFTWARE_VERSION = "0.1.0"
MAX_DIDS = 8  # DIDs in one ReadDataByIdentifier
SNAPSHOT_RECORD = 0x01
EXT_OCCURRENCE = 0x01
EXT_AGING = 0x02


class Nrc(enum.IntEnum):
    """Negative response codes this server sends."""

    SERVICE_NOT_SUPPORTED = 0x11
    SUBFUNCTION_NOT_SUPPORTED = 0x12
    INCORRECT_LENGTH = 0x13
    BUSY_REPEAT_REQUEST = 0x21
    CONDITIONS_NOT_CORRECT = 0x22
    REQUEST_SEQUENCE_ERROR = 0x24
    REQUEST_OUT_OF_RANGE = 0x31
    SECURITY_ACCESS_DENIED = 0x33
    INVALID_KEY = 0x35
    EXCEEDED_ATTEMPTS = 0x36
    DELAY_NOT_EXPIRED = 0x37
    RESPONSE_PENDING = 0x78
    SUBFUNCTION_NOT_SUPPORTED_IN_SESSION = 0x7E
    SERVICE_NOT_SUPPORTED_IN_SESSION = 0x7F


# not sent to a functionally addressed request (ISO 14229-1:2013, 7.5)
FUNCTIONAL_SILENT = frozenset(
    {
        Nrc.SERVICE_NOT_SUPPORTED,
        Nrc.SUBFUNCTION_NOT_SUPPORTED,
        Nrc.REQUEST_OUT_OF_RANGE,
        Nrc.SUBFUNCTION_NOT_SUPPORTED_IN_SESSION,
        Nrc.SERVICE_NOT_SUPPORTED_IN_SESSION,
    }
)
SUPPRESSIBLE = frozenset({0x10, 0x11, 0x27, 0x31, 0x3E})  # services whose sub-function has the SPRMIB


class Session(enum.IntEnum):
    DEFAULT = 0x01
    EXTENDED = 0x03


class NegativeResponse(Exception):
    """Raised inside a service to answer with a negative response."""

    def __init__(self, nrc: Nrc) -> None:
        super().__init__(nrc.name)
        self.nrc = nrc


def key_for(seed: bytes) -> bytes:
    """The SecurityAccess level-1 key of ``seed`` (4 bytes, big-endian)."""
    s = int.from_bytes(seed, "big") ^ 0x5747_4231
    k = ((s << 7) | (s >> 25)) & 0xFFFF_FFFF
    return ((k + 0x0B00_57E5) & 0xFFFF_FFFF).to_bytes(4, "big")


def crc16_ccitt(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (the calibration identifier's checksum)."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def _u16(value: float, scale: float) -> bytes:
    return struct.pack(">H", min(max(round(value / scale), 0), 0xFFFF))


def _s16(value: float, scale: float) -> bytes:
    return struct.pack(">h", min(max(round(value / scale), -0x8000), 0x7FFF))


def _u32(value: float) -> bytes:
    return struct.pack(">I", min(max(round(value), 0), 0xFFFF_FFFF))


def _ascii(text: str, size: int) -> bytes:
    return text.encode("ascii")[:size].ljust(size, b" ")


SOURCES = {"nominal": 0, "eol": 1, "autofind": 2}


class Context:
    """What a service may read besides the application: the step's receive counters and loop timing."""

    def __init__(self, rx: RxStats, loop: LoopView) -> None:
        self.rx = rx
        self.loop = loop


def snapshot_values(s: Snapshot) -> dict[int, bytes]:
    """A freeze frame as its DIDs (:data:`SNAPSHOT_DIDS`)."""
    return {
        0x0110: _s16(s.position_pct, 0.01),
        0x0111: _u16(s.demand_pct, 0.01),
        0x0112: _u16(s.duty_pct, 0.01),
        0x0113: _u16(s.voltage_v, 0.0001),
        0x0114: _u16(s.engine_rpm, 1.0),
        0x0115: _u32(s.t * 1000.0),
    }


SNAPSHOT_DIDS = (0x0110, 0x0111, 0x0112, 0x0113, 0x0114, 0x0115)


def _live_snapshot(now: float, app: EcuApp) -> Snapshot:
    v = app.voltage_v if app.voltage_v is not None else 0.0
    measured = app.calibration.position(v) if app.voltage_v is not None else 0.0
    return Snapshot(now, measured, app.demand_pct, app.duty_pct, v, app.engine_rpm)


def _did_end_stops(now: float, app: EcuApp, ctx: Context) -> bytes:
    cal = app.calibration
    return (
        _u16(cal.v_closed, 0.0001)
        + _u16(cal.v_open, 0.0001)
        + bytes((SOURCES.get(cal.source, 0xFF), int(app.learn_state)))
    )


def _did_live(now: float, app: EcuApp, ctx: Context) -> bytes:
    return _s16(app.position_pct, 0.01) + _u16(app.demand_pct, 0.01) + bytes((int(app.mode),))


def _did_e2e(now: float, app: EcuApp, ctx: Context) -> bytes:
    c = ctx.rx.counters("WG_Feedback")
    sat = 0xFFFF
    return (
        bytes((int(app.e2e_state),))
        + _u32(c.ok)
        + struct.pack(
            ">HHHHH",
            min(c.lost, sat),
            min(c.crc_errors, sat),
            min(c.sequence_errors, sat),
            min(c.repeated, sat),
            min(c.length_errors + c.out_of_range, sat),
        )
    )


def _did_loop(now: float, app: EcuApp, ctx: Context) -> bytes:
    p50, p99 = ctx.loop.recent_percentiles()
    return _u16(p50, 1e-6) + _u16(p99, 1e-6) + _u16(ctx.loop.max_s, 1e-6) + _u32(ctx.loop.late)


def _electric(app: EcuApp) -> ElectricController | None:
    ctl = app.controller
    return ctl if isinstance(ctl, ElectricController) else None


def _did_friction(now: float, app: EcuApp, ctx: Context) -> bytes:
    ctl = _electric(app)
    if ctl is None:
        raise NegativeResponse(Nrc.CONDITIONS_NOT_CORRECT)
    return _u16(ctl.p.friction_ff_pct, 0.01)


def _did_landing_band(now: float, app: EcuApp, ctx: Context) -> bytes:
    ctl = _electric(app)
    if ctl is None or ctl.p.soft_landing is None:
        raise NegativeResponse(Nrc.CONDITIONS_NOT_CORRECT)
    return _u16(ctl.p.soft_landing.band_pct, 0.01)


# the plant learning's state in DID 0x0130
PLANT_NOT_LEARNED, PLANT_LEARNING, PLANT_LEARNED, PLANT_REFUSED = 0, 1, 2, 3


def _did_plant(now: float, app: EcuApp, ctx: Context) -> bytes:
    """The learned motor model: state u8, |K| (%/s per %), T, dead time (ms), Coulomb and static friction, fit."""
    m = app.plant
    state = (
        PLANT_LEARNING
        if app.plant_learning
        else PLANT_LEARNED
        if m is not None
        else PLANT_REFUSED
        if app.plant_reason
        else PLANT_NOT_LEARNED
    )
    if m is None:
        return bytes((state,)) + bytes(12)
    return (
        bytes((state,))
        + _u16(abs(m.K_motor), 0.01)
        + _u16(m.T_motor * 1e3, 0.01)
        + _u16(m.L_motor * 1e3, 0.01)
        + _u16(m.friction_coulomb_pct, 0.01)
        + _u16(m.friction_static_pct, 0.01)
        + _u16(m.fit_ident_pct, 0.01)
    )


def calibration_id(app: EcuApp) -> str:
    """The calibration identifier: the stops' source and a CRC-16 of the calibration values."""
    cal = app.calibration
    raw = _u16(cal.v_closed, 0.0001) + _u16(cal.v_open, 0.0001)
    ctl = _electric(app)
    if ctl is not None:
        raw += _u16(ctl.p.friction_ff_pct, 0.01)
        if ctl.p.soft_landing is not None:
            raw += _u16(ctl.p.soft_landing.band_pct, 0.01)
    return f"{cal.source[:3].upper()}-{crc16_ccitt(raw):04X}"


Reader = Callable[[float, EcuApp, Context], bytes]


def _snapshot_reader(did: int) -> Reader:
    def read(now: float, app: EcuApp, ctx: Context) -> bytes:
        return snapshot_values(_live_snapshot(now, app))[did]

    return read


# DID -> (reader, size in bytes); the table of the README
DIDS: dict[int, tuple[Reader, int]] = {
    0xF188: (lambda now, app, ctx: _ascii(SOFTWARE_NUMBER, 8), 8),
    0xF189: (lambda now, app, ctx: _ascii(SOFTWARE_VERSION, 8), 8),
    0xF1A0: (lambda now, app, ctx: _ascii(calibration_id(app), 8), 8),
    0x0100: (_did_end_stops, 6),
    0x0101: (_did_live, 5),
    0x0102: (_did_e2e, 15),
    0x0103: (_did_loop, 10),
    **{did: (_snapshot_reader(did), 4 if did == 0x0115 else 2) for did in SNAPSHOT_DIDS},
    0x0120: (_did_friction, 2),
    0x0121: (_did_landing_band, 2),
    0x0130: (_did_plant, 13),
}


def _write_friction(app: EcuApp, value: float) -> None:
    ctl = _electric(app)
    if ctl is None:
        raise NegativeResponse(Nrc.CONDITIONS_NOT_CORRECT)
    if not 0.0 <= value <= 10.0:
        raise NegativeResponse(Nrc.REQUEST_OUT_OF_RANGE)
    ctl.p = replace(ctl.p, friction_ff_pct=value)


def _write_landing_band(app: EcuApp, value: float) -> None:
    ctl = _electric(app)
    if ctl is None or ctl.p.soft_landing is None:
        raise NegativeResponse(Nrc.CONDITIONS_NOT_CORRECT)
    try:
        landing = replace(ctl.p.soft_landing, band_pct=value)
    except ConfigError:
        raise NegativeResponse(Nrc.REQUEST_OUT_OF_RANGE) from None
    ctl.p = replace(ctl.p, soft_landing=landing)


# writable DID -> (writer, size, scale): the raw value is an unsigned 16-bit number times scale
WRITABLE: dict[int, tuple[Callable[[EcuApp, float], None], int, float]] = {
    0x0120: (_write_friction, 2, 0.01),
    0x0121: (_write_landing_band, 2, 0.01),
}


def routine_record(app: EcuApp) -> bytes:
    """The auto-find's result: learn state, stop voltages (0.1 mV), duration (ms)."""
    af = app.autofind
    duration = af.duration_s if af is not None else app.learn_duration_s
    cal = app.calibration
    stops = _u16(cal.v_closed, 0.0001) + _u16(cal.v_open, 0.0001)
    return bytes((int(app.learn_state),)) + stops + _u16(duration, 0.001)
