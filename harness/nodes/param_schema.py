"""The schema of the parameter files beyond the dataclasses' own fields: the model and spread
dataclasses, and the physical range of each number (one table per dataclass), read by
:mod:`harness.nodes.params`."""

from __future__ import annotations

import math
from dataclasses import dataclass

from dbc.errors import ConfigError
from ecu.app import Calibration, EcuConfig
from ecu.autofind import AutoFindParams
from ecu.diagnostics import DiagnosticLimits
from ecu.direction_aware import DirectionAwareParams
from ecu.electric import ElectricControllerParams
from ecu.ident import Model
from ecu.lambda_pi import LambdaPIParams
from ecu.pulsation import PulsationParams
from ecu.registry import CONTROLLER_PARAMS, DEFAULT_CONTROLLER
from ecu.softlanding import SoftLandingParams, TighteningParams
from ecu.vacuum import VacuumModel
from emulator.electric import ElectricParams
from emulator.sensor import SensorParams
from emulator.unit import Unit
from emulator.vacuum import VacuumParams

Range = tuple[float, float, str]  # (lowest, highest, unit)
INF = math.inf


@dataclass(frozen=True)
class Spread:
    """A population of units around a base unit, uniform in each range (``wgbench verify``)."""

    K_motor_rel: tuple[float, float] = (0.7, 1.3)  # factor on K_motor
    T_motor_rel: tuple[float, float] = (0.7, 1.3)  # factor on T_motor
    friction_rel: tuple[float, float] = (0.5, 2.5)  # one factor on static and Coulomb friction
    L_motor_s: tuple[float, float] = (0.015, 0.025)  # dead time, s
    stop_pct: float = 5.0  # end stops +- this, % of nominal travel
    sensor_gain_rel: float = 0.03  # sensor slope +- this, relative

    def __post_init__(self) -> None:
        for name in ("K_motor_rel", "T_motor_rel", "friction_rel", "L_motor_s"):
            lo, hi = getattr(self, name)
            if not 0.0 < lo <= hi:
                raise ConfigError(f"spread: {name} needs 0 < low <= high, got [{lo}, {hi}]")


