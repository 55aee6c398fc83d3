"""Electric servo model for control: eq. (3) and its ZOH discretisation eq. (5).

State x = [x1, x2] = [speed %/s, position %], input u = PWM - 50 % (the
paper's convention: PWM 50 % = no torque), output y = x2.

Eq. (3) as printed has A's second row [0 1], which would make position grow
exponentially by itself and have nothing to do with speed.  The text says
position is the integral of speed (the 1/s factor of eq. 1), i.e.
x2' = x1, so the second row is [1 0]; that is what is implemented.

Sign: position % counts towards closed (100 % = closed) while a PWM above
50 % opens, so in these coordinates K_motor is negative.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from dbc.errors import ConfigError

Array = NDArray[np.float64]


def continuous_model(K_motor: float, T_motor: float) -> tuple[Array, Array, Array]:
    """(A, B, C) of eq. (3), shapes (2, 2), (2, 1), (1, 2)."""
    if T_motor <= 0:
        raise ConfigError("T_motor must be > 0")
    A = np.array([[-1.0 / T_motor, 0.0], [1.0, 0.0]])
    B = np.array([[K_motor / T_motor], [0.0]])
    C = np.array([[0.0, 1.0]])
    return A, B, C


def zoh(A: Array, B: Array, Ts: float) -> tuple[Array, Array]:
    """(F, G) of eq. (4) by eq. (5): expm([[A Ts, B Ts], [0, 0]]) = [[F, G], [0, I]]."""
    if Ts <= 0:
        raise ConfigError("sample time must be > 0")
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * Ts
    M[:n, n:] = B * Ts
    import scipy.linalg  # imported on use: the design runs once, the import would cost every start

    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n:]
