"""The ECU's UDS server (ISO 14229-1), sans-IO: request bytes and ``now`` in, response bytes out.

:class:`UdsServer` holds the diagnostic state (session, security access, the
S3 timer, a response pending) and answers one complete request at a time
(:meth:`UdsServer.handle`); :meth:`UdsServer.poll` gives what it sends on
its own (a repeated responsePending 0x78, the end of a routine).  It reads
and changes the ECU application it is handed (:class:`~ecu.app.EcuApp`); the
transport (:mod:`ecu.isotp`) and the step (:mod:`ecu.step`) are elsewhere.

Services (see the README, "Diagnostics over UDS", for the tables):

======  =============================  ==========================================
SID     service                        sessions, notes
======  =============================  ==========================================
0x10    DiagnosticSessionControl       0x01 default, 0x03 extended
0x3E    TesterPresent                  0x00; keeps a non-default session (S3 5 s)
0x11    ECUReset                       0x01 hard (any session), 0x03 soft
                                       (extended only): the application restarts
0x19    ReadDTCInformation             0x01, 0x02, 0x04 (snapshot 0x01), 0x06
                                       (extended data 0x01 occurrences, 0x02 aging)
0x14    ClearDiagnosticInformation     group 0xFFFFFF
0x22    ReadDataByIdentifier           up to 8 DIDs a request
0x2E    WriteDataByIdentifier          extended session, security unlocked
0x27    SecurityAccess                 extended session; 0x01 seed, 0x02 key
0x31    RoutineControl                 extended session; 0xFF00 end-stop auto-find,
                                       0x01 start (0x78 pending, then the result),
                                       0x03 results
======  =============================  ==========================================

Functionally addressed requests get no negative response 0x11, 0x12, 0x31,
0x7E or 0x7F (ISO 14229-1:2013, 7.5); a set suppressPosRspMsgIndicationBit
suppresses the positive response only.

Key of SecurityAccess level 1 (documented, for the tester): with the seed
``s`` as a big-endian 32-bit number, ``key = (rotl32(s ^ 0x57474231, 7) +
0x0B0057E5) mod 2**32`` (:func:`key_for`).  Three wrong keys give 0x36 and
a 10 s delay (0x37 to a seed request until it has passed).

Bounded work: one request per step at most, each answered in O(its length
+ the number of DTCs) with no loop over time; the step calls :meth:`poll`
only while diagnostics are active.
"""

from __future__ import annotations

import struct

from ecu.app import EcuApp, Mode
from ecu.autofind import LearnState
from ecu.diagnostics import Dtc
from ecu.udsdata import (
    DIDS,
    EXT_AGING,
    EXT_OCCURRENCE,
    FUNCTIONAL_SILENT,
    MAX_DIDS,
    SNAPSHOT_DIDS,
    SNAPSHOT_RECORD,
    SUPPRESSIBLE,
    WRITABLE,
    Context,
    NegativeResponse,
    Nrc,
    Session,
    key_for,
    routine_record,
    snapshot_values,
)

__all__ = ["Context", "Nrc", "Session", "UdsServer", "key_for"]

S3_S = 5.0  # S3_server: a non-default session without requests falls back to default
P2_MS = 50  # P2_server_max
P2_STAR_MS = 5000  # P2*_server_max
PENDING_EVERY_S = 2.0  # a routine still running repeats 0x78 this often (well inside P2*)
SECURITY_ATTEMPTS = 3
SECURITY_DELAY_S = 10.0
ROUTINE_AUTOFIND = 0xFF00
ROUTINE_TIMEOUT_S = 20.0  # a find that has not ended by then is answered conditionsNotCorrect
DTC_AVAILABILITY_MASK = 0xFF
DTC_FORMAT_ISO14229 = 0x01


