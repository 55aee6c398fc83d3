"""Opening the bench's CAN bus from a ``--bus interface:channel`` spec, safely.

``open_bus("socketcan:vcan0")`` opens any python-can interface;
``open_bus(None)`` honours python-can's own configuration (``CAN_INTERFACE``
/ ``CAN_CHANNEL`` / ``CAN_CONFIG`` environment variables, ``~/.canrc``).
Extra bus arguments follow the channel after commas:
``udp_multicast:239.74.71.1,port=43114`` or ``pcan:PCAN_USBBUS1,bitrate=500000``.

``udp_multicast`` sends UDP datagrams to whichever interface routes its
group, normally the LAN.  Every udp_multicast bus this module opens is
therefore checked first: the group must be IPv4 in 239.0.0.0/8
(administratively scoped) and ``ip route get <group>`` must say ``dev lo``
(a loopback-only network namespace, see docs/realtime.md), and the TTL
defaults to 0, which Linux delivers to local sockets only.  Real multi-host
use needs the explicit ``allow_lan_multicast`` override.  The bus is
:class:`~harness.buses.udp.LoopbackUdpMulticastBus`: python-can's, with its
own echoes dropped at the socket.

Any failure is one :class:`~dbc.errors.BusSetupError` line, no traceback.
"""

from __future__ import annotations

import errno
import ipaddress
import shutil
import socket
import subprocess
from dataclasses import dataclass, field
from typing import Any

import can
import can.util

from dbc.errors import BusSetupError
from harness.buses.udp import LoopbackUdpMulticastBus

TEST_GROUP = "239.74.71.1"  # the tests' multicast group (also in .ci/run)
DEFAULT_PORT = 43113  # python-can's own default: can.logger, can.viewer, cantools monitor join without options
ADMIN_SCOPE = ipaddress.ip_network("239.0.0.0/8")
RCVBUF_BYTES = 4 << 20  # ~5000 queued datagrams instead of the default ~256

CONFIG_HINT = "pass --bus interface:channel, or set CAN_INTERFACE/CAN_CHANNEL or ~/.canrc"
LOOPBACK_HINT = (
    "run it inside a loopback-only network namespace: "
    "unshare -n sh -c 'ip link set lo up; ip link set lo multicast on; ip route add 224.0.0.0/4 dev lo; ...' "
    "(docs/realtime.md), or pass --allow-lan-multicast for a real multi-host bus"
)


@dataclass(frozen=True)
class BusSpec:
    """A parsed ``interface:channel[,key=value...]``; None fields come from python-can's config."""

    interface: str | None = None
    channel: str | None = None
    options: dict[str, Any] = field(default_factory=dict)

    def __str__(self) -> str:
        if self.interface is None:
            return "python-can configuration"
        text = self.interface if self.channel is None else f"{self.interface}:{self.channel}"
        return text + "".join(f",{k}={v}" for k, v in self.options.items())


def parse_bus(spec: str | None) -> BusSpec:
    """Parse ``--bus``; None or "" means: use python-can's configuration."""
    if not spec:
        return BusSpec()
    head, *opts = spec.split(",")
    interface, sep, channel = head.partition(":")
    if not interface:
        raise BusSetupError(f"--bus {spec!r}: expected interface:channel, e.g. socketcan:vcan0")
    options: dict[str, Any] = {}
    for opt in opts:
        key, eq, value = opt.partition("=")
        if not eq or not key.strip():
            raise BusSetupError(f"--bus {spec!r}: option {opt!r} is not key=value")
        options[key.strip()] = can.util.cast_from_string(value.strip())
    return BusSpec(interface, channel if sep and channel else None, options)


def multicast_route_dev(group: str) -> str:
    """The network device the kernel routes ``group`` through (``ip route get``)."""
    ip = shutil.which("ip")
    if ip is None:
        raise BusSetupError("udp_multicast: cannot check the route of the group: the `ip` command is missing")
    try:
        out = subprocess.run([ip, "-o", "route", "get", group], capture_output=True, text=True, timeout=5, check=False)
    except (OSError, subprocess.TimeoutExpired) as err:
        raise BusSetupError(f"udp_multicast: `ip route get {group}` failed: {err}") from err
    words = out.stdout.split()
    if out.returncode != 0 or "dev" not in words[:-1]:
        reason = out.stderr.strip() or out.stdout.strip() or f"exit {out.returncode}"
        raise BusSetupError(f"udp_multicast: no route to {group} ({reason}); {LOOPBACK_HINT}")
    return words[words.index("dev") + 1]


