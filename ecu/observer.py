"""Discrete Kalman observer of speed and position on the model of eq. (4).

The reference implementation is filterpy's ``KalmanFilter``.  The ECU's 1 kHz
loop uses :class:`ScalarKalman`, the same predict/update equations written out
for two states and one measurement (the filterpy version costs ~20 us a step,
this one ~3 us); the tests run both on the same data and require agreement
to 1e-9.

Beyond the paper, the observer can know the actuator's dead time: the input
it predicts with is the command sent ``delay_steps`` samples ago, the one
acting on the motor now.  With ``delay_steps = 0`` it is the paper's
observer.
"""

from __future__ import annotations

from collections import deque
from typing import Protocol

import numpy as np

from ecu.model import Array


class FilterpyKalman:
    """Observer built on filterpy.kalman.KalmanFilter (the reference)."""

    def __init__(self, F: Array, G: Array, H: Array, Qn: Array, Rn: float, x0: Array, P0: Array) -> None:
        # imported on use: filterpy pulls in scipy.stats, half a second at every start otherwise
        from filterpy.kalman import KalmanFilter

        kf = KalmanFilter(dim_x=2, dim_z=1, dim_u=1)
        kf.F = F.copy()
        kf.B = G.copy()
        kf.H = H.copy()
        kf.Q = Qn.copy()
        kf.R = np.array([[Rn]])
        kf.x = x0.reshape(2, 1).astype(float)
        kf.P = P0.copy()
        self.kf = kf

    def update(self, z: float) -> tuple[float, float]:
        """Correct with the measured position z; returns the estimate (x1, x2)."""
        self.kf.update(np.array([[z]]))
        return float(self.kf.x[0, 0]), float(self.kf.x[1, 0])

    def predict(self, u: float) -> None:
        """Propagate one sample with the input u acting on the plant."""
        self.kf.predict(u=np.array([[u]]))


class ScalarKalman:
    """The same filter as :class:`FilterpyKalman` for n=2, m=1, in plain floats.

    Assumes H = [0, 1] (position measured), as in eq. (4).
    """

    def __init__(self, F: Array, G: Array, H: Array, Qn: Array, Rn: float, x0: Array, P0: Array) -> None:
        if not np.allclose(H, [[0.0, 1.0]]):
            raise ValueError("ScalarKalman assumes H = [0, 1]")
        self.f11, self.f12, self.f21, self.f22 = (float(v) for v in F.ravel())
        self.g1, self.g2 = float(G[0, 0]), float(G[1, 0])
        self.q11, self.q12, self.q21, self.q22 = (float(v) for v in Qn.ravel())
        self.r = float(Rn)
        self.x1, self.x2 = float(x0.ravel()[0]), float(x0.ravel()[1])
        self.p11, self.p12, self.p21, self.p22 = (float(v) for v in P0.ravel())

    def update(self, z: float) -> tuple[float, float]:
        """Correct with the measured position z; returns the estimate (x1, x2)."""
        # update: S = P22 + R, K = P H' / S = [P12, P22] / S
        p11, p12, p21, p22 = self.p11, self.p12, self.p21, self.p22
        s = p22 + self.r
        k1, k2 = p12 / s, p22 / s
        y = z - self.x2
        x1 = self.x1 + k1 * y
        x2 = self.x2 + k2 * y
        # Joseph form as filterpy: P = (I-KH) P (I-KH)' + K R K'
        # I-KH = [[1, -k1], [0, 1-k2]]
        a, b, d = -k1, 1.0 - k2, self.r
        m11 = p11 + a * p21
        m12 = p12 + a * p22
        m21 = b * p21
        m22 = b * p22
        n11 = m11 + m12 * a
        n12 = m12 * b
        n21 = m21 + m22 * a
        n22 = m22 * b
        p11 = n11 + k1 * d * k1
        p12 = n12 + k1 * d * k2
        p21 = n21 + k2 * d * k1
        p22 = n22 + k2 * d * k2
        self.x1, self.x2 = x1, x2
        self.p11, self.p12, self.p21, self.p22 = p11, p12, p21, p22
        return x1, x2

    def predict(self, u: float) -> None:
        """Propagate one sample with the input u acting on the plant."""
        # x = F x + G u; P = F P F' + Q
        x1, x2 = self.x1, self.x2
        p11, p12, p21, p22 = self.p11, self.p12, self.p21, self.p22
        f11, f12, f21, f22 = self.f11, self.f12, self.f21, self.f22
        self.x1 = f11 * x1 + f12 * x2 + self.g1 * u
        self.x2 = f21 * x1 + f22 * x2 + self.g2 * u
        t11 = f11 * p11 + f12 * p21
        t12 = f11 * p12 + f12 * p22
        t21 = f21 * p11 + f22 * p21
        t22 = f21 * p12 + f22 * p22
        self.p11 = t11 * f11 + t12 * f12 + self.q11
        self.p12 = t11 * f21 + t12 * f22 + self.q12
        self.p21 = t21 * f11 + t22 * f12 + self.q21
        self.p22 = t21 * f21 + t22 * f22 + self.q22


class Observer(Protocol):
    """What the controllers need of an observer."""

    def update(self, z: float) -> tuple[float, float]: ...

    def predict(self, u: float) -> None: ...


OBSERVERS: dict[str, type[ScalarKalman] | type[FilterpyKalman]] = {"scalar": ScalarKalman, "filterpy": FilterpyKalman}


class DelayedInput:
    """The command history: returns the input that acts ``delay_steps`` samples later."""

    def __init__(self, delay_steps: int, u0: float = 0.0) -> None:
        self._buf: deque[float] = deque([u0] * delay_steps)

    def push(self, u: float) -> float:
        """Store the new command; return the one now acting on the plant."""
        if not self._buf:
            return u
        self._buf.append(u)
        return self._buf.popleft()