# --- the physical ranges, one table per dataclass -------------------------------------
_T = (1e-4, 10.0, "s")  # a time constant
_PWM = (0.0, 50.0, "% PWM")
_PCT = (0.0, 100.0, "%")
_V = (0.0, 5.0, "V")
RANGES: dict[type, dict[str, Range]] = {
    Unit: {"seed": (0, 2**63 - 1, ""), "theta_open": (-25.0, 25.0, "%"), "theta_closed": (75.0, 125.0, "%")},
    ElectricParams: {
        "K_motor": (0.1, 1000.0, "(%/s)/% PWM"),
        "T_motor": (1e-4, 1.0, "s"),
        "L_motor": (0.0, 0.2, "s"),
        "friction_static_pct": _PWM,
        "friction_coulomb_pct": _PWM,
        "exhaust_pct_at_full_load": _PWM,
        "pulsation_pct_at_full_load": _PWM,
        "return_spring_open_pct": _PWM,
        "return_spring_closed_pct": _PWM,
        "flutter_pct_at_full_load": (0.0, 10.0, "%"),
        "stop_stiffness": (1.0, 1e6, "% PWM/%"),
        "stop_zeta": (0.0, 5.0, ""),
        "seat_force_n_per_pct": (0.0, 1000.0, "N/% PWM"),
        "seal_threshold_n": (0.0, 1e4, "N"),
        "dt_internal_s": (1e-6, 1e-4, "s"),
        "impact_debounce_s": (0.0, 1.0, "s"),
        "supply_v": (1.0, 60.0, "V"),
        "winding_ohm": (0.01, 100.0, "ohm"),
        "thermal_r_k_per_w": (0.0, 100.0, "K/W"),
        "thermal_tau_s": (0.1, 1e4, "s"),
        "ambient_c": (-40.0, 150.0, "degC"),
    },
    SensorParams: {
        "v_open": _V,
        "v_closed": _V,
        "noise_v": (0.0, 0.5, "V"),
        "adc_bits": (1, 24, "bit"),
        "adc_ref_v": (1.0, 10.0, "V"),
    },
    VacuumParams: {
        "p_amb_kpa": (50.0, 120.0, "kPa"),
        "L_epc_s": (0.0, 0.2, "s"),
        "tau_solenoid_s": _T,
        "epc_u_lo_pct": _PCT,
        "epc_u_hi_pct": _PCT,
        "epc_vac_max_kpa": (0.0, 100.0, "kPa"),
        "epc_hyst_pct": (0.0, 20.0, "% duty"),
        "tau_evac_s": _T,
        "tau_vent_s": _T,
        "tau_bleed_s": _T,
        "pilot_kpa": (0.0, 50.0, "kPa"),
        "sat_band_pct": (0.0, 20.0, "% duty"),
        "evac_sat_kpa": (0.0, 100.0, "kPa"),
        "preload_kpa": (0.0, 100.0, "kPa"),
        "span_kpa": (1.0, 100.0, "kPa"),
        "friction_pct": (0.0, 10.0, "%"),
        "tau_mech_s": _T,
        "exhaust_open_kpa": (0.0, 50.0, "kPa"),
        "exhaust_closed_kpa": (0.0, 50.0, "kPa"),
        "pulsation_kpa": (0.0, 50.0, "kPa"),
        "flow_damping_close": (0.0, 10.0, ""),
        "flow_assist_open": (0.0, 0.99, ""),
        "flutter_pct_at_full_load": (0.0, 10.0, "%"),
        "pump_kpa": (0.0, 100.0, "kPa"),
        "tau_pump_s": (0.01, 100.0, "s"),
        "volume_ratio": (0.0, 1.0, ""),
        "seat_force_n_per_kpa": (0.0, 100.0, "N/kPa"),
        "seal_threshold_n": (0.0, 1e4, "N"),
        "dt_internal_s": (1e-6, 1e-4, "s"),
        "supply_v": (1.0, 60.0, "V"),
        "coil_ohm": (0.1, 1000.0, "ohm"),
        "thermal_r_k_per_w": (0.0, 100.0, "K/W"),
        "thermal_tau_s": (0.1, 1e4, "s"),
        "ambient_c": (-40.0, 150.0, "degC"),
    },
    EcuConfig: {"feedback_timeout_s": (1e-3, 1.0, "s"), "safe_open_duty_pct": _PCT},
    Calibration: {"v_closed": _V, "v_open": _V},
    ElectricControllerParams: {
        "K_motor": (-1000.0, -0.1, "(%/s)/% PWM"),
        "T_motor": (1e-4, 1.0, "s"),
        "Ts": (1e-4, 0.1, "s"),
        "q1": (0.0, 1e6, ""),
        "q2": (1e-9, 1e6, ""),
        "qi": (0.0, 1e6, ""),
        "r": (1e-9, 1e6, ""),
        "kf_q_speed": (0.0, 1e8, "(%/s)^2"),
        "kf_q_pos": (0.0, 1e4, "%^2"),
        "kf_r": (1e-9, 100.0, "%^2"),
        "integral_band_pct": _PCT,
        "stall_band_pct": _PCT,
        "stall_time_s": (0.0, 1.0, "s"),
        "integral_speed_max_pct_s": (0.0, 100000.0, "%/s"),
        "stall_integral_gain": (0.0, 100.0, ""),
        "breakaway_cut": (0.0, 1.0, ""),
        "rest_speed_pct_s": (0.0, 1000.0, "%/s"),
        "speed_window_s": (1e-4, 1.0, "s"),
        "friction_ff_pct": (0.0, 20.0, "% PWM"),
        "friction_ff_band_pct": (0.0, 10.0, "%"),
        "load_ff_pct": (-20.0, 20.0, "% PWM"),
        "dither_pct": (0.0, 20.0, "% PWM"),
        "dither_period_s": (2e-4, 0.1, "s"),
        "dither_rest_s": (0.0, 1.0, "s"),
        "dither_on_pct": (0.0, 10.0, "%"),
        "dither_off_pct": (0.0, 10.0, "%"),
        "dither_max_pct": (0.0, 50.0, "%"),
        "delay_steps": (0, 200, "samples"),
        "ref_wn": (1.0, 1000.0, "rad/s"),
        "ref_speed_max_pct_s": (1.0, 100000.0, "%/s"),
        "duty_min": _PCT,
        "duty_max": _PCT,
    },
    SoftLandingParams: {
        "band_pct": (0.0, 50.0, "%"),
        "duty_limit_pct": _PWM,
        "lookahead_s": (0.0, 1.0, "s"),
        "speed_min_pct_s": (0.0, 1000.0, "%/s"),
    },
    TighteningParams: {
        "closed_demand_pct": (90.0, 100.0, "%"),
        "tighten_pct": (0.0, 20.0, "% PWM"),
        "approach_drive_pct": _PWM,
        "seat_band_pct": (0.0, 10.0, "%"),
        "seat_samples": (1, 10000, "samples"),
        "hold_limit_pct": _PWM,
        "lift_band_pct": (0.0, 10.0, "%"),
    },
    AutoFindParams: {
        "K_motor": (0.1, 1000.0, "(%/s)/% PWM"),
        "friction_pct": (0.0, 20.0, "% PWM"),
        "lookahead_s": (0.0, 1.0, "s"),
        "v_open_nominal": _V,
        "v_closed_nominal": _V,
        "Ts": (1e-4, 0.1, "s"),
        "sweep_timeout_s": (0.1, 60.0, "s"),
    },
    DiagnosticLimits: {
        "sensor_low_v": _V,
        "sensor_high_v": _V,
        "feedback_timeout_s": (1e-3, 1.0, "s"),
        "engine_timeout_s": (1e-3, 10.0, "s"),
    },
    PulsationParams: {"n_v": (1, 16, ""), "order": (1, 4, ""), "Ts": (1e-4, 0.1, "s")},
    LambdaPIParams: {"lam": (0.01, 100.0, ""), "T_wg": (1e-3, 10.0, "s"), "Ts": (1e-4, 0.1, "s")},
    DirectionAwareParams: {"Ts": (1e-4, 0.1, "s")},
    VacuumModel: {
        "c1": (0.01, 100.0, "% position per % duty"),
        "c2": (-1000.0, 1000.0, "%"),
        "hyst_pct": (0.0, 50.0, "duty %"),
        "T_wg": (1e-3, 10.0, "s"),
        "fit_ramps_pct": (-1e6, 100.0, "%"),
        "fit_ident_pct": (-1e6, 100.0, "%"),
        "fit_valid_pct": (-1e6, 100.0, "%"),
    },
    Model: {
        "K_motor": (-1000.0, -0.1, "(%/s)/% PWM"),
        "T_motor": (1e-4, 1.0, "s"),
        "L_motor": (0.0, 0.2, "s"),
        "friction_coulomb_pct": (0.0, 20.0, "% PWM"),
        "friction_static_pct": (0.0, 20.0, "% PWM"),
        "Ts": (1e-4, 0.1, "s"),
    },
    Spread: {"stop_pct": (0.0, 25.0, "%"), "sensor_gain_rel": (0.0, 0.5, "")},
}
# string fields with a fixed set of values
CHOICES: dict[tuple[type, str], tuple[str, ...]] = {
    (EcuConfig, "actuator"): tuple(DEFAULT_CONTROLLER),
    (EcuConfig, "controller"): tuple(CONTROLLER_PARAMS),
    (Calibration, "source"): ("nominal", "eol", "autofind"),
    (PulsationParams, "kind"): ("ellip", "butter"),
}
ACTUATORS = ("electric", "vacuum")
UNIT_SECTIONS = {"electric": "electric", "vacuum": "vacuum"}
