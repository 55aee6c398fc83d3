"""Dither for a valve that static friction holds short of its demand.

Static friction holds a valve at rest wherever the position loop's drive
there falls inside the friction band: up to static friction over the
proportional gain away from the demand, 0.5-1 % of travel on the units with
the most of it, which the integral takes 100-200 ms to wind through and then
overshoots on breaking away (the excess of static over Coulomb friction).

So a valve at rest for ``rest_samples`` with an error between ``on_pct`` and
``max_pct`` gets a square dither of ``amplitude_pct`` around the command, of
``period_samples``, until the error is within ``off_pct`` or the demand
moves on.  Each half period breaks the valve away, so it creeps at a speed
the command's mean sets: the loop sees the friction as a damping instead of
a band.  A larger error is the loop's to remove, not friction's.

The emulator's motor has no electrical lag (its dead time stands for the
PWM filtering), so every sample of the dither acts on the shaft; a real
H-bridge and winding filter a 125 Hz square wave somewhat, and the
amplitude is a calibration to check on the unit.

Pure and clock-free: one :meth:`StictionDither.step` per sample.
"""

from __future__ import annotations


class StictionDither:
    """The dither's state: off, or the sample within its period."""

    def __init__(
        self,
        amplitude_pct: float,
        period_samples: int,
        rest_samples: int,
        on_pct: float,
        off_pct: float,
        max_pct: float,
    ) -> None:
        self.amplitude_pct = amplitude_pct
        self.period = max(2, period_samples)
        self.rest = max(1, rest_samples)
        self.on_pct, self.off_pct, self.max_pct = on_pct, off_pct, max_pct
        self.k = -1  # sample within the period; -1: off
        self.demand_pct = 0.0  # the demand it started on

    @property
    def active(self) -> bool:
        return self.k >= 0

    def reset(self) -> None:
        self.k = -1

    def step(self, rest_samples: int, error_pct: float, demand_pct: float) -> float:
        """The dither to add to this sample's command, % PWM; ``rest_samples``: how long the valve has been at rest."""
        k = self.k
        on = self.on_pct
        if k >= 0 and (-self.off_pct <= error_pct <= self.off_pct or not -on <= demand_pct - self.demand_pct <= on):
            k = self.k = -1
        if k < 0:
            if not self.amplitude_pct or rest_samples < self.rest or not on < abs(error_pct) < self.max_pct:
                return 0.0
            k, self.demand_pct = 0, demand_pct
        self.k = (k + 1) % self.period
        return self.amplitude_pct if 2 * k < self.period else -self.amplitude_pct
