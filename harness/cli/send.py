"""``wgbench send`` and the named commands that act on a running bench, every frame E2E-protected.

``send MESSAGE SIGNAL=VALUE ...`` encodes one DBC message with the codec, so
its alive counter and CRC are right (a frame typed into ``cansend`` fails the
CRC); signals not given take their DBC start value (``GenSigStartValue``) or
0, within range.  A value is a number or one of the signal's value names
(``Demand_Mode=POSITION``).  ``--repeat N --period S`` sends N frames S apart,
the counter counting up, as a cyclic sender would.

The named commands send the frames a vehicle side would: ``clear-dtc``,
``autofind`` and ``reset-stats`` a WG_Demand burst with that Demand_Request
(then two without), ``open-loop DUTY`` WG_Demand in open loop, ``fault
inject|clear|clear-all`` HIL_FaultInject.  A burst, not one frame: a
receiver that last heard another sender re-synchronises its counter on the
first frame and accepts the next.  Only one WG_Demand sender should be on
the bus (stop ``wgbench demand`` first); the ECU holds the last demand.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

from dbc.errors import ConfigError
from harness.cli.args import BusOptions, add_bus_arguments, non_negative_float, percent, positive_int

if TYPE_CHECKING:
    from dbc.codec import Codec

BURST = 10  # frames of a named command, 10 ms apart (WG_Demand's cycle)
BURST_PERIOD_S = 0.01


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``send``, ``clear-dtc``, ``autofind``, ``reset-stats``, ``open-loop`` and ``fault``."""
    help_text = "send a DBC message, alive counter and CRC filled in (signals as NAME=VALUE)"
    p = subparsers.add_parser("send", help=help_text, description=help_text)
    p.add_argument("message", help="DBC message name, e.g. WG_Demand")
    p.add_argument("signals", nargs="*", metavar="SIGNAL=VALUE", help="a number or a value name, e.g. Demand_Mode=1")
    p.add_argument("--repeat", type=positive_int, default=1, help="frames to send (default 1)")
    p.add_argument("--period", type=non_negative_float, default=None, help="seconds between frames (default: "
                   "the message's cycle time, or 0.01)")  # fmt: skip
    p.add_argument("--counter", type=int, default=0, help="alive counter of the first frame (0..15, default 0)")
    _common(p)
    p.set_defaults(handler=_send)

    for name, request, what in (
        ("clear-dtc", "CLEAR_DTC", "clear the ECU's DTCs"),
        ("autofind", "AUTOFIND", "ask the ECU to learn the end stops again"),
        ("reset-stats", "RESET_STATS", "send Demand_Request RESET_STATS (the ECU does not act on it yet)"),
        ("plant-learn", "PLANT_LEARN", "ask the electric ECU to learn its motor and redesign its controller"),
    ):
        help_text = f"running bench: {what} (a WG_Demand burst with Demand_Request {request})"
        p = subparsers.add_parser(name, help=help_text, description=help_text)
        p.add_argument(
            "--position", type=percent, help="closed-loop demand the frames carry (default: standby, no control)"
        )
        _common(p)
        p.set_defaults(handler=_request, request=request)

    help_text = "running bench: open-loop duty (WG_Demand in OPEN_LOOP mode)"
    p = subparsers.add_parser("open-loop", help=help_text, description=help_text)
    p.add_argument("duty", type=percent, help="duty %% (electric: 50 = no torque; vacuum: EPC duty)")
    _common(p)
    p.set_defaults(handler=_open_loop)

    help_text = "running bench: inject or clear an emulator fault (HIL_FaultInject; needs --fault-injection)"
    p = subparsers.add_parser("fault", help=help_text, description=help_text)
    p.add_argument("action", choices=("inject", "clear", "clear-all"))
    p.add_argument("fault", nargs="?", help="fault name (e.g. SENSOR_SHORT_GND) or number; not with clear-all")
    p.add_argument("--mode", default="VALUE", help="VALUE, FREEZE, RANDOM or OFFSET (default VALUE)")
    p.add_argument("--param", default="0", help="the fault's parameter (0: its default)")
    p.add_argument("--duration", type=non_negative_float, default=0.0, help="seconds; 0 = until cleared")
    _common(p)
    p.set_defaults(handler=_fault)


def _common(p: argparse.ArgumentParser) -> None:
    add_bus_arguments(p)
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")


# --- the values -------------------------------------------------------------------
def _signal_value(codec: Codec, message: str, signal: str, text: str) -> float:
    """``text`` as a physical value of ``message.signal``: a number or a value name; range-checked."""
    spec = codec.spec(message)
    sig = spec.message.get_signal_by_name(signal)
    choices = {str(v).upper(): float(k) for k, v in (sig.choices or {}).items()}
    try:
        value = choices[text.upper()] if text.upper() in choices else float(text)
    except ValueError:
        names = f" or one of {', '.join(str(v) for v in (sig.choices or {}).values())}" if choices else ""
        raise ConfigError(f"{message}.{signal}={text}: not a number{names}") from None
    low, high = spec.ranges.get(signal, (-math.inf, math.inf))
    if not low <= value <= high:  # also false for NaN
        raise ConfigError(f"{message}.{signal}={text}: outside {low:g}..{high:g}{' ' + sig.unit if sig.unit else ''}")
    return value


