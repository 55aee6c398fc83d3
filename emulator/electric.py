"""Electric servo wastegate actuator: eq. (1) plus what a real unit adds.

Eq. (1), G_motor(s) = K_motor / ((s T_motor + 1) s) * exp(-s L_motor), is the
core: the PWM deviation from 50 % drives the shaft speed through a first-order
lag, speed integrates to position, and the command acts after the dead time
L_motor (19 ms measured in the paper).  On top of the paper's linear model the
emulator has what makes a controller earn its integral action:

* static and Coulomb friction of the gear train, expressed as the PWM
  deviation needed to break away / keep moving;
* hard end stops: a stiff, damped unilateral contact, with the speed at each
  impact recorded and the force on the valve seat when closed;
* exhaust back-pressure pushing the valve open, growing with engine load and
  with closure (the pressure acts on the flap area), plus the exhaust
  pulsation at n_v * N_e / 60 Hz;
* flutter of the valve flap at the pulsation frequency, seen by the
  position sensor (below);
* unit-to-unit spread of the end-stop positions (see :mod:`emulator.unit`).

Flutter.  The pulsation force alone barely moves the shaft: through the
motor's lag and integrator, 1 % PWM at 80 Hz is a few thousandths of a %
of travel, and static friction holds a shaft at rest against it.  What the
sensor does see on a real unit is the flap and linkage fluttering on the
gear train's backlash and the rod's compliance, ahead of the friction that
holds the motor.  That linkage mode lies well above the pulsation (a few
hundred Hz), so its deflection follows the pulsation force quasi-statically:
``flutter_pct_at_full_load * load * sin(pulsation phase)``, added to the
position the sensor reads (:meth:`ElectricActuator.sensed_theta`), not to the
shaft position the ground truth reports.  A valve pressed on its seat does
not flutter.  It costs one ``sin`` per sensor sample (1 kHz), nothing in the
10 kHz integration.

Coordinates: ``theta`` is the shaft position in nominal travel %, 100 =
nominal closed; ``omega`` its speed in %/s, positive = closing.  Internally
the drive is ``50 - duty`` (positive closes), so that the PWM convention of
the paper holds: above 50 % opens, below closes.

Default parameters and why:

* ``K_motor`` = 20 %/s per % PWM: a full 50 % deviation gives 1000 %/s, full
  travel in about 0.1 s, typical of electric wastegate actuators;
* ``T_motor`` = 25 ms: rotor plus gear inertia against back-EMF damping;
* ``L_motor`` = 19 ms: the paper's measured delay (PWM filtering, driver
  dead time and the gearbox backlash taken up);
* friction: 2.5 % PWM to break away, 1.5 % to keep moving;
* exhaust force: 8 % PWM equivalent at 100 % load on a closed valve; at the
  paper's 2400 rpm / 25 % throttle point (33 % load) about 2.5 %;
* a fail-safe return spring towards open, 3 % PWM equivalent at the open
  stop to 3.5 % at the closed stop: above static friction everywhere, so a
  de-energised actuator opens the valve (30-40 %/s, engine off), and nearly
  constant, so the ECU's integral holds it wherever the valve is;
* pulsation: 3 % PWM amplitude at 100 % load;
* flutter: 1 % of travel amplitude at 100 % load, so about 0.35 % at the
  paper's 2400-3000 rpm / 25 % throttle points, ten times the sensor noise;
* stop contact: 2000 % PWM per % penetration, damped to zeta = 0.5;
  12 N of seat force per % PWM of net pressing drive; sealed above 40 N.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from dbc.errors import ConfigError
from emulator.valve import ValveTravel


@dataclass(frozen=True)
class ElectricParams:
    """Parameters of the electric actuator model (see module docstring)."""

    K_motor: float = 20.0  # (%/s) per % PWM deviation
    T_motor: float = 0.025  # s
    L_motor: float = 0.019  # s, dead time on the command
    friction_static_pct: float = 2.5
    friction_coulomb_pct: float = 1.5
    exhaust_pct_at_full_load: float = 8.0
    pulsation_pct_at_full_load: float = 3.0
    return_spring_open_pct: float = 3.0  # fail-safe return spring towards open, at the open stop
    return_spring_closed_pct: float = 3.5  # ... and at the closed stop
    flutter_pct_at_full_load: float = 1.0  # % of travel, seen by the sensor
    stop_stiffness: float = 2000.0  # % PWM per % penetration
    stop_zeta: float = 0.5
    seat_force_n_per_pct: float = 12.0
    seal_threshold_n: float = 40.0
    dt_internal_s: float = 1e-4  # 10 kHz integration
    impact_debounce_s: float = 0.02  # contacts closer than this are one impact and its bounces
    supply_v: float = 12.0
    winding_ohm: float = 1.2
    thermal_r_k_per_w: float = 1.5
    thermal_tau_s: float = 60.0
    ambient_c: float = 60.0  # under-bonnet temperature

    def __post_init__(self) -> None:
        if self.K_motor <= 0 or self.T_motor <= 0 or self.L_motor < 0:
            raise ConfigError("electric actuator: K_motor, T_motor must be > 0 and L_motor >= 0")
        if not 0 < self.dt_internal_s <= 1e-4:
            raise ConfigError("electric actuator: dt_internal_s must be in (0, 1e-4] (>= 10 kHz)")
        if self.friction_coulomb_pct > self.friction_static_pct:
            raise ConfigError("electric actuator: Coulomb friction cannot exceed static friction")

    @property
    def stop_damping(self) -> float:
        """Contact damping (% PWM per %/s) that gives ``stop_zeta``."""
        wn = math.sqrt(self.K_motor * self.stop_stiffness / self.T_motor)
        return max(0.0, (2.0 * self.stop_zeta * wn * self.T_motor - 1.0) / self.K_motor)


class ElectricActuator(ValveTravel):
    """State and integration of one electric actuator unit.

    Time is an input: :meth:`command` stamps a new duty with the time it was
    received, :meth:`advance_to` integrates up to a time, applying each command
    ``L_motor`` after it arrived.
    """

    def __init__(
        self, params: ElectricParams, theta_open: float = 0.0, theta_closed: float = 100.0, theta0: float | None = None
    ) -> None:
        if theta_closed - theta_open < 50.0:
            raise ConfigError("electric actuator: end stops closer than 50 % of nominal travel")
        self.p = params
        self.theta_open = theta_open
        self.theta_closed = theta_closed
        self.theta = theta_open + 0.5 * (theta_closed - theta_open) if theta0 is None else theta0
        self.omega = 0.0
        self.t = 0.0
        self.drive_pct = 0.0  # applied (delayed) drive, closing positive
        self.energised = False
        self._pending: deque[tuple[float, float, bool]] = deque()
        self.load_pct = 0.0
        self.pulsation_phase = 0.0
        self.pulsation_hz = 0.0
        self.in_contact = 0  # 0 none, 1 open stop, 2 closed stop
        self.impact_speed = 0.0  # %/s at the latest stop impact (bounces included in it)
        self.impacts = 0  # stop contacts, bounces counted
        self._left_contact_t = -1.0
        self.seat_force_n = 0.0
        self.current_a = 0.0
        self.winding_c = params.ambient_c
        self.friction_scale = 1.0  # fault hook: raised friction
        self.jammed = False  # fault hook: valve mechanically blocked
        self.motor_open = False  # fault hook: no torque
        self._c_stop = params.stop_damping

    # --- inputs -------------------------------------------------------
    def command(self, t_s: float, duty_pct: float, energised: bool = True) -> None:
        """A drive command received at ``t_s``; it acts at ``t_s + L_motor``."""
        self._pending.append((t_s + self.p.L_motor, duty_pct, energised))

    def set_engine(self, load_pct: float, pulsation_hz: float) -> None:
        """Engine operating point seen by the valve."""
        self.load_pct = load_pct
        self.pulsation_hz = pulsation_hz

    # --- outputs ------------------------------------------------------
    @property
    def applied_duty_pct(self) -> float:
        """The PWM duty acting on the motor now (after the dead time)."""
        return 50.0 - self.drive_pct if self.energised else 50.0

    @property
    def sealed(self) -> bool:
        """Whether the seat force exceeds the sealing threshold."""
        return self.seat_force_n >= self.p.seal_threshold_n

    # --- integration ----------------------------------------------------
    def advance_to(self, t_s: float) -> None:
        """Integrate from the current time to ``t_s`` (no-op if not later)."""
        pending = self._pending
        elapsed = t_s - self.t
        while self.t < t_s:
            t_next = t_s
            if pending and pending[0][0] <= self.t:
                _, duty, energised = pending.popleft()
                self.energised = energised
                self.drive_pct = 50.0 - duty
                continue
            if pending and pending[0][0] < t_next:
                t_next = pending[0][0]
            self._integrate(t_next - self.t)
            self.t = t_next
        if elapsed > 0.0:
            self._slow_update(elapsed)

    def _integrate(self, span_s: float) -> None:
        p: ElectricParams = self.p  # typed (the mixin's is Any): compiled, native field reads
        n = max(1, math.ceil(span_s / p.dt_internal_s - 1e-9))
        dt = span_s / n
        b_gain = dt * p.K_motor / p.T_motor  # speed gain per substep
        a_decay = 1.0 - dt / p.T_motor
        f_s = p.friction_static_pct * self.friction_scale
        f_c = p.friction_coulomb_pct * self.friction_scale
        k_stop = p.stop_stiffness
        c_stop = self._c_stop
        lo, hi = self.theta_open, self.theta_closed
        inv_span = 1.0 / (hi - lo)
        load = self.load_pct / 100.0
        exh_full = p.exhaust_pct_at_full_load * load
        # opening forces: exhaust (grows with closure: the pressure acts on the flap) and
        # the return spring (preloaded at open, stiffer towards closed)
        exh0 = 0.3 * exh_full + p.return_spring_open_pct
        exh1 = 0.7 * exh_full + p.return_spring_closed_pct - p.return_spring_open_pct
        puls = p.pulsation_pct_at_full_load * load
        # pulsation sin(phase) advanced by rotation: exact, no sin() per substep
        w_dt = 2.0 * math.pi * self.pulsation_hz * dt
        cw, sw = math.cos(w_dt), math.sin(w_dt)
        phase = self.pulsation_phase
        sn, cs = math.sin(phase), math.cos(phase)
        drive = 0.0 if (not self.energised or self.motor_open) else self.drive_pct
        base = drive - exh0  # the first operation of each substep's net force, the same every substep
        neg_fs = -f_s
        theta, omega = self.theta, self.omega
        contact = self.in_contact
        seat = 0.0
        jammed = self.jammed
        t_local = self.t
        for _k in range(n):  # a named index: compiled, "_" is Any (an int object each pass)
            t_local += dt
            closure = (theta - lo) * inv_span
            if closure > 1.0:
                closure = 1.0
            elif closure < 0.0:
                closure = 0.0
            net = base - exh1 * closure + puls * sn
            sn, cs = sn * cw + cs * sw, cs * cw - sn * sw
            if theta > hi:
                f = -(k_stop * (theta - hi) + c_stop * omega)
                if f < 0.0:
                    net += f
                    seat = -f
                if contact != 2:
                    contact = 2
                    self._impact(abs(omega), t_local)
            elif theta < lo:
                f = k_stop * (lo - theta) - c_stop * omega
                if f > 0.0:
                    net += f
                if contact != 1:
                    contact = 1
                    self._impact(abs(omega), t_local)
            elif contact:
                contact = 0
                seat = 0.0
                self._left_contact_t = t_local
            if jammed:
                omega = 0.0
                continue
            if omega == 0.0:
                if neg_fs <= net <= f_s:
                    continue  # stuck: static friction holds
                new = b_gain * (net - f_c if net > 0.0 else net + f_c)
            else:
                new = a_decay * omega + b_gain * (net - f_c if omega > 0.0 else net + f_c)
                if (new > 0.0) != (omega > 0.0) and neg_fs <= net <= f_s:
                    new = 0.0  # speed crosses zero inside the stiction band: it sticks
            omega = new
            theta += omega * dt
        self.theta, self.omega = theta, omega
        self.pulsation_phase = (phase + w_dt * n) % (2.0 * math.pi)
        self.in_contact = contact
        self.seat_force_n = seat * p.seat_force_n_per_pct if contact == 2 else 0.0

    def _impact(self, speed: float, t: float) -> None:
        # bounces within a few ms belong to the impact that caused them: the
        # figure of an impact is its first (largest) contact speed
        if t - self._left_contact_t > self.p.impact_debounce_s:
            self.impact_speed = speed
        else:
            self.impact_speed = max(self.impact_speed, speed)
        self.impacts += 1

    def _slow_update(self, dt_s: float) -> None:
        # motor current from the H-bridge voltage minus back-EMF; winding
        # temperature as a first-order thermal mass (only for diagnostics)
        p: ElectricParams = self.p
        if not self.energised or self.motor_open:
            self.current_a = 0.0
        else:
            no_load = p.K_motor * 50.0  # %/s at full drive
            v = p.supply_v * self.drive_pct / 50.0 - p.supply_v * self.omega / no_load
            self.current_a = v / p.winding_ohm
        power = self.current_a * self.current_a * p.winding_ohm
        target = p.ambient_c + power * p.thermal_r_k_per_w
        self.winding_c += (target - self.winding_c) * min(1.0, dt_s / p.thermal_tau_s)
