"""From an identified model to a calibration: the observer and the LQR of eq. (3)-(12).

:func:`design` takes a :class:`~harness.nodes.params.Model` (eq. 1: K_motor,
T_motor, dead time; the Coulomb friction of the fit) and gives the ECU
configuration: the controller's model (eq. 3, discretised by ZOH, eq. 5), the
dead time as whole samples known to the observer, the LQR weights and the
Kalman covariances kept at their design values (the paper's reasoning, q2 >>
q1; they are chosen for the structure, not for one unit), the friction
feed-forward from the identified Coulomb friction, and the constants of the
reference trajectory (two degrees of freedom: the demand shaped by a critically
damped second order of ``REF_WN``, its speed and acceleration fed forward
through the model, so that the LQR only corrects what the model misses -- on
a population of units that differ from the model this is what keeps small steps
from overshooting), and the constants of the features that depend on the plant: the soft-landing look-ahead (dead time +
time constant) and the end-stop find's feed-forward gain, friction and
look-ahead (dead time + time constant + half its speed window).

Numbers are rounded to what an identification resolves (0.1 %/s per % on
K, 0.1 ms on T, whole samples on the dead time, 0.1 % PWM on friction), so a
re-identification of the same unit gives the same calibration.
"""

from __future__ import annotations

import math
from dataclasses import replace

from ecu.app import EcuConfig
from ecu.autofind import AutoFindParams
from ecu.electric import ElectricControllerParams
from ecu.softlanding import SoftLandingParams
from harness.nodes.params import Model

REF_WN = 40.0  # rad/s: 2 % of a step in 0.15 s plus the dead time, within fig. 14's 0.3 s


def design(model: Model, base: EcuConfig | None = None) -> EcuConfig:
    """The ECU configuration designed for ``model`` (other settings from ``base``, default the ECU's)."""
    base = base or EcuConfig()
    ctl = base.controller_params if isinstance(base.controller_params, ElectricControllerParams) else None
    ctl = ctl or ElectricControllerParams()
    ts = ctl.Ts
    K = round(model.K_motor, 1)
    T = round(model.T_motor, 4)
    delay = max(0, round(model.L_motor / ts))
    friction = round(model.friction_coulomb_pct, 1)
    lag = delay * ts + T  # dead time + motor time constant
    soft = replace(ctl.soft_landing or SoftLandingParams(), lookahead_s=round(lag, 3))
    params = replace(
        ctl,
        K_motor=K,
        T_motor=T,
        delay_steps=delay,
        friction_ff_pct=friction,
        ref_wn=REF_WN,
        soft_landing=soft if ctl.soft_landing is not None else None,
    )
    af = base.autofind or AutoFindParams()
    autofind = replace(
        af,
        K_motor=-K,
        friction_pct=friction,
        lookahead_s=math.ceil((lag + 0.5 * af.deriv_window_s) * 100.0 - 1e-9) / 100.0,  # to 10 ms, upwards
    )
    return replace(base, actuator="electric", controller=None, controller_params=params, autofind=autofind)