def frame_values(codec: Codec, message: str, assignments: Sequence[str]) -> dict[str, float]:
    """Every application signal of ``message``: the ``NAME=VALUE`` ``assignments``, the rest their start value."""
    if message in codec.raw:
        raise ConfigError(f"{message} is a diagnostic message (raw ISO-TP frames): use wgbench uds")
    spec = codec.spec(message)
    given: dict[str, float] = {}
    for word in assignments:
        name, eq, text = word.partition("=")
        if not eq or not name or not text:
            raise ConfigError(f"{word!r}: give signals as NAME=VALUE")
        if name in (spec.crc_signal, spec.counter_signal):
            raise ConfigError(f"{message}.{name}: the codec fills in counter and CRC (--counter sets the first)")
        if name not in spec.app_signals:
            raise ConfigError(f"{message} has no signal {name!r} (its signals: {', '.join(spec.app_signals)})")
        given[name] = _signal_value(codec, message, name, text)
    out = {}
    for name in spec.app_signals:
        if name in given:
            out[name] = given[name]
            continue
        sig = spec.message.get_signal_by_name(name)
        start = float(sig.initial) if isinstance(sig.initial, int | float) else 0.0
        low, high = spec.ranges.get(name, (start, start))
        out[name] = min(max(start, low), high)
    return out


# --- sending ----------------------------------------------------------------------
def send_frames(
    bus: BusOptions,
    frames: Sequence[tuple[str, Mapping[str, float]]],
    period_s: float,
    counter: int = 0,
) -> list[tuple[int, bytes]]:
    """Send ``frames`` (message, values) ``period_s`` apart, each message's counter counting up from ``counter``."""
    import can

    from dbc.codec import default_codec
    from harness.buses.factory import open_bus

    codec = default_codec()
    if not 0 <= counter <= 15:
        raise ConfigError(f"--counter must be from 0 to 15, not {counter}")
    counters: dict[str, int] = {}
    sent: list[tuple[int, bytes]] = []
    handle = open_bus(bus.spec, allow_lan_multicast=bus.allow_lan_multicast)
    try:
        t_next = time.monotonic()
        for i, (name, values) in enumerate(frames):
            k = counters.get(name, counter)
            counters[name] = (k + 1) & 0x0F
            fid, data = codec.encode(name, values, k)
            if i:
                t_next += period_s
                time.sleep(max(0.0, t_next - time.monotonic()))
            try:
                handle.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            except can.CanError as err:
                raise ConfigError(f"cannot send {name}: {err}") from err
            sent.append((fid, data))
    finally:
        handle.shutdown()
    return sent


def _report(args: argparse.Namespace, what: str, sent: list[tuple[int, bytes]]) -> int:
    if not args.quiet:
        first = f"{sent[0][0]:03X}#{sent[0][1].hex().upper()}"
        print(f"sent {what}: {len(sent)} frame(s), the first {first}")
    return 0


def _send(args: argparse.Namespace) -> int:
    from dbc.codec import default_codec

    codec = default_codec()
    values = frame_values(codec, args.message, args.signals)
    period = args.period
    if period is None:
        period = codec.cycle_time_s(args.message) or BURST_PERIOD_S
    sent = send_frames(BusOptions.from_namespace(args), [(args.message, values)] * args.repeat, period, args.counter)
    return _report(args, args.message, sent)


def _demand(mode: str, position: float = 0.0, request: str = "NONE", duty: float = 50.0) -> dict[str, float]:
    from dbc.values import DemandMode, DemandRequest

    return {
        "Demand_Mode": float(DemandMode[mode]),
        "Demand_Position": position,
        "Demand_Request": float(DemandRequest[request]),
        "Demand_Duty": round(duty * 2) / 2,
    }


def _request(args: argparse.Namespace) -> int:
    mode, position = ("POSITION", args.position) if args.position is not None else ("STANDBY", 0.0)
    frames = [("WG_Demand", _demand(mode, position, args.request))] * BURST
    frames += [("WG_Demand", _demand(mode, position))] * 2
    sent = send_frames(BusOptions.from_namespace(args), frames, BURST_PERIOD_S)
    where = f"position {position:g} %" if args.position is not None else "standby"
    return _report(args, f"WG_Demand with Demand_Request {args.request} ({where})", sent)


def _open_loop(args: argparse.Namespace) -> int:
    frames = [("WG_Demand", _demand("OPEN_LOOP", duty=args.duty))] * BURST
    sent = send_frames(BusOptions.from_namespace(args), frames, BURST_PERIOD_S)
    return _report(args, f"WG_Demand open loop at {args.duty:g} %", sent)


def _fault(args: argparse.Namespace) -> int:
    from dbc.codec import default_codec
    from dbc.values import FaultAction, FaultId

    codec = default_codec()
    if args.action == "clear-all":
        if args.fault is not None:
            raise ConfigError("fault clear-all takes no fault name")
        fault = "NONE"
    elif args.fault is None:
        raise ConfigError(f"fault {args.action} needs a fault name ({', '.join(f.name for f in FaultId if f)})")
    else:
        fault = args.fault
    action = {"inject": FaultAction.INJECT, "clear": FaultAction.CLEAR, "clear-all": FaultAction.CLEAR_ALL}
    words = [f"Fault_Action={int(action[args.action])}", f"Fault_Id={fault}", f"Fault_Mode={args.mode}"]
    words += [f"Fault_Param={args.param}", f"Fault_Duration={round(args.duration * 1000)}"]
    values = frame_values(codec, "HIL_FaultInject", words)
    sent = send_frames(BusOptions.from_namespace(args), [("HIL_FaultInject", values)] * 3, BURST_PERIOD_S)
    name = FaultId(int(values["Fault_Id"])).name if int(values["Fault_Id"]) in set(FaultId) else fault
    return _report(args, f"HIL_FaultInject {args.action} {name}", sent)
