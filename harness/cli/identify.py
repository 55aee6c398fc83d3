"""``wgbench identify``: eq. (1) from square PWM pulses, and its model fit."""

from __future__ import annotations

import argparse

from harness.cli.args import add_seed_argument


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``identify``."""
    help_text = "identify eq. (1) from square PWM pulses and report its model fit (eq. 2)"
    p = subparsers.add_parser("identify", help=help_text, description=help_text)
    add_seed_argument(p, 1, "actuator unit (default 1)")
    p.set_defaults(handler=_identify)


def _identify(args: argparse.Namespace) -> int:
    from harness.experiments.ident import identify

    r = identify(args.seed)
    print(f"unit {args.seed}, open-loop square pulses through WG_Demand (engine off)")
    print(f"K_motor = {r.K_motor:.2f} %/s per % PWM (negative: above 50 % opens)")
    print(f"T_motor = {r.T_motor * 1e3:.1f} ms, L_motor = {r.L_motor * 1e3:.0f} ms")
    print(f"input offset u0 = {r.u0_pct:+.2f} % PWM (balances the return spring; eq. 1 assumes 0)")
    print(f"model fit (eq. 2): identification data {r.fit_ident_pct:.2f} %, validation data {r.fit_valid_pct:.2f} %")
    return 0
