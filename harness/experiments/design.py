"""From an identified model to a calibration: the observer and the LQR of eq. (3)-(12).

:func:`design` takes a :class:`~harness.nodes.params.Model` (eq. 1: K_motor,
T_motor, dead time; the Coulomb friction of the fit) and gives the ECU
configuration: the controller's model (eq. 3, discretised by ZOH, eq. 5), the
dead time as whole samples known to the observer, the LQR weights and the
Kalman covariances kept at their design values (the paper's reasoning, q2 >>
q1; they are chosen for the structure, not for one unit), the friction
feed-forward from the identified Coulomb friction, the integral action (its
weight, band and speed gate: :data:`QI`, :data:`INTEGRAL_BAND_PCT`,
:data:`INTEGRAL_SPEED_MAX_PCT_S`, and its faster rate on a stuck valve and what it gives back when the
valve breaks away: :data:`STALL_INTEGRAL_GAIN`, :data:`BREAKAWAY_CUT`; all for the population's friction),
and the constants of the reference trajectory (two degrees of freedom: the demand shaped by a critically
damped second order of ``REF_WN``, its speed and acceleration fed forward
through the model, so that the LQR only corrects what the model misses -- on
a population of units that differ from the model this is what keeps small steps
from overshooting), and the constants of the features that depend on the plant: the soft-landing look-ahead (dead time +
time constant) and the end-stop find's feed-forward gain, friction and
look-ahead (dead time + time constant + half its speed window).

The plant-dependent part is :func:`ecu.adapt.adapt`, the rule the ECU also
applies on line to the model it learns on its own unit (:mod:`ecu.plantlearn`).

:func:`design_vacuum` does the same for a vacuum actuator's eq. (6)/(7) model
(``wgbench identify --actuator vacuum``): the lambda-tuned PI or the
direction-aware controller.
"""

from __future__ import annotations

from dataclasses import replace

from dbc.errors import ConfigError
from ecu.adapt import adapt
from ecu.app import EcuConfig
from ecu.autofind import AutoFindParams
from ecu.direction_aware import DirectionAwareParams
from ecu.electric import ElectricControllerParams
from ecu.lambda_pi import LambdaPIParams
from ecu.registry import DEFAULT_CONTROLLER
from harness.nodes.params import Model, VacuumModel

REF_WN = 40.0  # rad/s: 2 % of a step in 0.15 s plus the dead time, within fig. 14's 0.3 s
# The integral action, designed for the population rather than for the one identified unit: static
# friction up to 2.5x the identified one holds the valve short of a small step's 2 % band, and the
# integral is what moves it.  Twice the LQR's default weight on it, acting within 5 % of the demand
# (the default: 3 %), but only while the valve moves slower than 100 %/s: winding up during the
# approach is what made small steps overshoot.  `wgbench verify --population 200`, population seeds
# 0 / 1 / 2 (units within spec; units whose every step overshoots <= 5 %; units stable):
#   the defaults (qi 100, band 3 %, always):   60 / 45 / 63;   174 / 164 / 175;   199 / 200 / 197
#   qi 200, band 5 %, always:                  91 / 85 / 97;   140 / 145 / 156;   199 / 200 / 197
#   qi 200, band 5 %, below 100 %/s (these):   96 / 96 / 107;  177 / 178 / 172;   199 / 200 / 196
QI = 200.0
INTEGRAL_BAND_PCT = 5.0
INTEGRAL_SPEED_MAX_PCT_S = 100.0
# Where static friction holds the valve short of the demand (at rest for the stall time), the integral
# runs at three times its rate; and once the valve breaks away it gives back half of what it gained while
# stuck (the excess of static over Coulomb friction, which would otherwise carry it past the demand).
# Same measure as above, with the integral action above:
#   without (rate x1, nothing given back):     96 / 96 / 107;   177 / 178 / 172;   199 / 200 / 196
#   rate x3, half given back (these):          117 / 120 / 129; 177 / 172 / 178;   199 / 200 / 196
#   rate x4, 0.6 given back:                   111 / 105 / -;   (seeds 0 / 1 only: more steady-state misses)
#   on the first 100 units of seed 0: without 48, rate x3 with nothing given back 48, x3 with 0.3 given
#   back 56, 0.5 given back 64, 0.8 given back 50; x2 with 0.5 given back 63; x6 with nothing, 24 (and
#   28 units hunting)
STALL_INTEGRAL_GAIN = 3.0
BREAKAWAY_CUT = 0.5


def design(model: Model, base: EcuConfig | None = None) -> EcuConfig:
    """The ECU configuration designed for ``model`` (other settings from ``base``, default the ECU's)."""
    base = base or EcuConfig()
    ctl = base.controller_params if isinstance(base.controller_params, ElectricControllerParams) else None
    ctl = replace(
        ctl or ElectricControllerParams(),
        ref_wn=REF_WN,
        qi=QI,
        integral_band_pct=INTEGRAL_BAND_PCT,
        integral_speed_max_pct_s=INTEGRAL_SPEED_MAX_PCT_S,
        stall_integral_gain=STALL_INTEGRAL_GAIN,
        breakaway_cut=BREAKAWAY_CUT,
    )
    params, autofind = adapt(ctl, base.autofind or AutoFindParams(), model)  # the rule the ECU applies on line
    return replace(base, actuator="electric", controller=None, controller_params=params, autofind=autofind)


def design_vacuum(model: VacuumModel, base: EcuConfig | None = None, controller: str | None = None) -> EcuConfig:
    """The vacuum ECU's configuration for an identified eq. (6)/(7) model.

    The lambda-tuned PI (the default) takes the static map and T_wg, its lambda from ``base`` (or its
    default); the direction-aware controller the static map and the duty hysteresis, the rest of its
    design from ``base`` (it is reasoned in :mod:`ecu.direction_aware`, not identified).  Rounded
    to what the identification resolves (c1 to 0.01, c2 to 0.1 %, hysteresis to 0.1 % duty, T_wg to
    1 ms), so re-identifying the same unit gives the same calibration.
    """
    if base is None or base.actuator != "vacuum":
        base = EcuConfig(actuator="vacuum")
    name = controller or base.controller or DEFAULT_CONTROLLER["vacuum"]
    c1, c2 = round(model.c1, 2), round(model.c2, 1)
    params: LambdaPIParams | DirectionAwareParams
    if name == "lambda-pi":
        own = base.controller_params if isinstance(base.controller_params, LambdaPIParams) else LambdaPIParams()
        params = replace(own, c1=c1, c2=c2, T_wg=round(model.T_wg, 3))
    elif name == "direction-aware":
        da = base.controller_params if isinstance(base.controller_params, DirectionAwareParams) else None
        params = replace(da or DirectionAwareParams(), c1=c1, c2=c2, hyst_pct=round(model.hyst_pct, 1))
    else:
        raise ConfigError(f"no vacuum design for controller {name!r}; choose lambda-pi or direction-aware")
    controller_name = None if name == DEFAULT_CONTROLLER["vacuum"] else name
    return replace(base, actuator="vacuum", controller=controller_name, controller_params=params)
