"""Arithmetic of the hot paths that compiles to machine instructions and gives what the builtins give.

Compiled with the other hot-path modules (``tools/build_native.py``), a call
of a builtin such as ``round`` is a call of a Python object; the functions
here are a few instructions instead, with the same results to the bit (the
tests compare them with the builtins, and the recorded logs are the same
compiled and interpreted).  :data:`NATIVE` tells a caller which it runs as:
interpreted, the builtin is the faster and is what it should call.
"""

from __future__ import annotations

import math
import random
import types
from typing import Final

TWOPI: Final = 2.0 * math.pi  # as random.py has it


def round_half_even(x: float) -> int:
    """``round(x)`` for a finite float: the nearest integer, a tie to the even one.

    Exact: ``x - floor(x)`` needs no rounding but for ``x`` in (-0.5, 0), where the
    difference is above 0.5 and its rounding can reach 0.5 at most, which the
    tie then takes to 0, as ``round`` does.  Infinity raises OverflowError and
    NaN ValueError, as ``round`` does.
    """
    r = math.floor(x)
    d = x - r
    if d > 0.5 or (d == 0.5 and r & 1):
        return r + 1
    return r


def gauss(rng: random.Random, mu: float, sigma: float) -> float:
    """``rng.gauss(mu, sigma)``: the same draw, and the same state left in ``rng``.

    Python's own algorithm (``random.Random.gauss``: Box-Muller, the second
    value of a pair kept in ``rng.gauss_next``), on ``rng``'s own generator and
    its ``gauss_next``, so that calls of either kind can be mixed.
    """
    z: object = getattr(rng, "gauss_next")  # noqa: B009  (not in the type stubs)
    setattr(rng, "gauss_next", None)  # noqa: B010
    if z is None:
        x2pi = rng.random() * TWOPI
        g2rad = math.sqrt(-2.0 * math.log(1.0 - rng.random()))
        setattr(rng, "gauss_next", math.sin(x2pi) * g2rad)  # noqa: B010
        value = math.cos(x2pi) * g2rad
    else:
        value = float(z)  # type: ignore[arg-type]  # a float, put there by a gauss
    return mu + value * sigma


# whether this module runs compiled (its functions are then builtins, not Python functions)
NATIVE: Final[bool] = not isinstance(round_half_even, types.FunctionType)
