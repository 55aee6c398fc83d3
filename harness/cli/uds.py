"""``wgbench uds``: diagnostics of the running ECU over UDS on ISO-TP, with udsoncan's Client, on any python-can bus."""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Callable, Iterator
from typing import Any

from harness.cli.args import BusOptions, add_bus_arguments


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``uds dtcs|clear|read|write|autofind|reset``."""
    help_text = "UDS diagnostics of the ECU (ISO 14229 over ISO-TP: requests 0x7E0, responses 0x7E8)"
    p = subparsers.add_parser("uds", help=help_text, description=help_text)
    commands = p.add_subparsers(dest="uds_command", required=True, metavar="SERVICE")

    def command(name: str, text: str, handler: Callable[[Any, argparse.Namespace], int]) -> argparse.ArgumentParser:
        c = commands.add_parser(name, help=text, description=text)
        add_bus_arguments(c)
        c.add_argument("--timeout", type=float, default=5.0, help="P2/request timeout in seconds (default 5)")
        c.set_defaults(handler=lambda args: _run(args, handler))
        return c

    c = command("dtcs", "DTCs by status mask, with their status byte, freeze frame and counters", _dtcs)
    c.add_argument("--mask", type=lambda s: int(s, 0), default=0xFF, help="DTC status mask (default 0xFF)")
    command("clear", "ClearDiagnosticInformation of every DTC (group 0xFFFFFF)", _clear)
    c = command("read", "ReadDataByIdentifier (a DID number or name, see --list)", _read)
    c.add_argument("did", nargs="?", help="e.g. 0x0101 or live")
    c.add_argument("--list", action="store_true", help="list the DIDs")
    c = command("write", "WriteDataByIdentifier of a calibration value (extended session, security access)", _write)
    c.add_argument("did", help="0x0120 / friction-ff or 0x0121 / landing-band")
    c.add_argument("value", type=float, help="physical value (%%)")
    command("autofind", "RoutineControl 0xFF00: learn the end stops, wait for the result", _autofind)
    command("reset", "ECUReset hard (0x01): the ECU application restarts, calibration kept", _reset)


def _did(text: str) -> int:
    from harness.nodes.tester import DID_NAMES

    return DID_NAMES[text] if text in DID_NAMES else int(text, 0)


@contextlib.contextmanager
def _client(args: argparse.Namespace) -> Iterator[Any]:
    import can
    from udsoncan.client import Client

    from harness.buses.factory import open_bus
    from harness.nodes.tester import bus_connection, client_config

    bus_opts = BusOptions.from_namespace(args)
    bus = open_bus(bus_opts.spec, allow_lan_multicast=bus_opts.allow_lan_multicast)
    notifier = can.Notifier(bus, [], timeout=0.05)
    try:
        conn = bus_connection(bus, notifier)
        config = client_config(p2_timeout=args.timeout, request_timeout=max(args.timeout, 30.0))
        with Client(conn, config=config) as client:
            yield client
    finally:
        notifier.stop()
        bus.shutdown()


def _run(args: argparse.Namespace, handler: Callable[[Any, argparse.Namespace], int]) -> int:
    from udsoncan.exceptions import NegativeResponseException, TimeoutException

    if getattr(args, "list", False):
        from harness.nodes.tester import DID_NAMES

        for name, did in DID_NAMES.items():
            print(f"0x{did:04X}  {name}")
        return 0
    try:
        with _client(args) as client:
            return handler(client, args)
    except NegativeResponseException as err:
        print(f"uds: negative response 0x{err.response.code:02X} ({err.response.code_name})")
        return 1
    except TimeoutException as err:
        print(f"uds: no response ({err})")
        return 1


def _dtcs(client: Any, args: argparse.Namespace) -> int:
    from harness.nodes.tester import DTC_NAMES

    dtcs = client.get_dtc_by_status_mask(args.mask).service_data.dtcs
    print(f"{len(dtcs)} DTC(s) with status & 0x{args.mask:02X}")
    for dtc in dtcs:
        status = dtc.status.get_byte_as_int()
        print(f"  {dtc.id:06X} {DTC_NAMES.get(dtc.id, '?'):<22} status 0x{status:02X}")
        snap = client.get_dtc_snapshot_by_dtc_number(dtc.id, record_number=1).service_data.dtcs[0]
        for s in snap.snapshots:
            print(f"      snapshot 0x{s.did:04X} = {s.data:g}")
        ext = client.get_dtc_extended_data_by_dtc_number(dtc.id, 0xFF).service_data.dtcs[0]
        counters = {e.record_number: e.raw_data[0] for e in ext.extended_data}
        print(f"      occurrences {counters.get(1, 0)}, aging {counters.get(2, 0)} cycle(s)")
    return 0


def _clear(client: Any, args: argparse.Namespace) -> int:
    client.clear_dtc(0xFFFFFF)
    print("uds: DTCs cleared")
    return 0


def _read(client: Any, args: argparse.Namespace) -> int:
    if args.did is None:
        print("uds read: give a DID (or --list)")
        return 2
    did = _did(args.did)
    value = client.read_data_by_identifier(did).service_data.values[did]
    print(f"0x{did:04X} = {value}")
    return 0


def _write(client: Any, args: argparse.Namespace) -> int:
    did = _did(args.did)
    client.change_session(3)
    client.unlock_security_access(1)
    client.write_data_by_identifier(did, args.value)
    value = client.read_data_by_identifier(did).service_data.values[did]
    print(f"0x{did:04X} written: {value}")
    return 0


def _autofind(client: Any, args: argparse.Namespace) -> int:
    client.change_session(3)
    record = client.start_routine(0xFF00).service_data.routine_status_record
    state = record[0]
    v_closed, v_open = int.from_bytes(record[1:3], "big") * 1e-4, int.from_bytes(record[3:5], "big") * 1e-4
    duration = int.from_bytes(record[5:7], "big") * 1e-3
    print(f"auto-find: state {state}, stops {v_closed:.4f} V closed / {v_open:.4f} V open, {duration:.3f} s")
    return 0


def _reset(client: Any, args: argparse.Namespace) -> int:
    client.ecu_reset(1)
    print("uds: ECU reset")
    return 0
