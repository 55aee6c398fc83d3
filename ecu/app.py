"""The ECU application: modes, sensor calibration and the position controller.

Pure and clock-free: the node hands in what it received with the time, and
asks for the command once per sample.

Modes (ECU_Status.Status_Mode):

* INIT: no valid feedback yet; output de-energised.
* STANDBY: demand mode STANDBY (or no demand yet); de-energised.
* POSITION_CONTROL: closed-loop position control on the demanded position.
* OPEN_LOOP: the demanded duty is applied as is (identification runs, eq. 2).
* SAFE_STATE: a confirmed fault asks for it (see :mod:`ecu.monitors`): the
  valve driven open, or the output stage off; feedback lost always ends here.
* AUTOFIND: the end stops are being learned (:mod:`ecu.autofind`, eq. 14),
  at start-up (``EcuConfig.autofind_at_start``) or on Demand_Request
  AUTOFIND; the position controller is off meanwhile, the demand waits.  A
  found pair of stops becomes the calibration (source "autofind"); a failed
  find keeps the previous one and sets ``learn_failed``.  On Demand_Request
  PLANT_LEARN the electric ECU learns its motor instead (:mod:`ecu.plantlearn`:
  a breakaway test, square pulses, the fit of eq. 1) and redesigns its controller for
  the model it found (:mod:`ecu.adapt`); that model is what it keeps across
  starts (``EcuConfig.plant``, its non-volatile memory).

The measured position passes the pulsation filter of eq. (13)
(:mod:`ecu.pulsation`), retuned from ENG_Status; the controller is told its
lag.  Both features belong to the electric wastegate (:data:`FEATURES`).

Diagnostics run every sample (:class:`~ecu.monitors.Monitors`), the ECU's
own watchdog among them (the time since the previous sample: a step that
comes late by far more than its period is a stall of the ECU itself); the
time the ECU did not run is not held against its feedback and engine
timeouts (as AUTOSAR Com counts its deadlines in main-function cycles), so
a stall of the whole host is the watchdog's, not a lost feedback; a
Demand_Request CLEAR_DTC clears them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

from dbc import values
from dbc.errors import ConfigError
from ecu.adapt import adapt
from ecu.autofind import AutoFind, LearnState
from ecu.config import FEATURES as FEATURES
from ecu.config import SAFE_OPEN_DUTY_PCT as SAFE_OPEN_DUTY_PCT
from ecu.config import Calibration as Calibration
from ecu.config import EcuConfig as EcuConfig
from ecu.diagnostics import Dtc, E2EState, E2EStateMachine
from ecu.electric import ElectricControllerParams
from ecu.ident import Model
from ecu.monitors import Monitors, Reaction
from ecu.plantlearn import FitRunner, PlantLearn
from ecu.pulsation import PulsationFilter
from ecu.registry import DEFAULT_CONTROLLER, make_controller
from ecu.security import Security

# the DBC's value tables (dbc/values.py, generated from it) under the names the controller uses
Mode = values.StatusMode  # ECU_Status.Status_Mode
Request = values.DemandRequest  # WG_Demand.Demand_Request
DemandMode = values.DemandMode  # WG_Demand.Demand_Mode
# what the 1 kHz sample compares with, as constants: compiled, each is a C static (an enum
# member otherwise costs a lookup of its class in the module and of itself in the class)
_INIT: Final = Mode.INIT
_STANDBY: Final = Mode.STANDBY
_POSITION_CONTROL: Final = Mode.POSITION_CONTROL
_OPEN_LOOP: Final = Mode.OPEN_LOOP
_SAFE_STATE: Final = Mode.SAFE_STATE
_DEMAND_POSITION: Final = DemandMode.POSITION
_DEMAND_OPEN_LOOP: Final = DemandMode.OPEN_LOOP
_DEMAND_MODES: Final = {int(m): m for m in DemandMode}
_DRIVE_OPEN: Final = Reaction.DRIVE_OPEN
_DEENERGISE: Final = Reaction.DEENERGISE
_BOOST_LIMIT: Final = Reaction.BOOST_LIMIT
_CLEAR_DTC: Final = Request.CLEAR_DTC
_RESET_STATS: Final = Request.RESET_STATS
_AUTOFIND: Final = Request.AUTOFIND
_PLANT_LEARN: Final = Request.PLANT_LEARN


class EcuApp:
    """Modes and control of the ECU; one :meth:`step` per 1 ms sample."""

    def __init__(self, config: EcuConfig | None = None) -> None:
        self.cfg = cfg = config or EcuConfig()
        name = cfg.controller or DEFAULT_CONTROLLER.get(cfg.actuator)
        if name is None:
            known = ", ".join(sorted(DEFAULT_CONTROLLER))
            raise ConfigError(f"unknown actuator {cfg.actuator!r}; choose from {known}")
        self._controller_name = name
        self.autofind_params = cfg.autofind
        self.plant: Model | None = None  # the learned model the controller is designed for
        self.plant_learn: PlantLearn | None = None
        self._plant_pending = False
        self.plant_reason = ""  # why the last plant learning failed ("" if it did not)
        self.fit_runner: FitRunner | None = None  # the real-time node's background worker for the fit
        self.controller = make_controller(name, cfg.controller_params)
        safe = cfg.safe_open_duty_pct if cfg.safe_open_duty_pct is not None else SAFE_OPEN_DUTY_PCT.get(cfg.actuator)
        if safe is None:
            raise ConfigError(f"no safe-state duty for actuator {cfg.actuator!r}")
        self.safe_open_duty_pct = safe
        self.calibration = cfg.calibration
        self.mode = Mode.INIT
        self.demand_mode = DemandMode.STANDBY
        self.demand_pct = 0.0
        self.demand_duty_pct = 50.0
        self.request = 0
        self.reset_stats = False  # RESET_STATS received: the node step resets its counters
        self.voltage_v: float | None = None
        self.t_feedback: float | None = None
        self.engine_rpm = 0.0
        self.engine_load_pct = 0.0
        self.t_engine: float | None = None
        self.duty_pct = 50.0
        self.energised = False
        self.position_pct = 0.0
        self.motor_fault = False
        self.overtemp = False
        self.learn_failed = False  # set by end-stop learning
        self.monitors = Monitors(cfg.actuator, cfg.limits)
        self.security = Security(cfg.authenticated)
        # the safe state of a masquerade: output stage off; the vacuum EPC off vents (closes): full vacuum
        self._intrusion_reaction = Reaction.DEENERGISE if cfg.actuator == "electric" else Reaction.DRIVE_OPEN
        features = FEATURES.get(cfg.actuator, frozenset())
        self._can_autofind = "autofind" in features
        self.autofind: AutoFind | None = None
        self._autofind_pending = cfg.autofind_at_start and self._can_autofind
        self.learn_state = {"eol": LearnState.CALIBRATED, "autofind": LearnState.DONE}.get(
            cfg.calibration.source, LearnState.NOT_RUN
        )
        self.learn_duration_s = 0.0
        self.learn_reason = ""
        use_filter = cfg.pulsation is not None and "pulsation" in features
        self.pulsation = PulsationFilter(cfg.pulsation) if use_filter else None
        # a controller that can compensate the filter's lag says so with this method
        self._set_lag: Callable[[float], None] | None = getattr(self.controller, "set_measurement_lag", None)
        if cfg.plant is not None:
            self._adopt_plant(cfg.plant)
        self.voltage_f: float | None = None  # pulsation-filtered sensor voltage
        self._engine_new = False  # an ENG_Status since the last retune
        self._engine_fresh: bool | None = None  # None: not tuned yet
        self.e2e = E2EStateMachine(window=cfg.limits.e2e_window)
        self.reaction = Reaction.NONE
        self._t_step: float | None = None  # the previous sample: the watchdog measures the gap to it

    # --- inputs ---------------------------------------------------------
    def on_feedback(self, t: float, voltage_v: float, motor_fault: bool = False, overtemp: bool = False) -> None:
        self.voltage_v = voltage_v
        self.t_feedback = t
        self.motor_fault = motor_fault
        self.overtemp = overtemp

    def on_feedback_e2e(self, t: float, ok_frames: int, bad_frames: int) -> None:
        """This sample's WG_Feedback receptions for the E2E state machine (once per sample)."""
        e2e = self.e2e
        for _i in range(ok_frames):
            e2e.check(True)
        for _i in range(bad_frames):
            e2e.check(False)
        if not ok_frames and not bad_frames and self.t_feedback is not None:
            e2e.no_new_data()  # counted apart: the feedback timeout supervises it in time

    def on_demand(self, t: float, mode: int, position_pct: float, request: int, duty_pct: float) -> None:
        self.demand_mode = _DEMAND_MODES[mode] if mode in _DEMAND_MODES else DemandMode(mode)  # raises on others
        self.demand_pct = position_pct
        self.request = request
        self.demand_duty_pct = duty_pct
        if request == _CLEAR_DTC:
            self.clear_dtcs()
        elif request == _RESET_STATS:
            self.reset_stats = True
        elif request == _AUTOFIND and self._can_autofind and self.autofind is None:
            self._autofind_pending = True
        elif request == _PLANT_LEARN:
            self.request_plant_learn()

    def clear_dtcs(self) -> None:
        """ClearDiagnosticInformation: every DTC, the monitors' and the intrusion monitors'."""
        self.monitors.clear()
        self.security.clear()

    def all_dtcs(self) -> list[Dtc]:
        """Every DTC of the ECU (UDS ReadDTCInformation)."""
        return [*self.monitors.dtcs.values(), *self.security.dtcs.values()]

    def on_engine(self, t: float, speed_rpm: float, load_pct: float) -> None:
        self.engine_rpm = speed_rpm
        self.engine_load_pct = load_pct
        self.t_engine = t
        self._engine_new = True

    # --- one sample -----------------------------------------------------------
    def step(self, t: float) -> tuple[bool, float]:
        """The command for this sample: (energised, duty %)."""
        lim = self.cfg.limits
        t_prev, self._t_step = self._t_step, t
        gap = 0.0 if t_prev is None else t - t_prev
        if t_prev is not None and gap > lim.watchdog_pending_s:
            # the ECU itself did not run (its watchdog files that): the time is not held against its inputs,
            # so a stall of the whole host (sender and ECU at once) is not a lost feedback on resume
            credit = gap - lim.sample_period_s
            if self.t_feedback is not None and self.t_feedback <= t_prev:
                self.t_feedback += credit
            if self.t_engine is not None and self.t_engine <= t_prev:
                self.t_engine += credit
        t_fb = self.t_feedback
        fresh = t_fb is not None and t - t_fb <= self.cfg.feedback_timeout_s
        overdue = t_fb is not None and t - t_fb > lim.feedback_pending_s
        measured = self.calibration.position(self.voltage_v) if self.voltage_v is not None else 0.0
        self.reaction = reaction = self.monitors.sample_values(
            t,
            self.voltage_v,
            fresh,
            self.e2e.state,
            self.t_engine is not None and t - self.t_engine <= lim.engine_timeout_s,
            self.t_engine is not None,
            self.mode is _POSITION_CONTROL,
            self.demand_pct,
            measured,
            self.duty_pct,
            self.motor_fault,
            self.overtemp,
            self.learn_failed,
            self.engine_rpm,
            overdue,
            gap,
        )
        if self.security.safe_state and reaction < self._intrusion_reaction:
            self.reaction = reaction = self._intrusion_reaction
        if self.voltage_v is None:
            return self._output(_INIT, False, 50.0)
        self._filter(t, self.voltage_v)
        if reaction >= _DRIVE_OPEN or not fresh:
            if self.autofind is not None:
                self._end_autofind(t, "safe state (a fault, or feedback lost) during the find")
            if self.plant_learn is not None:
                self._end_plant_learn(t, "safe state (a fault, or feedback lost) during the plant learning")
            elif self._plant_pending:  # asked for in a safe state: refused, not left waiting
                self._plant_pending, self.plant_reason = False, "refused: the ECU is in a safe state"
        if reaction is _DEENERGISE:
            return self._output(_SAFE_STATE, False, 50.0)
        if reaction is _DRIVE_OPEN or not fresh:
            return self._output(_SAFE_STATE, True, self.safe_open_duty_pct)
        return self._control(t, measured)

    def _filter(self, t: float, voltage_v: float) -> None:
        """Eq. (13): the pulsation filter on the sensor voltage, retuned from the engine speed."""
        filt = self.pulsation
        if filt is None:
            self.voltage_f = voltage_v
            return
        # retune on a new engine speed, or when it goes stale (cheap at 1 kHz: no design here)
        fresh = self.t_engine is not None and t - self.t_engine <= filt.p.stale_s
        if self._engine_new or fresh != self._engine_fresh:
            filt.tune_from_engine(self.engine_rpm if fresh else None, 0.0 if fresh else None)
            self._engine_new, self._engine_fresh = False, fresh
            if self._set_lag is not None:
                self._set_lag(filt.tau_s)
        self.voltage_f = filt.step(voltage_v)

    def _control(self, t: float, measured: float) -> tuple[bool, float]:
        """Closed- or open-loop control, when no fault intervenes."""
        raw = measured
        if self.voltage_f is not None:
            measured = self.calibration.position(self.voltage_f)
        self.position_pct = measured
        if self._autofind_pending or self.autofind is not None:
            return self._autofind_step(t)
        if self._plant_pending or self.plant_learn is not None:
            return self._plant_step(t, raw, measured)
        ctl = self.controller
        if self.demand_mode is _DEMAND_POSITION:
            if self.mode is not _POSITION_CONTROL:
                ctl.reset(measured)
            duty = ctl.step(measured, self.demand_pct)
            self.position_pct = ctl.x2
            return self._output(_POSITION_CONTROL, True, duty)
        if self.demand_mode is _DEMAND_OPEN_LOOP:
            ctl.hold_open_loop(self.demand_duty_pct, measured)
            return self._output(_OPEN_LOOP, True, self.demand_duty_pct)
        return self._output(_STANDBY, False, 50.0)

    def _autofind_step(self, t: float) -> tuple[bool, float]:
        """One sample of the end-stop find; the calibration changes when it is done."""
        if self.autofind is None:
            self.autofind = AutoFind(t, self.autofind_params)
            self._autofind_pending = False
            self.learn_failed = False
        af = self.autofind
        duty = af.step(t, self.voltage_f if self.voltage_f is not None else 0.0)
        self.learn_state = af.state
        if af.finished:
            self._end_autofind(t, af.reason)
            return self._output(Mode.AUTOFIND, False, 50.0)
        return self._output(Mode.AUTOFIND, True, duty)

    def _end_autofind(self, t: float, reason: str) -> None:
        af = self.autofind
        if af is None:
            return
        af.abort(t, reason)
        self.autofind = None
        self.learn_duration_s = af.duration_s
        self.learn_state = af.state
        if af.state is LearnState.DONE and af.v_closed is not None and af.v_open is not None:
            self.calibration = Calibration(af.v_closed, af.v_open, source="autofind")
        else:
            self.learn_failed = True  # a diagnostic, not a hang: the previous calibration stays
            self.learn_reason = af.reason

    def _plant_step(self, t: float, raw: float, measured: float) -> tuple[bool, float]:
        """One sample of the plant learning (:meth:`PlantLearn.command`)."""
        pl = self.plant_learn
        if pl is None:
            pl = self.plant_learn = PlantLearn(t, self.cfg.plant_learn, self.fit_runner)
            self._plant_pending, self.plant_reason = False, ""
            self.controller.reset(measured)
        out = pl.command(self.controller, t, raw, measured)
        if pl.finished:
            self._end_plant_learn(t, pl.reason)
        return self._output(Mode.AUTOFIND, True, out)

    def _end_plant_learn(self, t: float, reason: str) -> None:
        pl = self.plant_learn
        if pl is None:
            return
        pl.abort(t, reason)
        self.plant_learn = None
        if pl.model is not None:
            self._adopt_plant(pl.model)
        else:
            self.plant_reason = pl.reason

    def _adopt_plant(self, model: Model) -> None:
        """Redesign the controller (and the end-stop find's feed-forward) for a learned model."""
        params = getattr(self.controller, "p", None)  # adapt() replaces every plant-dependent setting
        if not isinstance(params, ElectricControllerParams):
            self.plant_reason = "this controller has no model to adapt"
            return
        adapted, self.autofind_params = adapt(params, self.cfg.autofind, model)
        self.controller = make_controller(self._controller_name, adapted)
        self._set_lag = getattr(self.controller, "set_measurement_lag", None)
        if self._set_lag is not None and self.pulsation is not None:
            self._set_lag(self.pulsation.tau_s)
        self.plant = model

    def request_plant_learn(self) -> bool:
        """Ask for the motor to be learned (as Demand_Request PLANT_LEARN does); False if it cannot be."""
        electric = self.cfg.actuator == "electric"
        if electric and self.plant_learn is None and self.autofind is None:
            self._plant_pending = True
        return electric

    @property
    def plant_learning(self) -> bool:  # the motor is being learned (or is about to be)
        return self._plant_pending or self.plant_learn is not None

    def request_autofind(self) -> bool:
        """Ask for an end-stop find (as Demand_Request AUTOFIND does); False if this actuator has none."""
        if not self._can_autofind:
            return False
        if self.autofind is None:
            self._autofind_pending = True
        return True

    @property
    def autofind_pending(self) -> bool:
        """An end-stop find is asked for and starts with the next fresh feedback."""
        return self._autofind_pending

    @property
    def pulsation_active(self) -> bool:
        """Whether the eq. (13) low-pass is in the measurement path."""
        return self.pulsation is not None and self.pulsation.active

    def _output(self, mode: Mode, energised: bool, duty: float) -> tuple[bool, float]:
        self.mode = mode
        self.energised = energised
        self.duty_pct = duty
        return energised, duty

    @property
    def boost_limit(self) -> bool:
        """Whether the engine is asked to limit boost (any safe state or a BOOST_LIMIT fault)."""
        return self.reaction >= _BOOST_LIMIT or self.mode is _SAFE_STATE

    @property
    def e2e_state(self) -> E2EState:
        """The WG_Feedback E2E state."""
        return self.e2e.state

    @property
    def speed_pct_s(self) -> float:
        """Observer speed estimate (0 outside position control)."""
        return self.controller.x1 if self.mode is _POSITION_CONTROL else 0.0