def check_multicast(group: str, allow_lan: bool = False) -> None:
    """Refuse a udp_multicast group that is not IPv4 admin-scoped or not routed via ``lo``."""
    try:
        addr = ipaddress.ip_address(group)
    except ValueError:
        raise BusSetupError(f"udp_multicast: channel {group!r} is not an IP address") from None
    if addr.version != 4 or addr not in ADMIN_SCOPE:
        raise BusSetupError(f"udp_multicast: use an IPv4 group in {ADMIN_SCOPE} (e.g. {TEST_GROUP}), not {group}")
    if allow_lan:
        return
    dev = multicast_route_dev(group)
    if dev != "lo":
        raise BusSetupError(f"udp_multicast: group {group} routes via dev {dev}, not lo: refusing; {LOOPBACK_HINT}")


def resolve(spec: BusSpec) -> dict[str, Any]:
    """The full bus configuration: the spec over python-can's configuration."""
    given: dict[str, Any] = dict(spec.options)
    if spec.interface is not None:
        given["interface"] = spec.interface
    if spec.channel is not None:
        given["channel"] = spec.channel
    try:
        config: dict[str, Any] = dict(can.util.load_config(config=given))
    except can.CanInterfaceNotImplementedError as err:
        if spec.interface is None:
            raise BusSetupError(f"no --bus given, and python-can's configuration: {err} ({CONFIG_HINT})") from err
        raise BusSetupError(f"bus {spec}: {err}") from err
    except (ValueError, TypeError) as err:  # python-can's own checks of the values (port, bitrate, ...)
        raise BusSetupError(f"bus {spec}: {err}") from err
    if config.get("interface") is None:
        raise BusSetupError(f"no --bus given and python-can has no configuration ({CONFIG_HINT})")
    return config


def open_bus(spec: str | BusSpec | None, *, allow_lan_multicast: bool = False) -> can.BusABC:
    """Open the bus described by ``spec`` (see the module docstring); BusSetupError on failure."""
    parsed = spec if isinstance(spec, BusSpec) else parse_bus(spec)
    config = resolve(parsed)
    if config["interface"] == "udp_multicast":
        if config.get("channel") is None:
            config["channel"] = TEST_GROUP
        config["channel"] = str(config["channel"])
        check_multicast(config["channel"], allow_lan_multicast)
        config.setdefault("port", DEFAULT_PORT)
        config.setdefault("hop_limit", 1 if allow_lan_multicast else 0)
        config.setdefault("fd", False)
        _check_udp_options(spec, config)
    where = f"{config['interface']}:{config.get('channel')}"
    try:
        if config["interface"] == "udp_multicast":
            bus: can.BusABC = LoopbackUdpMulticastBus(**{k: v for k, v in config.items() if k != "interface"})
        else:
            bus = can.Bus(**config)
    except (can.CanError, OSError, ValueError, TypeError, ImportError) as err:
        hint = ""
        if isinstance(err, OSError) and err.errno == errno.EAFNOSUPPORT:
            hint = " (no SocketCAN on this machine: use udp_multicast, see docs/realtime.md)"
        raise BusSetupError(f"cannot open bus {where}: {err or type(err).__name__}{hint}") from err
    if config["interface"] == "udp_multicast":
        _enlarge_rcvbuf(bus)
    return bus


def _check_udp_options(spec: str | BusSpec | None, config: dict[str, Any]) -> None:
    """One clear line for a udp_multicast option python-can would only trip over later."""
    port = config["port"]
    if type(port) is not int or not 0 < port < 65536:
        raise BusSetupError(f"bus {spec}: port={port!r} is not a UDP port (1..65535)")
    hop = config["hop_limit"]
    if type(hop) is not int or not 0 <= hop <= 255:
        raise BusSetupError(f"bus {spec}: hop_limit={hop!r} is not 0..255")
    if type(config["fd"]) is not bool:
        raise BusSetupError(f"bus {spec}: fd={config['fd']!r} is not true or false")


def _enlarge_rcvbuf(bus: can.BusABC) -> None:
    # a stalled reader (GC, scheduling, a 10 ms poll) must not overflow the
    # socket queue; root may exceed net.core.rmem_max with SO_RCVBUFFORCE
    fd = bus.fileno()
    if fd < 0:
        return
    sock = socket.socket(fileno=socket.dup(fd))
    try:
        for opt in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
            if opt is None:
                continue
            try:
                sock.setsockopt(socket.SOL_SOCKET, opt, RCVBUF_BYTES)
                return
            except OSError:
                continue
    finally:
        sock.close()


def rcvbuf_bytes(bus: can.BusABC) -> int:
    """The socket receive buffer of a socket-based bus (0 if it has none)."""
    try:
        fd = bus.fileno()
    except NotImplementedError:
        return 0
    if fd < 0:
        return 0
    sock = socket.socket(fileno=socket.dup(fd))
    try:
        return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))
    finally:
        sock.close()
