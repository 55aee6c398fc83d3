"""From an identified model of eq. (1) to the controller's model-dependent settings.

One rule, used twice: ``wgbench design`` applies it to the reference unit's
model to make the shipped calibration (:mod:`harness.experiments.design`),
and the ECU applies it on line to the model it learned on its own unit
(:mod:`ecu.plantlearn`), keeping everything else of its calibration.

What depends on the plant: the controller's model (K, T: eq. 3, and through
it the LQR of eq. 8-12 and the observer), the dead time in whole samples
known to the observer, the friction feed-forward (the identified Coulomb
friction), the soft-landing look-ahead (dead time + time constant), and the
end-stop find's feed-forward gain, friction and look-ahead (dead time + time
constant + half its speed window).  A model with a measured static friction
(the ECU's own breakaway test) also sets the dither that frees a valve stuck
short of its demand (``DITHER_SHARE`` of that friction), the feed-forward of
the duty that balanced the valve (the return spring, engine off).  Numbers are rounded to what an
identification resolves (0.1 %/s per % on K, 0.1 ms on T, whole samples on
the dead time, 0.1 % PWM on friction), so a re-identification of the same
unit gives the same design.
"""

from __future__ import annotations

import math
from dataclasses import replace

from ecu.autofind import AutoFindParams
from ecu.electric import ElectricControllerParams
from ecu.ident import Model

# The dither's amplitude, a share of the measured static friction.  200 units (`wgbench verify
# --population 200 --learn`, population seeds 0 / 1 / 2), within spec: no dither 183 / 183 / 187
# (191 / 192 / 195 within 5 % overshoot); 0.6 of it 198 / 198 / 197; 0.8 198 / 198 / 197 (every unit
# within 5 % overshoot either way); 1.0 195 / 198 / 196 (the valve creeps faster than the loop stops it).
DITHER_SHARE = 0.8


def adapt(
    params: ElectricControllerParams, autofind: AutoFindParams, model: Model
) -> tuple[ElectricControllerParams, AutoFindParams]:
    """``params`` and ``autofind`` with their plant-dependent settings taken from ``model``."""
    ts = params.Ts
    K = round(model.K_motor, 1)
    T = round(model.T_motor, 4)
    delay = max(0, round(model.L_motor / ts))
    friction = round(model.friction_coulomb_pct, 1)
    static = model.friction_static_pct
    dither, balance = params.dither_pct, params.load_ff_pct
    if static > 0.0:  # measured by a breakaway test
        dither, balance = round(DITHER_SHARE * static, 1), round(model.u0_pct, 1)
    lag = delay * ts + T  # dead time + motor time constant
    soft = params.soft_landing
    if soft is not None:
        soft = replace(soft, lookahead_s=round(lag, 3))
    adapted = replace(
        params,
        K_motor=K,
        T_motor=T,
        delay_steps=delay,
        friction_ff_pct=friction,
        soft_landing=soft,
        dither_pct=dither,
        load_ff_pct=balance,
    )
    af = replace(
        autofind,
        K_motor=-K,
        friction_pct=friction,
        lookahead_s=math.ceil((lag + 0.5 * autofind.deriv_window_s) * 100.0 - 1e-9) / 100.0,  # to 10 ms, upwards
    )
    return adapted, af
