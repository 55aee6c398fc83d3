"""``wgbench schema``: the JSON Schema of a command's ``--json`` document (docs/json.md)."""

from __future__ import annotations

import argparse


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``schema``."""
    from harness.cli.schemas import SCHEMAS

    help_text = "print the JSON Schema of a command's --json document"
    p = subparsers.add_parser("schema", help=help_text, description=help_text)
    p.add_argument("name", choices=sorted(SCHEMAS), help="the command")
    p.set_defaults(handler=_schema)


def _schema(args: argparse.Namespace) -> int:
    import json

    from harness.cli.schemas import SCHEMAS

    print(json.dumps(SCHEMAS[args.name], indent=1))
    return 0