class UdsServer:
    """The diagnostic state of the ECU and its services."""

    def __init__(self, seed: int = 0x5747_4231) -> None:
        self.session = Session.DEFAULT
        self.unlocked = False
        self.last_request_t = 0.0
        self._seed_state = seed & 0xFFFF_FFFF or 1
        self._seed: bytes | None = None  # the seed awaiting its key
        self._failed_keys = 0
        self._locked_until = 0.0
        # a request answered 0x78 that is still running: (sid, sub-function, its start time)
        self._pending: tuple[int, int, float] | None = None
        self._pending_sent = 0.0
        self.routine_started = False
        self.reset_requested = False  # the step restarts the application once the response is out
        self.requests = 0
        self.negative = 0

    # --- entry points ----------------------------------------------------------
    def handle(self, now: float, request: bytes, functional: bool, app: EcuApp, ctx: Context) -> bytes | None:
        """The response to one complete request; None when nothing is sent (suppressed)."""
        self.requests += 1
        self.last_request_t = now
        if not request:
            return None
        sid = request[0]
        suppress = sid in SUPPRESSIBLE and len(request) >= 2 and bool(request[1] & 0x80)
        try:
            if self._pending is not None:
                raise NegativeResponse(Nrc.BUSY_REPEAT_REQUEST)
            response = self._service(now, sid, request, app, ctx)
        except NegativeResponse as nr:
            if functional and nr.nrc in FUNCTIONAL_SILENT:
                return None
            self.negative += 1
            return bytes((0x7F, sid, int(nr.nrc)))
        if response[0] == 0x7F:  # responsePending: the final response comes from poll, never suppressed
            return response
        return None if suppress else response

    def poll(self, now: float, app: EcuApp) -> bytes | None:
        """What the server sends on its own at ``now``: the S3 fallback, a repeated 0x78, a finished routine."""
        if self.session is not Session.DEFAULT and self._pending is None and now - self.last_request_t > S3_S:
            self._enter(Session.DEFAULT)
        if self._pending is None:
            return None
        sid, sub, t0 = self._pending
        if not app.autofind_pending and app.autofind is None:
            self._pending = None
            self.last_request_t = now
            if app.learn_state is LearnState.DONE:
                return bytes((0x71, sub)) + ROUTINE_AUTOFIND.to_bytes(2, "big") + routine_record(app)
            return bytes((0x7F, sid, int(Nrc.CONDITIONS_NOT_CORRECT)))
        if now - t0 > ROUTINE_TIMEOUT_S:
            self._pending = None
            return bytes((0x7F, sid, int(Nrc.CONDITIONS_NOT_CORRECT)))
        if now - self._pending_sent >= PENDING_EVERY_S:
            self._pending_sent = now
            return bytes((0x7F, sid, int(Nrc.RESPONSE_PENDING)))
        return None

    @property
    def active(self) -> bool:
        """Whether :meth:`poll` has anything to watch (a non-default session or a pending response)."""
        return self.session is not Session.DEFAULT or self._pending is not None

    def restart(self) -> None:
        """After an ECUReset: default session, locked (the attempt counter and its delay survive)."""
        self._enter(Session.DEFAULT)
        self._pending = None
        self.reset_requested = False

    # --- services --------------------------------------------------------------
    def _service(self, now: float, sid: int, req: bytes, app: EcuApp, ctx: Context) -> bytes:
        if sid == 0x10:
            return self._session_control(now, req)
        if sid == 0x3E:
            return self._tester_present(req)
        if sid == 0x11:
            return self._ecu_reset(req)
        if sid == 0x19:
            return self._read_dtc(req, app)
        if sid == 0x14:
            return self._clear_dtc(req, app)
        if sid == 0x22:
            return self._read_did(now, req, app, ctx)
        if sid == 0x2E:
            return self._write_did(req, app)
        if sid == 0x27:
            return self._security_access(now, req)
        if sid == 0x31:
            return self._routine_control(now, req, app)
        raise NegativeResponse(Nrc.SERVICE_NOT_SUPPORTED)

    def _enter(self, session: Session) -> None:
        self.session = session
        self.unlocked = False  # every session transition locks again
        self._seed = None

    def _session_control(self, now: float, req: bytes) -> bytes:
        if len(req) != 2:
            raise NegativeResponse(Nrc.INCORRECT_LENGTH)
        sub = req[1] & 0x7F
        if sub not in (Session.DEFAULT, Session.EXTENDED):
            raise NegativeResponse(Nrc.SUBFUNCTION_NOT_SUPPORTED)
        self._enter(Session(sub))
        return bytes((0x50, sub)) + struct.pack(">HH", P2_MS, P2_STAR_MS // 10)

    def _tester_present(self, req: bytes) -> bytes:
        if len(req) != 2:
            raise NegativeResponse(Nrc.INCORRECT_LENGTH)
        if req[1] & 0x7F != 0x00:
            raise NegativeResponse(Nrc.SUBFUNCTION_NOT_SUPPORTED)
        return b"\x7e\x00"

    def _ecu_reset(self, req: bytes) -> bytes:
        if len(req) != 2:
            raise NegativeResponse(Nrc.INCORRECT_LENGTH)
        sub = req[1] & 0x7F
        if sub not in (0x01, 0x03):
            raise NegativeResponse(Nrc.SUBFUNCTION_NOT_SUPPORTED)
        if sub == 0x03 and self.session is not Session.EXTENDED:
            raise NegativeResponse(Nrc.SUBFUNCTION_NOT_SUPPORTED_IN_SESSION)
        self.reset_requested = True
        return bytes((0x51, sub))

    # --- DTCs ------------------------------------------------------------------
    def _read_dtc(self, req: bytes, app: EcuApp) -> bytes:
        if len(req) < 2:
            raise NegativeResponse(Nrc.INCORRECT_LENGTH)
        sub = req[1]
        dtcs = app.all_dtcs()
        if sub in (0x01, 0x02):
            if len(req) != 3:
                raise NegativeResponse(Nrc.INCORRECT_LENGTH)
            mask = req[2]
            matching = [d for d in dtcs if d.status & mask]
            if sub == 0x01:
                head = bytes((0x59, 0x01, DTC_AVAILABILITY_MASK, DTC_FORMAT_ISO14229))
                return head + struct.pack(">H", len(matching))
            return bytes((0x59, 0x02, DTC_AVAILABILITY_MASK)) + b"".join(
                d.code.to_bytes(3, "big") + bytes((d.status,)) for d in matching
            )
        if sub in (0x04, 0x06):
            if len(req) != 6:
                raise NegativeResponse(Nrc.INCORRECT_LENGTH)
            code = int.from_bytes(req[2:5], "big")
            record = req[5]
            dtc = next((d for d in dtcs if d.code == code), None)
            if dtc is None:
                raise NegativeResponse(Nrc.REQUEST_OUT_OF_RANGE)
            head = bytes((0x59, sub)) + req[2:5] + bytes((dtc.status,))
            if sub == 0x04:
                return head + self._snapshot_records(dtc, record)
            return head + self._extended_records(dtc, record)
        raise NegativeResponse(Nrc.SUBFUNCTION_NOT_SUPPORTED)

    @staticmethod
    def _snapshot_records(dtc: Dtc, record: int) -> bytes:
        if record not in (SNAPSHOT_RECORD, 0xFF):
            raise NegativeResponse(Nrc.REQUEST_OUT_OF_RANGE)
        if dtc.snapshot is None:
            return b""
        values = snapshot_values(dtc.snapshot)
        body = b"".join(did.to_bytes(2, "big") + values[did] for did in SNAPSHOT_DIDS)
        return bytes((SNAPSHOT_RECORD, len(SNAPSHOT_DIDS))) + body

    @staticmethod
    def _extended_records(dtc: Dtc, record: int) -> bytes:
        records = {EXT_OCCURRENCE: dtc.occurrences, EXT_AGING: dtc.aging}
        if record == 0xFF:
            return b"".join(bytes((n, v)) for n, v in records.items())
        if record not in records:
            raise NegativeResponse(Nrc.REQUEST_OUT_OF_RANGE)
        return bytes((record, records[record]))

    @staticmethod
    def _clear_dtc(req: bytes, app: EcuApp) -> bytes:
        if len(req) != 4:
            raise NegativeResponse(Nrc.INCORRECT_LENGTH)
        if req[1:4] != b"\xff\xff\xff":
            raise NegativeResponse(Nrc.REQUEST_OUT_OF_RANGE)
        app.clear_dtcs()
        return b"\x54"

    # --- data identifiers ------------------------------------------------------
    @staticmethod
    def _read_did(now: float, req: bytes, app: EcuApp, ctx: Context) -> bytes:
        if len(req) < 3 or len(req) % 2 != 1 or (len(req) - 1) // 2 > MAX_DIDS:
            raise NegativeResponse(Nrc.INCORRECT_LENGTH)
        dids = [int.from_bytes(req[i : i + 2], "big") for i in range(1, len(req), 2)]
        known = [did for did in dids if did in DIDS]
        if not known:
            raise NegativeResponse(Nrc.REQUEST_OUT_OF_RANGE)
        out = bytearray(b"\x62")
        for did in known:  # unsupported DIDs among supported ones are left out (ISO 14229-1)
            reader, size = DIDS[did]
            data = reader(now, app, ctx)
            assert len(data) == size
            out += did.to_bytes(2, "big") + data
        return bytes(out)

    def _write_did(self, req: bytes, app: EcuApp) -> bytes:
        if self.session is not Session.EXTENDED:
            raise NegativeResponse(Nrc.SERVICE_NOT_SUPPORTED_IN_SESSION)
        if len(req) < 4:
            raise NegativeResponse(Nrc.INCORRECT_LENGTH)
        did = int.from_bytes(req[1:3], "big")
        entry = WRITABLE.get(did)
        if entry is None:
            raise NegativeResponse(Nrc.REQUEST_OUT_OF_RANGE)
        if not self.unlocked:
            raise NegativeResponse(Nrc.SECURITY_ACCESS_DENIED)
        writer, size, scale = entry
        if len(req) != 3 + size:
            raise NegativeResponse(Nrc.INCORRECT_LENGTH)
        if app.mode is Mode.AUTOFIND:
            raise NegativeResponse(Nrc.CONDITIONS_NOT_CORRECT)
        writer(app, int.from_bytes(req[3:], "big") * scale)
        return b"\x6e" + req[1:3]

    # --- security access -------------------------------------------------------
    def _next_seed(self, now: float) -> bytes:
        x = self._seed_state ^ (int(now * 1000.0) & 0xFFFF_FFFF)
        x ^= (x << 13) & 0xFFFF_FFFF
        x ^= x >> 17
        x ^= (x << 5) & 0xFFFF_FFFF
        self._seed_state = x or 1
        return (x or 1).to_bytes(4, "big")

    def _security_access(self, now: float, req: bytes) -> bytes:
        if self.session is not Session.EXTENDED:
            raise NegativeResponse(Nrc.SERVICE_NOT_SUPPORTED_IN_SESSION)
        if len(req) < 2:
            raise NegativeResponse(Nrc.INCORRECT_LENGTH)
        sub = req[1] & 0x7F
        if sub == 0x01:
            if len(req) != 2:
                raise NegativeResponse(Nrc.INCORRECT_LENGTH)
            if now < self._locked_until:
                raise NegativeResponse(Nrc.DELAY_NOT_EXPIRED)
            if self.unlocked:
                return b"\x67\x01\x00\x00\x00\x00"  # already unlocked: seed zero
            self._seed = self._next_seed(now)
            return b"\x67\x01" + self._seed
        if sub == 0x02:
            if len(req) != 6:
                raise NegativeResponse(Nrc.INCORRECT_LENGTH)
            seed, self._seed = self._seed, None
            if seed is None:
                raise NegativeResponse(Nrc.REQUEST_SEQUENCE_ERROR)
            if req[2:6] != key_for(seed):
                self._failed_keys += 1
                if self._failed_keys >= SECURITY_ATTEMPTS:
                    self._failed_keys = 0
                    self._locked_until = now + SECURITY_DELAY_S
                    raise NegativeResponse(Nrc.EXCEEDED_ATTEMPTS)
                raise NegativeResponse(Nrc.INVALID_KEY)
            self._failed_keys = 0
            self.unlocked = True
            return b"\x67\x02"
        raise NegativeResponse(Nrc.SUBFUNCTION_NOT_SUPPORTED)

    # --- routines --------------------------------------------------------------
    def _routine_control(self, now: float, req: bytes, app: EcuApp) -> bytes:
        if self.session is not Session.EXTENDED:
            raise NegativeResponse(Nrc.SERVICE_NOT_SUPPORTED_IN_SESSION)
        if len(req) < 4:
            raise NegativeResponse(Nrc.INCORRECT_LENGTH)
        sub = req[1] & 0x7F
        routine = int.from_bytes(req[2:4], "big")
        if sub not in (0x01, 0x03):
            raise NegativeResponse(Nrc.SUBFUNCTION_NOT_SUPPORTED)
        if routine != ROUTINE_AUTOFIND:
            raise NegativeResponse(Nrc.REQUEST_OUT_OF_RANGE)
        if len(req) != 4:
            raise NegativeResponse(Nrc.INCORRECT_LENGTH)
        if sub == 0x03:
            if not self.routine_started:
                raise NegativeResponse(Nrc.REQUEST_SEQUENCE_ERROR)
            return b"\x71\x03" + req[2:4] + routine_record(app)
        # start: the find needs a trustworthy position and the output stage
        if app.autofind is not None or app.autofind_pending or app.mode in (Mode.INIT, Mode.SAFE_STATE):
            raise NegativeResponse(Nrc.CONDITIONS_NOT_CORRECT)
        if not app.request_autofind():
            raise NegativeResponse(Nrc.CONDITIONS_NOT_CORRECT)
        self.routine_started = True
        self._pending = (0x31, sub, now)
        self._pending_sent = now
        return bytes((0x7F, 0x31, int(Nrc.RESPONSE_PENDING)))
