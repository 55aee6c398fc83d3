"""Vacuum-actuated wastegate: EPC, diaphragm and spring, vacuum tank (section 4, figs. 2-6).

The paper identifies only the control model of eq. (6)/(7) and says that
simulation needs the nonlinearities (fig. 2: u_wg -> G_EPC -> p_act -> G_wg
-> x_wg).  This is that plant, built from the structure the paper reports:

* **EPC** (duty -> actuator pressure, fig. 3).  Duty is the fraction of time
  the solenoid is energised; 100 % vents the actuator to ambient, 0 % (or a
  de-energised solenoid) connects it to the vacuum tank, so a dead output
  stage opens the wastegate (fail-safe: no boost).  The static target is a
  regulated vacuum falling linearly with duty between two EPC dead zones;
  the regulator's internal friction is a play (backlash) operator on the duty,
  which gives the duty -> pressure hysteresis of fig. 3.  Pressure dynamics
  differ by direction: evacuating (opening) flows through the vacuum seat in
  proportion to the pressure error; venting (closing) opens the pilot-operated
  main vent only while the error exceeds ``pilot_kpa``, then only the bleed
  orifice is left: a fast jump followed by a slow creep (fig. 6 at 18 s).
  Near 100 % duty the solenoid holds the main vent open and the creep
  disappears (fig. 6 at 30 s).
* **Diaphragm and spring** (pressure -> position, fig. 4): the pressure
  difference to ambient acts on the diaphragm against the preloaded spring,
  helped by the exhaust force on the flap; position is linear in pressure
  between the stops, with only a small friction band (no clear hysteresis).
  Zero pressure difference lets the spring close the valve; ambient is the
  most the actuator can apply.  Preload and stroke together with the EPC dead
  zones give the position dead zones at both ends of fig. 5 (c_wg,min and
  c_wg,max of eq. 6).
* **Exhaust** (``set_engine``): a force pushing the flap open that grows with
  load and with closure, plus the pulsation at n_v N_e / 60 Hz; and flow
  damping that makes closing (into the exhaust stream) slower and opening
  (carried by it) faster, as section 7 discusses.
* **Vacuum tank** fed by the camshaft pump: every evacuation moves air from
  the actuator into the tank (a transient costs a little vacuum, section 3),
  the pump restores it independent of engine speed.
* **Flutter** of the flap at the pulsation frequency, seen by the sensor
  only, as on the electric unit (:meth:`VacuumActuator.sensed_theta`).

Fault hooks (set by :mod:`emulator.faults`): ``leak_rate`` (tank leak, kPa/s
at the nominal tank vacuum), ``epc_stuck`` (the EPC acts with this duty
whatever it is told), ``jammed`` (valve blocked), ``friction_scale``.

Coordinates as for the electric unit: ``theta`` in nominal travel %, 100 =
nominal closed (``theta_closed`` is this unit's seat, ``theta_open`` its
diaphragm stop), ``omega`` in %/s, positive = closing.  Pressures are
absolute, in kPa.

Default parameters and why (the paper gives structure, not values):

* ambient 100 kPa; camshaft pump holds the tank at 15 kPa (85 kPa vacuum,
  typical of a brake-vacuum pump), tank 20x the actuator volume, pump
  recovery 4 s;
* EPC: 5 ms dead time (pneumatic transport) and a 15 ms lag of the
  solenoid's mean force on the PWM, so a single short output glitch does not
  move the regulator; dead zones below 5 % and above 95 % duty; 80 kPa
  regulated vacuum at the low end (the tank must exceed it); play half-width
  2 % duty, about 1.8 kPa each way of fig. 3 hysteresis; evacuation 60 ms,
  main vent 25 ms, bleed 0.6 s (the creep of fig. 6), pilot threshold
  8 kPa, main vent held open within 3 % of full duty;
* diaphragm: the valve lifts at 10 kPa pressure difference (preload) and is
  fully open at 70 kPa (60 kPa span over the nominal stroke): with the EPC
  range that puts c_wg,min near 17 % and c_wg,max near 88 % duty and a
  slope c1 near 1.4 %/%; friction band 0.4 % of travel (no clear
  hysteresis, fig. 4); mechanical lag 20 ms; 5 N per kPa on the seat
  (a 50 cm^2 diaphragm), sealed above 20 N;
* exhaust: 2 kPa on the diaphragm at 100 % load on an open valve, 8 kPa
  closed; pulsation 2 kPa; closing flow damping +150 %, opening assist
  -33 % of the mechanical lag at 100 % load; flutter 1 % of travel at 100 %
  load, as the electric unit's flap;
* EPC coil 12 ohm at 12 V (1 A fully energised), thermal as the electric
  unit's winding.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from dbc.errors import ConfigError
from emulator.valve import ValveTravel


@dataclass(frozen=True)
class VacuumParams:
    """Parameters of the vacuum actuator model (see module docstring); pressures in kPa absolute."""

    p_amb_kpa: float = 100.0
    L_epc_s: float = 0.005  # dead time on the duty command
    tau_solenoid_s: float = 0.015  # the regulator follows the PWM's mean force
    epc_u_lo_pct: float = 5.0  # below: full regulated vacuum
    epc_u_hi_pct: float = 95.0  # above: ambient
    epc_vac_max_kpa: float = 80.0  # regulated vacuum below epc_u_lo_pct
    epc_hyst_pct: float = 2.0  # play half-width on the duty (fig. 3)
    tau_evac_s: float = 0.06
    tau_vent_s: float = 0.025  # main vent
    tau_bleed_s: float = 0.6  # bleed orifice: the slow closing creep
    pilot_kpa: float = 8.0  # venting error above which the main vent opens
    sat_band_pct: float = 3.0  # within this of 100 % duty the main vent is held open
    evac_sat_kpa: float = 20.0  # evacuation slows when the tank is closer than this
    preload_kpa: float = 10.0  # pressure difference at which the valve lifts
    span_kpa: float = 60.0  # pressure difference over the nominal stroke
    friction_pct: float = 0.4  # half-width of the friction band, % travel
    tau_mech_s: float = 0.02
    exhaust_open_kpa: float = 2.0  # at 100 % load, valve open
    exhaust_closed_kpa: float = 8.0  # at 100 % load, valve closed
    pulsation_kpa: float = 2.0  # at 100 % load
    flow_damping_close: float = 1.5  # relative extra lag closing at 100 % load
    flow_assist_open: float = 0.5  # relative speed-up opening at 100 % load
    flutter_pct_at_full_load: float = 1.0  # % of travel, seen by the sensor
    pump_kpa: float = 15.0
    tau_pump_s: float = 4.0
    volume_ratio: float = 0.05  # actuator / tank volume
    seat_force_n_per_kpa: float = 5.0
    seal_threshold_n: float = 20.0
    dt_internal_s: float = 1e-4  # 10 kHz integration
    supply_v: float = 12.0
    coil_ohm: float = 12.0
    thermal_r_k_per_w: float = 1.5
    thermal_tau_s: float = 60.0
    ambient_c: float = 60.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.epc_u_lo_pct < self.epc_u_hi_pct <= 100.0:
            raise ConfigError("vacuum actuator: need 0 <= epc_u_lo_pct < epc_u_hi_pct <= 100")
        if min(self.tau_solenoid_s, self.tau_evac_s, self.tau_vent_s, self.tau_bleed_s) <= 0.0:
            raise ConfigError("vacuum actuator: time constants must be > 0")
        if min(self.tau_mech_s, self.tau_pump_s) <= 0.0:
            raise ConfigError("vacuum actuator: time constants must be > 0")
        if not 0 < self.dt_internal_s <= 1e-4:
            raise ConfigError("vacuum actuator: dt_internal_s must be in (0, 1e-4] (>= 10 kHz)")
        if self.span_kpa <= 0.0 or self.preload_kpa < 0.0 or self.L_epc_s < 0.0:
            raise ConfigError("vacuum actuator: span_kpa must be > 0, preload_kpa and L_epc_s >= 0")
        if self.pump_kpa >= self.p_amb_kpa - self.epc_vac_max_kpa:
            raise ConfigError("vacuum actuator: the pump must reach below the EPC's lowest regulated pressure")
        if self.epc_hyst_pct < 0.0 or self.friction_pct < 0.0 or self.pilot_kpa < 0.0:
            raise ConfigError("vacuum actuator: hysteresis, friction and pilot threshold must be >= 0")

    def epc_target_kpa(self, u_eff_pct: float) -> float:
        """Static EPC output pressure at an effective (post-hysteresis) duty."""
        s = (u_eff_pct - self.epc_u_lo_pct) / (self.epc_u_hi_pct - self.epc_u_lo_pct)
        s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
        return self.p_amb_kpa - self.epc_vac_max_kpa * (1.0 - s)


class VacuumActuator(ValveTravel):
    """State and integration of one vacuum wastegate unit.

    Same interface as :class:`emulator.electric.ElectricActuator`: time is an
    input; :meth:`command` stamps a duty with its arrival time, it acts
    ``L_epc`` later; :meth:`advance_to` integrates up to a time.
    """

    def __init__(
        self, params: VacuumParams, theta_open: float = 0.0, theta_closed: float = 100.0, theta0: float | None = None
    ) -> None:
        if theta_closed - theta_open < 50.0:
            raise ConfigError("vacuum actuator: end stops closer than 50 % of nominal travel")
        self.p = p = params
        self.theta_open = theta_open
        self.theta_closed = theta_closed
        theta = theta_open + 0.5 * (theta_closed - theta_open) if theta0 is None else theta0
        self.theta = min(max(theta, theta_open), theta_closed)
        self.omega = 0.0
        self.t = 0.0
        self.load_pct = 0.0
        self.pulsation_hz = 0.0
        self.pulsation_phase = 0.0
        self.tank_kpa = p.pump_kpa
        self.leak_rate = 0.0  # fault hook: tank leak, kPa/s at the nominal tank vacuum
        self.epc_stuck: float | None = None  # fault hook: the EPC acts with this duty %
        self.jammed = False  # fault hook: valve mechanically blocked
        self.friction_scale = 1.0  # fault hook: raised friction
        self.actuator_kpa = p.p_amb_kpa
        self.u_eff_pct = 100.0  # EPC regulator position after its friction (play)
        self.u_sol_pct = 100.0  # duty seen through the solenoid's lag
        self.duty_pct = 100.0
        self.energised = True
        self._started = False
        self._rest(0.0)
        self._pending: deque[tuple[float, float, bool]] = deque()
        self.in_contact = 2 if self.theta >= theta_closed else (1 if self.theta <= theta_open else 0)
        self.impact_speed = 0.0
        self.seat_force_n = 0.0
        self.current_a = 0.0
        self.winding_c = p.ambient_c

    # --- inputs -------------------------------------------------------
    def command(self, t_s: float, duty_pct: float, energised: bool = True) -> None:
        """An EPC duty received at ``t_s``; it acts at ``t_s + L_epc``."""
        self._pending.append((t_s + self.p.L_epc_s, duty_pct, energised))

    def set_engine(self, load_pct: float, pulsation_hz: float) -> None:
        """Engine operating point seen by the valve; before the first step the unit rests under it."""
        self.load_pct = load_pct
        self.pulsation_hz = pulsation_hz
        if not self._started:
            self._rest(load_pct)

    def _rest(self, load_pct: float) -> None:
        # in equilibrium at theta under this load: the pressure that holds it
        # and the EPC duty that produces that pressure
        p: VacuumParams = self.p  # typed (the mixin's is Any): compiled, native field reads
        closure = (self.theta - self.theta_open) / (self.theta_closed - self.theta_open)
        f_exh = load_pct / 100.0 * (p.exhaust_open_kpa + (p.exhaust_closed_kpa - p.exhaust_open_kpa) * closure)
        dp = (self.theta_closed - self.theta) * p.span_kpa / 100.0 + p.preload_kpa - f_exh
        dp = min(max(dp, 0.0), p.epc_vac_max_kpa)
        self.actuator_kpa = p.p_amb_kpa - dp
        self.u_eff_pct = p.epc_u_lo_pct + (1.0 - dp / p.epc_vac_max_kpa) * (p.epc_u_hi_pct - p.epc_u_lo_pct)
        self.u_sol_pct = self.duty_pct = self.u_eff_pct

    # --- outputs ------------------------------------------------------
    @property
    def applied_duty_pct(self) -> float:
        """The EPC duty acting now (after the dead time); de-energised is 0 %."""
        if self.epc_stuck is not None:
            return self.epc_stuck
        return self.duty_pct if self.energised else 0.0

    @property
    def sealed(self) -> bool:
        """Whether the seat force exceeds the sealing threshold."""
        return self.seat_force_n >= self.p.seal_threshold_n

    # --- integration ----------------------------------------------------
    def advance_to(self, t_s: float) -> None:
        """Integrate from the current time to ``t_s`` (no-op if not later)."""
        pending = self._pending
        elapsed = t_s - self.t
        if elapsed > 0.0:
            self._started = True
        while self.t < t_s:
            t_next = t_s
            if pending and pending[0][0] <= self.t:
                _, duty, energised = pending.popleft()
                self._apply(min(max(duty, 0.0), 100.0), energised)
                continue
            if pending and pending[0][0] < t_next:
                t_next = pending[0][0]
            self._integrate(t_next - self.t)
            self.t = t_next
        if elapsed > 0.0:
            self._slow_update(elapsed)

    def _apply(self, duty_pct: float, energised: bool) -> None:
        self.energised = energised
        self.duty_pct = duty_pct

    def _integrate(self, span_s: float) -> None:
        p: VacuumParams = self.p
        n = max(1, math.ceil(span_s / p.dt_internal_s - 1e-9))
        dt = span_s / n
        # the solenoid's mean force follows the PWM with a lag (exact over the
        # span); the regulator then moves only once that force has taken up
        # its friction: a play operator, the hysteresis of fig. 3
        u_cmd = self.applied_duty_pct
        u = self.u_sol_pct + (u_cmd - self.u_sol_pct) * (1.0 - math.exp(-span_s / p.tau_solenoid_s))
        self.u_sol_pct = u
        h = p.epc_hyst_pct
        if u > self.u_eff_pct + h:
            self.u_eff_pct = u - h
        elif u < self.u_eff_pct - h:
            self.u_eff_pct = u + h
        tank = self.tank_kpa
        p_t = max(p.epc_target_kpa(self.u_eff_pct), tank + 1.0)  # cannot regulate below the supply
        # the solenoid fully energised holds the main vent open: no pilot threshold
        pilot = p.pilot_kpa * min(1.0, (100.0 - u) / p.sat_band_pct) if p.sat_band_pct > 0.0 else p.pilot_kpa
        k_evac = dt / p.tau_evac_s
        k_vent = dt / p.tau_vent_s
        k_bleed = dt / p.tau_bleed_s
        inv_sat = 1.0 / p.evac_sat_kpa
        vol = p.volume_ratio
        load = self.load_pct / 100.0
        lo, hi = self.theta_open, self.theta_closed
        inv_span = 1.0 / (hi - lo)
        exh0 = p.exhaust_open_kpa * load
        exh1 = (p.exhaust_closed_kpa - p.exhaust_open_kpa) * load
        puls = p.pulsation_kpa * load
        k_pos = 100.0 / p.span_kpa  # % travel per kPa
        base = hi + (p.preload_kpa - p.p_amb_kpa) * k_pos  # theta_eq = base - (p_act ... ) below
        k_close = dt / (p.tau_mech_s * (1.0 + p.flow_damping_close * load))
        k_open = dt * (1.0 + p.flow_assist_open * load) / p.tau_mech_s
        fr = p.friction_pct * self.friction_scale
        jammed = self.jammed
        w_dt = 2.0 * math.pi * self.pulsation_hz * dt
        cw, sw = math.cos(w_dt), math.sin(w_dt)
        phase = self.pulsation_phase
        sn, cs = math.sin(phase), math.cos(phase)
        pa = self.actuator_kpa
        theta = self.theta
        contact = self.in_contact
        theta_eq = theta
        omega = 0.0
        inv_dt = 1.0 / dt
        for _k in range(n):  # a named index: compiled, "_" is Any (an int object each pass)
            e = p_t - pa
            if e > 0.0:
                pa += e * k_bleed + ((e - pilot) * k_vent if e > pilot else 0.0)
            else:
                avail = (pa - tank) * inv_sat
                d = e * k_evac * (avail if avail < 1.0 else 1.0)
                pa += d
                tank -= d * vol  # the air taken out of the actuator goes into the tank
            closure = (theta - lo) * inv_span
            # exhaust force pushes the flap open: the same as more pressure difference
            f = exh0 + exh1 * (closure if closure < 1.0 else 1.0) + puls * sn
            sn, cs = sn * cw + cs * sw, cs * cw - sn * sw
            theta_eq = base + (pa - f) * k_pos
            err = theta_eq - theta
            if jammed:
                d_theta = 0.0
            elif err > fr:
                d_theta = (err - fr) * k_close
            elif err < -fr:
                d_theta = (err + fr) * k_open
            else:
                d_theta = 0.0
            theta += d_theta
            omega = d_theta * inv_dt
            if theta >= hi:
                theta = hi
                if contact != 2:
                    contact = 2
                    self.impact_speed = abs(omega)
                omega = 0.0
            elif theta <= lo:
                theta = lo
                if contact != 1:
                    contact = 1
                    self.impact_speed = abs(omega)
                omega = 0.0
            elif contact:
                contact = 0
        self.actuator_kpa = pa
        self.tank_kpa = tank
        self.theta, self.omega = theta, omega
        self.pulsation_phase = (phase + w_dt * n) % (2.0 * math.pi)
        self.in_contact = contact
        # net spring force pressing the flap on its seat, in kPa on the diaphragm
        self.seat_force_n = (theta_eq - hi) / k_pos * p.seat_force_n_per_kpa if contact == 2 else 0.0
        if self.seat_force_n < 0.0:
            self.seat_force_n = 0.0

    def _slow_update(self, dt_s: float) -> None:
        p: VacuumParams = self.p
        # camshaft pump towards its base vacuum; a leak lets ambient air in
        # in proportion to the pressure difference across it
        # (linear in the tank pressure: stepped exactly, whatever dt_s)
        k_leak = self.leak_rate / (p.p_amb_kpa - p.pump_kpa)
        rate = k_leak + 1.0 / p.tau_pump_s
        target = (k_leak * p.p_amb_kpa + p.pump_kpa / p.tau_pump_s) / rate
        self.tank_kpa += (target - self.tank_kpa) * (1.0 - math.exp(-rate * dt_s))
        # EPC coil: mean current of the PWM, coil temperature for diagnostics
        u = self.applied_duty_pct
        self.current_a = p.supply_v / p.coil_ohm * u / 100.0
        power = p.supply_v * self.current_a
        target = p.ambient_c + power * p.thermal_r_k_per_w
        self.winding_c += (target - self.winding_c) * min(1.0, dt_s / p.thermal_tau_s)
