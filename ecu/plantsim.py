"""Eq. (1) with Coulomb friction, simulated sample by sample: the inner loop of the plant fit.

Pure and clock-free, compiled with the hot path (``tools/build_native.py``):
:func:`ecu.ident.fit_model` calls it a few thousand times per identification,
once per cost evaluation of its least squares.
"""

from __future__ import annotations

import math


def simulate_friction(
    K: float,
    T: float,
    fc: float,
    delay_steps: int,
    duty: list[float],
    x0: float,
    u0: float,
    ts: float,
    fs: float,
    start: int = 0,
) -> list[float]:
    """Position of eq. (1) with Coulomb friction ``fc`` and static friction ``max(fs, fc)`` (% PWM) on the
    motor's input, every ``ts`` from rest.

    ``duty`` is the commanded PWM % per sample, acting ``delay_steps`` samples
    later; the motor's input is ``-(duty - 50 - u0)`` (closing positive, as in
    the emulator's coordinates, with ``K`` the ECU's negative gain).  The
    speed follows the first-order lag exactly over each sample (ZOH), the
    position integrates it by the trapezoidal rule; at rest the shaft breaks
    away only once the drive leaves the static band, and it sticks where the
    drive is within that band and its speed would change sign.  The shaft is at
    rest at ``x0`` until sample ``start``; from there the commands act, those
    sent before it included (the record's own history; before the record, the
    motor idle at 50 %).
    """
    n = len(duty)
    fs = max(fs, fc)
    a = math.exp(-ts / T)
    b = (1.0 - a) * abs(K)
    out = [0.0] * n
    x = x0
    w = 0.0
    for k in range(n):
        out[k] = x
        if k < start:
            continue
        net = -(duty[k - delay_steps] - 50.0 - u0) if k >= delay_steps else u0
        w_old = w
        if w == 0.0:
            if -fs <= net <= fs:
                continue
            w = b * (net - fc if net > 0.0 else net + fc)
        else:
            nw = a * w + b * (net - fc if w > 0.0 else net + fc)
            if (nw > 0.0) != (w > 0.0) and -fs <= net <= fs:
                nw = 0.0
            w = nw
        x += 0.5 * (w + w_old) * ts
    return out
