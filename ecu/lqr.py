"""LQR state feedback of eq. (8)-(12), with optional integral action.

J = integral of x' Q x + u^2 (eq. 9), P from the continuous algebraic Riccati
equation eq. (11) (``scipy.linalg.solve_continuous_are``), L = B' P (eq. 10)
and u = l2 (r - x2) - l1 x1 (eq. 12, l0 = l2 for unit static gain).

The paper notes that friction and limited resolution can leave a static
error and that an integral part can be added to the sum.  Here that is done
the LQR way: the state is augmented with xi = integral of (r - x2) dt, its
weight qi is a third diagonal entry of Q, and the same Riccati equation gives
[l1, l2, li]; with qi = 0 the design is the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbc.errors import ConfigError
from ecu.model import Array


@dataclass(frozen=True)
class LqrDesign:
    """The result of one LQR design."""

    L: Array  # (1, 2) or (1, 3): [l1, l2] or [l1, l2, li]
    P: Array  # Riccati solution
    A: Array  # the (possibly augmented) design model
    B: Array
    Q: Array
    R: Array

    @property
    def l1(self) -> float:
        return float(self.L[0, 0])

    @property
    def l2(self) -> float:
        return float(self.L[0, 1])

    @property
    def li(self) -> float:
        return float(self.L[0, 2]) if self.L.shape[1] > 2 else 0.0

    def riccati_residual(self) -> float:
        """Max |Q + A'P + PA - P B R^-1 B' P| (eq. 11): zero for an exact solution."""
        A, B, P, Q, R = self.A, self.B, self.P, self.Q, self.R
        res = Q + A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T) @ P
        return float(np.max(np.abs(res)))


def design(A: Array, B: Array, q1: float, q2: float, qi: float = 0.0, r: float = 1.0) -> LqrDesign:
    """LQR on eq. (3) with Q = diag(q1, q2[, qi]) and R = r (the paper's r = 1)."""
    if q1 < 0 or q2 <= 0 or qi < 0 or r <= 0:
        raise ConfigError("LQR weights: need q1 >= 0, q2 > 0, qi >= 0, r > 0")
    if qi > 0:
        # xi' = r - x2: for the regulator design (r = 0) xi' = -x2
        A = np.block([[A, np.zeros((2, 1))], [np.array([[0.0, -1.0, 0.0]])]])
        B = np.vstack([B, [[0.0]]])
        Q = np.diag([q1, q2, qi])
    else:
        Q = np.diag([q1, q2])
    R = np.array([[r]])
    import scipy.linalg  # imported on use: the design runs once, the import would cost every start

    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    L = np.linalg.solve(R, B.T @ P)
    return LqrDesign(L=L, P=P, A=A, B=B, Q=Q, R=R)
