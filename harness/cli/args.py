"""Argument groups shared by several ``wgbench`` commands, one constructor each.

* the bus: ``--bus`` and ``--allow-lan-multicast``, read back as a
  :class:`BusOptions`;
* the node scheduling options: ``--spin-us``, ``--rt-priority``,
  ``--slice-us``, ``--loop-every-ms``, read back as a :class:`Scheduling`
  (in seconds), which also builds them again for a launcher's children;
* the unit: ``--seed``, whose default and help each command chooses;
* the number checks every numeric option uses as its ``type=``: each
  refuses NaN, infinities and values that mean nothing for that option
  with one argparse error line (exit 2).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from harness.runtime.rtclock import DEFAULT_HOLD_S, DEFAULT_SLICE_S, DEFAULT_SPIN_S, Scheduling


# --- numbers ------------------------------------------------------------------------
def finite_float(text: str) -> float:
    """A finite number (no NaN, no infinity)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be greater than 0, not {text!r}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0."""
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, not {text!r}")
    return value


def percent(text: str) -> float:
    """A finite number from 0 to 100."""
    value = finite_float(text)
    if not 0 <= value <= 100:
        raise argparse.ArgumentTypeError(f"must be from 0 to 100 (%), not {text!r}")
    return value


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None


def positive_int(text: str) -> int:
    """An integer >= 1."""
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, not {text!r}")
    return value


def non_negative_int(text: str) -> int:
    """An integer >= 0."""
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, not {text!r}")
    return value


def rt_priority(text: str) -> int:
    """A SCHED_FIFO priority, 1..99, or 0 for none."""
    value = _integer(text)
    if not 0 <= value <= 99:
        raise argparse.ArgumentTypeError(f"must be from 0 (none) to 99, not {text!r}")
    return value


# --- the bus ------------------------------------------------------------------------
BUS_HELP = (
    "python-can bus, e.g. socketcan:vcan0 or udp_multicast:239.74.71.1[,port=N]; "
    "default: python-can's configuration (CAN_INTERFACE/CAN_CHANNEL, ~/.canrc)"
)


def add_bus_arguments(
    parser: argparse.ArgumentParser, *, help_text: str = BUS_HELP, lan_multicast: bool = True
) -> None:
    """``--bus INTERFACE:CHANNEL`` and (unless ``lan_multicast`` is false) ``--allow-lan-multicast``."""
    parser.add_argument("--bus", metavar="INTERFACE:CHANNEL", help=help_text)
    if lan_multicast:
        parser.add_argument(
            "--allow-lan-multicast",
            action="store_true",
            help="udp_multicast only: allow a group routed via a real network interface (multi-host use; "
            "without it the group must route via lo)",
        )


@dataclass(frozen=True)
class BusOptions:
    """Where a command's bus is: a ``--bus`` spec (None: python-can's configuration)."""

    spec: str | None = None
    allow_lan_multicast: bool = False

    @classmethod
    def from_namespace(cls, ns: argparse.Namespace) -> BusOptions:
        """The options :func:`add_bus_arguments` added."""
        return cls(ns.bus, getattr(ns, "allow_lan_multicast", False))

    def argv(self) -> list[str]:
        """The same options again, for a child process."""
        return (["--bus", self.spec] if self.spec else []) + ["--allow-lan-multicast"] * self.allow_lan_multicast


# --- scheduling ---------------------------------------------------------------------
SCHEDULING_HELP = {
    "spin_us": f"busy-wait this long before each deadline (default {DEFAULT_SPIN_S * 1e6:g} us; 0: sleep only)",
    "rt_priority": "run SCHED_FIFO at priority N (1..99; needs root): bounded wake-up latency on a busy machine",
    "slice_us": f"without --rt-priority: ask the fair scheduler for this time slice (Linux >= 6.12, no privilege; "
    f"default {DEFAULT_SLICE_S * 1e6:g} us; 0: the kernel's default)",
    "loop_every_ms": f"give the event loop a turn every MS of ticks, sleeping to each tick's deadline in between: "
    f"less CPU, signals answered within MS (default {DEFAULT_HOLD_S * 1e3:g}; 0: after every tick)",
}


def add_scheduling_arguments(
    parser: argparse.ArgumentParser,
    *,
    spin_default_s: float | None = DEFAULT_SPIN_S,
    help_text: Mapping[str, str] | None = None,
) -> None:
    """``--spin-us`` (unless ``spin_default_s`` is None), ``--rt-priority``, ``--slice-us``, ``--loop-every-ms``.

    ``help_text`` replaces the help of some of them (keys: their ``dest``).
    """
    helps = {**SCHEDULING_HELP, **(help_text or {})}
    if spin_default_s is not None:
        parser.add_argument("--spin-us", type=non_negative_float, default=spin_default_s * 1e6, help=helps["spin_us"])
    parser.add_argument("--rt-priority", type=rt_priority, default=0, metavar="N", help=helps["rt_priority"])
    parser.add_argument(
        "--slice-us", type=non_negative_float, default=DEFAULT_SLICE_S * 1e6, metavar="US", help=helps["slice_us"]
    )
    parser.add_argument(
        "--loop-every-ms",
        type=non_negative_float,
        default=DEFAULT_HOLD_S * 1e3,
        metavar="MS",
        help=helps["loop_every_ms"],
    )


def scheduling_from_namespace(ns: argparse.Namespace) -> Scheduling:
    """The options :func:`add_scheduling_arguments` added (no ``--spin-us``: the nodes' default)."""
    spin_us = getattr(ns, "spin_us", None)
    return Scheduling(
        spin_s=DEFAULT_SPIN_S if spin_us is None else spin_us * 1e-6,
        rt_priority=ns.rt_priority,
        slice_s=ns.slice_us * 1e-6,
        hold_s=ns.loop_every_ms * 1e-3,
    )


# --- the unit -----------------------------------------------------------------------
def add_seed_argument(parser: argparse.ArgumentParser, default: int | None, help_text: str | None = None) -> None:
    """``--seed N``: the actuator unit (and noise) a command draws."""
    parser.add_argument("--seed", type=int, default=default, help=help_text)


# --- output -------------------------------------------------------------------------
def add_output_arguments(parser: argparse.ArgumentParser, *, junit: bool = False, progress: bool = False) -> None:
    """``--json`` (one document on stdout, docs/json.md), ``--junit FILE`` and ``--quiet`` (no progress bar)."""
    parser.add_argument(
        "--json",
        action="store_true",
        help="print one JSON document instead of the tables (schema: `wgbench schema COMMAND`, docs/json.md)",
    )
    if junit:
        parser.add_argument("--junit", type=Path, metavar="FILE", help="also write a JUnit XML report")
    if progress:
        parser.add_argument(
            "-q", "--quiet", action="store_true", help="no progress bar (there is none when stderr is not a terminal)"
        )
