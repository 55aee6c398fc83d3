"""The hot paths' own arithmetic (dbc.fastmath) gives what the builtins give, to the bit."""

from __future__ import annotations

import math
import random

import pytest

from dbc.fastmath import gauss, round_half_even

# ties either way, the floats next to them, the narrow range (-0.5, 0) where x - floor(x) rounds,
# and large magnitudes (no fraction left)
TRICKY = [
    0.0,
    -0.0,
    0.5,
    1.5,
    2.5,
    -0.5,
    -1.5,
    -2.5,
    0.49999999999999994,
    -0.49999999999999994,
    -0.5000000000000001,
    -0.2500000000000001,
    -1e-300,
    1e-300,
    4503599627370495.5,
    -4503599627370495.5,
    4503599627370497.0,
    2.0**60,
    -(2.0**60),
    65535.49999999999,
    6553.5,
]


@pytest.mark.parametrize(
    "x", TRICKY + [math.nextafter(t, math.inf) for t in TRICKY] + [math.nextafter(t, -math.inf) for t in TRICKY]
)
def test_round_half_even_is_round_on_the_edge_cases(x: float) -> None:
    assert round_half_even(x) == round(x)
    assert type(round_half_even(x)) is int


def test_round_half_even_is_round_on_600_000_draws() -> None:
    rng = random.Random(7)
    for _ in range(200_000):
        for x in (rng.uniform(-70000.0, 70000.0), rng.uniform(-2.0, 2.0), rng.randint(-9999, 9999) / 2.0):
            assert round_half_even(x) == round(x), x


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_round_half_even_raises_as_round(bad: float) -> None:
    with pytest.raises(type(_raised(round, bad))):
        round_half_even(bad)


def _raised(fn: object, x: float) -> BaseException:
    try:
        fn(x)  # type: ignore[operator]
    except (OverflowError, ValueError) as err:
        return err
    raise AssertionError(f"{fn}({x}) did not raise")


def test_gauss_draws_what_random_gauss_draws_and_leaves_the_same_state() -> None:
    ours, theirs = random.Random("sensor-noise-3"), random.Random("sensor-noise-3")
    for k in range(20_001):
        sigma = 0.0015 if k % 3 else 2.5
        assert gauss(ours, 0.25, sigma) == theirs.gauss(0.25, sigma)
        if k % 1000 == 999:  # mixed with the generator's own draws and its own gauss
            assert ours.random() == theirs.random()
            assert ours.gauss(0.0, 1.0) == theirs.gauss(0.0, 1.0)
    assert ours.getstate() == theirs.getstate()
